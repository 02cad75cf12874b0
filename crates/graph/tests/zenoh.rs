//! The Zenoh kinds (`ros2`, `bridge_out`, `bridge_in`): defaults, every key read, and the
//! problems refused with their place.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::Path;

use lidarflow_kinds::bridge::{LinkClock, ZenohMode};
use lidarflow_kinds::parse;

fn graph(text: &str) -> Result<lidarflow_graph::Graph, String> {
    parse(text, Path::new("inline.toml")).map_err(|e| e.to_string())
}

const SOURCE: &str = "name = \"g\"\n[nodes.lidar]\nkind = \"synthetic\"\nrings = 4\ncolumns = 10\n";

#[test]
fn a_ros2_node_takes_rmw_zenohs_defaults() {
    let g = graph(&format!(
        "{SOURCE}[nodes.to-ros]\nkind = \"ros2\"\ninput = \"lidar\"\n"
    ))
    .unwrap();
    let Some(p) = g
        .node("to-ros")
        .unwrap()
        .kind
        .get::<lidarflow_kinds::ros2::Ros2Params>()
    else {
        panic!()
    };
    assert_eq!(p.endpoint.mode, ZenohMode::Peer);
    assert_eq!(p.endpoint.connect, ["tcp/localhost:7447"]);
    assert!(p.endpoint.listen.is_empty());
    assert_eq!((p.domain_id, p.topic.as_str()), (0, "/lidarflow/points"));
    assert_eq!(p.node_name, "to_ros", "a ROS node name has no `-`");
    assert_eq!((p.frame_id.as_str(), p.namespace.as_str()), ("lidar", "/"));
    assert_eq!(p.layout, lidarflow_kinds::ros2::Layout::Lidarflow);
    assert_eq!(p.distro, lidarflow_kinds::ros2::Distro::Jazzy);
    assert!(g.is_leaf(g.node("to-ros").unwrap().id));
}

#[test]
fn a_ros2_node_is_a_client_of_a_router_on_another_computer_unless_told() {
    let mode = |keys: &str| {
        let g = graph(&format!(
            "{SOURCE}[nodes.ros]\nkind = \"ros2\"\ninput = \"lidar\"\n{keys}"
        ))
        .unwrap();
        let p = g
            .node("ros")
            .unwrap()
            .kind
            .get::<lidarflow_kinds::ros2::Ros2Params>()
            .cloned()
            .unwrap();
        p.endpoint.mode
    };
    // This computer's router (rmw_zenoh's default): a peer, as ROS 2's own nodes are.
    assert_eq!(mode(""), ZenohMode::Peer);
    assert_eq!(
        mode("connect = [\"tcp/127.0.0.1:7447\"]\n"),
        ZenohMode::Peer
    );
    assert_eq!(mode("connect = [\"tcp/[::1]:7447\"]\n"), ZenohMode::Peer);
    assert_eq!(
        mode("connect = []\nlisten = [\"tcp/0.0.0.0:7448\"]\n"),
        ZenohMode::Peer
    );
    // Another computer's router: a client of it.
    assert_eq!(
        mode("connect = [\"tcp/192.168.1.10:7447\"]\n"),
        ZenohMode::Client
    );
    assert_eq!(
        mode("connect = [\"tcp/localhost:7447\", \"tcp/robot.local:7447\"]\n"),
        ZenohMode::Client
    );
    // What the file says stands.
    assert_eq!(
        mode("mode = \"peer\"\nconnect = [\"tcp/192.168.1.10:7447\"]\n"),
        ZenohMode::Peer
    );
    assert_eq!(mode("mode = \"client\"\n"), ZenohMode::Client);
}

#[test]
fn a_ros2_node_reads_every_key() {
    let g = graph(&format!(
        "{SOURCE}[nodes.ros]\nkind = \"ros2\"\ninput = \"lidar\"\nmode = \"client\"\n\
         connect = [\"tcp/10.0.0.1:7447\"]\nlisten = [\"tcp/0.0.0.0:0\"]\ndomain_id = 42\n\
         topic = \"/robot1/points\"\npose_topic = \"/robot1/pose\"\nframe_id = \"os_sensor\"\n\
         map_frame_id = \"odom\"\nnode_name = \"lidar_bridge\"\nnamespace = \"/robot1\"\n\
         layout = \"autoware\"\ndistro = \"humble\"\n"
    ))
    .unwrap();
    let Some(p) = g
        .node("ros")
        .unwrap()
        .kind
        .get::<lidarflow_kinds::ros2::Ros2Params>()
    else {
        panic!()
    };
    assert_eq!(p.endpoint.mode, ZenohMode::Client);
    assert_eq!(p.endpoint.listen, ["tcp/0.0.0.0:0"]);
    assert_eq!(p.domain_id, 42);
    assert_eq!(
        (p.topic.as_str(), p.pose_topic.as_str()),
        ("/robot1/points", "/robot1/pose")
    );
    assert_eq!(
        (p.frame_id.as_str(), p.map_frame_id.as_str()),
        ("os_sensor", "odom")
    );
    assert_eq!(
        (p.node_name.as_str(), p.namespace.as_str()),
        ("lidar_bridge", "/robot1")
    );
    assert_eq!(p.layout, lidarflow_kinds::ros2::Layout::Autoware);
    assert_eq!(p.distro, lidarflow_kinds::ros2::Distro::Humble);
}

