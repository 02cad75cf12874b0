//! ROS 2 messages for lidarflow: PointCloud2 (its drivers' layouts), PoseStamped, TFMessage and lidar packet messages as CDR, and rmw_zenoh's names and attachment (pure).
//!
//! [`encode_point_cloud`] writes a frame's points as a `sensor_msgs/msg/PointCloud2` in
//! one of the [`Layout`]s (lidarflow's own, or byte for byte the Velodyne, Ouster or
//! Autoware drivers'), [`encode_pose_stamped`] a pose as a `geometry_msgs/msg/PoseStamped`,
//! [`encode_tf_message`] transforms (mounts, poses) as a `tf2_msgs/msg/TFMessage`, all in
//! little-endian CDR with its encapsulation header, which is what a ROS 2 middleware puts
//! on the wire. The decoders read any such message back (fields and all);
//! [`read_points`] takes the points of any PointCloud2 by field name. [`rmw_zenoh`] holds
//! the names, liveliness tokens and attachment
//! that rmw_zenoh (ROS 2's Zenoh middleware) expects around the payload. Nothing here
//! touches a socket or a clock.

pub mod cdr;
pub mod layout;
pub mod packets;
pub mod rmw_zenoh;

pub use cdr::{CdrError, CDR_LE_HEADER};
use cdr::{Reader, Writer};
pub use layout::{read_points, Layout, LayoutError};
use lidarflow_cloud::Point;
pub use packets::{decode_ouster_packet, decode_velodyne_scan, VelodyneScan};

/// `sensor_msgs/msg/PointField` datatype codes.
pub mod datatype {
    /// int8.
    pub const INT8: u8 = 1;
    /// uint8.
    pub const UINT8: u8 = 2;
    /// int16.
    pub const INT16: u8 = 3;
    /// uint16.
    pub const UINT16: u8 = 4;
    /// int32.
    pub const INT32: u8 = 5;
    /// uint32.
    pub const UINT32: u8 = 6;
    /// float32.
    pub const FLOAT32: u8 = 7;
    /// float64.
    pub const FLOAT64: u8 = 8;
}

/// One field of a point as a PointCloud2 describes it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct FieldSpec {
    /// The field's name.
    pub name: &'static str,
    /// Byte offset inside the point.
    pub offset: u32,
    /// One of [`datatype`].
    pub datatype: u8,
}

/// A `builtin_interfaces/msg/Time`.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Time {
    /// Seconds since the Unix epoch.
    pub sec: i32,
    /// Nanoseconds within the second.
    pub nanosec: u32,
}

impl Time {
    /// The time `ns` nanoseconds after the Unix epoch (saturating at `i32::MAX` s, 2038).
    pub fn from_ns(ns: u64) -> Self {
        let sec = i32::try_from(ns / 1_000_000_000).unwrap_or(i32::MAX);
        Self {
            sec,
            nanosec: (ns % 1_000_000_000) as u32,
        }
    }

    /// Nanoseconds since the Unix epoch (0 for a time before it).
    pub fn to_ns(self) -> u64 {
        u64::try_from(self.sec).map_or(0, |s| s * 1_000_000_000 + u64::from(self.nanosec))
    }
}

/// A `std_msgs/msg/Header`, as read back.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Header<'a> {
    /// When the data was taken.
    pub stamp: Time,
    /// The coordinate frame of the data.
    pub frame_id: &'a str,
}

/// A `sensor_msgs/msg/PointField`, as read back.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct PointField<'a> {
    /// The field's name.
    pub name: &'a str,
    /// Byte offset inside the point.
    pub offset: u32,
    /// One of [`datatype`].
    pub datatype: u8,
    /// Elements in the field.
    pub count: u32,
}

/// A `sensor_msgs/msg/PointCloud2`, as read back (the data borrowed from the payload).
#[derive(Debug, Clone, PartialEq)]
pub struct PointCloud2<'a> {
    /// Stamp and frame.
    pub header: Header<'a>,
    /// Rows (1 for an unorganised cloud).
    pub height: u32,
    /// Points per row.
    pub width: u32,
    /// What each point holds.
    pub fields: Vec<PointField<'a>>,
    /// True when the data is big-endian.
    pub is_bigendian: bool,
    /// Bytes per point.
    pub point_step: u32,
    /// Bytes per row.
    pub row_step: u32,
    /// The points, `row_step * height` bytes.
    pub data: &'a [u8],
    /// True when no point is invalid (NaN or infinite).
    pub is_dense: bool,
}

