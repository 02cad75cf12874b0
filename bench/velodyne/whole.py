"""Whole-process decode of a VLP-16 capture: `lidarflow export --format none` against a
Python process running velodyne-decoder's `read_pcap` loop on the same file, each a fresh
process (start-up, file reading and decoding included), alternated round by round on one
core. CPU time (user + system, from wait4) is the fair figure on a shared machine.

    python whole.py --capture CAP [--lidarflow BIN ...] [--rounds 7]

Several `--lidarflow` binaries (e.g. a baseline commit's and this one's) run in the same
rounds; a value may start with environment settings, e.g. `"LIDARFLOW_SIMD=off BIN"`. Prints per tool p50 / min CPU and wall seconds, M points/s at the p50 CPU, and
each lidarflow binary's ratio over velodyne-decoder.
"""

import argparse
import os
import statistics
import subprocess
import sys
import time

PY_LOOP = r"""
import sys, velodyne_decoder as vd
config = vd.Config(model=vd.Model.VLP16, min_range=0.0, max_range=200.0, cut_angle=0.0)
n = 0
for stamp, points in vd.read_pcap(sys.argv[1], config):
    n += len(points)
print(n)
"""


def run(cmd, env):
    """Runs cmd with `env` added to the environment; returns (cpu s, wall s, stdout)."""
    t0 = time.perf_counter()
    p = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, env={**os.environ, **env})
    out = p.stdout.read()
    err = p.stderr.read()
    _, status, usage = os.wait4(p.pid, 0)
    wall = time.perf_counter() - t0
    if os.waitstatus_to_exitcode(status) != 0:
        sys.exit(f"whole.py: {' '.join(cmd)} failed: {err.decode(errors='replace')[-400:]}")
    return usage.ru_utime + usage.ru_stime, wall, out.decode()


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--capture", required=True)
    ap.add_argument("--lidarflow", action="append", required=True, help="lidarflow binary (repeatable)")
    ap.add_argument("--rounds", type=int, default=7)
    args = ap.parse_args()
    tools = {}
    for value in args.lidarflow:
        words = value.split()
        env = dict(w.split("=", 1) for w in words[:-1])
        tools[f"lidarflow {value}"] = ([words[-1], "export", args.capture, "--model", "VLP-16", "--format", "none"], env)
    tools["velodyne-decoder read_pcap"] = ([sys.executable, "-c", PY_LOOP, args.capture], {})
    cpu = {t: [] for t in tools}
    wall = {t: [] for t in tools}
    points = {}
    for _ in range(args.rounds):
        for name, (cmd, env) in tools.items():
            c, w, out = run(cmd, env)
            cpu[name].append(c)
            wall[name].append(w)
            if name.startswith("velodyne-decoder"):
                points[name] = int(out.strip().splitlines()[-1])
            else:
                # "...: N frames (...), M points, ..."
                words = out.replace(",", "").split()
                points[name] = int(words[words.index("points") - 1])
    ref = "velodyne-decoder read_pcap"
    print(f"capture {args.capture}, {args.rounds} rounds, load {os.getloadavg()[0]:.2f}")
    print(f"{'tool':<60} {'points':>9} {'CPU p50 s':>9} {'CPU min':>8} {'wall p50':>9} {'M pts/s':>8} {'ratio':>6}")
    ref_cpu = statistics.median(cpu[ref])
    for name in tools:
        c = statistics.median(cpu[name])
        ratio = f"{ref_cpu / c:.1f}x" if name != ref else ""
        print(f"{name:<60} {points[name]:>9} {c:>9.3f} {min(cpu[name]):>8.3f} "
              f"{statistics.median(wall[name]):>9.3f} {points[name] / c / 1e6:>8.1f} {ratio:>6}")
    print("(ratio: velodyne-decoder's CPU p50 over the lidarflow binary's; points differ by its "
          "packet-granular scans and our cut rule, see README)")


if __name__ == "__main__":
    main()
