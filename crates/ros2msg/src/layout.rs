//! PointCloud2 point layouts: lidarflow's own and the upstream ROS 2 drivers' (Velodyne,
//! Ouster, Autoware), byte for byte, and a reader that takes any cloud's fields by name.
//!
//! Each upstream layout is the field table of the file cited on its [`Layout`] variant,
//! read from the upstream source (names, datatypes, offsets, point step). Clouds are one
//! row (`height = 1`, `is_dense` true unless a point is not finite): lidarflow's frames
//! hold returns only, after whatever the graph filtered, which is the form each upstream
//! driver writes when it is told not to organise (`organize_cloud: false`, ouster-ros's
//! `organized: false`; Autoware's clouds are unorganised anyway).

use lidarflow_cloud::Point;

use crate::datatype::{FLOAT32, UINT16, UINT32, UINT8};
use crate::{FieldSpec, PointCloud2};

/// How a PointCloud2's points are laid out.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub enum Layout {
    /// lidarflow's own: x y z intensity (float32), `t` (uint32 ns after the stamp), ring,
    /// cluster (uint16), label (uint8); step 28.
    #[default]
    Lidarflow,
    /// velodyne_pointcloud's XYZIRT (ros-drivers/velodyne, ros2 branch,
    /// `velodyne_pointcloud/src/lib/pointcloudXYZIRT.cpp`): x y z intensity (float32),
    /// ring (uint16, 0 = the lowest beam), `time` (float32 seconds after the stamp),
    /// packed by sensor_msgs' `addPointField` (no padding): step 22.
    Velodyne,
    /// ouster-ros's default `original` point, `ouster_ros::Point` (ouster-lidar/ouster-ros,
    /// `ouster-ros/include/ouster_ros/os_point.h`; EIGEN_ALIGN16 after PCL_ADD_POINT4D):
    /// x y z, intensity (float32) at 16, `t` (uint32 ns after the stamp), reflectivity,
    /// ring (the row, 0 = the top beam), ambient (uint16), range (uint32 mm); step 48.
    Ouster {
        /// Rows of the sensor (its beams), to count `ring` from the top as ouster-ros
        /// does; 0 until the sink has read it from the graph.
        rows: u16,
    },
    /// Autoware's PointXYZIRCAEDT (autowarefoundation/autoware_core,
    /// `common/autoware_point_types/include/autoware/point_types/types.hpp`): x y z
    /// (float32), intensity, return_type (uint8), channel (uint16), azimuth, elevation
    /// (float32 radians), distance (float32 m), `time_stamp` (uint32 ns after the stamp,
    /// what Autoware's distortion corrector reads); step 32, what its
    /// `is_data_layout_compatible_with_point_xyzircaedt` accepts.
    Autoware,
}

/// Autoware's `ReturnType` (types.hpp): a single-return sensor's strongest return.
pub const AUTOWARE_SINGLE_STRONGEST: u8 = 1;

/// Autoware's `ReturnType` for the last return.
pub const AUTOWARE_SINGLE_LAST: u8 = 2;

const fn field(name: &'static str, offset: u32, datatype: u8) -> FieldSpec {
    FieldSpec {
        name,
        offset,
        datatype,
    }
}

/// lidarflow's fields, in order (see [`Layout::Lidarflow`]).
pub const LIDARFLOW_FIELDS: [FieldSpec; 8] = [
    field("x", 0, FLOAT32),
    field("y", 4, FLOAT32),
    field("z", 8, FLOAT32),
    field("intensity", 12, FLOAT32),
    field("t", 16, UINT32),
    field("ring", 20, UINT16),
    field("cluster", 22, UINT16),
    field("label", 24, UINT8),
];

/// velodyne_pointcloud's XYZIRT fields, in the order the driver adds them.
pub const VELODYNE_FIELDS: [FieldSpec; 6] = [
    field("x", 0, FLOAT32),
    field("y", 4, FLOAT32),
    field("z", 8, FLOAT32),
    field("intensity", 12, FLOAT32),
    field("ring", 16, UINT16),
    field("time", 18, FLOAT32),
];

/// ouster-ros's `original` point fields, in registration order.
pub const OUSTER_FIELDS: [FieldSpec; 9] = [
    field("x", 0, FLOAT32),
    field("y", 4, FLOAT32),
    field("z", 8, FLOAT32),
    field("intensity", 16, FLOAT32),
    field("t", 20, UINT32),
    field("reflectivity", 24, UINT16),
    field("ring", 26, UINT16),
    field("ambient", 28, UINT16),
    field("range", 32, UINT32),
];

