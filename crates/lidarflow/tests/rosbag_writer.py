"""Writes ROS 2 bags the way a ROS 2 recording of a lidar driver holds them, with the
pure-Python `rosbags` (its own rosbag2 writers, no ROS install), for tests/rosbag.rs.

usage: rosbag_writer.py PACKETS OUT_DIR KIND
       rosbag_writer.py --clouds OUT_DIR

PACKETS holds (u64 receive time ns, u32 length, payload) records, little-endian. KIND
`velodyne` writes `velodyne_msgs/msg/VelodyneScan` messages of up to 76 packets on
/velodyne_packets; `ouster` one `ouster_sensor_msgs/msg/PacketMsg` per packet on
/ouster/lidar_packets. Each is written twice: OUT_DIR/db3 (sqlite3) and OUT_DIR/mcap.
A /diagnostics-like String topic is written beside it, so a reader must pick its topic.

--clouds writes /ouster/points: ouster-ros organised clouds (`ouster_ros::Point`, 16 x 64,
a third of the pixels NaN), 10 Hz, and OUT_DIR/clouds.json with the points kept; and one
String on /status, before the first cloud (a topic of another type).
"""

import json
import struct
import sys

import numpy as np
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

# ros-drivers/velodyne: velodyne_msgs/msg/VelodynePacket.msg and VelodyneScan.msg.
VELODYNE_PACKET = "builtin_interfaces/Time stamp\nuint8[1206] data\n"
VELODYNE_SCAN = ("uint32 PACKETS_PER_REVOLUTION = 260\nstd_msgs/Header header\n"
                 "VelodynePacket[] packets\n")
# ouster-lidar/ouster-ros: ouster-sensor-msgs/msg/PacketMsg.msg.
OUSTER_PACKET = "uint8[] buf\n"
PACKETS_PER_SCAN = 76


def read_packets(path):
    data = open(path, "rb").read()
    at, out = 0, []
    while at < len(data):
        time_ns, length = struct.unpack_from("<QI", data, at)
        at += 12
        out.append((time_ns, data[at:at + length]))
        at += length
    return out


