#!/usr/bin/env bash
# The Python example stage (examples/python-stage, numpy on the shared-memory frame)
# and the Rust example stage (examples/rust-stage), the same height band, side by side
# on the same frames with a Rust passthrough as the baseline hop, in one graph run:
# each stage's processing time per frame (p50/p99/max) and its ratio to the
# passthrough's, for 30 k and 130 k points per frame.
#
#   bench/python-stage/run.sh [SECONDS]        (default 20 per size)
#
# Uses the venv ./test.sh makes (target/ci-venv, with `pip install ./python`), or
# $LIDARFLOW_PYTHON.
set -euo pipefail
cd "$(dirname "$0")/../.."
SECONDS_PER_SIZE=${1:-20}
PY=${LIDARFLOW_PYTHON:-$PWD/target/ci-venv/bin/python}
"$PY" -c "import lidarflow" || { echo "no lidarflow Python package: ./test.sh installs it (pip install ./python)"; exit 1; }
cargo build --release -p lidarflow -p rust-stage
OUT=${OUT:-target/bench-python-stage}
mkdir -p "$OUT"
echo "machine: $(getconf _NPROCESSORS_ONLN) cores, $(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2 | xargs), load $(cut -d' ' -f1-3 /proc/loadavg)"
# Places per frame (rings x columns); the synthetic room returns about 77% of them:
# ~30 k and ~130 k points (the figure printed is what `lidarflow echo` saw).
for size in "32 1212" "128 1313"; do
    set -- $size
    graph="$OUT/graph-$1x$2.toml"
    cat > "$graph" <<TOML
name = "bench-py-$1x$2"

[nodes.lidar]
kind = "synthetic"
rate_hz = 10
rings = $1
columns = $2

[nodes.passthrough]
kind = "passthrough"
input = "lidar"

[nodes.rust_band]
kind = "exec"
command = ["$PWD/target/release/rust-stage"]
input = "lidar"
publishes = "points"
min_z_m = -1.0
max_z_m = 1.5

[nodes.python_band]
kind = "exec"
command = ["$PY", "$PWD/examples/python-stage/stage.py"]
input = "lidar"
publishes = "points"
min_z_m = -1.0
max_z_m = 1.5
TOML
    ./target/release/lidarflow run "$graph" --duration "$SECONDS_PER_SIZE" --report "$OUT/report-$1x$2.json" > "$OUT/run-$1x$2.log" 2>&1 &
    sleep 4
    points=$(./target/release/lidarflow echo "$graph" lidar --count 1 2>/dev/null | awk '/^seq/ {print $4}')
    wait
    "$PY" - "$OUT/report-$1x$2.json" "$points" <<'PY'
import json, sys
report = json.load(open(sys.argv[1]))
stages = {s["name"]: s for s in report["stages"]}
base = stages["passthrough"]["processing"]
print(f"\n{sys.argv[2]} points/frame, {stages['lidar']['frames_out']} frames   p50 ms   p99 ms   max ms   p50 / passthrough   p99 / passthrough   dropped")
for name in ("passthrough", "rust_band", "python_band"):
    s = stages[name]
    p = s["processing"]
    print(f"  {name:<14} {p['p50_ms']:8.3f} {p['p99_ms']:8.3f} {p['max_ms']:8.3f} {p['p50_ms'] / base['p50_ms']:17.1f}x {p['p99_ms'] / base['p99_ms']:18.1f}x {s['dropped']:9}")
PY
done
echo "load at the end: $(cut -d' ' -f1-3 /proc/loadavg)"