/// Autoware's PointXYZIRCAEDT fields, in registration order.
pub const AUTOWARE_FIELDS: [FieldSpec; 10] = [
    field("x", 0, FLOAT32),
    field("y", 4, FLOAT32),
    field("z", 8, FLOAT32),
    field("intensity", 12, UINT8),
    field("return_type", 13, UINT8),
    field("channel", 14, UINT16),
    field("azimuth", 16, FLOAT32),
    field("elevation", 20, FLOAT32),
    field("distance", 24, FLOAT32),
    field("time_stamp", 28, UINT32),
];

/// The largest point step of any layout (the per-point scratch buffer).
pub const MAX_POINT_STEP: usize = 48;

impl Layout {
    /// Every layout's name, as the `layout` parameter spells it.
    pub const NAMES: [&'static str; 4] = ["lidarflow", "velodyne", "ouster", "autoware"];

    /// The layout called `name` (an Ouster one with `rows` 0).
    pub fn from_name(name: &str) -> Option<Self> {
        match name {
            "lidarflow" => Some(Self::Lidarflow),
            "velodyne" => Some(Self::Velodyne),
            "ouster" => Some(Self::Ouster { rows: 0 }),
            "autoware" => Some(Self::Autoware),
            _ => None,
        }
    }

    /// The name the `layout` parameter gives it.
    pub fn name(self) -> &'static str {
        match self {
            Self::Lidarflow => "lidarflow",
            Self::Velodyne => "velodyne",
            Self::Ouster { .. } => "ouster",
            Self::Autoware => "autoware",
        }
    }

    /// The fields, in order.
    pub fn fields(self) -> &'static [FieldSpec] {
        match self {
            Self::Lidarflow => &LIDARFLOW_FIELDS,
            Self::Velodyne => &VELODYNE_FIELDS,
            Self::Ouster { .. } => &OUSTER_FIELDS,
            Self::Autoware => &AUTOWARE_FIELDS,
        }
    }

    /// Bytes per point.
    pub fn point_step(self) -> u32 {
        match self {
            // 25 bytes of fields padded to a multiple of 4, so floats stay aligned.
            Self::Lidarflow => 28,
            Self::Velodyne => 22,
            Self::Ouster { .. } => 48,
            Self::Autoware => 32,
        }
    }

    /// Writes `p` into `out` (`point_step` bytes, zeroed by the caller: padding stays 0).
    pub(crate) fn write(self, p: &Point, out: &mut [u8]) {
        let mut put = |offset: usize, bytes: &[u8]| {
            out[offset..offset + bytes.len()].copy_from_slice(bytes);
        };
        put(0, &p.x.to_le_bytes());
        put(4, &p.y.to_le_bytes());
        put(8, &p.z.to_le_bytes());
        let intensity = f32::from(p.intensity);
        match self {
            Self::Lidarflow => {
                put(12, &intensity.to_le_bytes());
                put(16, &p.time_offset_ns.to_le_bytes());
                put(20, &u16::from(p.ring).to_le_bytes());
                put(22, &p.cluster.to_le_bytes());
                put(24, &[p.label]);
            }
            Self::Velodyne => {
                put(12, &intensity.to_le_bytes());
                put(16, &u16::from(p.ring).to_le_bytes());
                put(
                    18,
                    &((f64::from(p.time_offset_ns) * 1e-9) as f32).to_le_bytes(),
                );
            }
            Self::Ouster { rows } => {
                // lidarflow keeps one return strength (the source's `intensity` choice):
                // it fills both intensity and reflectivity; near-IR is not kept.
                put(16, &intensity.to_le_bytes());
                put(20, &p.time_offset_ns.to_le_bytes());
                put(24, &p.intensity.to_le_bytes());
                let row = rows.saturating_sub(1).saturating_sub(u16::from(p.ring));
                put(26, &row.to_le_bytes());
                put(32, &((distance_m(p) * 1000.0).round() as u32).to_le_bytes());
            }
            Self::Autoware => {
                put(12, &[p.intensity.min(255) as u8]);
                let return_type = if p.return_index == 0 {
                    AUTOWARE_SINGLE_STRONGEST
                } else {
                    AUTOWARE_SINGLE_LAST
                };
                put(13, &[return_type]);
                put(14, &u16::from(p.ring).to_le_bytes());
                let azimuth = p.y.atan2(p.x).rem_euclid(std::f32::consts::TAU);
                put(16, &azimuth.to_le_bytes());
                put(20, &p.z.atan2(p.x.hypot(p.y)).to_le_bytes());
                put(24, &distance_m(p).to_le_bytes());
                put(28, &p.time_offset_ns.to_le_bytes());
            }
        }
    }
}

/// The point's distance from the frame's origin, metres.
fn distance_m(p: &Point) -> f32 {
    (p.x * p.x + p.y * p.y + p.z * p.z).sqrt()
}

