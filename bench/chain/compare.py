#!/usr/bin/env python3
"""Open3D's equivalent of the filter -> ground -> cluster chain on the frames
`chain_eval --write DIR` wrote, per stage, against lidarflow's times from the same run.

Per frame, single thread (OMP_NUM_THREADS=1 and the CPU pinning of run.sh), on the
same points (float64 copies made outside the timing), with the parameters
`rust.json` records (those of graphs/vlp16.toml):
  - filter: `remove_non_finite_points()`, `crop(box, invert=True)` (the robot body),
    then the range crop as numpy + `select_by_index` (Open3D has no range crop);
  - ground: `segment_plane(0.1, 3, 1000)` and `select_by_index(inliers, invert=True)`
    (Open3D has no terrain-following segmenter: one RANSAC plane);
  - cluster: `cluster_dbscan(tolerance, min_points=1)` (Euclidean clustering), the
    size filter in numpy, and per kept cluster `select_by_index` with
    `get_axis_aligned_bounding_box()` and `get_oriented_bounding_box()` (lidarflow
    writes an axis-aligned and an oriented box per cluster too).
Two clocks on both sides: wall, and CPU time: lidarflow's thread (it runs on the
calling thread only, from /proc/thread-self/schedstat), Open3D's whole process
(time.process_time_ns: Open3D 0.20 runs some of these in a TBB pool that ignores
OMP_NUM_THREADS, so its calling thread's time would undercount). run.sh pins both to
one CPU. On this shared machine the CPU-time ratio is the fair one.
"""

import json
import sys
import time
from pathlib import Path

import numpy as np
import open3d as o3d


def percentile(values, q):
    v = np.sort(np.asarray(values, dtype=float))
    v = v[~np.isnan(v)]
    if len(v) == 0:
        return float("nan")
    rank = int(np.clip(np.ceil(q * len(v)), 1, len(v)))
    return float(v[rank - 1])


