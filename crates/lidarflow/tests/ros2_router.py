"""The ROS 2 computer of a two-computer test, for tests/ros2.rs: a Zenoh router set up as
rmw_zenoh's `rmw_zenohd` sets one up (DEFAULT_RMW_ZENOH_ROUTER_CONFIG.json5: router
mode, listening on tcp/[::]:7447, multicast scouting off, gossip without multihop), and
a subscriber set up as an rmw_zenoh node's session (DEFAULT_RMW_ZENOH_SESSION_CONFIG.json5:
a peer connecting to the router on localhost, listening on localhost only), both from
Python `eclipse-zenoh`. Counts the clouds and liveliness tokens that reach the subscriber
through the router, and writes them as JSON.

usage: ros2_router.py PORT OUT.json SECONDS
"""

import json
import sys
import time

import zenoh


def main():
    port, out_path, seconds = sys.argv[1], sys.argv[2], float(sys.argv[3])
    router_conf = zenoh.Config()
    router_conf.insert_json5("mode", '"router"')
    router_conf.insert_json5("listen/endpoints", json.dumps([f"tcp/[::]:{port}"]))
    router_conf.insert_json5("scouting/multicast/enabled", "false")
    router_conf.insert_json5("scouting/gossip/enabled", "true")
    router_conf.insert_json5("scouting/gossip/multihop", "false")
    router = zenoh.open(router_conf)
    node_conf = zenoh.Config()
    node_conf.insert_json5("mode", '"peer"')
    node_conf.insert_json5("connect/endpoints", json.dumps([f"tcp/localhost:{port}"]))
    node_conf.insert_json5("listen/endpoints", '["tcp/localhost:0"]')
    node_conf.insert_json5("scouting/multicast/enabled", "false")
    node = zenoh.open(node_conf)
    clouds, tokens = [], set()

    def on_cloud(sample):
        clouds.append(len(sample.payload.to_bytes()))

    def on_token(sample):
        if sample.kind == zenoh.SampleKind.PUT:
            tokens.add(str(sample.key_expr))

    liveliness = node.liveliness().declare_subscriber("@ros2_lv/**", on_token, history=True)
    subscriber = node.declare_subscriber("0/lidarflow/points/**", on_cloud)
    print("ready", flush=True)
    deadline = time.time() + seconds
    while time.time() < deadline:
        time.sleep(0.2)
    subscriber.undeclare()
    liveliness.undeclare()
    node.close()
    router.close()
    with open(out_path, "w") as out:
        json.dump({"clouds": len(clouds), "bytes": sum(clouds), "tokens": sorted(tokens)}, out)


if __name__ == "__main__":
    main()
