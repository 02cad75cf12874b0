//! `ros2_in`: subscribe to a `sensor_msgs/msg/PointCloud2` topic the way an rmw_zenoh
//! node does, so a robot that already runs a ROS 2 lidar driver feeds lidarflow's
//! stages with it. Each cloud becomes one frame: its points taken by field name (any of
//! the layouts the `ros2` sink writes, and any cloud with float x, y, z; empty pixels of
//! an organised cloud skipped), its stamp and point times kept (a cloud stamped after
//! its first point, as the Velodyne driver's default, gets its frame's first point
//! time from its earliest point). Clouds of any distribution are received (the key's
//! hash segment is a wildcard); the subscription's liveliness token, in `distro`'s
//! form, lets `ros2 topic info` list it. A gap in a publisher's sequence numbers is
//! counted as dropped frames; a message that is not a readable cloud as a bad packet.
//!
//! Zenoh hands each message over in a buffer of its own, and the cloud's field list is
//! read into a small vector: two allocations per cloud, none per point.

mod params;
pub use params::*;

// Its parameters are always built, so `lidarflow check` reads the table of every kind;
// the stage, which needs Zenoh, only with the `zenoh` feature.
#[cfg(feature = "zenoh")]
mod stage;
#[cfg(feature = "zenoh")]
pub use stage::*;
