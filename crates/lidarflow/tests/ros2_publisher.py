"""A ROS 2 lidar driver without ROS, for tests/ros2.rs: publishes PointCloud2 clouds the
way the Velodyne and Ouster ROS 2 drivers lay them out, over Python `eclipse-zenoh` with
rmw_zenoh's key expressions and attachment, serialized by `rosbags`. Waits until the
`ros2_in` nodes' subscription tokens appear (as rmw_zenoh's graph cache would see them),
then sends; writes what it sent, point by point, as JSON.

usage: ros2_publisher.py LISTEN_LOCATOR OUT.json

/velodyne_points (Jazzy's key): velodyne_pointcloud's XYZIRT, one row, `time` float32
seconds before the stamp (the driver stamps a scan with its last packet); sequence
number 4 is skipped, as if lost. /ouster/points (Humble's key, no type hash): ouster-ros's
point, organised 16 x 64, a third of the pixels empty (NaN). One message on
/velodyne_points is not a cloud at all.
"""

import json
import struct
import sys
import time

import numpy as np
import zenoh
from rosbags.typesys import Stores, get_typestore

CLOUD = "sensor_msgs/msg/PointCloud2"
DDS = "sensor_msgs::msg::dds_::PointCloud2_"
CLOUDS = 6
GID = bytes(range(16))