/// Why a cloud's points cannot be read.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum LayoutError {
    /// A field lidarflow needs is missing or of a type it cannot read.
    #[error("the cloud has no {0} field lidarflow can read (its fields: {1})")]
    Missing(&'static str, String),
    /// A field does not fit inside the point.
    #[error("field `{0}` at offset {1} does not fit in a point of {2} bytes")]
    Outside(String, u32, u32),
    /// The data length is neither `width * height * point_step` nor `row_step * height`
    /// with rows longer than their points.
    #[error(
        "the cloud has {len} data bytes for {points} points of {step} bytes \
         (row_step {row_step})"
    )]
    Length {
        /// Data bytes.
        len: usize,
        /// width * height.
        points: u64,
        /// point_step.
        step: u32,
        /// row_step.
        row_step: u32,
    },
}

/// One field as the reader takes it.
#[derive(Debug, Clone, Copy)]
struct Slot {
    offset: usize,
    datatype: u8,
}

/// A point time field: nanoseconds (`t`, `time_stamp`, `offset_time`) or seconds
/// (`time`) after the header stamp.
#[derive(Debug, Clone, Copy)]
enum TimeSlot {
    Ns(Slot),
    Seconds(Slot),
}

/// Where a cloud's fields are, matched by name: x y z (float32 or float64), and, each
/// optional, intensity, ring (or Autoware's `channel`), a point time, cluster, label.
#[derive(Debug, Clone, Copy)]
pub struct FieldMap {
    xyz: [Slot; 3],
    intensity: Option<Slot>,
    ring: Option<Slot>,
    time: Option<TimeSlot>,
    cluster: Option<Slot>,
    label: Option<Slot>,
    big_endian: bool,
}

/// Bytes of one value of PointField `datatype` (0 for an unknown code).
fn datatype_bytes(datatype: u8) -> u32 {
    match datatype {
        1 | 2 => 1,
        3 | 4 => 2,
        5..=7 => 4,
        8 => 8,
        _ => 0,
    }
}

impl FieldMap {
    /// The fields of `cloud` by name; an error when x, y or z is missing or a field
    /// does not fit in the point.
    pub fn of(cloud: &PointCloud2<'_>) -> Result<Self, LayoutError> {
        let names = || {
            let all: Vec<&str> = cloud.fields.iter().map(|f| f.name).collect();
            all.join(" ")
        };
        let find = |wanted: &[&str]| -> Result<Option<Slot>, LayoutError> {
            let Some(f) = cloud.fields.iter().find(|f| wanted.contains(&f.name)) else {
                return Ok(None);
            };
            let size = datatype_bytes(f.datatype);
            if size == 0 {
                return Ok(None);
            }
            if f.offset
                .checked_add(size)
                .is_none_or(|end| end > cloud.point_step)
            {
                return Err(LayoutError::Outside(
                    f.name.to_string(),
                    f.offset,
                    cloud.point_step,
                ));
            }
            Ok(Some(Slot {
                offset: f.offset as usize,
                datatype: f.datatype,
            }))
        };
        let mut xyz = [Slot {
            offset: 0,
            datatype: FLOAT32,
        }; 3];
        for (slot, name) in xyz.iter_mut().zip(["x", "y", "z"]) {
            *slot = find(&[name])?
                .filter(|s| matches!(s.datatype, FLOAT32 | 8))
                .ok_or_else(|| LayoutError::Missing(name, names()))?;
        }
        let time = match find(&["t", "time_stamp", "offset_time"])? {
            Some(slot) => Some(TimeSlot::Ns(slot)),
            None => find(&["time"])?.map(TimeSlot::Seconds),
        };
        Ok(Self {
            xyz,
            intensity: find(&["intensity"])?,
            ring: find(&["ring", "channel"])?,
            time,
            cluster: find(&["cluster"])?,
            label: find(&["label"])?,
            big_endian: cloud.is_bigendian,
        })
    }

    /// The value of `slot` in the point `bytes`, as f64.
    fn value(&self, bytes: &[u8], slot: Slot) -> f64 {
        let at = &bytes[slot.offset..];
        macro_rules! num {
            ($t:ty, $n:literal) => {{
                let mut b = [0u8; $n];
                b.copy_from_slice(&at[..$n]);
                f64::from(if self.big_endian {
                    <$t>::from_be_bytes(b)
                } else {
                    <$t>::from_le_bytes(b)
                })
            }};
        }
        match slot.datatype {
            1 => num!(i8, 1),
            2 => num!(u8, 1),
            3 => num!(i16, 2),
            4 => num!(u16, 2),
            5 => num!(i32, 4),
            6 => num!(u32, 4),
            7 => num!(f32, 4),
            _ => num!(f64, 8),
        }
    }

