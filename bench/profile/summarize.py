#!/usr/bin/env python3
"""Summarise bench/profile/run.sh's outputs as the tables of bench/profile/README.md."""
import glob
import json
import os
import sys

work = sys.argv[1]


def load(path):
    with open(path) as f:
        return json.load(f)


def path_rows(report, goals):
    for p in report["paths"]:
        e = p["end_to_end"]
        goal = goals.get(p["leaf"])
        verdict = ""
        if goal is not None:
            verdict = "met" if e["p99_ms"] < goal and p["lost"] == 0 else "NOT met"
        print(
            f"| {' -> '.join(p['nodes'])} | {e['count']} | {e['p50_ms']:.2f} | {e['p99_ms']:.2f} | "
            f"{e['max_ms']:.2f} | {p['lost']} | {p['misses']} | "
            f"{'-' if goal is None else f'< {goal} ms: {verdict}'} |"
        )


def machine(report):
    m = report["machine"]
    return (f"{m['cores']} cores, {m['cpu_model']}, load {m['load_at_start'][0]:.2f} at start, "
            f"{m['load_at_end'][0]:.2f} at end")


goals = {"cluster": 10.0, "mapper": 30.0}
pace = load(os.path.join(work, "pace", "report.json"))
print(f"### Recorded pace ({pace['input']}, speed {pace['speed']}; {machine(pace)})\n")
print("| path | frames | p50 ms | p99 ms | max ms | never finished | over budget | goal p99 |")
print("|---|---:|---:|---:|---:|---:|---:|---|")
path_rows(pace, goals)
dropped = sum(s["dropped"] for s in pace["stages"])
print(f"\nframes dropped by any stage: {dropped}; source frames {pace['source_frames']}\n")
print("| stage | p50 ms | p99 ms | max ms | queue p99 ms | CPU ms/frame | peak RSS MB |")
print("|---|---:|---:|---:|---:|---:|---:|")
for s in pace["stages"]:
    p, q = s["processing"], s["queueing"]
    print(f"| {s['name']} | {p['p50_ms']:.2f} | {p['p99_ms']:.2f} | {p['max_ms']:.2f} | "
          f"{'-' if q is None else format(q['p99_ms'], '.2f')} | "
          f"{s['cpu_ms_per_frame']:.2f} | {s['max_rss_mb']:.1f} |")

fast = load(os.path.join(work, "max", "report.json"))
print(f"\n### --speed max ({machine(fast)})\n")
multiple = fast.get("real_time_multiple")
print(f"{fast['source_frames']} frames at {fast['frames_per_second']:.1f} frames/s = "
      f"{multiple:.1f}x real time (goal 10x: {'met' if multiple and multiple >= 10 else 'NOT met'}); "
      f"dropped {sum(s['dropped'] for s in fast['stages'])}\n")
print("| path | frames | p50 ms | p99 ms | max ms | never finished | over budget | goal p99 |")
print("|---|---:|---:|---:|---:|---:|---:|---|")
path_rows(fast, {})

print("\n### Scaling (synthetic sensor in a room, 10 Hz, obstacle chain)\n")
print("| points/frame | e2e p50 ms | e2e p99 ms | filter p50 | ground p50 | cluster p50 | "
      "source p50 | dropped | p50 per 100k points |")
print("|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
rows = []
for path in glob.glob(os.path.join(work, "scale-*", "report.json")):
    n = int(path.split("scale-")[1].split(os.sep)[0])
    rows.append((n, load(path)))
for n, r in sorted(rows, key=lambda x: x[0]):
    e = r["paths"][0]["end_to_end"]
    st = {s["name"]: s for s in r["stages"]}
    print(f"| {n} | {e['p50_ms']:.2f} | {e['p99_ms']:.2f} | "
          f"{st['filter']['processing']['p50_ms']:.2f} | {st['ground']['processing']['p50_ms']:.2f} | "
          f"{st['cluster']['processing']['p50_ms']:.2f} | {st['lidar']['processing']['p50_ms']:.2f} | "
          f"{sum(s['dropped'] for s in r['stages'])} | {e['p50_ms'] / n * 1e5:.2f} |")

print("\n### Overhead: one process against the graph, the same frames\n")
print("| round | frames | in process p50 / p99 ms | graph p50 / p99 ms | difference p50 / p99 ms | "
      "graph / in process p50 | p99 | CPU ms/frame in process / graph |")
print("|---|---:|---:|---:|---:|---:|---:|---:|")
for path in sorted(glob.glob(os.path.join(work, "ipc-*.json"))):
    r = load(path)
    a, g, d = r["in_process_ms"], r["graph_ms"], r["difference_ms"]
    print(f"| {os.path.basename(path)[:-5]} | {r['frames']} | {a['p50']:.3f} / {a['p99']:.3f} | "
          f"{g['p50']:.3f} / {g['p99']:.3f} | {d['p50']:.3f} / {d['p99']:.3f} | "
          f"{r['ratio_p50']:.3f} ({(r['ratio_p50'] - 1) * 100:+.1f} %) | "
          f"{r['ratio_p99']:.3f} ({(r['ratio_p99'] - 1) * 100:+.1f} %) | "
          f"{r['in_process_cpu_ms_per_frame']:.3f} / {r['graph_cpu_ms_per_frame']:.3f} "
          f"({(r['graph_cpu_ms_per_frame'] / r['in_process_cpu_ms_per_frame'] - 1) * 100:+.1f} %) |")
