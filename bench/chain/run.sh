#!/usr/bin/env bash
# The filter -> ground -> cluster chain of graphs/vlp16.toml on simulated street frames,
# lidarflow and Open3D's equivalent side by side in one run, single thread.
#
#   bench/chain/run.sh [chain_eval flags...]     e.g. --seconds 32 --repeats 3
#
# Builds and runs `chain_eval` (lidarflow's per-stage times; writes the frames to $OUT),
# then compare.py runs Open3D's chain on the same frames (every $O3D_EVERY-th frame,
# default all). Both are pinned to one CPU ($CHAIN_BENCH_CPU, default the last one).
# Creates its venv at ${LIDARFLOW_VENV:-bench/.venv} with open3d-cpu 0.20.0 and numpy.
set -euo pipefail
cd "$(dirname "$0")/../.."
OUT=${OUT:-bench/chain/out}
VENV=${LIDARFLOW_VENV:-bench/.venv}
CORES=$(getconf _NPROCESSORS_ONLN)
CPU=${CHAIN_BENCH_CPU:-$((CORES - 1))}
export OMP_NUM_THREADS=1

. bench/open3d-venv.sh
open3d_venv "$VENV"

echo "machine: $CORES cores, $(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2 | xargs), load $(cut -d' ' -f1-3 /proc/loadavg); both sides pinned to CPU $CPU"
cargo build --release -p lidarflow-bench --bin chain_eval
mkdir -p "$OUT"
taskset -c "$CPU" "${CARGO_TARGET_DIR:-target}/release/chain_eval" --write "$OUT" "$@"
echo
taskset -c "$CPU" "$VENV/bin/python" bench/chain/compare.py "$OUT" "${O3D_EVERY:-1}"
echo "load at the end: $(cut -d' ' -f1-3 /proc/loadavg)"