def write_clouds(out_dir):
    store = get_typestore(Stores.ROS2_HUMBLE)
    Cloud = store.types["sensor_msgs/msg/PointCloud2"]
    Field = store.types["sensor_msgs/msg/PointField"]
    Header = store.types["std_msgs/msg/Header"]
    Time = store.types["builtin_interfaces/msg/Time"]
    # ouster-ros ouster_ros::Point (os_point.h): step 48.
    point = np.dtype({"names": ["x", "y", "z", "intensity", "t", "reflectivity", "ring",
                                "ambient", "range"],
                      "formats": ["<f4", "<f4", "<f4", "<f4", "<u4", "<u2", "<u2", "<u2", "<u4"],
                      "offsets": [0, 4, 8, 16, 20, 24, 26, 28, 32], "itemsize": 48})
    spec = [("x", 0, 7), ("y", 4, 7), ("z", 8, 7), ("intensity", 16, 7), ("t", 20, 6),
            ("reflectivity", 24, 4), ("ring", 26, 4), ("ambient", 28, 4), ("range", 32, 6)]
    rng = np.random.default_rng(11)
    rows, cols, expected, messages = 16, 64, [], []
    for i in range(8):
        stamp_ns = 1_700_000_000_000_000_000 + i * 100_000_000
        o = np.zeros(rows * cols, dtype=point)
        for name, lo, hi in [("x", -60, 60), ("y", -60, 60), ("z", -3, 10)]:
            o[name] = rng.uniform(lo, hi, rows * cols)
        o["intensity"] = rng.integers(0, 3000, rows * cols)
        o["ring"] = np.repeat(np.arange(rows), cols)
        o["t"] = np.tile(np.arange(cols) * 1_562_500, rows)
        empty = rng.uniform(size=rows * cols) < 0.33
        for name in ["x", "y", "z"]:
            o[name][empty] = np.nan
        msg = Cloud(header=Header(stamp=Time(sec=stamp_ns // 10**9, nanosec=stamp_ns % 10**9),
                                  frame_id="os_sensor"),
                    height=rows, width=cols,
                    fields=[Field(name=n, offset=off, datatype=d, count=1) for n, off, d in spec],
                    is_bigendian=False, point_step=48, row_step=48 * cols,
                    data=np.frombuffer(o.tobytes(), dtype=np.uint8), is_dense=False)
        messages.append((stamp_ns + 5_000_000, bytes(store.serialize_cdr(msg, CLOUD))))
        kept = o[~empty]
        expected.append({"stamp_ns": stamp_ns, "x": kept["x"].tolist(), "y": kept["y"].tolist(),
                         "z": kept["z"].tolist(), "intensity": kept["intensity"].tolist(),
                         "ring": kept["ring"].tolist(), "t": [int(t) for t in kept["t"]]})
    for name, plugin in [("db3", StoragePlugin.SQLITE3), ("mcap", StoragePlugin.MCAP)]:
        with Writer(f"{out_dir}/{name}", version=9, storage_plugin=plugin) as writer:
            topic = writer.add_connection("/ouster/points", CLOUD, typestore=store)
            other = writer.add_connection("/status", "std_msgs/msg/String", typestore=store)
            for i, (t, raw) in enumerate(messages):
                if i == 0:
                    String = store.types["std_msgs/msg/String"]
                    note = bytes(store.serialize_cdr(String(data="up"), "std_msgs/msg/String"))
                    writer.write(other, t - 1, note)
                writer.write(topic, t, raw)
    with open(f"{out_dir}/clouds.json", "w") as out:
        json.dump(expected, out)


CLOUD = "sensor_msgs/msg/PointCloud2"


def main():
    if sys.argv[1] == "--clouds":
        write_clouds(sys.argv[2])
        return
    packets_path, out_dir, kind = sys.argv[1], sys.argv[2], sys.argv[3]
    store = get_typestore(Stores.ROS2_JAZZY)
    store.register({
        **get_types_from_msg(VELODYNE_PACKET, "velodyne_msgs/msg/VelodynePacket"),
        **get_types_from_msg(VELODYNE_SCAN, "velodyne_msgs/msg/VelodyneScan"),
        **get_types_from_msg(OUSTER_PACKET, "ouster_sensor_msgs/msg/PacketMsg"),
    })
    Time = store.types["builtin_interfaces/msg/Time"]
    Header = store.types["std_msgs/msg/Header"]
    String = store.types["std_msgs/msg/String"]
    packets = read_packets(packets_path)
    stamp = lambda ns: Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)
    messages = []  # (time ns, CDR bytes)
    if kind == "velodyne":
        Packet = store.types["velodyne_msgs/msg/VelodynePacket"]
        Scan = store.types["velodyne_msgs/msg/VelodyneScan"]
        topic, msgtype = "/velodyne_packets", "velodyne_msgs/msg/VelodyneScan"
        for i in range(0, len(packets), PACKETS_PER_SCAN):
            group = packets[i:i + PACKETS_PER_SCAN]
            scan = Scan(header=Header(stamp=stamp(group[-1][0]), frame_id="velodyne"),
                        packets=[Packet(stamp=stamp(t), data=np.frombuffer(p, dtype=np.uint8))
                                 for t, p in group])
            messages.append((group[-1][0], bytes(store.serialize_cdr(scan, msgtype))))
    else:
        Msg = store.types["ouster_sensor_msgs/msg/PacketMsg"]
        topic, msgtype = "/ouster/lidar_packets", "ouster_sensor_msgs/msg/PacketMsg"
        for t, p in packets:
            msg = Msg(buf=np.frombuffer(p, dtype=np.uint8))
            messages.append((t, bytes(store.serialize_cdr(msg, msgtype))))
    for name, plugin in [("db3", StoragePlugin.SQLITE3), ("mcap", StoragePlugin.MCAP)]:
        with Writer(f"{out_dir}/{name}", version=9, storage_plugin=plugin) as writer:
            lidar = writer.add_connection(topic, msgtype, typestore=store)
            other = writer.add_connection("/status", "std_msgs/msg/String", typestore=store)
            for i, (t, raw) in enumerate(messages):
                writer.write(lidar, t, raw)
                if i % 10 == 0:
                    note = String(data=f"message {i}")
                    writer.write(other, t, bytes(store.serialize_cdr(note, "std_msgs/msg/String")))
    print(f"{len(messages)} messages of {len(packets)} packets", flush=True)


if __name__ == "__main__":
    main()
