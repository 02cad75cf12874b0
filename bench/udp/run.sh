#!/usr/bin/env bash
# bench/udp: the live UDP path at several times a sensor's rate, this tree against a
# baseline commit (one recv per datagram before recvmmsg), in one run.
#
#   bench/udp/run.sh [BASELINE_REV]     # default a134b1e
#   UDP_BENCH_SPEEDS="1 2 4" UDP_BENCH_SECONDS=10 bench/udp/run.sh
#
# A simulated OS2-128 2048x10 drive (RNG19: 128 lidar packets per frame, 1280 per
# second, ~6.6 KB each... see the printed rate) is sent over loopback by
# `lidarflow replay --speed N` to an `ouster` node on udp://127.0.0.1:7502 feeding one
# light stage; the graph runs under `lidarflow run --report`. Printed per speed and
# binary: frames made and expected, packets the decoder counted lost, datagrams the
# kernel dropped for a full buffer, and the source's processing p99. The baseline is
# built once from a git worktree (bench/baseline.sh).
set -euo pipefail
cd "$(dirname "$0")/../.."
BASE_REV=${1:-a134b1e}
TARGET=${CARGO_TARGET_DIR:-target}
WORK=$TARGET/bench-udp
RUN_S=${UDP_BENCH_SECONDS:-10}
SPEEDS=${UDP_BENCH_SPEEDS:-"1 4"}

. bench/baseline.sh
bench_against "$BASE_REV" "$WORK"
"$NEW" sim --model OS2-128 --mode 2048x10 --seconds "$RUN_S" --out "$WORK/os2" > /dev/null
cat > "$WORK/graph.toml" <<TOML
name = "bench-udp-$$"

[nodes.lidar]
kind = "ouster"
metadata = "os2/metadata.json"
source = "udp://127.0.0.1:7502"

[nodes.sink]
kind = "passthrough"
input = "lidar"
TOML
frames_expected=$((RUN_S * 10))
for speed in $SPEEDS; do
    for bin in base new; do
        lf=$BASE
        [ "$bin" = new ] && lf=$NEW
        out=$WORK/$bin-x$speed
        "$lf" run "$WORK/graph.toml" --quiet --report "$out.json" > "$out.log" 2>&1 &
        run=$!
        sleep 2
        "$NEW" replay "$WORK/os2/capture.pcap" --to udp://127.0.0.1 --speed "$speed" > "$out.replay.log" 2>&1
        sleep 1
        kill -INT "$run"
        wait "$run" || true
        python3 - "$out.json" "$bin" "$speed" "$frames_expected" <<'PY'
import json, sys
rep, b, speed, expected = json.load(open(sys.argv[1])), sys.argv[2], sys.argv[3], int(sys.argv[4])
s = {x["name"]: x for x in rep["stages"]}["lidar"]
c = s.get("counters", s)
lost = c.get("lost_packets", 0)
kd = c.get("kernel_drops", 0)
print(f"x{speed:3} {b:5} frames {s['frames_out']:4} of {expected}  lost packets {lost:6}  kernel drops {kd:6}  processing p99 {s['processing']['p99_ms']:.2f} ms")
PY
    done
done
