//! The point fields a file may carry, by the names tools give them, shared by the PCD,
//! PLY and text readers.

use crate::Point;

/// A [`Point`] field a file column fills.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Slot {
    /// `x`, metres.
    X,
    /// `y`, metres.
    Y,
    /// `z`, metres.
    Z,
    /// `intensity` (also CloudCompare's `scalar_intensity`).
    Intensity,
    /// `time_ns` (lidarflow) or `t` (ouster-ros): nanoseconds after the frame start.
    TimeNs,
    /// `time` (velodyne ROS driver): seconds after the frame start.
    TimeS,
    /// `ring`.
    Ring,
    /// `return`.
    Return,
    /// `label`.
    Label,
    /// `cluster`.
    Cluster,
    /// `sensor` (which input of a merge).
    Sensor,
}

/// The slot a column named `name` fills (case-insensitive), if any.
pub(crate) fn slot_of(name: &str) -> Option<Slot> {
    let name = name.trim().trim_matches('"');
    let is = |s: &str| name.eq_ignore_ascii_case(s);
    Some(if is("x") {
        Slot::X
    } else if is("y") {
        Slot::Y
    } else if is("z") {
        Slot::Z
    } else if is("intensity") || is("scalar_intensity") {
        Slot::Intensity
    } else if is("time_ns") || is("t") {
        Slot::TimeNs
    } else if is("time") {
        Slot::TimeS
    } else if is("ring") {
        Slot::Ring
    } else if is("return") {
        Slot::Return
    } else if is("label") {
        Slot::Label
    } else if is("cluster") {
        Slot::Cluster
    } else if is("sensor") {
        Slot::Sensor
    } else {
        return None;
    })
}

/// Sets the field `slot` of `point` from `v`, rounding and saturating integer fields
/// (NaN gives 0).
pub(crate) fn set(point: &mut Point, slot: Slot, v: f64) {
    let sat = |v: f64, max: f64| {
        if v.is_finite() {
            v.round().clamp(0.0, max)
        } else {
            0.0
        }
    };
    match slot {
        Slot::X => point.x = v as f32,
        Slot::Y => point.y = v as f32,
        Slot::Z => point.z = v as f32,
        Slot::Intensity => point.intensity = sat(v, f64::from(u16::MAX)) as u16,
        Slot::TimeNs => point.time_offset_ns = sat(v, f64::from(u32::MAX)) as u32,
        Slot::TimeS => point.time_offset_ns = sat(v * 1e9, f64::from(u32::MAX)) as u32,
        Slot::Ring => point.ring = sat(v, 255.0) as u8,
        Slot::Return => point.return_index = sat(v, 255.0) as u8,
        Slot::Label => point.label = sat(v, 255.0) as u8,
        Slot::Cluster => point.cluster = sat(v, f64::from(u16::MAX)) as u16,
        Slot::Sensor => point.sensor = sat(v, 255.0) as u8,
    }
}

/// True when the point's coordinates are all finite. Readers skip the others: organized
/// clouds (PCL, ROS) mark a pixel without a return with NaN coordinates.
pub(crate) fn is_finite(point: &Point) -> bool {
    point.x.is_finite() && point.y.is_finite() && point.z.is_finite()
}

/// Appends `v` in the shortest decimal form that reads back as the same `f32`.
pub(crate) fn push_f32(out: &mut Vec<u8>, v: f32) {
    use std::io::Write;
    // Writing to a Vec cannot fail.
    let _ = write!(out, "{v}");
}

/// Appends a point's `x`, `y` and `z` the way [`push_f32`] does, `separator` between
/// them (the start of a text row in PCD ascii, XYZ and CSV).
pub(crate) fn push_xyz(out: &mut Vec<u8>, p: &Point, separator: u8) {
    push_f32(out, p.x);
    out.push(separator);
    push_f32(out, p.y);
    out.push(separator);
    push_f32(out, p.z);
}

/// Appends a whole text row of every field, `separator` between them, then a newline:
/// x y z intensity t ring return_index label cluster sensor (PCD ascii's and CSV's order).
pub(crate) fn push_row(out: &mut Vec<u8>, p: &Point, separator: u8) {
    use std::io::Write as _;
    push_xyz(out, p, separator);
    let s = char::from(separator);
    // Writing to a Vec cannot fail.
    let _ = writeln!(
        out,
        "{s}{}{s}{}{s}{}{s}{}{s}{}{s}{}{s}{}",
        p.intensity, p.time_offset_ns, p.ring, p.return_index, p.label, p.cluster, p.sensor
    );
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_text_row_holds_every_field_in_order() {
        let p = Point {
            x: 1.5,
            y: -2.0,
            z: 0.25,
            intensity: 7,
            time_offset_ns: 1000,
            ring: 3,
            return_index: 1,
            label: 2,
            cluster: 9,
            sensor: 4,
        };
        let mut out = Vec::new();
        push_row(&mut out, &p, b' ');
        push_row(&mut out, &p, b',');
        assert_eq!(
            out,
            b"1.5 -2 0.25 7 1000 3 1 2 9 4\n1.5,-2,0.25,7,1000,3,1,2,9,4\n"
        );
    }

    #[test]
    fn names_and_aliases_map_to_slots() {
        assert_eq!(slot_of("X"), Some(Slot::X));
        assert_eq!(slot_of("scalar_Intensity"), Some(Slot::Intensity));
        assert_eq!(slot_of("t"), Some(Slot::TimeNs));
        assert_eq!(slot_of("\"ring\""), Some(Slot::Ring));
        assert_eq!(slot_of("rgb"), None);
        let mut p = Point::default();
        set(&mut p, Slot::TimeS, 0.000_05);
        assert_eq!(p.time_offset_ns, 50_000);
        set(&mut p, Slot::Intensity, 70_000.0);
        assert_eq!(p.intensity, u16::MAX);
        set(&mut p, Slot::Ring, f64::NAN);
        assert_eq!(p.ring, 0);
        set(&mut p, Slot::Label, 2.6);
        assert_eq!(p.label, 3);
    }
}
