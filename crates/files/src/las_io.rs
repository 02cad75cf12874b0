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

use crate::files::{Capacity, FileError, LAZ_MAX_POINTS_PER_BYTE};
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

/// Points read from a LAS/LAZ file per batch: the buffers grow with the points read,
/// never from the header's count alone (a header may claim 2^40 points over a few bytes).
const READ_BATCH_POINTS: u64 = 65_536;

/// Reads a LAS or LAZ file into `out` (cleared first).
pub(crate) fn decode_into(bytes: &[u8], out: &mut Vec<Point>) -> Result<(), FileError> {
    out.clear();
    let capacity = header_capacity(bytes, bytes.len() as u64)?;
    let raw = las::raw::Header::read_from(Cursor::new(bytes))?;
    let compressed = las::point::Format::new(raw.point_data_record_format)
        .map(|f| f.is_compressed)
        .unwrap_or(false);
    if !compressed && capacity.claimed > capacity.possible {
        return Err(FileError::LasTruncated {
            points: capacity.claimed,
            record_bytes: u64::from(raw.point_data_record_length),
            data_at: u64::from(raw.offset_to_point_data),
            file_bytes: bytes.len() as u64,
            present: capacity.possible,
        });
    }
    let mut reader = las::Reader::new(Cursor::new(bytes.to_vec()))?;
    let mut data = las::PointDataBuilder::new()
        .for_header(reader.header())
        .build();
    let mut times = Vec::new();
    loop {
        let read = reader.fill_points(READ_BATCH_POINTS, &mut data)?;
        if read == 0 {
            break;
        }
        for point in data.points() {
            push_point(point?, out, &mut times);
        }
    }
    finish_times(out, &times);
    out.retain(crate::fields::is_finite);
    Ok(())
}

/// Appends a LAS point to `out` and its GPS time to `times`.
fn push_point(p: las::Point, out: &mut Vec<Point>, times: &mut Vec<f64>) {
    let class = u8::from(p.classification);
    times.push(p.gps_time.unwrap_or(0.0));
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

/// Sets the points' time offsets from their GPS `times`: relative to the earliest when
/// the times are absolute (above what a u32 of nanoseconds holds).
fn finish_times(out: &mut [Point], times: &[f64]) {
    let finite = || times.iter().copied().filter(|t| t.is_finite());
    let earliest_s = finite().fold(f64::INFINITY, f64::min);
    let latest_s = finite().fold(0.0f64, f64::max);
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
}

/// What a LAS/LAZ header claims, and how many points a file of `file_bytes` bytes can
/// hold: its records (LAS), or [`LAZ_MAX_POINTS_PER_BYTE`] per byte (LAZ).
pub(crate) fn header_capacity(bytes: &[u8], file_bytes: u64) -> Result<Capacity, las::Error> {
    let raw = las::raw::Header::read_from(Cursor::new(bytes))?;
    let claimed = match raw.large_file {
        Some(large) if large.number_of_point_records > 0 => large.number_of_point_records,
        _ => u64::from(raw.number_of_point_records),
    };
    let body_bytes = file_bytes.saturating_sub(u64::from(raw.offset_to_point_data));
    let compressed = las::point::Format::new(raw.point_data_record_format)
        .map(|f| f.is_compressed)
        .unwrap_or(false);
    if compressed {
        return Ok(Capacity {
            claimed,
            possible: body_bytes.saturating_mul(LAZ_MAX_POINTS_PER_BYTE),
            body_bytes,
            rule: format!("LASzip holds at most {LAZ_MAX_POINTS_PER_BYTE} points per byte"),
        });
    }
    Ok(Capacity::records(
        claimed,
        body_bytes,
        u64::from(raw.point_data_record_length),
    ))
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
