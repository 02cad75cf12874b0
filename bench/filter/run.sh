#!/usr/bin/env bash
# lidarflow-filter vs Open3D, per operation, single-threaded, same inputs and parameters.
# Usage: bench/filter/run.sh   (from anywhere; see bench/filter/README.md)
set -euo pipefail
cd "$(dirname "$0")/../.."

VENV="${LIDARFLOW_VENV:-bench/.venv}"
TARGET="${CARGO_TARGET_DIR:-target}"
WORK="${FILTER_BENCH_WORK:-$TARGET/filter-bench}"
# The last CPU; both sides are pinned to it (Open3D would otherwise use a thread per core).
CPU="${FILTER_BENCH_CPU:-$(( $(nproc) - 1 ))}"

. bench/open3d-venv.sh
open3d_venv "$VENV"

cargo build --release -q -p lidarflow-filter --example make_frames
cargo build --release -q -p lidarflow-bench --bin filter_ops
mkdir -p "$WORK"
"$TARGET/release/examples/make_frames" "$WORK" 5

echo "== machine: $(nproc) CPUs, $(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2 | sed 's/^ //'), load $(cut -d' ' -f1-3 /proc/loadavg)"
echo "== lidarflow-filter (Rust, pinned to CPU $CPU)"
taskset -c "$CPU" "$TARGET/release/filter_ops" --input "$WORK/vlp16.bin" "$WORK/merged.bin" --out "$WORK"
echo "== Open3D (pinned to CPU $CPU) and agreement"
OMP_NUM_THREADS=1 FILTER_BENCH_CPU="$CPU" "$VENV/bin/python" bench/filter/compare.py --work "$WORK" --json "$WORK/filter-ops.json" "$@"
