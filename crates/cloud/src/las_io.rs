//! LAS and LAZ (ASPRS lidar exchange format, and its LASzip compression) through the
//! `las` crate, the maintained Rust implementation (with `laz` for LASzip).
//!
//! lidarflow writes LAS 1.4 point format 6 with 0.1 mm coordinate steps and maps:
//! intensity -> intensity; ring -> user data; return index -> return number - 1;
//! time offset -> GPS time in seconds after the frame start; cluster -> point source
//! id; label -> classification (unlabelled 0 "never classified", ground 2, not ground 1
//! "unclassified", other labels 64 + label, the user-definable range). Reading maps
//! back; other ASPRS classes read as not ground. GPS times of files from elsewhere
//! (absolute, above 4.29 s) are taken relative to the file's earliest point.

use std::io::Cursor;

use crate::{label, Point};

/// Coordinate step of the files lidarflow writes: 0.1 mm, well under any sensor's
/// noise, and an i32 of them still spans ±214 km.
const SCALE_M: f64 = 1e-4;
/// LAS classification codes lidarflow's labels map to.
const CLASS_NEVER_CLASSIFIED: u8 = 0;
const CLASS_UNCLASSIFIED: u8 = 1;
const CLASS_GROUND: u8 = 2;
/// First user-definable class (LAS 1.4): labels from 3 up go to 64 + label.
const CLASS_USER: u8 = 64;
/// The longest time a u32 of nanoseconds holds, seconds.
const MAX_OFFSET_S: f64 = u32::MAX as f64 * 1e-9;

/// Reads a LAS or LAZ file into `out` (cleared first).
pub(crate) fn decode_into(bytes: &[u8], out: &mut Vec<Point>) -> Result<(), las::Error> {
    out.clear();
    let mut reader = las::Reader::new(Cursor::new(bytes.to_vec()))?;
    let data = reader.read_all()?;
    out.reserve(data.len());
    let mut earliest_s = f64::INFINITY;
    let mut latest_s = 0.0f64;
    let mut times = Vec::with_capacity(data.len());
    for point in data.points() {
        let p = point?;
        let class = u8::from(p.classification);
        let t = p.gps_time.unwrap_or(0.0);
        if t.is_finite() {
            earliest_s = earliest_s.min(t);
            latest_s = latest_s.max(t);
        }
        times.push(t);
        out.push(Point {
            intensity: p.intensity,
            ring: p.user_data,
            return_index: p.return_number.saturating_sub(1),
            cluster: p.point_source_id,
            label: match class {
                CLASS_NEVER_CLASSIFIED => label::UNLABELLED,
                CLASS_GROUND => label::GROUND,
                c if c >= CLASS_USER => c - CLASS_USER,
                _ => label::NOT_GROUND,
            },
            ..Point::at(p.x as f32, p.y as f32, p.z as f32)
        });
    }
    let origin_s = if latest_s > MAX_OFFSET_S {
        earliest_s
    } else {
        0.0
    };
    for (p, t) in out.iter_mut().zip(times) {
        let ns = ((t - origin_s) * 1e9).round();
        p.time_offset_ns = if ns.is_finite() {
            ns.clamp(0.0, f64::from(u32::MAX)) as u32
        } else {
            0
        };
    }
    out.retain(crate::fields::is_finite);
    Ok(())
}

/// The number of points a LAS/LAZ header declares (reads only the header).
pub(crate) fn header_points(bytes: &[u8]) -> Result<usize, las::Error> {
    let raw = las::raw::Header::read_from(Cursor::new(bytes))?;
    let n = match raw.large_file {
        Some(large) if large.number_of_point_records > 0 => large.number_of_point_records,
        _ => u64::from(raw.number_of_point_records),
    };
    Ok(usize::try_from(n).unwrap_or(usize::MAX))
}

/// Writes `points` as LAS (or LAZ when `compressed`) into `out`, replacing it.
pub(crate) fn encode(
    points: &[Point],
    compressed: bool,
    out: &mut Vec<u8>,
) -> Result<(), las::Error> {
    let mut builder = las::Builder::from((1, 4));
    builder.point_format = las::point::Format::new(6)?;
    builder.point_format.is_compressed = compressed;
    builder.generating_software = "lidarflow".to_string();
    let step = las::Transform {
        scale: SCALE_M,
        offset: 0.0,
    };
    builder.transforms = las::Vector {
        x: step,
        y: step,
        z: step,
    };
    let header = builder.into_header()?;
    out.clear();
    let mut writer = las::Writer::new(Cursor::new(std::mem::take(out)), header)?;
    for p in points {
        let class = match p.label {
            label::UNLABELLED => CLASS_NEVER_CLASSIFIED,
            label::GROUND => CLASS_GROUND,
            label::NOT_GROUND => CLASS_UNCLASSIFIED,
            other => CLASS_USER.saturating_add(other),
        };
        writer.write_point(las::Point {
            x: f64::from(p.x),
            y: f64::from(p.y),
            z: f64::from(p.z),
            intensity: p.intensity,
            return_number: p.return_index.saturating_add(1).min(15),
            number_of_returns: p.return_index.saturating_add(1).min(15),
            classification: las::point::Classification::new(class)?,
            user_data: p.ring,
            point_source_id: p.cluster,
            gps_time: Some(f64::from(p.time_offset_ns) * 1e-9),
            ..las::Point::default()
        })?;
    }
    *out = writer.into_inner()?.into_inner();
    Ok(())
}