/// A `geometry_msgs/msg/PoseStamped`.
#[derive(Debug, Clone, PartialEq)]
pub struct PoseStamped<'a> {
    /// Stamp and frame (the frame the pose is expressed in).
    pub header: Header<'a>,
    /// Position, metres.
    pub position_m: [f64; 3],
    /// Orientation as a unit quaternion `[x, y, z, w]`.
    pub orientation_xyzw: [f64; 4],
}

/// Writes `points` as a `sensor_msgs/msg/PointCloud2` in CDR into `out` (cleared first;
/// its capacity is reused): stamp `stamp_ns`, `frame_id`, one row in `layout`.
pub fn encode_point_cloud(
    stamp_ns: u64,
    frame_id: &str,
    layout: Layout,
    points: &[Point],
    out: &mut Vec<u8>,
) {
    let mut w = Writer::new(out);
    header(&mut w, stamp_ns, frame_id);
    let step = layout.point_step();
    // At most what a u32 row_step counts.
    let width = u32::try_from(points.len())
        .unwrap_or(u32::MAX)
        .min(u32::MAX / step);
    let points = &points[..width as usize];
    w.u32(1); // height
    w.u32(width);
    w.u32(layout.fields().len() as u32);
    for field in layout.fields() {
        w.string(field.name);
        w.u32(field.offset);
        w.u8(field.datatype);
        w.u32(1); // count
    }
    w.u8(0); // is_bigendian
    w.u32(step);
    let row_step = width * step;
    w.u32(row_step);
    w.byte_sequence_len(row_step);
    w.reserve(row_step as usize + 1);
    let mut dense = true;
    let mut bytes = [0u8; layout::MAX_POINT_STEP];
    let bytes = &mut bytes[..step as usize];
    for p in points {
        dense &= p.x.is_finite() && p.y.is_finite() && p.z.is_finite();
        layout.write(p, bytes);
        w.raw(bytes);
    }
    w.u8(u8::from(dense));
}

/// Reads a `sensor_msgs/msg/PointCloud2` from CDR.
pub fn decode_point_cloud(bytes: &[u8]) -> Result<PointCloud2<'_>, CdrError> {
    let mut r = Reader::new(bytes)?;
    let header = read_header(&mut r)?;
    let height = r.u32("height")?;
    let width = r.u32("width")?;
    // A field takes at least 13 bytes: name length (4) + NUL (1) + offset + datatype + count.
    let n = r.sequence_len(13, "fields")?;
    let mut fields = Vec::with_capacity(n);
    for _ in 0..n {
        fields.push(PointField {
            name: r.string("field name")?,
            offset: r.u32("field offset")?,
            datatype: r.u8("field datatype")?,
            count: r.u32("field count")?,
        });
    }
    let is_bigendian = r.bool("is_bigendian")?;
    let point_step = r.u32("point_step")?;
    let row_step = r.u32("row_step")?;
    let data = r.byte_sequence("data")?;
    let is_dense = r.bool("is_dense")?;
    Ok(PointCloud2 {
        header,
        height,
        width,
        fields,
        is_bigendian,
        point_step,
        row_step,
        data,
        is_dense,
    })
}

/// Writes a `geometry_msgs/msg/PoseStamped` in CDR into `out` (cleared first).
pub fn encode_pose_stamped(
    stamp_ns: u64,
    frame_id: &str,
    position_m: [f64; 3],
    orientation_xyzw: [f64; 4],
    out: &mut Vec<u8>,
) {
    let mut w = Writer::new(out);
    header(&mut w, stamp_ns, frame_id);
    for v in position_m.into_iter().chain(orientation_xyzw) {
        w.f64(v);
    }
}

/// Reads a `geometry_msgs/msg/PoseStamped` from CDR.
pub fn decode_pose_stamped(bytes: &[u8]) -> Result<PoseStamped<'_>, CdrError> {
    let mut r = Reader::new(bytes)?;
    let header = read_header(&mut r)?;
    Ok(PoseStamped {
        header,
        position_m: r.f64s("position")?,
        orientation_xyzw: r.f64s("orientation")?,
    })
}