    /// The time of the point in `bytes` after the header stamp, ns (0 without a time
    /// field; negative before the stamp, as the Velodyne driver's default stamp, the
    /// scan's last packet, puts most points).
    pub fn time_ns(&self, bytes: &[u8]) -> i64 {
        match self.time {
            Some(TimeSlot::Ns(s)) => self.value(bytes, s) as i64,
            Some(TimeSlot::Seconds(s)) => (self.value(bytes, s) * 1e9).round() as i64,
            None => 0,
        }
    }

    /// The point in `bytes` (one `point_step`), its time offset counted from `base_ns`
    /// after the header stamp; `None` when its coordinates are not finite or all zero
    /// (an organised cloud's empty pixel: NaN in the Velodyne and Ouster drivers, zeros
    /// in others). Values beyond a field of lidarflow's saturate.
    pub fn point_after(&self, bytes: &[u8], base_ns: i64) -> Option<Point> {
        let [x, y, z] = self.xyz.map(|s| self.value(bytes, s) as f32);
        if !(x.is_finite() && y.is_finite() && z.is_finite()) || (x, y, z) == (0.0, 0.0, 0.0) {
            return None;
        }
        let get = |slot: Option<Slot>| slot.map_or(0.0, |s| self.value(bytes, s));
        let offset_ns = self.time_ns(bytes).saturating_sub(base_ns);
        Some(Point {
            x,
            y,
            z,
            intensity: get(self.intensity).round() as u16,
            ring: get(self.ring) as u8,
            time_offset_ns: offset_ns.clamp(0, i64::from(u32::MAX)) as u32,
            cluster: get(self.cluster) as u16,
            label: get(self.label) as u8,
            ..Point::default()
        })
    }

    /// [`point_after`](Self::point_after) the header stamp.
    pub fn point(&self, bytes: &[u8]) -> Option<Point> {
        self.point_after(bytes, 0)
    }
}

/// Where a cloud's points lie in its data: `height` rows `row_bytes` apart, each starting
/// with `width` points of `step` bytes (the rest of a padded row is skipped). From
/// [`check_length`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Rows {
    /// Rows (a cloud's height).
    height: usize,
    /// Bytes of a row's points: width * point_step.
    points_bytes: usize,
    /// Bytes from one row's start to the next's: row_step, or points_bytes when the
    /// data is packed.
    row_bytes: usize,
    /// Bytes per point.
    step: usize,
}

impl Rows {
    /// Each point's bytes in `data` (the checked cloud's), row by row; a row cut short
    /// (other data than the cloud's) yields none.
    pub fn points<'a>(&self, data: &'a [u8]) -> impl Iterator<Item = &'a [u8]> + 'a {
        let Rows {
            height,
            points_bytes,
            row_bytes,
            step,
        } = *self;
        // An empty row (width 0) has no points and must not reach `chunks(0)`.
        let rows = if points_bytes == 0 { 0 } else { height };
        data.chunks(row_bytes.max(1))
            .take(rows)
            .flat_map(move |row| row.get(..points_bytes).unwrap_or(&[]).chunks_exact(step))
    }
}

/// Checks that `cloud`'s data holds `height` rows of `width` points of its step, packed
/// (`width * height * point_step` bytes, whatever `row_step` says: some senders leave it
/// 0) or in rows of `row_step` bytes with padding after each row's points
/// (`row_step * height` bytes), and says where the points are.
pub fn check_length(cloud: &PointCloud2<'_>) -> Result<Rows, LayoutError> {
    let (width, height) = (u64::from(cloud.width), u64::from(cloud.height));
    let step = u64::from(cloud.point_step);
    let len = cloud.data.len() as u64;
    // Checked: width and height are the sender's to claim (the fuzzer found 2^32 x 2^32
    // points overflowing the byte count).
    let points_bytes = width.checked_mul(step);
    let packed = points_bytes.and_then(|b| b.checked_mul(height)) == Some(len);
    let row_step = u64::from(cloud.row_step);
    let padded =
        points_bytes.is_some_and(|b| row_step > b) && row_step.checked_mul(height) == Some(len);
    if step == 0 || !(packed || padded) {
        return Err(LayoutError::Length {
            len: cloud.data.len(),
            points: width * height,
            step: cloud.point_step,
            row_step: cloud.row_step,
        });
    }
    let points_bytes = (width * step) as usize;
    Ok(Rows {
        height: height as usize,
        points_bytes,
        row_bytes: if packed {
            points_bytes
        } else {
            row_step as usize
        },
        step: step as usize,
    })
}

/// The points of any PointCloud2 whose x, y, z are float32 or float64, its other fields
/// taken by name ([`FieldMap`]); empty pixels skipped. An error when the fields or the
/// data length do not add up.
pub fn read_points(cloud: &PointCloud2<'_>) -> Result<Vec<Point>, LayoutError> {
    let map = FieldMap::of(cloud)?;
    let rows = check_length(cloud)?;
    Ok(rows
        .points(cloud.data)
        .filter_map(|b| map.point(b))
        .collect())
}
