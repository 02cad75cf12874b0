//! KITTI Velodyne scans (`.bin`): little-endian f32 `x y z reflectance` per point, no
//! header, reflectance 0..1.
//!
//! lidarflow's intensity is the sensor's 0..255 scale (Velodyne), so reflectance is
//! intensity / 255 (an intensity above 255 saturates at 1) and reads back as
//! reflectance x 255, rounded. Nothing else of a point is kept.

use crate::fields::{is_finite, set, Slot};
use crate::Point;

/// Bytes of one point: four f32.
pub const RECORD_BYTES: usize = 16;

/// The intensity that reflectance 1.0 stands for.
const FULL_SCALE: f32 = 255.0;

/// Why a KITTI scan could not be read.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum KittiError {
    /// The file is not a whole number of 16-byte points.
    #[error("KITTI scan of {bytes} bytes is not a whole number of 16-byte points ({extra} bytes over): truncated or not a KITTI .bin")]
    Truncated {
        /// The file's length.
        bytes: usize,
        /// Bytes after the last whole point.
        extra: usize,
    },
}

/// Reads a scan into `out` (cleared first); points with NaN coordinates are skipped.
pub(crate) fn decode_into(bytes: &[u8], out: &mut Vec<Point>) -> Result<(), KittiError> {
    out.clear();
    let extra = bytes.len() % RECORD_BYTES;
    if extra != 0 {
        return Err(KittiError::Truncated {
            bytes: bytes.len(),
            extra,
        });
    }
    out.reserve(bytes.len() / RECORD_BYTES);
    for r in bytes.chunks_exact(RECORD_BYTES) {
        let f = |i: usize| f32::from_le_bytes([r[i], r[i + 1], r[i + 2], r[i + 3]]);
        let mut p = Point::at(f(0), f(4), f(8));
        set(&mut p, Slot::Intensity, f64::from(f(12) * FULL_SCALE));
        if is_finite(&p) {
            out.push(p);
        }
    }
    Ok(())
}

/// Writes `points` as a scan into `out`, clearing it first.
pub(crate) fn encode(points: &[Point], out: &mut Vec<u8>) {
    out.clear();
    out.reserve(points.len() * RECORD_BYTES);
    for p in points {
        let reflectance = f32::from(p.intensity).min(FULL_SCALE) / FULL_SCALE;
        for v in [p.x, p.y, p.z, reflectance] {
            out.extend_from_slice(&v.to_le_bytes());
        }
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    #[test]
    fn a_hand_made_scan_is_read_and_round_trips() {
        let mut file = Vec::new();
        for v in [1.0f32, -2.5, 0.25, 0.5, 4.0, 5.0, 6.0, 1.0] {
            file.extend(v.to_le_bytes());
        }
        let mut points = Vec::new();
        decode_into(&file, &mut points).unwrap();
        assert_eq!(points.len(), 2);
        assert_eq!(
            (points[0].x, points[0].y, points[0].z, points[0].intensity),
            (1.0, -2.5, 0.25, 128)
        );
        assert_eq!(points[1].intensity, 255);
        let all: Vec<Point> = (0..=255u16)
            .map(|i| Point {
                intensity: i,
                ..Point::at(f32::from(i) * 0.1, 1.0, -1.0)
            })
            .collect();
        let mut buf = Vec::new();
        encode(&all, &mut buf);
        decode_into(&buf, &mut points).unwrap();
        assert_eq!(points, all);
    }

    #[test]
    fn a_cut_scan_is_an_error() {
        let mut buf = Vec::new();
        encode(&[Point::at(1.0, 2.0, 3.0); 3], &mut buf);
        buf.pop();
        assert_eq!(
            decode_into(&buf, &mut Vec::new()),
            Err(KittiError::Truncated {
                bytes: 47,
                extra: 15
            })
        );
    }
}
