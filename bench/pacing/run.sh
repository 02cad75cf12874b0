#!/usr/bin/env bash
# bench/pacing: the CPU a sensor source spends per frame replaying a capture at its
# recorded pace, this tree against a baseline commit, in one run.
#
#   bench/pacing/run.sh [BASELINE_REV]     # default a134b1e: a nap per packet
#   PACING_BENCH_SECONDS=20 PACING_BENCH_ROUNDS=3 bench/pacing/run.sh
#
# The baseline is built once from a git worktree (bench/baseline.sh).
# Captures: a simulated 60 s VLP-16 drive and a 30 s OS1-64 1024x10 drive (lidar and IMU
# packets). Each round runs `lidarflow profile --speed 1` of bench/pacing/*.toml with the
# baseline binary, then this tree's, alternating. Printed per sensor and binary: the
# source's CPU ms per frame (the mean over rounds; `profile`'s cpu_ms_per_frame), and the
# end-to-end latency to the sink (p50/p99/max over all rounds' frames, worst round) and
# the ratios. Standard-library Python only.
set -euo pipefail
cd "$(dirname "$0")/../.."
BASE_REV=${1:-a134b1e}
TARGET=${CARGO_TARGET_DIR:-target}
WORK=$TARGET/bench-pacing
RUN_S=${PACING_BENCH_SECONDS:-20}
ROUNDS=${PACING_BENCH_ROUNDS:-3}

. bench/baseline.sh
bench_against "$BASE_REV" "$WORK"
"$NEW" sim --model VLP-16 --seconds 60 --out "$WORK/vlp16" > /dev/null
"$NEW" sim --model OS1-64 --mode 1024x10 --seconds 30 --out "$WORK/os1" > /dev/null
sed "s|METADATA|$PWD/$WORK/os1/metadata.json|" bench/pacing/os1-64.toml > "$WORK/os1-64.toml"

for round in $(seq 1 "$ROUNDS"); do
    for bin in base new; do
        lf=$BASE
        [ "$bin" = new ] && lf=$NEW
        for sensor in vlp16 os1; do
            graph=bench/pacing/vlp16.toml
            [ "$sensor" = os1 ] && graph=$WORK/os1-64.toml
            out=$WORK/$sensor-$bin-$round
            "$lf" profile "$graph" --pcap "$WORK/$sensor/capture.pcap" --speed 1 \
                --duration "${RUN_S}s" --quiet --out "$out" > "$out.log" 2>&1 || [ $? -eq 1 ]
            echo "   round $round $bin $sensor: $(grep -c . "$out/frames.csv") rows"
        done
    done
done
python3 - "$WORK" "$ROUNDS" <<'PY'
import csv, json, sys
work, rounds = sys.argv[1], int(sys.argv[2])
def pct(v, q):
    v = sorted(v)
    return v[min(len(v) - 1, int(q * len(v)))] if v else float("nan")
print(f"{'sensor':8} {'binary':9} {'source CPU ms/frame':>20} {'e2e p50 ms':>11} {'p99 ms':>8} {'max ms':>8} {'frames':>7}")
res = {}
for sensor in ["vlp16", "os1"]:
    for b in ["base", "new"]:
        cpu, e2e, frames = [], [], 0
        for r in range(1, rounds + 1):
            rep = json.load(open(f"{work}/{sensor}-{b}-{r}/report.json"))
            st = {s["name"]: s for s in rep["stages"]}
            cpu.append(st["lidar"]["cpu_ms_per_frame"])
            frames += st["lidar"]["frames_out"]
            path = rep["paths"][0]
            e2e.append(path["end_to_end"])
        c = sum(cpu) / len(cpu)
        p50 = sum(e["p50_ms"] for e in e2e) / len(e2e)
        p99 = max(e["p99_ms"] for e in e2e)
        mx = max(e["max_ms"] for e in e2e)
        res[(sensor, b)] = (c, p50, p99)
        print(f"{sensor:8} {b:9} {c:20.3f} {p50:11.2f} {p99:8.2f} {mx:8.2f} {frames:7}")
for sensor in ["vlp16", "os1"]:
    (cb, pb, qb), (cn, pn, qn) = res[(sensor, "base")], res[(sensor, "new")]
    print(f"{sensor}: CPU per frame new/base {cn / cb:.3f} ({cb / cn:.1f}x less); e2e p50 new/base {pn / pb:.2f}, p99 {qn / qb:.2f}")
PY
