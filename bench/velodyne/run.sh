#!/usr/bin/env bash
# VLP-16 decode throughput and point agreement, lidarflow-velodyne vs velodyne-decoder 3.1.0,
# side by side in one run on the same packets, pinned to one core. See README.md here.
#
# Environment:
#   LIDARFLOW_DATA   real captures (default ../shared/data relative to the repo root)
#   LIDARFLOW_VENV   Python venv, created if missing (default bench/.venv, gitignored)
#   CARGO_TARGET_DIR cargo's target folder (default target); outputs go to its velodyne-bench/
#   VBENCH_PASSES    timed passes per decoder and capture (default 50)
#   VBENCH_SECONDS   length of the simulated capture, s (default 20)
set -euo pipefail

repo="$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd)"
cd "$repo"

data="${LIDARFLOW_DATA:-../shared/data}"
venv="${LIDARFLOW_VENV:-bench/.venv}"
target="${CARGO_TARGET_DIR:-target}"
passes="${VBENCH_PASSES:-50}"
seconds="${VBENCH_SECONDS:-20}"
out="$target/velodyne-bench"

strongest="$data/velodyne/vlp16_strongest_2018.pcap"
rpm1200="$data/velodyne/vlp16_1200rpm_50frames.pcap"
for f in "$strongest" "$rpm1200"; do
    if [[ ! -f "$f" ]]; then
        echo "run.sh: missing capture $f (set LIDARFLOW_DATA to the folder holding velodyne/; see shared/data/README.md)" >&2
        exit 1
    fi
done

if [[ ! -x "$venv/bin/python" ]]; then
    echo "== creating venv $venv"
    python3 -m venv "$venv"
fi
"$venv/bin/pip" install --quiet --disable-pip-version-check "velodyne-decoder==3.1.0" numpy

echo "== building"
cargo build --release --quiet -p lidarflow-bench --bin velodyne_decode
cargo build --release --quiet -p lidarflow

mkdir -p "$out"
echo "== simulating ${seconds} s of VLP-16 packets"
"$target/release/lidarflow" sim --seconds "$seconds" --out "$out/sim"

pin=()
if command -v taskset >/dev/null; then
    pin=(taskset -c 0)
else
    echo "run.sh: taskset not found; running unpinned" >&2
fi

echo "== machine: $(nproc) cpus, $(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2- | xargs), load $(cut -d' ' -f1-3 /proc/loadavg)"
echo "== command: ${pin[*]} $venv/bin/python bench/velodyne/compare.py ... --passes $passes"
"${pin[@]}" "$venv/bin/python" bench/velodyne/compare.py \
    --bin "$target/release/velodyne_decode" \
    --capture "vlp16_strongest_2018=$strongest" \
    --capture "vlp16_1200rpm_50frames=$rpm1200" \
    --capture "sim_${seconds}s=$out/sim/capture.pcap" \
    --agreement vlp16_strongest_2018 \
    --agreement vlp16_1200rpm_50frames \
    --passes "$passes" \
    --out "$out"

echo "== whole process: lidarflow export --format none vs a Python read_pcap loop (whole.py)"
"${pin[@]}" "$venv/bin/python" bench/velodyne/whole.py \
    --capture "$out/sim/capture.pcap" \
    --lidarflow "$target/release/lidarflow" \
    --rounds "${VBENCH_WHOLE_ROUNDS:-5}"
