#!/usr/bin/env bash
# bench/profile: the figures of `lidarflow profile` (issue #7) on this machine, in one run.
#
#   bench/profile/run.sh                  # everything, ~6 minutes
#   PROFILE_BENCH_SECONDS=30 bench/profile/run.sh
#
# 1. A simulated 60 s street drive (`lidarflow sim`: genuine VLP-16 packets).
# 2. The full VLP-16 graph (bench/profile/vlp16-paths.toml: obstacle and mapping paths)
#    replaying it at the recorded pace: end-to-end p50 / p99 / max per path, drops.
# 3. The same at --speed max: frames per second as a multiple of real time.
# 4. Scaling: the obstacle chain on a synthetic sensor at 30 k, 130 k, 260 k and 1 M
#    points per frame (bench/profile/synthetic-scale.toml), 10 Hz.
# 5. Overhead: the obstacle chain in one process (no IPC) against the graph across
#    processes, frame for frame on the same capture (bench/src/bin/ipc_overhead.rs),
#    alternating in-process and graph runs.
# Outputs go to $PROFILE_BENCH_WORK (default $CARGO_TARGET_DIR/bench-profile); the summary
# is printed by bench/profile/summarize.py (standard-library Python only).
set -euo pipefail
cd "$(dirname "$0")/../.."
TARGET=${CARGO_TARGET_DIR:-target}
WORK=${PROFILE_BENCH_WORK:-$TARGET/bench-profile}
DRIVE_S=${PROFILE_BENCH_SECONDS:-60}
SCALE_FRAMES=${PROFILE_BENCH_SCALE_FRAMES:-100}
ROUNDS=${PROFILE_BENCH_ROUNDS:-2}

cargo build --release -q -p lidarflow -p lidarflow-bench --bin ipc_overhead
LF=$TARGET/release/lidarflow
rm -rf "$WORK"
mkdir -p "$WORK"
echo "== machine: $(nproc) CPUs, $(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2 | xargs), load $(cut -d' ' -f1-3 /proc/loadavg)"

echo "== 1. simulating a ${DRIVE_S} s drive"
"$LF" sim --seconds "$DRIVE_S" --out "$WORK/sim" > "$WORK/sim.log"
CAPTURE=$WORK/sim/capture.pcap

# profile exits 1 when a budget was missed: that is a result here, not a failure.
profile() { "$LF" profile "$@" --quiet || [ $? -eq 1 ]; }

echo "== 2. full graph at recorded pace"
profile bench/profile/vlp16-paths.toml --pcap "$CAPTURE" --speed 1 --out "$WORK/pace" | tee "$WORK/pace.log"
echo "== 3. full graph at --speed max"
profile bench/profile/vlp16-paths.toml --pcap "$CAPTURE" --speed max --out "$WORK/max" | tee "$WORK/max.log"

echo "== 4. scaling"
for size in 16:1875 64:2048 128:2048 128:8192; do
  rings=${size%:*}; columns=${size#*:}
  n=$((rings * columns))
  sed -e "s/RINGS/$rings/" -e "s/COLUMNS/$columns/" -e "s/FRAMES/$SCALE_FRAMES/" \
    bench/profile/synthetic-scale.toml > "$WORK/scale-$n.toml"
  profile "$WORK/scale-$n.toml" --out "$WORK/scale-$n" > "$WORK/scale-$n.log"
  echo "   $n points per frame: done"
done

echo "== 5. overhead: one process against the graph, same frames"
OBSTACLE=bench/profile/obstacle.toml
for round in $(seq 1 "$ROUNDS"); do
  profile "$OBSTACLE" --pcap "$CAPTURE" --speed 1 --frames 300 --out "$WORK/ipc-$round" > "$WORK/ipc-$round.log"
  "$TARGET/release/ipc_overhead" --pcap "$CAPTURE" --graph "$OBSTACLE" --profile "$WORK/ipc-$round" \
    --frames 300 --json "$WORK/ipc-$round.json" | tee "$WORK/ipc-$round.txt"
done

echo "== summary"
python3 bench/profile/summarize.py "$WORK"
echo "load after: $(cut -d' ' -f1-3 /proc/loadavg)"