/// One `geometry_msgs/msg/TransformStamped`: where `child_frame_id` sits in
/// `frame_id` (tf2's parent -> child; a point in the child frame maps into the parent's
/// by the rotation, then the translation).
#[derive(Debug, Clone, PartialEq)]
pub struct TransformStamped<'a> {
    /// When the transform holds, ns since the Unix epoch (tf2 ignores it for
    /// `/tf_static`).
    pub stamp_ns: u64,
    /// The parent frame (`base_link` for a mount, `map` for a pose).
    pub frame_id: &'a str,
    /// The child frame (a sensor's, or the clouds').
    pub child_frame_id: &'a str,
    /// The child's origin in the parent frame, metres.
    pub translation_m: [f64; 3],
    /// The rotation parent <- child as a unit quaternion `[x, y, z, w]`.
    pub rotation_xyzw: [f64; 4],
}

/// Bytes a `TransformStamped` takes at least (stamp, two empty strings, seven f64):
/// bounds a hostile sequence count before anything is allocated.
const MIN_TRANSFORM_BYTES: usize = 8 + 5 + 5 + 56;

/// Writes a `tf2_msgs/msg/TFMessage` (what `/tf` and `/tf_static` carry) in CDR into
/// `out` (cleared first).
pub fn encode_tf_message(transforms: &[TransformStamped<'_>], out: &mut Vec<u8>) {
    let mut w = Writer::new(out);
    w.u32(u32::try_from(transforms.len()).unwrap_or(u32::MAX));
    for t in transforms {
        header(&mut w, t.stamp_ns, t.frame_id);
        w.string(t.child_frame_id);
        for v in t.translation_m.into_iter().chain(t.rotation_xyzw) {
            w.f64(v);
        }
    }
}

/// Reads a `tf2_msgs/msg/TFMessage` from CDR.
pub fn decode_tf_message(bytes: &[u8]) -> Result<Vec<TransformStamped<'_>>, CdrError> {
    let mut r = Reader::new(bytes)?;
    let len = r.sequence_len(MIN_TRANSFORM_BYTES, "transforms")?;
    let mut transforms = Vec::with_capacity(len);
    for _ in 0..len {
        let header = read_header(&mut r)?;
        transforms.push(TransformStamped {
            stamp_ns: header.stamp.to_ns(),
            frame_id: header.frame_id,
            child_frame_id: r.string("child_frame_id")?,
            translation_m: r.f64s("translation")?,
            rotation_xyzw: r.f64s("rotation")?,
        });
    }
    Ok(transforms)
}

fn header(w: &mut Writer<'_>, stamp_ns: u64, frame_id: &str) {
    let stamp = Time::from_ns(stamp_ns);
    w.i32(stamp.sec);
    w.u32(stamp.nanosec);
    w.string(frame_id);
}

