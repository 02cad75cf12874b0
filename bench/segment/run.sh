#!/usr/bin/env bash
# Ground segmentation: lidarflow's RANSAC and zone method against Open3D's
# segment_plane (and the reference Patchwork++) on the same simulated street frames.
#
#   bench/segment/run.sh                 # 10 s of street (99 frames), 3 timing repeats
#   bench/segment/run.sh --seconds 3     # any ground-eval flag is passed on
#
# LIDARFLOW_VENV: the Python venv to use or create (default bench/.venv).
# SEGMENT_BENCH_OUT: where frames and results go (default $TMPDIR/lidarflow-segment-bench).
set -euo pipefail
cd "$(dirname "$0")/../.."

venv=${LIDARFLOW_VENV:-bench/.venv}
out=${SEGMENT_BENCH_OUT:-${TMPDIR:-/tmp}/lidarflow-segment-bench}

. bench/open3d-venv.sh
open3d_venv "$venv"
# The reference Patchwork++ is optional: compare.py skips it when it is missing.
"$venv/bin/pip" install -q pypatchworkpp==1.4.1 || echo "pypatchworkpp not installed; skipping it"

rm -rf "$out"
mkdir -p "$out"
echo "machine: $(nproc) cores, $(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2 | xargs), load $(cut -d' ' -f1-3 /proc/loadavg)"
cargo run -q --release -p lidarflow-bench --bin ground_eval -- \
    --write-frames "$out" --json "$out/ground_eval.json" "$@" | tee "$out/ground_eval.txt"
echo
OMP_NUM_THREADS=1 "$venv/bin/python" bench/segment/compare.py "$out" "$out/ground_eval.json" \
    | grep -v "INITIALIZATION COMPLETE" | tee "$out/compare.txt"
