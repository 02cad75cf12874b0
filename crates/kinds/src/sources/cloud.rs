//! A `sensor_msgs/msg/PointCloud2` (from a ROS 2 topic or a bag) as one frame.

use lidarflow_node::{Context, Frames};
use lidarflow_ros2msg::layout::{check_length, FieldMap};

/// Sends the CDR cloud `bytes` (from `what`: a key or a topic) as a frame: its points by
/// field name ([`FieldMap`]), empty pixels skipped, the first point time the cloud's
/// earliest point (a Velodyne driver's stamp is its scan's last packet). A message that
/// is not a readable cloud is a bad packet; one larger than the topic a failed frame.
/// True when a frame was sent.
pub(crate) fn send_cloud(
    ctx: &mut Context,
    frames: &mut Frames<'_>,
    bytes: &[u8],
    received_ns: u64,
    what: &str,
) -> bool {
    let cloud = match lidarflow_ros2msg::decode_point_cloud(bytes) {
        Ok(cloud) => cloud,
        Err(e) => {
            ctx.recorder.bad_packets(1);
            ctx.log_limited(&format_args!("refused a message on {what}: {e}"));
            return false;
        }
    };
    let (map, rows) = match FieldMap::of(&cloud).and_then(|map| Ok((map, check_length(&cloud)?))) {
        Ok(found) => found,
        Err(e) => {
            ctx.recorder.bad_packets(1);
            ctx.log_limited(&format_args!("refused a cloud on {what}: {e}"));
            return false;
        }
    };
    let times = rows
        .points(cloud.data)
        .filter(|b| map.point(b).is_some())
        .map(|b| map.time_ns(b));
    let (min_ns, max_ns) = times.fold((i64::MAX, i64::MIN), |(lo, hi), t| (lo.min(t), hi.max(t)));
    let base_ns = if min_ns == i64::MAX { 0 } else { min_ns };
    let spare = frames.spare_mut();
    let (mut written, mut beyond) = (0usize, 0usize);
    for b in rows.points(cloud.data) {
        let Some(p) = map.point_after(b, base_ns) else {
            continue;
        };
        match spare.get_mut(written) {
            Some(slot) => {
                *slot = p;
                written += 1;
            }
            None => beyond += 1,
        }
    }
    // No place at all although the cloud fits: the frame got no sample, which `send`
    // counts (as a failed loan, not as a cloud too large).
    if beyond > 0 && written == 0 && beyond <= frames.max_points() {
        return frames.send(ctx, received_ns);
    }
    if beyond > 0 {
        ctx.frame_failed(&format_args!(
            "a cloud on {what} has {} points, more than this node's max_points ({}); \
             raise max_points",
            written + beyond,
            frames.max_points()
        ));
        frames.discard();
        return false;
    }
    frames.commit(written);
    let first_point_ns = cloud.header.stamp.to_ns().saturating_add_signed(base_ns);
    let header = frames.header_mut();
    header.first_point_ns = first_point_ns;
    header.last_point_ns =
        first_point_ns.saturating_add_signed(max_ns.max(base_ns).saturating_sub(base_ns));
    frames.send(ctx, received_ns)
}