#[test]
fn bad_ros2_values_are_refused_with_their_place() {
    for (line, needle) in [
        ("topic = \"points\"", "absolute ROS name"),
        ("topic = \"/a//b\"", "absolute ROS name"),
        ("topic = \"/1a\"", "absolute ROS name"),
        ("domain_id = 300", "`domain_id`"),
        ("connect = [\"udp/1.2.3.4:7447\"]", "only tcp/"),
        ("connect = [\"tcp/1.2.3.4:0\"]", "port 0"),
        ("connect = \"tcp/1.2.3.4:7447\"", "array of locators"),
        ("mode = \"router\"", "\"peer\" or \"client\""),
        ("node_name = \"a-b\"", "`node_name`"),
        ("frame = \"x\"", "did you mean `frame_id`"),
        ("layout = \"velodine\"", "did you mean `velodyne`"),
        ("distro = \"iron\"", "`distro` `iron`"),
    ] {
        let e = graph(&format!(
            "{SOURCE}[nodes.ros]\nkind = \"ros2\"\ninput = \"lidar\"\n{line}\n"
        ))
        .unwrap_err();
        assert!(e.contains(needle), "{line}: {e}");
        assert!(e.contains("inline.toml:9:"), "{line}: {e}");
    }
    let e = graph(&format!(
        "{SOURCE}[nodes.ros]\nkind = \"ros2\"\ninput = \"lidar\"\nmode = \"client\"\nconnect = []\n"
    ))
    .unwrap_err();
    assert!(e.contains("needs a router"), "{e}");
}

#[test]
fn a_bridge_pair_reads_its_keys_and_sizes_the_receiving_topic() {
    let out = graph(&format!(
        "{SOURCE}[nodes.out]\nkind = \"bridge_out\"\ninput = \"lidar\"\n"
    ))
    .unwrap();
    let Some(p) = out
        .node("out")
        .unwrap()
        .kind
        .get::<lidarflow_kinds::bridge::BridgeOutParams>()
    else {
        panic!()
    };
    assert_eq!(p.endpoint.listen, ["tcp/0.0.0.0:7450"]);
    let g = graph(
        "name = \"main\"\n[nodes.in]\nkind = \"bridge_in\"\nfrom = \"sensor/lidar\"\n\
         connect = [\"tcp/10.0.0.1:7450\"]\nmax_points = 28800\nclock = \"estimate\"\n\
         [nodes.rec]\nkind = \"record\"\ninput = \"in\"\ndir = \"x\"\n",
    )
    .unwrap();
    let node = g.node("in").unwrap();
    let Some(p) = node.kind.get::<lidarflow_kinds::bridge::BridgeInParams>() else {
        panic!()
    };
    assert_eq!((p.graph.as_str(), p.node.as_str()), ("sensor", "lidar"));
    assert_eq!(p.clock, LinkClock::Estimate);
    assert_eq!(node.max_points, 28_800);
    assert_eq!(g.node("rec").unwrap().max_points, 28_800);
    assert_eq!(
        lidarflow_kinds::bridge::bridge_key_expr(&p.graph, &p.node),
        "lidarflow/sensor/lidar/points"
    );
}

#[test]
fn a_bridge_in_without_its_required_keys_says_what_to_add() {
    let e = graph("name = \"main\"\n[nodes.in]\nkind = \"bridge_in\"\n").unwrap_err();
    for needle in [
        "has no `from`",
        "has no `max_points`",
        "neither `connect` nor `listen`",
    ] {
        assert!(e.contains(needle), "{needle}: {e}");
    }
    let e = graph(
        "name = \"main\"\n[nodes.in]\nkind = \"bridge_in\"\nfrom = \"sensor\"\n\
         connect = [\"tcp/h:1\"]\nmax_points = 10\nclock = \"ntp\"\ninput = \"x\"\n",
    )
    .unwrap_err();
    for needle in ["\"GRAPH/NODE\"", "`clock`"] {
        assert!(e.contains(needle), "{needle}: {e}");
    }
    let e = graph(
        "name = \"main\"\n[nodes.in]\nkind = \"bridge_in\"\nfrom = \"sensor/lidar\"\n\
         connect = [\"tcp/h:1\"]\nmax_points = 10\ninput = \"in\"\n",
    )
    .unwrap_err();
    assert!(e.contains("is a source and reads nothing"), "{e}");
}