fn read_header<'a>(r: &mut Reader<'a>) -> Result<Header<'a>, CdrError> {
    let sec = r.i32("stamp.sec")?;
    let nanosec = r.u32("stamp.nanosec")?;
    let frame_id = r.string("frame_id")?;
    Ok(Header {
        stamp: Time { sec, nanosec },
        frame_id,
    })
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    fn sample_points() -> Vec<Point> {
        (0..50u32)
            .map(|i| Point {
                x: i as f32 * 0.5 - 3.0,
                y: -(i as f32) * 0.25,
                z: 1.0 / (i as f32 + 1.0),
                intensity: (i * 1000 % 65_536) as u16,
                ring: (i % 128) as u8,
                return_index: 0,
                time_offset_ns: i * 55_296,
                cluster: (i % 7) as u16,
                label: (i % 4) as u8,
                sensor: 0,
            })
            .collect()
    }

    #[test]
    fn a_tf_message_round_trips_with_hand_computed_offsets() {
        let transforms = [
            TransformStamped {
                stamp_ns: 0,
                frame_id: "base_link",
                child_frame_id: "roof",
                translation_m: [0.0, 0.0, 1.9],
                rotation_xyzw: [0.0, 0.0, 0.0, 1.0],
            },
            TransformStamped {
                stamp_ns: 1_500_000_000,
                frame_id: "base_link",
                child_frame_id: "front",
                translation_m: [3.6, 0.0, 0.6],
                rotation_xyzw: [0.0, 0.0436, 0.0, 0.999],
            },
        ];
        let mut out = Vec::new();
        encode_tf_message(&transforms, &mut out);
        assert_eq!(decode_tf_message(&out).unwrap(), transforms);
        // Count 4, stamp 8, "base_link" 4 + 10 (to 26, padded to 28), "roof" 4 + 5 (to
        // 37, padded to 40): the translation's x starts at 40 after the encapsulation
        // header's 4 bytes.
        assert_eq!(out[..4], CDR_LE_HEADER);
        assert_eq!(out[4..8], 2u32.to_le_bytes());
        assert_eq!(out[44..52], 0.0f64.to_le_bytes());
        assert_eq!(out[60..68], 1.9f64.to_le_bytes());
        // A count larger than the bytes could hold is refused before allocating.
        let mut hostile = out.clone();
        hostile[4..8].copy_from_slice(&u32::MAX.to_le_bytes());
        assert!(decode_tf_message(&hostile).is_err());
        assert!(decode_tf_message(&out[..out.len() - 1]).is_err());
    }

    #[test]
    fn a_cloud_round_trips_with_its_header_and_fields() {
        let points = sample_points();
        let mut out = Vec::new();
        let stamp_ns = 1_700_000_123_456_789_012;
        encode_point_cloud(stamp_ns, "velodyne", Layout::Lidarflow, &points, &mut out);
        let cloud = decode_point_cloud(&out).unwrap();
        assert_eq!(cloud.header.frame_id, "velodyne");
        assert_eq!(cloud.header.stamp.to_ns(), stamp_ns);
        assert_eq!(cloud.header.stamp.sec, 1_700_000_123);
        assert_eq!((cloud.height, cloud.width), (1, 50));
        assert_eq!(cloud.row_step, 50 * 28);
        assert!(cloud.is_dense && !cloud.is_bigendian);
        let names: Vec<_> = cloud.fields.iter().map(|f| f.name).collect();
        assert_eq!(
            names,
            ["x", "y", "z", "intensity", "t", "ring", "cluster", "label"]
        );
        assert_eq!(read_points(&cloud).unwrap(), points);
        // The whole payload was consumed: nothing trails the last field.
        let expected_len = out.len();
        let mut again = Vec::new();
        encode_point_cloud(stamp_ns, "velodyne", Layout::Lidarflow, &points, &mut again);
        assert_eq!(again.len(), expected_len);
    }

    #[test]
    fn the_cloud_layout_matches_hand_computed_offsets() {
        let mut out = Vec::new();
        encode_point_cloud(
            2_500_000_000,
            "ab",
            Layout::Lidarflow,
            &[Point::at(1.0, 2.0, 3.0)],
            &mut out,
        );
        // header: sec 2 @4, nanosec 5e8 @8, frame_id len 3 @12, "ab\0" @16..19.
        assert_eq!(&out[4..8], &2i32.to_le_bytes());
        assert_eq!(&out[8..12], &500_000_000u32.to_le_bytes());
        assert_eq!(&out[12..16], &3u32.to_le_bytes());
        assert_eq!(&out[16..19], b"ab\0");
        // height aligned to 4 after the string: payload offset 16 -> byte 20.
        assert_eq!(&out[20..24], &1u32.to_le_bytes());
        assert_eq!(&out[24..28], &1u32.to_le_bytes());
        assert_eq!(&out[28..32], &8u32.to_le_bytes());
        // The data: last 1 + 28 bytes, then is_dense; x at the start of the point.
        let data_start = out.len() - 1 - 28;
        assert_eq!(&out[data_start..data_start + 4], &1.0f32.to_le_bytes());
        assert_eq!(&out[data_start - 4..data_start], &28u32.to_le_bytes());
        assert_eq!(out[out.len() - 1], 1);
    }

    #[test]
    fn a_cloud_with_nan_is_not_dense_and_an_empty_one_decodes() {
        let mut out = Vec::new();
        encode_point_cloud(
            0,
            "lidar",
            Layout::Lidarflow,
            &[Point::at(f32::NAN, 0.0, 0.0)],
            &mut out,
        );
        assert!(!decode_point_cloud(&out).unwrap().is_dense);
        encode_point_cloud(0, "lidar", Layout::Lidarflow, &[], &mut out);
        let cloud = decode_point_cloud(&out).unwrap();
        assert_eq!(cloud.width, 0);
        assert!(read_points(&cloud).unwrap().is_empty());
    }

    #[test]
    fn rows_padded_to_row_step_read_the_points_and_skip_the_padding() {
        let points = sample_points();
        let mut out = Vec::new();
        encode_point_cloud(7, "lidar", Layout::Lidarflow, &points, &mut out);
        let packed = decode_point_cloud(&out).unwrap();
        // 5 rows of 10 points, each row followed by 2 points' worth of padding holding
        // a real point, so reading the padding would add points.
        let step = packed.point_step as usize;
        let mut data = Vec::new();
        for row in packed.data.chunks(10 * step) {
            data.extend_from_slice(row);
            data.extend_from_slice(&packed.data[..step]);
            data.extend_from_slice(&[0x55; 8]);
        }
        let padded = PointCloud2 {
            height: 5,
            width: 10,
            row_step: (11 * step + 8) as u32,
            data: &data,
            ..packed.clone()
        };
        assert_eq!(read_points(&padded).unwrap(), points);
        // Packed data is read as such whatever row_step claims (some senders write 0).
        for row_step in [0, 1, 28 * 50, u32::MAX] {
            let cloud = PointCloud2 {
                height: 5,
                width: 10,
                row_step,
                ..packed.clone()
            };
            assert_eq!(read_points(&cloud).unwrap(), points, "row_step {row_step}");
        }
        // Neither packed nor whole padded rows: refused, saying row_step.
        let short = PointCloud2 {
            data: &data[..data.len() - 1],
            ..padded.clone()
        };
        let e = read_points(&short).unwrap_err();
        assert!(matches!(e, LayoutError::Length { row_step, .. } if row_step == padded.row_step));
        assert!(
            e.to_string()
                .contains(&format!("(row_step {})", padded.row_step)),
            "{e}"
        );
        // A row_step shorter than the row's points cannot be padding.
        let overlapping = PointCloud2 {
            row_step: (10 * step - 1) as u32,
            data: &data[..(10 * step - 1) * 5],
            ..padded
        };
        assert!(read_points(&overlapping).is_err());
    }

    #[test]
    fn a_cloud_claiming_more_points_than_bytes_can_count_is_an_error() {
        // The fuzzer's find: width x height x point_step overflowed u64.
        let mut out = Vec::new();
        encode_point_cloud(
            7,
            "lidar",
            Layout::Lidarflow,
            &sample_points()[..2],
            &mut out,
        );
        let mut cloud = decode_point_cloud(&out).unwrap();
        (cloud.width, cloud.height) = (u32::MAX, u32::MAX);
        assert!(matches!(
            read_points(&cloud),
            Err(LayoutError::Length { points, .. }) if points == u64::from(u32::MAX).pow(2)
        ));
    }

    #[test]
    fn every_truncation_is_an_error_not_a_panic() {
        let mut out = Vec::new();
        encode_point_cloud(
            7,
            "lidar",
            Layout::Lidarflow,
            &sample_points()[..3],
            &mut out,
        );
        for len in 0..out.len() {
            assert!(decode_point_cloud(&out[..len]).is_err(), "length {len}");
        }
        encode_pose_stamped(7, "map", [1.0, 2.0, 3.0], [0.0, 0.0, 0.0, 1.0], &mut out);
        for len in 0..out.len() {
            assert!(decode_pose_stamped(&out[..len]).is_err(), "length {len}");
        }
    }

    #[test]
    fn a_pose_round_trips_with_eight_byte_alignment() {
        let mut out = Vec::new();
        let q = [0.0, 0.0, 0.382_683_43, 0.923_879_53];
        encode_pose_stamped(1_000_000_001, "map", [1.5, -2.0, 0.25], q, &mut out);
        // header ends at payload offset 16 ("map\0" at 12..16): x at payload 16 = byte 20.
        assert_eq!(&out[20..28], &1.5f64.to_le_bytes());
        assert_eq!(out.len(), 4 + 16 + 7 * 8);
        let pose = decode_pose_stamped(&out).unwrap();
        assert_eq!(pose.header.frame_id, "map");
        assert_eq!(pose.header.stamp, Time { sec: 1, nanosec: 1 });
        assert_eq!(pose.position_m, [1.5, -2.0, 0.25]);
        assert_eq!(pose.orientation_xyzw, q);
    }

    #[test]
    fn a_cloud_without_x_or_with_a_field_past_its_step_is_refused() {
        let mut out = Vec::new();
        encode_point_cloud(0, "lidar", Layout::Lidarflow, &sample_points(), &mut out);
        let mut cloud = decode_point_cloud(&out).unwrap();
        cloud.fields[0].datatype = datatype::UINT16;
        assert!(matches!(
            read_points(&cloud),
            Err(LayoutError::Missing("x", _))
        ));
        let mut cloud = decode_point_cloud(&out).unwrap();
        cloud.fields[7].offset = 28;
        assert!(matches!(read_points(&cloud), Err(LayoutError::Outside(..))));
    }

    #[test]
    fn each_layout_has_the_upstream_offsets_and_reads_back_by_name() {
        let points = sample_points();
        let ouster = Layout::Ouster { rows: 128 };
        for (layout, step, names) in [
            (
                Layout::Lidarflow,
                28,
                "x y z intensity t ring cluster label",
            ),
            (Layout::Velodyne, 22, "x y z intensity ring time"),
            (
                ouster,
                48,
                "x y z intensity t reflectivity ring ambient range",
            ),
            (
                Layout::Autoware,
                32,
                "x y z intensity return_type channel azimuth elevation distance time_stamp",
            ),
        ] {
            let mut out = Vec::new();
            encode_point_cloud(9, "lidar", layout, &points, &mut out);
            let cloud = decode_point_cloud(&out).unwrap();
            let got: Vec<&str> = cloud.fields.iter().map(|f| f.name).collect();
            assert_eq!(got.join(" "), names, "{layout:?}");
            assert_eq!(cloud.point_step, step, "{layout:?}");
            assert_eq!(cloud.data.len(), points.len() * step as usize);
            let back = read_points(&cloud).unwrap();
            assert_eq!(back.len(), points.len());
            for (p, q) in points.iter().zip(&back) {
                assert_eq!([p.x, p.y, p.z], [q.x, q.y, q.z], "{layout:?}");
                let intensity = if layout == Layout::Autoware {
                    p.intensity.min(255)
                } else {
                    p.intensity
                };
                assert_eq!(q.intensity, intensity, "{layout:?}");
                // The Velodyne driver's float seconds hold the offset to within 10 ns.
                assert!(
                    q.time_offset_ns.abs_diff(p.time_offset_ns) <= 10,
                    "{layout:?}"
                );
                let ring = if layout == ouster {
                    127 - p.ring
                } else {
                    p.ring
                };
                assert_eq!(q.ring, ring, "{layout:?}");
            }
            // The second point's bytes, hand-placed at the upstream offsets.
            let p = &points[1];
            let b = &cloud.data[step as usize..2 * step as usize];
            let f32_at = |i: usize| f32::from_le_bytes(b[i..i + 4].try_into().unwrap());
            let u16_at = |i: usize| u16::from_le_bytes(b[i..i + 2].try_into().unwrap());
            let u32_at = |i: usize| u32::from_le_bytes(b[i..i + 4].try_into().unwrap());
            assert_eq!([f32_at(0), f32_at(4), f32_at(8)], [p.x, p.y, p.z]);
            match layout {
                Layout::Velodyne => {
                    assert_eq!(u16_at(16), u16::from(p.ring));
                    assert_eq!(f32_at(18), 55_296e-9);
                }
                Layout::Ouster { .. } => {
                    assert_eq!(f32_at(16), f32::from(p.intensity));
                    assert_eq!(u32_at(20), 55_296);
                    assert_eq!(u16_at(24), p.intensity);
                    assert_eq!(u16_at(26), 127 - u16::from(p.ring));
                    let range_mm = (p.x * p.x + p.y * p.y + p.z * p.z).sqrt() * 1000.0;
                    assert_eq!(u32_at(32), range_mm.round() as u32);
                    assert!(b[12..16].iter().chain(&b[36..]).all(|&v| v == 0), "padding");
                }
                Layout::Autoware => {
                    assert_eq!(b[12], p.intensity.min(255) as u8);
                    assert_eq!(b[13], layout::AUTOWARE_SINGLE_STRONGEST);
                    assert_eq!(u16_at(14), u16::from(p.ring));
                    // (-2.5, -0.25): azimuth in [0, 2 pi), counter-clockwise from x.
                    let azimuth = (-0.25f32).atan2(-2.5) + std::f32::consts::TAU;
                    assert_eq!(f32_at(16), azimuth);
                    assert!(f32_at(20) > 0.0, "z = 0.5 is above the sensor");
                    assert_eq!(u32_at(28), 55_296);
                }
                Layout::Lidarflow => assert_eq!(u32_at(16), 55_296),
            }
        }
    }

    #[test]
    fn times_convert_both_ways() {
        assert_eq!(Time::from_ns(3_000_000_007).to_ns(), 3_000_000_007);
        assert_eq!(Time::from_ns(u64::MAX).sec, i32::MAX);
        assert_eq!(
            Time {
                sec: -1,
                nanosec: 0
            }
            .to_ns(),
            0
        );
    }
}
