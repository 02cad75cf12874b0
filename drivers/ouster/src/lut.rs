//! The XYZ lookup table: per pixel a direction and an offset, so `p = r·direction + offset`
//! (ouster-sdk `make_xyz_lut` + `cartesianT`, spec §2.7).

use std::f64::consts::PI;

use crate::metadata::SensorInfo;

/// Metres per range unit (ranges are mm).
const RANGE_UNIT_M: f64 = 0.001;

/// Direction and offset of one pixel, metres per mm and metres, in the sensor frame.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct LutEntry {
    /// Unit direction × 0.001 (metres per mm of range), after lidar-to-sensor rotation.
    pub direction: [f32; 3],
    /// Beam origin offset, metres, after the lidar-to-sensor transform.
    pub offset: [f32; 3],
}

/// Per-pixel XYZ table for the staggered H × W image, stored column-major
/// (`col * H + row`), built once from the metadata.
#[derive(Debug, Clone)]
pub struct XyzLut {
    rows: usize,
    columns: usize,
    entries: Vec<LutEntry>,
}

impl XyzLut {
    /// Build the table from beam angles, beam-to-lidar offsets and the lidar-to-sensor
    /// transform. Points come out in ouster-sdk's "sensor" frame: x forward (away from
    /// the connector), y left, z up. `info` should be [validated](SensorInfo::validate).
    pub fn new(info: &SensorInfo) -> XyzLut {
        let rows = usize::from(info.pixels_per_column);
        let columns = usize::from(info.columns_per_frame);
        let b2l = &info.beam_to_lidar_transform;
        let t = &info.lidar_to_sensor_transform;
        // xyzlut.cpp: the beam origin is n along x and nz along z of the beam frame; the
        // range is measured from it, so `r − n_dist` along the beam.
        let n_mm = b2l[3];
        let nz_mm = b2l[11];
        let n_dist_mm = if nz_mm == 0.0 {
            n_mm
        } else {
            (n_mm * n_mm + nz_mm * nz_mm).sqrt()
        };
        let rotate = |v: [f64; 3]| -> [f64; 3] {
            [
                t[0] * v[0] + t[1] * v[1] + t[2] * v[2],
                t[4] * v[0] + t[5] * v[1] + t[6] * v[2],
                t[8] * v[0] + t[9] * v[1] + t[10] * v[2],
            ]
        };
        let mut entries = Vec::with_capacity(rows * columns);
        let column_rad = 2.0 * PI / columns.max(1) as f64;
        for col in 0..columns {
            let encoder = 2.0 * PI - col as f64 * column_rad;
            for row in 0..rows {
                let azimuth = -info
                    .beam_azimuth_angles_deg
                    .get(row)
                    .copied()
                    .unwrap_or(0.0)
                    * PI
                    / 180.0;
                let altitude = info
                    .beam_altitude_angles_deg
                    .get(row)
                    .copied()
                    .unwrap_or(0.0)
                    * PI
                    / 180.0;
                let dir = [
                    (encoder + azimuth).cos() * altitude.cos(),
                    (encoder + azimuth).sin() * altitude.cos(),
                    altitude.sin(),
                ];
                let off = [
                    encoder.cos() * n_mm - dir[0] * n_dist_mm,
                    encoder.sin() * n_mm - dir[1] * n_dist_mm,
                    -dir[2] * n_dist_mm + nz_mm,
                ];
                let d = rotate(dir);
                let o = rotate(off);
                let o = [o[0] + t[3], o[1] + t[7], o[2] + t[11]];
                entries.push(LutEntry {
                    direction: d.map(|x| (x * RANGE_UNIT_M) as f32),
                    offset: o.map(|x| (x * RANGE_UNIT_M) as f32),
                });
            }
        }
        XyzLut {
            rows,
            columns,
            entries,
        }
    }

    /// The table with `mount` (robot <- sensor) applied to every pixel: a point
    /// `r·direction + offset` then lands in the robot's frame.
    pub fn mounted(mut self, mount: Option<&lidarflow_cloud::Mount>) -> XyzLut {
        if let Some(mount) = mount {
            for e in &mut self.entries {
                e.direction = mount.rotate(e.direction);
                e.offset = mount.apply_xyz(e.offset);
            }
        }
        self
    }

    /// Rows (H).
    pub fn rows(&self) -> usize {
        self.rows
    }

    /// Columns (W).
    pub fn columns(&self) -> usize {
        self.columns
    }

    /// Entries column-major (`col * H + row`).
    pub fn entries(&self) -> &[LutEntry] {
        &self.entries
    }

    /// The entry of pixel (`row`, `col`); `None` outside the image.
    pub fn entry(&self, row: usize, col: usize) -> Option<LutEntry> {
        if row >= self.rows || col >= self.columns {
            return None;
        }
        self.entries.get(col * self.rows + row).copied()
    }

    /// Sensor-frame XYZ in metres of a return at `range_mm` on pixel (`row`, `col`);
    /// (0, 0, 0) for range 0 (no return), as ouster-sdk, or outside the image.
    pub fn xyz(&self, row: usize, col: usize, range_mm: u32) -> [f32; 3] {
        match self.entry(row, col) {
            Some(e) if range_mm != 0 => xyz_of(&e, range_mm),
            _ => [0.0; 3],
        }
    }
}

/// `r·direction + offset` (plain multiply-add: `mul_add` is a libm call without an FMA target).
#[inline(always)]
pub(crate) fn xyz_of(e: &LutEntry, range_mm: u32) -> [f32; 3] {
    let r = range_mm as f32;
    [
        r * e.direction[0] + e.offset[0],
        r * e.direction[1] + e.offset[1],
        r * e.direction[2] + e.offset[2],
    ]
}
