//! Any bytes as a ROS 2 message, lidar packet message or rmw_zenoh attachment (the first
//! byte picks which):
//! decoding must return the message or an error, never panic or allocate what a
//! length field merely claims; the points read from a cloud by field name must encode
//! back in any layout (the selector's next bits pick which) and read to as many points.
#![no_main]

use libfuzzer_sys::fuzz_target;
use lidarflow_ros2msg::rmw_zenoh::Attachment;
use lidarflow_ros2msg::{
    decode_ouster_packet, decode_point_cloud, decode_pose_stamped, decode_velodyne_scan,
    encode_point_cloud, encode_pose_stamped, read_points, Layout,
};

fuzz_target!(|data: &[u8]| {
    let Some((&selector, message)) = data.split_first() else {
        return;
    };
    match selector % 4 {
        0 => {
            let Ok(cloud) = decode_point_cloud(message) else {
                return;
            };
            let Ok(points) = read_points(&cloud) else {
                return;
            };
            let layout = match selector / 4 % 4 {
                0 => Layout::Lidarflow,
                1 => Layout::Velodyne,
                2 => Layout::Ouster { rows: 128 },
                _ => Layout::Autoware,
            };
            let mut out = Vec::new();
            let stamp_ns = cloud.header.stamp.to_ns();
            encode_point_cloud(stamp_ns, cloud.header.frame_id, layout, &points, &mut out);
            let again = decode_point_cloud(&out).expect("an encoded cloud must decode");
            let again = read_points(&again).expect("an encoded cloud reads back");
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
        3 => {
            // Every packet of a scan is whole: 1206 bytes inside the message.
            if let Ok(scan) = decode_velodyne_scan(message) {
                assert!(scan.packets.iter().all(|p| p.data.len() == 1206));
            }
            if let Ok(buf) = decode_ouster_packet(message) {
                assert!(buf.len() + 8 <= message.len());
            }
        }
        _ => {
            if let Ok(attachment) = Attachment::decode(message) {
                assert_eq!(attachment.encode().as_slice(), message);
            }
        }
    }
});
