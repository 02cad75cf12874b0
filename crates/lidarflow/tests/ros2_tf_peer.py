"""A late ROS 2 subscriber of /tf_static without ROS, for tests/ros2.rs: Python
`eclipse-zenoh` connects after the `ros2` node has sent its mounts and subscribes the way
rmw_zenoh subscribes a transient-local topic (a zenoh-ext advanced subscriber that
queries the history of publishers it detects), beside a plain (volatile) subscriber that
must get nothing; `rosbags` decodes the CDR as tf2_msgs/msg/TFMessage and computes the
type's RIHS01 hash. Writes one JSON document with everything it saw.

usage: ros2_tf_peer.py CONNECT_LOCATOR OUT.json SECONDS
"""

import json
import sys
import time

import zenoh
from rosbags.typesys import Stores, get_typestore
from zenoh.ext import HistoryConfig, Int64, RecoveryConfig, UInt8, z_deserialize

TF = "tf2_msgs/msg/TFMessage"


def main():
    connect, out_path, seconds = sys.argv[1], sys.argv[2], float(sys.argv[3])
    store = get_typestore(Stores.ROS2_JAZZY)
    conf = zenoh.Config()
    conf.insert_json5("mode", '"peer"')
    conf.insert_json5("connect/endpoints", json.dumps([connect]))
    conf.insert_json5("scouting/multicast/enabled", "false")
    session = zenoh.open(conf)
    cached, live, tokens = [], [], set()

    def keep(into):
        def on_sample(sample):
            attached = sample.attachment.to_bytes() if sample.attachment is not None else b""
            into.append((str(sample.key_expr), sample.payload.to_bytes(), attached))
        return on_sample

    def on_token(sample):
        if sample.kind == zenoh.SampleKind.PUT:
            tokens.add(str(sample.key_expr))

    liveliness = session.liveliness().declare_subscriber("@ros2_lv/**", on_token, history=True)
    plain = session.declare_subscriber("*/tf_static/**", keep(live))
    # rmw_zenoh's subscription of a reliable transient-local topic of depth 1.
    advanced = zenoh.ext.declare_advanced_subscriber(
        session, "*/tf_static/**", keep(cached),
        history=HistoryConfig(detect_late_publishers=True, max_samples=1),
        recovery=RecoveryConfig(heartbeat=True))
    deadline = time.time() + seconds
    while time.time() < deadline and not cached:
        time.sleep(0.1)
    time.sleep(0.5)  # anything else that would come
    advanced.undeclare()
    plain.undeclare()
    liveliness.undeclare()
    session.close()

    def decode(key, payload, raw):
        seq, stamp, gid = z_deserialize(tuple[Int64, Int64, list[UInt8]], zenoh.ZBytes(raw))
        msg = store.deserialize_cdr(payload, TF)
        return {
            "key": key,
            "attachment": {"sequence_number": seq, "source_timestamp_ns": stamp,
                           "gid_len": len(gid)},
            "transforms": [{
                "frame_id": t.header.frame_id,
                "child_frame_id": t.child_frame_id,
                "stamp_ns": t.header.stamp.sec * 1_000_000_000 + t.header.stamp.nanosec,
                "translation": [t.transform.translation.x, t.transform.translation.y,
                                t.transform.translation.z],
                "rotation": [t.transform.rotation.x, t.transform.rotation.y,
                             t.transform.rotation.z, t.transform.rotation.w],
            } for t in msg.transforms],
        }

    with open(out_path, "w") as out:
        json.dump({
            "hash": store.hash_rihs01(TF),
            "cached": [decode(*m) for m in cached],
            "live": len(live),
            "tokens": sorted(tokens),
        }, out)
    print(f"{len(cached)} cached, {len(live)} live, {len(tokens)} tokens", flush=True)


if __name__ == "__main__":
    main()
