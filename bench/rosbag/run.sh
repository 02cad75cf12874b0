#!/usr/bin/env bash
# Reading a drive from a ROS 2 bag against reading it from the pcap of the same packets,
# side by side: `lidarflow export --format none` (decode and count only) of a simulated
# VLP-16 capture, of its packets as VelodyneScan messages in a .db3 bag and in an .mcap
# bag (written by the Python `rosbags` library, as in crates/lidarflow/tests/rosbag.rs),
# RUNS times each, interleaved; prints p50/p99/max wall time and the ratio to the pcap's.
#
#   bench/rosbag/run.sh [SECONDS] [RUNS]        (default 60 s of drive, 9 runs)
#
# Uses the venv ./test.sh makes (target/ci-venv), or $LIDARFLOW_PYTHON.
set -euo pipefail
cd "$(dirname "$0")/../.."
SECONDS_OF_DRIVE=${1:-60}
RUNS=${2:-9}
PY=${LIDARFLOW_PYTHON:-$PWD/target/ci-venv/bin/python}
"$PY" -c "import rosbags, numpy" || { echo "no Python with rosbags: ./test.sh makes target/ci-venv"; exit 1; }
cargo build --release -p lidarflow
OUT=${OUT:-target/bench-rosbag}
rm -rf "$OUT" && mkdir -p "$OUT"
echo "machine: $(getconf _NPROCESSORS_ONLN) cores, $(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2 | xargs), load $(cut -d' ' -f1-3 /proc/loadavg)"
target/release/lidarflow sim --seconds "$SECONDS_OF_DRIVE" --out "$OUT/sim" >/dev/null
# The capture's data packets (port 2368) as the (time, length, payload) records the
# writer reads: classic pcap, Ethernet + IPv4 + UDP headers (42 bytes), as `sim` writes.
"$PY" - "$OUT/sim/capture.pcap" "$OUT/packets.bin" <<'PY'
import struct, sys
data = open(sys.argv[1], "rb").read()
nano = data[:4] == b"\x4d\x3c\xb2\xa1"
at, out = 24, bytearray()
while at + 16 <= len(data):
    sec, frac, incl, _ = struct.unpack_from("<IIII", data, at)
    frame = data[at + 16:at + 16 + incl]
    at += 16 + incl
    if len(frame) >= 42 and struct.unpack_from(">H", frame, 36)[0] == 2368:
        ns = sec * 1_000_000_000 + (frac if nano else frac * 1000)
        payload = frame[42:]
        out += struct.pack("<QI", ns, len(payload)) + payload
open(sys.argv[2], "wb").write(out)
PY
"$PY" crates/lidarflow/tests/rosbag_writer.py "$OUT/packets.bin" "$OUT" velodyne
du -sh "$OUT/sim/capture.pcap" "$OUT/db3" "$OUT/mcap" | sed 's/^/size: /'
for run in $(seq "$RUNS"); do
    for input in sim/capture.pcap db3 mcap; do
        start=$(date +%s%N)
        target/release/lidarflow export "$OUT/$input" --model VLP-16 --format none > "$OUT/last-$(basename "$input").txt"
        echo "$input $(( ($(date +%s%N) - start) / 1000 ))" >> "$OUT/times.txt"
    done
done
head -1 "$OUT/last-capture.pcap.txt"
head -1 "$OUT/last-db3.txt"
"$PY" - "$OUT/times.txt" <<'PY'
import sys
times = {}
for line in open(sys.argv[1]):
    name, us = line.split()
    times.setdefault(name, []).append(int(us) / 1000)
def pct(v, q):
    v = sorted(v)
    return v[min(len(v) - 1, round(q * (len(v) - 1)))]
base = pct(times["sim/capture.pcap"], 0.5)
for name, v in times.items():
    print(f"{name:18} p50 {pct(v, .5):8.1f} ms  p99 {pct(v, .99):8.1f} ms  max {max(v):8.1f} ms"
          f"  p50 ratio to pcap {pct(v, .5) / base:.2f}x  ({len(v)} runs)")
PY
