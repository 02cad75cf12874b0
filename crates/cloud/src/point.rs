//! The point every stage reads and writes.

#[cfg(feature = "shm")]
use iceoryx2::prelude::ZeroCopySend;

/// One LiDAR return, 24 bytes, in the sensor frame (x forward, y left, z up).
///
/// Kept small on purpose: point data dominates memory bandwidth, and every stage
/// touches every point. Fields that later stages write (`label`, `cluster`) are
/// zero when a source emits the point.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq)]
#[cfg_attr(feature = "shm", derive(ZeroCopySend), type_name("lidarflow::Point"))]
pub struct Point {
    /// Forward coordinate, metres.
    pub x: f32,
    /// Left coordinate, metres.
    pub y: f32,
    /// Up coordinate, metres.
    pub z: f32,
    /// Return strength as the sensor reports it (Velodyne 0..=255, Ouster reflectivity
    /// or signal), unitless.
    pub intensity: u16,
    /// The laser's rank by elevation, 0 = the lowest beam (ROS's "ring"; also the row
    /// of the sensor's image).
    pub ring: u8,
    /// Which return of a multi-return sensor this is: 0 the strongest (or the only
    /// one, or both returns when they coincide), 1 the last.
    pub return_index: u8,
    /// Time of the firing after the frame's first point, nanoseconds.
    pub time_offset_ns: u32,
    /// Cluster id written by the clusterer, 0 = not in a cluster.
    pub cluster: u16,
    /// Class written by later stages; see [`label`].
    pub label: u8,
    /// Which input of a `merge` the point came from (its place in the node's
    /// `inputs`, 0 = the first); 0 from a single sensor. Written as `sensor` in PCD.
    pub sensor: u8,
}

/// Values of [`Point::label`].
pub mod label {
    /// No stage has classified this point.
    pub const UNLABELLED: u8 = 0;
    /// The ground segmenter called this point ground.
    pub const GROUND: u8 = 1;
    /// The ground segmenter called this point not ground (an obstacle candidate).
    pub const NOT_GROUND: u8 = 2;
    /// Change detection found no static map surface near this point: it moved.
    pub const DYNAMIC: u8 = 3;
}

impl Point {
    /// A point at `x, y, z` metres with everything else zero.
    pub const fn at(x: f32, y: f32, z: f32) -> Self {
        Self {
            x,
            y,
            z,
            intensity: 0,
            ring: 0,
            return_index: 0,
            time_offset_ns: 0,
            cluster: 0,
            label: 0,
            sensor: 0,
        }
    }

    /// Distance from the sensor origin, metres.
    #[inline(always)]
    pub fn range_m(&self) -> f32 {
        (self.x * self.x + self.y * self.y + self.z * self.z).sqrt()
    }

    /// The point as [`Point::WIRE_BYTES`] little-endian bytes in field order (x y z
    /// f32, intensity u16, ring, return, time u32, cluster u16, label, sensor): the
    /// in-memory layout on little-endian machines, spelt out for formats that cross
    /// machines (the bridge, Foxglove clouds).
    pub fn to_le_bytes(&self) -> [u8; Self::WIRE_BYTES] {
        let mut b = [0u8; Self::WIRE_BYTES];
        b[0..4].copy_from_slice(&self.x.to_le_bytes());
        b[4..8].copy_from_slice(&self.y.to_le_bytes());
        b[8..12].copy_from_slice(&self.z.to_le_bytes());
        b[12..14].copy_from_slice(&self.intensity.to_le_bytes());
        b[14] = self.ring;
        b[15] = self.return_index;
        b[16..20].copy_from_slice(&self.time_offset_ns.to_le_bytes());
        b[20..22].copy_from_slice(&self.cluster.to_le_bytes());
        b[22] = self.label;
        b[23] = self.sensor;
        b
    }

    /// The point [`Point::to_le_bytes`] wrote.
    pub fn from_le_bytes(b: &[u8; Self::WIRE_BYTES]) -> Self {
        let f32_at = |i: usize| f32::from_le_bytes([b[i], b[i + 1], b[i + 2], b[i + 3]]);
        Self {
            x: f32_at(0),
            y: f32_at(4),
            z: f32_at(8),
            intensity: u16::from_le_bytes([b[12], b[13]]),
            ring: b[14],
            return_index: b[15],
            time_offset_ns: u32::from_le_bytes([b[16], b[17], b[18], b[19]]),
            cluster: u16::from_le_bytes([b[20], b[21]]),
            label: b[22],
            sensor: b[23],
        }
    }

    /// Bytes of [`Point::to_le_bytes`].
    pub const WIRE_BYTES: usize = 24;
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn wire_bytes_round_trip_in_field_order() {
        let p = Point {
            x: 1.5,
            y: -2.25,
            z: 3.0,
            intensity: 0x1234,
            ring: 7,
            return_index: 1,
            time_offset_ns: 0x0102_0304,
            cluster: 0xabcd,
            label: 2,
            sensor: 9,
        };
        let b = p.to_le_bytes();
        assert_eq!(&b[0..4], &1.5f32.to_le_bytes());
        assert_eq!(&b[12..14], &[0x34, 0x12]);
        assert_eq!(&b[16..20], &[0x04, 0x03, 0x02, 0x01]);
        assert_eq!((b[14], b[15], b[22], b[23]), (7, 1, 2, 9));
        assert_eq!(Point::from_le_bytes(&b), p);
    }

    #[test]
    fn point_is_24_bytes_without_padding() {
        assert_eq!(std::mem::size_of::<Point>(), 24);
        assert_eq!(std::mem::align_of::<Point>(), 4);
    }

    #[test]
    fn range_is_euclidean() {
        assert!((Point::at(3.0, 4.0, 12.0).range_m() - 13.0).abs() < 1e-6);
    }
}
