#!/usr/bin/env bash
# Clustering accuracy on the simulated street, and speed side by side with Open3D.
#
#   bench/cluster/run.sh [cluster_eval flags...]
#
# Builds and runs `cluster_eval` (accuracy + lidarflow timings; writes the timed frames
# to $OUT), then compare.py runs Open3D on the same points (single thread). Creates its
# own venv at ${LIDARFLOW_VENV:-bench/.venv} with open3d-cpu 0.20.0 and numpy.
set -euo pipefail
cd "$(dirname "$0")/../.."
OUT=${OUT:-bench/cluster/out}
VENV=${LIDARFLOW_VENV:-bench/.venv}
CORES=$(getconf _NPROCESSORS_ONLN)
export OMP_NUM_THREADS=1

. bench/open3d-venv.sh
open3d_venv "$VENV"

echo "machine: $CORES cores, $(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2 | xargs), load $(cut -d' ' -f1-3 /proc/loadavg)"
cargo build --release -p lidarflow-bench --bin cluster_eval
mkdir -p "$OUT"
"${CARGO_TARGET_DIR:-target}/release/cluster_eval" --write "$OUT" --json "$OUT/rust-report.json" "$@"
echo
"$VENV/bin/python" bench/cluster/compare.py "$OUT"
echo "load at the end: $(cut -d' ' -f1-3 /proc/loadavg)"
