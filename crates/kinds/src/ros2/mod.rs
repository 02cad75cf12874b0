//! `ros2`: publish each frame as a `sensor_msgs/msg/PointCloud2`, and a mapper input's
//! poses as `geometry_msgs/msg/PoseStamped`, the way rmw_zenoh (ROS 2's Zenoh
//! middleware) does: CDR payloads on `<domain>/<topic>/<type>/<hash>`, each with the
//! attachment rmw_zenoh expects, and liveliness tokens for the node and its publishers so
//! `ros2 topic list` sees them. No ROS installation is needed on this computer.
//!
//! `layout` writes the clouds' points as lidarflow's fields or byte for byte as the
//! Velodyne, Ouster or Autoware drivers' point types ([`lidarflow_ros2msg::Layout`]);
//! `distro` names types as Humble's rmw_zenoh (no type hash) or Jazzy's and Kilted's
//! do ([`Distro`]).
//!
//! A mapper input's poses also go out on `/tf` (tf2's QoS: reliable, volatile, depth
//! 100) as the transform map -> the points' frame, so rviz2 with its fixed frame `map`
//! places the clouds.
//!
//! When sensors upstream have a `mount`, their transforms robot <- sensor go out once on
//! `/tf_static` as a `tf2_msgs/msg/TFMessage`, transient local (depth 1) the way tf2's
//! static broadcaster publishes them: rmw_zenoh keeps such a message in a zenoh-ext
//! advanced publisher's cache, which subscribers that start later (rviz2, `tf2_echo`)
//! query, so they get it whenever they join.
//!
//! Zenoh takes ownership of each message's bytes, so one buffer per message is allocated
//! (encoded into directly, sized from the previous message).

mod params;
pub use params::*;

// Its parameters are always built, so `lidarflow check` reads the table of every kind;
// the stage, which needs Zenoh, only with the `zenoh` feature.
#[cfg(feature = "zenoh")]
mod stage;
#[cfg(feature = "zenoh")]
pub use stage::*;
