#!/usr/bin/env bash
# Seeds the decode corpus with one message of each kind the target reads: selector 0 a
# two-point PointCloud2 in lidarflow's layout, 1 a PoseStamped, 2 an rmw_zenoh
# attachment, 3 a two-packet velodyne_msgs/VelodyneScan. Written by python3 from the CDR rules (crates/ros2msg/src/cdr.rs).
set -euo pipefail
cd "$(dirname "$0")"
mkdir -p corpus/decode
python3 - <<'PY'
import struct

class W:
    def __init__(self):
        self.b = bytearray(b"\x00\x01\x00\x00")
    def align(self, n):
        while (len(self.b) - 4) % n:
            self.b.append(0)
    def put(self, fmt, v):
        self.align(struct.calcsize(fmt))
        self.b += struct.pack("<" + fmt, v)
    def string(self, s):
        self.put("I", len(s) + 1)
        self.b += s.encode() + b"\x00"
    def header(self):
        self.put("i", 1700000000)
        self.put("I", 250000000)
        self.string("lidar")

fields = [("x", 0, 7), ("y", 4, 7), ("z", 8, 7), ("intensity", 12, 7), ("t", 16, 6),
          ("ring", 20, 4), ("cluster", 22, 4), ("label", 24, 2)]
w = W()
w.header()
w.put("I", 1)  # height
w.put("I", 2)  # width
w.put("I", len(fields))
for name, offset, datatype in fields:
    w.string(name)
    w.put("I", offset)
    w.b.append(datatype)
    w.put("I", 1)
w.b.append(0)  # is_bigendian
w.put("I", 28)
w.put("I", 56)
w.put("I", 56)
for i in range(2):
    w.b += struct.pack("<ffffIHHB3x", 1.0 + i, 2.0, 3.0, 100.0, 1000 * i, i, 0, 1)
w.b.append(1)  # is_dense
open("corpus/decode/cloud", "wb").write(b"\x00" + w.b)

w = W()
w.header()
for v in (1.0, 2.0, 3.0, 0.0, 0.0, 0.0, 1.0):
    w.put("d", v)
open("corpus/decode/pose", "wb").write(b"\x01" + w.b)

attachment = struct.pack("<qqB", 1, 1700000000250000000, 16) + bytes(range(16))
open("corpus/decode/attachment", "wb").write(b"\x02" + attachment)

w = W()
w.header()
w.put("I", 2)  # packets
for i in range(2):
    w.put("i", 1700000000)
    w.put("I", i)
    w.b += bytes([i]) * 1206
open("corpus/decode/velodyne_scan", "wb").write(b"\x03" + w.b)
PY
echo "seeded $(ls corpus/decode | wc -l) files"
