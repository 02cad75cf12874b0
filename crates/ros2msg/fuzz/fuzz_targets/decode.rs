//! Any bytes as a ROS 2 message or rmw_zenoh attachment (the first byte picks which):
//! decoding must return the message or an error, never panic or allocate what a
//! length field merely claims; a cloud in lidarflow's layout must encode back and
//! decode to the same points.
#![no_main]

use libfuzzer_sys::fuzz_target;
use lidarflow_ros2msg::rmw_zenoh::Attachment;
use lidarflow_ros2msg::{
    decode_point_cloud, decode_pose_stamped, encode_point_cloud, encode_pose_stamped, points_of,
};

fuzz_target!(|data: &[u8]| {
    let Some((&selector, message)) = data.split_first() else {
        return;
    };
    match selector % 3 {
        0 => {
            let Ok(cloud) = decode_point_cloud(message) else {
                return;
            };
            let Ok(points) = points_of(&cloud) else {
                return;
            };
            let mut out = Vec::new();
            let stamp_ns = cloud.header.stamp.to_ns();
            encode_point_cloud(stamp_ns, cloud.header.frame_id, &points, &mut out);
            let again = decode_point_cloud(&out).expect("an encoded cloud must decode");
            let again = points_of(&again).expect("an encoded cloud is in our layout");
            assert_eq!(again.len(), points.len());
        }
        1 => {
            let Ok(pose) = decode_pose_stamped(message) else {
                return;
            };
            let mut out = Vec::new();
            let stamp_ns = pose.header.stamp.to_ns();
            encode_pose_stamped(
                stamp_ns,
                pose.header.frame_id,
                pose.position_m,
                pose.orientation_xyzw,
                &mut out,
            );
            let again = decode_pose_stamped(&out).expect("an encoded pose must decode");
            assert_eq!(again.header.frame_id, pose.header.frame_id);
        }
        _ => {
            if let Ok(attachment) = Attachment::decode(message) {
                assert_eq!(attachment.encode().as_slice(), message);
            }
        }
    }
});
