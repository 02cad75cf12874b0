"""A ROS 2 subscriber without ROS, for tests/ros2.rs: Python `eclipse-zenoh` receives what
a `ros2` node publishes, `rosbags` decodes the CDR as sensor_msgs/msg/PointCloud2,
geometry_msgs/msg/PoseStamped and tf2_msgs/msg/TFMessage (and computes the types' RIHS01
hashes), zenoh-ext decodes the rmw_zenoh attachment, xxhash computes each liveliness
token's GID. Writes one JSON document with everything it saw.

usage: ros2_peer.py LISTEN_LOCATOR OUT.json SECONDS
"""

import json
import sys
import time

import numpy as np
import xxhash
import zenoh
from rosbags.typesys import Stores, get_typestore
from zenoh.ext import Int64, UInt8, z_deserialize

CLOUD = "sensor_msgs/msg/PointCloud2"
POSE = "geometry_msgs/msg/PoseStamped"
TF = "tf2_msgs/msg/TFMessage"
# PointField datatype -> numpy type (sensor_msgs/msg/PointField constants).
# Clouds written out value by value (the rest as per-field sums, to keep the file small).
FULL_CLOUDS = 3
NUMPY = {1: "i1", 2: "u1", 3: "<i2", 4: "<u2", 5: "<i4", 6: "<u4", 7: "<f4", 8: "<f8"}

# The point types of the upstream ROS 2 drivers, as their sources define them (name, numpy
# type, offset; point step), written here from those files, not from lidarflow's code:
# a cloud whose fields are exactly one of these is decoded with it.
UPSTREAM = {
    # ros-drivers/velodyne (ros2): velodyne_pointcloud/src/lib/pointcloudXYZIRT.cpp adds
    # x y z intensity (FLOAT32), ring (UINT16), time (FLOAT32) with sensor_msgs'
    # addPointField, which packs them without padding.
    "velodyne": ([("x", "<f4", 0), ("y", "<f4", 4), ("z", "<f4", 8), ("intensity", "<f4", 12),
                  ("ring", "<u2", 16), ("time", "<f4", 18)], 22),
    # ouster-lidar/ouster-ros: ouster-ros/include/ouster_ros/os_point.h, ouster_ros::Point:
    # PCL_ADD_POINT4D (x y z + 4 bytes), float intensity, uint32_t t, uint16_t
    # reflectivity, ring, ambient, uint32_t range; EIGEN_ALIGN16, so sizeof 48.
    "ouster": ([("x", "<f4", 0), ("y", "<f4", 4), ("z", "<f4", 8), ("intensity", "<f4", 16),
                ("t", "<u4", 20), ("reflectivity", "<u2", 24), ("ring", "<u2", 26),
                ("ambient", "<u2", 28), ("range", "<u4", 32)], 48),
    # autowarefoundation/autoware_core: common/autoware_point_types/include/autoware/
    # point_types/types.hpp, PointXYZIRCAEDT: float x y z; uint8_t intensity,
    # return_type; uint16_t channel; float azimuth, elevation, distance; uint32_t
    # time_stamp (sizeof 32).
    "autoware": ([("x", "<f4", 0), ("y", "<f4", 4), ("z", "<f4", 8), ("intensity", "u1", 12),
                  ("return_type", "u1", 13), ("channel", "<u2", 14), ("azimuth", "<f4", 16),
                  ("elevation", "<f4", 20), ("distance", "<f4", 24),
                  ("time_stamp", "<u4", 28)], 32),
}


def upstream_layout(msg):
    """The upstream layout whose fields the cloud has exactly (name, type, offset, step)."""
    fields = [(f.name, NUMPY[f.datatype], f.offset) for f in msg.fields]
    for name, (want, step) in UPSTREAM.items():
        if fields == want and msg.point_step == step and all(f.count == 1 for f in msg.fields):
            return name, np.dtype({"names": [n for n, _, _ in want],
                                   "formats": [t for _, t, _ in want],
                                   "offsets": [o for _, _, o in want], "itemsize": step})
    return None, None


