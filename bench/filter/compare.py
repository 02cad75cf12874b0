#!/usr/bin/env python3
"""Times Open3D on the same inputs and parameters as `filter_ops`, and checks agreement.

Run by run.sh (see README.md): reads the point files and the Rust results from
--work, pins itself to one CPU (so Open3D's TBB pool has one core, like the single
Rust thread), times each operation, and prints one table row per (frame, op).
"""

import argparse
import json
import os
import sys
import time

CPU = int(os.environ.get("FILTER_BENCH_CPU", str(os.cpu_count() - 1)))
os.sched_setaffinity(0, {CPU})  # before Open3D starts its thread pool

import numpy as np  # noqa: E402
import open3d as o3d  # noqa: E402

o3d.utility.set_verbosity_level(o3d.utility.VerbosityLevel.Error)

POINT = np.dtype(
    [
        ("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("intensity", "<u2"), ("ring", "u1"),
        ("return_index", "u1"), ("time_offset_ns", "<u4"), ("cluster", "<u2"),
        ("label", "u1"), ("sensor", "u1"),
    ]
)


def f32(v):
    """The f32 value Rust uses for a parameter, as a Python float."""
    return float(np.float32(v))


def load(path):
    data = open(path, "rb").read()
    if data[:4] != b"LFPT":
        sys.exit(f"{path}: not an LFPT point file")
    n = int.from_bytes(data[4:12], "little")
    return np.frombuffer(data[12:], dtype=POINT, count=n)


def xyz(points):
    return np.stack([points["x"], points["y"], points["z"]], axis=1).astype(np.float64)


def cloud(coords):
    pc = o3d.geometry.PointCloud()
    pc.points = o3d.utility.Vector3dVector(coords)
    return pc


def aabb(lo, hi):
    return o3d.geometry.AxisAlignedBoundingBox(
        np.array([f32(v) for v in lo]), np.array([f32(v) for v in hi])
    )


BODY = aabb([-2.5, -1.2, -2.0], [2.5, 1.2, 0.5])
ROI = aabb([-20.0, -10.0, -3.0], [20.0, 10.0, 3.0])
HEIGHT = aabb([-1e30, -1e30, -1.5], [1e30, 1e30, 2.0])


def remove_non_finite(pc):
    pc.remove_non_finite_points()
    return pc


def crop_range(pc, coords):
    r = np.sqrt((coords * coords).sum(axis=1))
    return pc.select_by_index(np.nonzero((r >= f32(1.0)) & (r <= f32(50.0)))[0])


def chain(pc):
    pc.remove_non_finite_points()
    pc = pc.crop(BODY, invert=True).voxel_down_sample(f32(0.1))
    return pc.remove_statistical_outlier(20, f32(2.0))[0]


# op -> (what Open3D runs, needs its own copy (the op is in place), peer description)
OPS = {
    "remove_invalid": (lambda pc, c: remove_non_finite(pc), True, "remove_non_finite_points"),
    "crop_range": (crop_range, False, "numpy range + select_by_index"),
    "crop_box_keep": (lambda pc, c: pc.crop(ROI), False, "crop(aabb)"),
    "crop_box_remove": (lambda pc, c: pc.crop(BODY, invert=True), False, "crop(aabb, invert=True)"),
    "crop_height": (lambda pc, c: pc.crop(HEIGHT), False, "crop(aabb, +-1e30 in x, y)"),
    "voxel_0.1": (lambda pc, c: pc.voxel_down_sample(f32(0.1)), False, "voxel_down_sample"),
    "every_4": (lambda pc, c: pc.uniform_down_sample(4), False, "uniform_down_sample"),
    "random_0.25": (lambda pc, c: pc.random_down_sample(f32(0.25)), False, "random_down_sample"),
    "statistical_20_2": (
        lambda pc, c: pc.remove_statistical_outlier(20, f32(2.0)), False, "remove_statistical_outlier"),
    "radius_0.5_3": (lambda pc, c: pc.remove_radius_outlier(3, f32(0.5)), False, "remove_radius_outlier"),
    "chain": (lambda pc, c: chain(pc), True, "the same four calls"),
}


def time_op(fn, pc, coords, copy, min_reps, max_reps, budget_s):
    times, cpu = [], []
    started = time.perf_counter()
    result = None
    for _ in range(2):  # warm-up
        result = fn(o3d.geometry.PointCloud(pc) if copy else pc, coords)
    while len(times) < max_reps and (len(times) < min_reps or time.perf_counter() - started < budget_s):
        arg = o3d.geometry.PointCloud(pc) if copy else pc
        # Process CPU time: Open3D runs some of these in a TBB pool (pinned to the same
        # CPU), so the calling thread's CPU time alone would miss the workers' share.
        c = time.process_time_ns()
        t = time.perf_counter()
        result = fn(arg, coords)
        times.append(time.perf_counter() - t)
        cpu.append(time.process_time_ns() - c)
    return result, np.array(times) * 1e6, np.array(cpu) / 1e3


def kept_indices(points, out):
    """Indices of `points` kept by an order-preserving Rust filter (out is a subsequence)."""
    raw_in = points.view(np.void)
    raw_out = out.view(np.void)
    kept, j = [], 0
    for i in range(len(raw_in)):
        if j < len(raw_out) and raw_in[i] == raw_out[j]:
            kept.append(i)
            j += 1
    if j != len(raw_out):
        raise RuntimeError("Rust output is not a subsequence of its input")
    return np.array(kept, dtype=np.int64)


def voxel_agreement(coords, rust_out, o3d_points, leaf):
    """Matches centroids by the voxel that holds them (Open3D's grid); max distance."""
    vmin = coords.min(axis=0) - leaf * 0.5

    def keyed(c):
        keys = np.floor((c - vmin) / leaf).astype(np.int64)
        return {tuple(k): v for k, v in zip(keys, c)}

    a, b = keyed(xyz(rust_out)), keyed(np.asarray(o3d_points))
    common = a.keys() & b.keys()
    err = max((np.abs(a[k] - b[k]).max() for k in common), default=0.0)
    return len(a.keys() ^ b.keys()), err


def agreement(op, points, coords, rust_out, o3d_result):
    if op in ("statistical_20_2", "radius_0.5_3"):
        o3d_kept = np.asarray(o3d_result[1], dtype=np.int64)
        rust_kept = kept_indices(points, rust_out)
        only_rust = np.setdiff1d(rust_kept, o3d_kept).size
        only_o3d = np.setdiff1d(o3d_kept, rust_kept).size
        ok = only_rust == 0 and only_o3d == 0
        return ok, f"kept sets: {only_rust} only in Rust, {only_o3d} only in Open3D"
    if op == "voxel_0.1":
        unmatched, err = voxel_agreement(coords, rust_out, o3d_result.points, f32(0.1))
        return unmatched == 0 and err < 1e-4, f"{unmatched} unmatched voxels, max centroid error {err:.2e} m"
    if op in ("remove_invalid", "crop_range", "crop_box_keep", "crop_box_remove", "crop_height", "every_4"):
        pc = o3d_result[0] if isinstance(o3d_result, tuple) else o3d_result
        a = np.sort(xyz(rust_out).view("f8,f8,f8"), axis=0)
        b = np.sort(np.asarray(pc.points).view("f8,f8,f8"), axis=0)
        same = a.shape == b.shape and bool((a == b).all())
        return same, "same points" if same else "different points"
    if op == "random_0.25":
        return None, "count only (different generators)"
    return None, "count only"


def count(result):
    if isinstance(result, tuple):
        result = result[0]
    return len(result.points)


def main():
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--work", required=True, help="folder with the point files and Rust results")
    ap.add_argument("--frames", nargs="+", default=["vlp16", "merged"])
    ap.add_argument("--min-reps", type=int, default=5)
    ap.add_argument("--max-reps", type=int, default=1000)
    ap.add_argument("--budget-s", type=float, default=2.0)
    ap.add_argument("--json", help="also write all numbers here")
    ap.add_argument("--ops", nargs="+", help="only these ops (default: all that filter_ops timed)")
    args = ap.parse_args()

    rust = {(r["frame"], r["op"]): r for r in json.load(open(os.path.join(args.work, "rust_timings.json")))}
    rows = []
    print(f"Open3D {o3d.__version__}, numpy {np.__version__}, pinned to CPU {CPU}, "
          f"OMP_NUM_THREADS={os.environ.get('OMP_NUM_THREADS', 'unset')}, load average {os.getloadavg()}")
    header = ("| frame | op | points in | Rust out | Open3D out | Rust p50 / p99 us | "
              "Open3D p50 / p99 us | p50 ratio | Rust / Open3D CPU p50 us | CPU p50 ratio | agreement |")
    print(header)
    print("|" + "---|" * 11)
    for frame in args.frames:
        points = load(os.path.join(args.work, f"{frame}.bin"))
        coords = xyz(points)
        pc = cloud(coords)
        for op, (fn, copy, peer) in OPS.items():
            if (frame, op) not in rust or (args.ops and op not in args.ops):
                continue
            r = rust[(frame, op)]
            rust_times = np.array(r["times_ns"], dtype=np.float64) / 1e3
            result, o3d_times, o3d_cpu = time_op(fn, pc, coords, copy, args.min_reps, args.max_reps, args.budget_s)
            rust_out = load(os.path.join(args.work, f"rust_{frame}_{op}.bin"))
            ok, detail = agreement(op, points, coords, rust_out, result)
            rp50, rp99 = np.percentile(rust_times, [50, 99])
            op50, op99 = np.percentile(o3d_times, [50, 99])
            rust_cpu = np.array(r.get("cpu_ns") or [np.nan], dtype=np.float64) / 1e3
            rc50, oc50 = np.percentile(rust_cpu, 50), np.percentile(o3d_cpu, 50)
            counts_equal = count(result) == len(rust_out)
            verdict = ("OK" if ok else "DIFFERS") if ok is not None else ("counts equal" if counts_equal else "counts differ")
            row = dict(frame=frame, op=op, peer=peer, points_in=len(points), rust_out=len(rust_out),
                       o3d_out=count(result), rust_p50_us=rp50, rust_p99_us=rp99, rust_max_us=rust_times.max(),
                       rust_reps=len(rust_times), o3d_p50_us=op50, o3d_p99_us=op99, o3d_max_us=o3d_times.max(),
                       o3d_reps=len(o3d_times), ratio_p50=op50 / rp50, rust_cpu_p50_us=rc50,
                       o3d_cpu_p50_us=oc50, ratio_cpu_p50=oc50 / rc50, agreement=verdict, detail=detail)
            rows.append(row)
            print(f"| {frame} | {op} | {len(points)} | {len(rust_out)} | {count(result)} | "
                  f"{rp50:.0f} / {rp99:.0f} | {op50:.0f} / {op99:.0f} | {op50 / rp50:.1f}x | "
                  f"{rc50:.0f} / {oc50:.0f} | {oc50 / rc50:.1f}x | "
                  f"{verdict}: {detail} |", flush=True)
    print(f"load average after: {os.getloadavg()}")
    if args.json:
        with open(args.json, "w") as f:
            json.dump(dict(cpu=CPU, open3d=o3d.__version__, rows=rows), f, indent=1)


if __name__ == "__main__":
    main()