def main():
    out_dir = Path(sys.argv[1] if len(sys.argv) > 1 else "bench/chain/out")
    every = int(sys.argv[2]) if len(sys.argv) > 2 else 1
    rust = json.loads((out_dir / "rust.json").read_text())
    xyz = np.load(out_dir / "frames_xyz.npy").astype(np.float64)
    lens = np.load(out_dir / "frames_len.npy")
    starts = np.concatenate([[0], np.cumsum(lens)])
    f32 = lambda v: float(np.float32(v))
    box = o3d.geometry.AxisAlignedBoundingBox(
        np.array([f32(v) for v in rust["crop_box_min_m"]]),
        np.array([f32(v) for v in rust["crop_box_max_m"]]))
    r_lo, r_hi = (f32(v) for v in rust["crop_range_m"])
    tol = f32(rust["tolerance_m"])
    size_lo, size_hi = rust["min_cluster_points"], rust["max_cluster_points"]
    o3d.utility.set_verbosity_level(o3d.utility.VerbosityLevel.Error)
    print(f"Open3D {o3d.__version__}, numpy {np.__version__}; {len(lens)} frames "
          f"(every {every}th timed), tolerance {tol} m, clusters of {size_lo}..{size_hi} points")
    if rust.get("cluster", "").startswith("RingBridging"):
        print("(the graph clusters by ring bridging, which Open3D does not have: its stand-in "
              "is Euclidean clustering at the same tolerance and size filter)")

    names = ["filter", "ground", "cluster", "chain"]
    wall = {n: [] for n in names}
    cpu = {n: [] for n in names}
    counts = []
    flat_boxes = 0

    def clock():
        return time.perf_counter(), time.process_time_ns()

    def since(t):
        return (time.perf_counter() - t[0]) * 1e3, (time.process_time_ns() - t[1]) * 1e-6

    for f in range(0, len(lens), every):
        pts = xyz[starts[f]:starts[f + 1]]
        pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(pts))
        o3d.utility.random.seed(0)
        t = clock()
        pc = pc.remove_non_finite_points()
        pc = pc.crop(box, invert=True)
        p = np.asarray(pc.points)
        r = np.linalg.norm(p, axis=1)
        pc = pc.select_by_index(np.nonzero((r >= r_lo) & (r <= r_hi))[0])
        w0, c0 = since(t)
        t = clock()
        _, inliers = pc.segment_plane(distance_threshold=0.1, ransac_n=3, num_iterations=1000)
        obstacles = pc.select_by_index(inliers, invert=True)
        w1, c1 = since(t)
        t = clock()
        labels = np.asarray(obstacles.cluster_dbscan(tol, 1))
        sizes = np.bincount(labels[labels >= 0]) if len(labels) else np.zeros(0, int)
        kept = np.nonzero((sizes >= size_lo) & (sizes <= size_hi))[0]
        order = np.argsort(labels, kind="stable")
        bounds = np.searchsorted(labels[order], np.arange(len(sizes) + 1))
        boxes = []
        for k in kept:
            member = obstacles.select_by_index(order[bounds[k]:bounds[k + 1]])
            aabb = member.get_axis_aligned_bounding_box()
            try:
                obb = member.get_oriented_bounding_box()
            except RuntimeError:
                # qhull needs 4 points not in one plane (3-point clusters, flat
                # slices): such a cluster gets its axis-aligned box only.
                obb = None
                flat_boxes += 1
            boxes.append((aabb, obb))
        w2, c2 = since(t)
        for n, (w, c) in zip(names, [(w0, c0), (w1, c1), (w2, c2), (w0 + w1 + w2, c0 + c1 + c2)]):
            wall[n].append(w)
            cpu[n].append(c)
        counts.append((len(pc.points), len(inliers), len(kept)))

    ours = dict((s[0], s[1]) for s in rust["stages"])
    print("\n| stage | lidarflow wall p50 / p99 / max ms | Open3D wall p50 / p99 / max ms | "
          "lidarflow CPU p50 / p99 / max ms | Open3D CPU p50 / p99 / max ms | "
          "Open3D / lidarflow CPU p50 | CPU p99 | wall p50 |")
    print("|---|---:|---:|---:|---:|---:|---:|---:|")
    rows = []
    for n in names:
        ow, oc = ours[n]["wall_ms"], ours[n]["cpu_ms"]
        q = lambda v: [percentile(v, x) for x in (0.5, 0.99, 1.0)]
        row = {"stage": n, "ours_wall": q(ow), "open3d_wall": q(wall[n]),
               "ours_cpu": q(oc), "open3d_cpu": q(cpu[n])}
        rows.append(row)
        fmt = lambda v: " / ".join(f"{x:.2f}" for x in v)
        print(f"| {n} | {fmt(row['ours_wall'])} | {fmt(row['open3d_wall'])} | "
              f"{fmt(row['ours_cpu'])} | {fmt(row['open3d_cpu'])} | "
              f"**{row['open3d_cpu'][0] / row['ours_cpu'][0]:.1f}x** | "
              f"{row['open3d_cpu'][1] / row['ours_cpu'][1]:.1f}x | "
              f"{row['open3d_wall'][0] / row['ours_wall'][0]:.1f}x |")
    theirs = np.array(counts, dtype=float)
    mine = rust["frames"][::every]
    print(f"\nper frame (mean), lidarflow / Open3D: after the filter "
          f"{np.mean([c['filtered'] for c in mine]):.0f} / {theirs[:, 0].mean():.0f}; "
          f"ground {np.mean([c['ground'] for c in mine]):.0f} / {theirs[:, 1].mean():.0f} "
          f"(Open3D's plane is often a facade, see bench/segment); "
          f"clusters {np.mean([c['clusters'] for c in mine]):.1f} / {theirs[:, 2].mean():.1f}")
    print(f"Open3D clusters without an oriented box (qhull refused: < 4 points or flat): "
          f"{flat_boxes}")
    (out_dir / "compare.json").write_text(json.dumps({"stages": rows}, indent=2))


if __name__ == "__main__":
    main()