def main():
    listen, out_path = sys.argv[1], sys.argv[2]
    store = get_typestore(Stores.ROS2_JAZZY)
    Cloud = store.types[CLOUD]
    Field = store.types["sensor_msgs/msg/PointField"]
    Header = store.types["std_msgs/msg/Header"]
    Time = store.types["builtin_interfaces/msg/Time"]
    rihs = store.hash_rihs01(CLOUD)
    conf = zenoh.Config()
    conf.insert_json5("mode", '"peer"')
    conf.insert_json5("listen/endpoints", json.dumps([listen]))
    conf.insert_json5("scouting/multicast/enabled", "false")
    session = zenoh.open(conf)
    tokens = set()

    def on_token(sample):
        if sample.kind == zenoh.SampleKind.PUT:
            tokens.add(str(sample.key_expr))

    liveliness = session.liveliness().declare_subscriber("@ros2_lv/**", on_token, history=True)
    print("ready", flush=True)
    want = ["/MS/%/%/velo_in/%velodyne_points/" + DDS + "/" + rihs + "/",
            "/MS/%/%/os_in/%ouster%points/" + DDS + "/TypeHashNotSupported/"]
    deadline = time.time() + 60
    while not all(any(w in t for t in tokens) for w in want):
        if time.time() > deadline:
            sys.exit(f"no subscription tokens {want} in {sorted(tokens)}")
        time.sleep(0.1)
    time.sleep(0.5)  # the subscriptions reach this peer just after their tokens
    rng = np.random.default_rng(7)
    sent = {"velodyne": [], "ouster": []}

    def put(key, msg, seq):
        attachment = struct.pack("<qq", seq, time.time_ns()) + bytes([16]) + GID
        payload = bytes(store.serialize_cdr(msg, CLOUD))
        session.put(key, payload, attachment=attachment)

    def fields(spec):
        return [Field(name=n, offset=o, datatype=d, count=1) for n, o, d in spec]

    # velodyne_pointcloud XYZIRT: x y z intensity (FLOAT32 = 7), ring (UINT16 = 4),
    # time (FLOAT32), packed: step 22.
    velodyne = np.dtype({"names": ["x", "y", "z", "intensity", "ring", "time"],
                         "formats": ["<f4", "<f4", "<f4", "<f4", "<u2", "<f4"],
                         "offsets": [0, 4, 8, 12, 16, 18], "itemsize": 22})
    # ouster-ros ouster_ros::Point: step 48.
    ouster = np.dtype({"names": ["x", "y", "z", "intensity", "t", "reflectivity", "ring",
                                 "ambient", "range"],
                       "formats": ["<f4", "<f4", "<f4", "<f4", "<u4", "<u2", "<u2", "<u2", "<u4"],
                       "offsets": [0, 4, 8, 16, 20, 24, 26, 28, 32], "itemsize": 48})
    base_ns = time.time_ns() - 10_000_000_000
    for i in range(CLOUDS):
        stamp_ns = base_ns + i * 100_000_000
        stamp = Time(sec=stamp_ns // 1_000_000_000, nanosec=stamp_ns % 1_000_000_000)
        n = 1500
        v = np.zeros(n, dtype=velodyne)
        v["x"] = rng.uniform(-40, 40, n)
        v["y"] = rng.uniform(-40, 40, n)
        v["z"] = rng.uniform(-2, 8, n)
        v["intensity"] = rng.integers(0, 256, n)
        v["ring"] = rng.integers(0, 16, n)
        v["time"] = np.linspace(-0.0995, 0.0, n, dtype=np.float32)
        msg = Cloud(header=Header(stamp=stamp, frame_id="velodyne"), height=1, width=n,
                    fields=fields([("x", 0, 7), ("y", 4, 7), ("z", 8, 7), ("intensity", 12, 7),
                                   ("ring", 16, 4), ("time", 18, 7)]),
                    is_bigendian=False, point_step=22, row_step=22 * n,
                    data=np.frombuffer(v.tobytes(), dtype=np.uint8), is_dense=True)
        seq = i + 1 if i < 3 else i + 2  # number 4 never arrives
        put(f"0/velodyne_points/{DDS}/{rihs}", msg, seq)
        sent["velodyne"].append({
            "stamp_ns": stamp_ns,
            "x": v["x"].tolist(), "y": v["y"].tolist(), "z": v["z"].tolist(),
            "intensity": v["intensity"].tolist(), "ring": v["ring"].tolist(),
            "time_ns": [round(float(t) * 1e9) for t in v["time"]],
        })
        rows, cols = 16, 64
        o = np.zeros(rows * cols, dtype=ouster)
        o["x"] = rng.uniform(-60, 60, rows * cols)
        o["y"] = rng.uniform(-60, 60, rows * cols)
        o["z"] = rng.uniform(-3, 10, rows * cols)
        o["intensity"] = rng.integers(0, 3000, rows * cols)
        o["ring"] = np.repeat(np.arange(rows), cols)
        o["t"] = np.tile(np.arange(cols) * 1_562_500, rows)
        empty = rng.uniform(size=rows * cols) < 0.33
        for name in ["x", "y", "z"]:
            o[name][empty] = np.nan
        msg = Cloud(header=Header(stamp=stamp, frame_id="os_sensor"), height=rows, width=cols,
                    fields=fields([("x", 0, 7), ("y", 4, 7), ("z", 8, 7), ("intensity", 16, 7),
                                   ("t", 20, 6), ("reflectivity", 24, 4), ("ring", 26, 4),
                                   ("ambient", 28, 4), ("range", 32, 6)]),
                    is_bigendian=False, point_step=48, row_step=48 * cols,
                    data=np.frombuffer(o.tobytes(), dtype=np.uint8), is_dense=False)
        put(f"0/ouster/points/{DDS}/TypeHashNotSupported", msg, i + 1)
        kept = o[~empty]
        sent["ouster"].append({
            "stamp_ns": stamp_ns,
            "x": kept["x"].tolist(), "y": kept["y"].tolist(), "z": kept["z"].tolist(),
            "intensity": kept["intensity"].tolist(), "ring": kept["ring"].tolist(),
            "time_ns": [int(t) for t in kept["t"]],
        })
        time.sleep(0.1)
    session.put(f"0/velodyne_points/{DDS}/{rihs}", b"\x00\x01\x00\x00not a cloud")
    time.sleep(1.0)
    liveliness.undeclare()
    session.close()
    with open(out_path, "w") as out:
        json.dump(sent, out)
    print("sent", flush=True)


if __name__ == "__main__":
    main()