def main():
    listen, out_path, seconds = sys.argv[1], sys.argv[2], float(sys.argv[3])
    store = get_typestore(Stores.ROS2_JAZZY)
    conf = zenoh.Config()
    conf.insert_json5("mode", '"peer"')
    conf.insert_json5("listen/endpoints", json.dumps([listen]))
    conf.insert_json5("scouting/multicast/enabled", "false")
    session = zenoh.open(conf)
    clouds, poses, tfs, tokens = [], [], [], set()

    def attachment(raw):
        seq, stamp, gid = z_deserialize(tuple[Int64, Int64, list[UInt8]], zenoh.ZBytes(raw))
        return {"sequence_number": seq, "source_timestamp_ns": stamp, "gid_len": len(gid),
                "gid": bytes(gid).hex()}

    def decode(key, payload, raw_attachment):
        parts = key.split("/")
        if "sensor_msgs::msg::dds_::PointCloud2_" in parts:
            msg = store.deserialize_cdr(payload, CLOUD)
            layout, dtype = upstream_layout(msg)
            if dtype is None:
                dtype = np.dtype({
                    "names": [f.name for f in msg.fields],
                    "formats": [NUMPY[f.datatype] for f in msg.fields],
                    "offsets": [f.offset for f in msg.fields],
                    "itemsize": msg.point_step,
                })
            points = np.frombuffer(msg.data.tobytes(), dtype=dtype)
            clouds.append({
                "key": key,
                "attachment": attachment(raw_attachment),
                "stamp_ns": msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec,
                "frame_id": msg.header.frame_id,
                "height": msg.height,
                "width": msg.width,
                "point_step": msg.point_step,
                "row_step": msg.row_step,
                "is_dense": bool(msg.is_dense),
                "upstream_layout": layout,
                "fields": [[f.name, f.offset, f.datatype, f.count] for f in msg.fields],
                # Every value of each topic's first clouds; sums per field of every cloud.
                "values": ({name: points[name].tolist() for name in points.dtype.names}
                           if sum(c["key"] == key for c in clouds) < FULL_CLOUDS else None),
                "sums": {name: float(points[name].astype(np.float64).sum())
                         for name in points.dtype.names},
            })
        elif "geometry_msgs::msg::dds_::PoseStamped_" in parts:
            msg = store.deserialize_cdr(payload, POSE)
            p, q = msg.pose.position, msg.pose.orientation
            poses.append({
                "key": key,
                "attachment": attachment(raw_attachment),
                "stamp_ns": msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec,
                "frame_id": msg.header.frame_id,
                "position": [p.x, p.y, p.z],
                "orientation": [q.x, q.y, q.z, q.w],
            })

        elif "tf2_msgs::msg::dds_::TFMessage_" in parts:
            msg = store.deserialize_cdr(payload, TF)
            for t in msg.transforms:
                tr, q = t.transform.translation, t.transform.rotation
                tfs.append({
                    "key": key,
                    "stamp_ns": t.header.stamp.sec * 1_000_000_000 + t.header.stamp.nanosec,
                    "frame_id": t.header.frame_id,
                    "child_frame_id": t.child_frame_id,
                    "translation": [tr.x, tr.y, tr.z],
                    "rotation": [q.x, q.y, q.z, q.w],
                })

    last_message = [time.time()]
    received = []

    # The callback only keeps the bytes: decoding in it would make a slow peer, and
    # Zenoh drops what a slow subscriber cannot take.
    def on_any(sample):
        last_message[0] = time.time()
        attached = sample.attachment.to_bytes() if sample.attachment is not None else b""
        received.append((str(sample.key_expr), sample.payload.to_bytes(), attached))

    # Discovery as rmw_zenoh does it: liveliness tokens, those alive at declaration
    # (history) and those that appear later.
    def on_token(sample):
        if sample.kind == zenoh.SampleKind.PUT:
            tokens.add(str(sample.key_expr))

    liveliness = session.liveliness().declare_subscriber("@ros2_lv/**", on_token, history=True)
    subscriber = session.declare_subscriber("*/**", on_any)
    print("ready", flush=True)
    deadline = time.time() + seconds
    while time.time() < deadline:
        time.sleep(0.2)
        # The graph has finished: nothing new for 3 s.
        if received and time.time() - last_message[0] > 3.0:
            break
    subscriber.undeclare()
    liveliness.undeclare()
    session.close()
    for key, payload, raw_attachment in received:
        decode(key, payload, raw_attachment)
    with open(out_path, "w") as out:
        json.dump({
            "hashes": {CLOUD: store.hash_rihs01(CLOUD), POSE: store.hash_rihs01(POSE),
                       TF: store.hash_rihs01(TF)},
            "clouds": clouds,
            "poses": poses,
            "tfs": tfs,
            "tokens": sorted(tokens),
            # Each token's GID as rmw_zenoh computes it: XXH3-128 (the reference C
            # library's binding), its low 64 bits then its high 64, little-endian.
            "token_gids": {t: xxhash.xxh3_128_intdigest(t.encode()).to_bytes(16, "little").hex()
                           for t in tokens},
        }, out)
    print(f"{len(clouds)} clouds, {len(poses)} poses, {len(tfs)} transforms, "
          f"{len(tokens)} tokens", flush=True)


if __name__ == "__main__":
    main()
