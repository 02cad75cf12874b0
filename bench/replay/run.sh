#!/usr/bin/env bash
# bench/replay: the shipped replay graph (graphs/replay-vlp16.toml: decode -> filter ->
# ground -> cluster -> record) at the recorded pace, end to end to the recorder, this
# tree against a baseline commit, in one run.
#
#   bench/replay/run.sh [BASELINE_REV]     # default 230de4d: the recorder writing inline
#   REPLAY_BENCH_SECONDS=20 REPLAY_BENCH_ROUNDS=3 bench/replay/run.sh
#
# The baseline is built once from a git worktree (bench/baseline.sh). Capture: a
# simulated 60 s VLP-16 street drive. Each round runs `lidarflow profile --speed 1` of the
# graph with the baseline binary, then this tree's, alternating. Printed per binary: the
# end-to-end latency from the source's frame to the recorder's done (p50 = mean of the
# rounds' p50, p99 and max = worst round) and each stage's processing p50/p99 (worst
# round); then the ratios new/base. Standard-library Python only.
set -euo pipefail
cd "$(dirname "$0")/../.."
BASE_REV=${1:-230de4d}
TARGET=${CARGO_TARGET_DIR:-target}
WORK=$TARGET/bench-replay
RUN_S=${REPLAY_BENCH_SECONDS:-20}
ROUNDS=${REPLAY_BENCH_ROUNDS:-3}

. bench/baseline.sh
bench_against "$BASE_REV" "$WORK"
"$NEW" sim --model VLP-16 --seconds 60 --out "$WORK/sim" > /dev/null

for round in $(seq 1 "$ROUNDS"); do
    for bin in base new; do
        lf=$BASE
        [ "$bin" = new ] && lf=$NEW
        out=$WORK/$bin-$round
        "$lf" profile graphs/replay-vlp16.toml --pcap "$WORK/sim/capture.pcap" --speed 1 \
            --duration "${RUN_S}s" --quiet --out "$out" > "$out.log" 2>&1 || [ $? -eq 1 ]
        echo "   round $round $bin: $(grep -c . "$out/frames.csv") rows, $(ls "$PWD/target/replay-frames" 2>/dev/null | wc -l) files"
        rm -rf target/replay-frames
    done
done
python3 - "$WORK" "$ROUNDS" <<'PY'
import json, sys
work, rounds = sys.argv[1], int(sys.argv[2])
res = {}
for b in ["base", "new"]:
    e2e, stages, frames = [], {}, 0
    for r in range(1, rounds + 1):
        rep = json.load(open(f"{work}/{b}-{r}/report.json"))
        for s in rep["stages"]:
            stages.setdefault(s["name"], []).append(s["processing"])
            if s["name"] == "recorder":
                frames += s["frames_out"]
        e2e.append(rep["paths"][0]["end_to_end"])
    res[b] = {
        "p50": sum(e["p50_ms"] for e in e2e) / len(e2e),
        "p99": max(e["p99_ms"] for e in e2e),
        "max": max(e["max_ms"] for e in e2e),
        "frames": frames,
        "stages": {n: (sum(p["p50_ms"] for p in v) / len(v), max(p["p99_ms"] for p in v)) for n, v in stages.items()},
    }
names = list(res["base"]["stages"])
print(f"{'binary':7} {'e2e p50 ms':>10} {'p99':>7} {'max':>7} {'frames':>7} | " + " ".join(f"{n + ' p50/p99':>18}" for n in names))
for b in ["base", "new"]:
    r = res[b]
    cells = " ".join(f"{r['stages'][n][0]:8.2f}/{r['stages'][n][1]:<9.2f}" for n in names)
    print(f"{b:7} {r['p50']:10.2f} {r['p99']:7.2f} {r['max']:7.2f} {r['frames']:7} | {cells}")
b, n = res["base"], res["new"]
print(f"new/base: e2e p50 {n['p50'] / b['p50']:.2f}, p99 {n['p99'] / b['p99']:.2f}, max {n['max'] / b['max']:.2f}; "
      f"recorder p99 {n['stages']['recorder'][1]:.2f} ms vs {b['stages']['recorder'][1]:.2f} ms")
PY
