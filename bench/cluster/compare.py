#!/usr/bin/env python3
"""Open3D on the frames `cluster_eval --write DIR` wrote: time ratios and agreement.

For each timed frame (VLP-16 and dense), on exactly the points lidarflow got:
  - DBSCAN: Open3D `cluster_dbscan(eps, min_points)` on the non-ground points, against
    lidarflow's DBSCAN (with boxes, and labels only);
  - Euclidean: Open3D `cluster_dbscan(tolerance, 1)` (DBSCAN with min_points 1 is the
    connected components of the radius graph, i.e. Euclidean clustering without a size
    filter), against lidarflow's Euclidean clustering (no size filter, with boxes);
  - normals: Open3D `estimate_normals(KDTreeSearchParamHybrid(radius, max_nn=k))` on all
    points, against `estimate_normals(k, radius)`.
Partition agreement: labels equal as they are (lidarflow numbers clusters as Open3D
does), equal up to relabelling, adjusted Rand index, and the differing points split
into border points (non-core) and others. Normals: |cos| of the angle to Open3D's
(Open3D's normals are unoriented).

Single thread: run with OMP_NUM_THREADS=1 (run.sh does). Two clocks on both sides:
wall (time.perf_counter / std::time::Instant) and the thread's CPU time
(time.thread_time_ns / /proc/thread-self/schedstat, the same kernel counter). On a
shared machine a 100 ms Open3D call is preempted far more often than a 5 ms lidarflow
call, which inflates wall-time ratios; the CPU-time ratio is the fair one.
"""

import json
import sys
import time
from pathlib import Path

import numpy as np
import open3d as o3d


def percentile(values, q):
    v = np.sort(np.asarray(values, dtype=float))
    if len(v) == 0:
        return float("nan")
    rank = int(np.clip(np.ceil(q * len(v)), 1, len(v)))
    return float(v[rank - 1])


def adjusted_rand_index(a, b):
    """ARI of two labelings (noise -1 is a label like any other)."""
    _, a = np.unique(a, return_inverse=True)
    _, b = np.unique(b, return_inverse=True)
    n = len(a)
    if n < 2:
        return 1.0
    pairs = a.astype(np.int64) * (b.max() + 1) + b
    _, counts = np.unique(pairs, return_counts=True)
    comb = lambda x: (x * (x - 1) / 2.0).sum()
    sum_ij = comb(counts.astype(float))
    sum_a = comb(np.bincount(a).astype(float))
    sum_b = comb(np.bincount(b).astype(float))
    expected = sum_a * sum_b / (n * (n - 1) / 2.0)
    maximum = (sum_a + sum_b) / 2.0
    if maximum == expected:
        return 1.0
    return float((sum_ij - expected) / (maximum - expected))


def same_up_to_relabelling(a, b):
    """Whether a bijection maps labels of a onto labels of b (noise onto noise)."""
    if len(a) != len(b):
        return False
    if not np.array_equal(a < 0, b < 0):
        return False
    pairs = np.unique(np.stack([a, b], axis=1), axis=0)
    return len(np.unique(pairs[:, 0])) == len(pairs) == len(np.unique(pairs[:, 1]))


def timed(fn, repeats):
    """Wall and thread-CPU ms of each of `repeats` runs after one warm-up."""
    fn()  # warm-up
    wall, cpu = [], []
    out = None
    for _ in range(repeats):
        c = time.thread_time_ns()
        t = time.perf_counter()
        out = fn()
        wall.append((time.perf_counter() - t) * 1e3)
        cpu.append((time.thread_time_ns() - c) * 1e-6)
    return (wall, cpu), out


def main():
    # `--normals-only`: time and compare normal estimation alone (skips the clusterings).
    normals_only = "--normals-only" in sys.argv[1:]
    args = [a for a in sys.argv[1:] if a != "--normals-only"]
    out_dir = Path(args[0] if args else "bench/cluster/out")
    rust = json.loads((out_dir / "rust.json").read_text())
    eps, min_points = rust["eps_m"], rust["min_points"]
    # lidarflow's parameters are f32: hand Open3D the same numbers.
    eps = float(np.float32(eps))
    tol = float(np.float32(rust["tolerance_m"]))
    k, radius = rust["normal_k"], float(np.float32(rust["normal_radius_m"]))
    repeats = rust["repeats"]
    print(f"Open3D {o3d.__version__}, numpy {np.__version__}; eps {eps} m, min_points "
          f"{min_points}, tolerance {tol} m; normals k {k}, radius {radius} m; {repeats} runs per frame")

    o3d_ms, o3d_cpu = {}, {}

    def keep(op, kind, times):
        o3d_ms.setdefault((op, kind), []).extend(times[0])
        o3d_cpu.setdefault((op, kind), []).extend(times[1])

    agreement = []
    normal_rows = []
    for name in rust["timed_frames"]:
        kind = name.rsplit("_", 1)[0]
        ng = np.load(out_dir / f"{name}_nonground.npy").astype(np.float64)
        allp = np.load(out_dir / f"{name}_all.npy").astype(np.float64)
        pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(ng))
        clusterings = ()
        if not normals_only:
            ms, labels = timed(lambda: np.asarray(pc.cluster_dbscan(eps, min_points)), repeats)
            keep("dbscan", kind, ms)
            ms, labels1 = timed(lambda: np.asarray(pc.cluster_dbscan(tol, 1)), repeats)
            keep("euclidean", kind, ms)
            clusterings = (("dbscan", labels, eps, min_points), ("euclidean", labels1, tol, 1))

        tree = o3d.geometry.KDTreeFlann(pc)
        for tag, ref, r, mp in clusterings:
            ours = np.load(out_dir / f"{name}_{'dbscan' if tag == 'dbscan' else 'euclid'}.npy")
            differ = np.nonzero(ours != ref)[0]
            border = 0
            for i in differ:
                count, _, _ = tree.search_radius_vector_3d(ng[i], r)
                border += int(count < mp)
            agreement.append({
                "frame": name, "method": tag, "points": len(ng),
                "clusters_open3d": int(ref.max() + 1), "clusters_ours": int(ours.max() + 1),
                "noise_open3d": int((ref < 0).sum()), "noise_ours": int((ours < 0).sum()),
                "identical": bool(np.array_equal(ours, ref)),
                "same_up_to_relabelling": same_up_to_relabelling(ours, ref),
                "ari": adjusted_rand_index(ours, ref),
                "differing_points": int(len(differ)), "differing_border_points": border,
            })

        pa = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(allp))
        param = o3d.geometry.KDTreeSearchParamHybrid(radius=radius, max_nn=k)

        def normals():
            pa.estimate_normals(param)
            return np.asarray(pa.normals)

        ms, ref_n = timed(normals, repeats)
        keep("normals", kind, ms)
        ours_n = np.load(out_dir / f"{name}_normals.npy").astype(np.float64)
        has = np.linalg.norm(ours_n, axis=1) > 0
        cos = np.abs((ours_n[has] * ref_n[has]).sum(axis=1))
        normal_rows.append((name, len(allp), int(has.sum()), float(np.median(cos)),
                            float(np.percentile(cos, 1)), int((cos < 0.99).sum())))

    pairs = [("dbscan+boxes", "dbscan"), ("dbscan labels only", "dbscan"),
             ("euclidean+boxes", "euclidean"), ("normals", "normals")]
    print("\n| operation | frames | points in (mean) | lidarflow wall p50 / p99 / max ms | Open3D wall p50 / p99 / max ms | lidarflow CPU p50 ms | Open3D CPU p50 ms | Open3D / lidarflow, CPU p50 | wall p50 | wall best |")
    print("|---|---|---:|---:|---:|---:|---:|---:|---:|---:|")
    results = []
    for t in rust["timings"]:
        if not t["ms"] or (normals_only and t["operation"] != "normals"):
            continue
        key = (dict(pairs)[t["operation"]], t["frame_kind"])
        theirs, theirs_cpu = o3d_ms.get(key, []), o3d_cpu.get(key, [])
        ours, ours_cpu = t["ms"], t.get("cpu_ms", [])
        row = {
            "operation": t["operation"], "frame_kind": t["frame_kind"],
            "points_in": float(np.mean(t["points_in"])),
            "ours_ms": [percentile(ours, q) for q in (0.5, 0.99, 1.0)],
            "open3d_ms": [percentile(theirs, q) for q in (0.5, 0.99, 1.0)],
            "ours_cpu_p50_ms": percentile(ours_cpu, 0.5),
            "open3d_cpu_p50_ms": percentile(theirs_cpu, 0.5),
        }
        row["ratio_cpu_p50"] = row["open3d_cpu_p50_ms"] / row["ours_cpu_p50_ms"]
        row["ratio_p50"] = row["open3d_ms"][0] / row["ours_ms"][0]
        row["ratio_min"] = min(theirs) / min(ours)
        results.append(row)
        o, th = row["ours_ms"], row["open3d_ms"]
        print(f"| {t['operation']} | {t['frame_kind']} | {row['points_in']:.0f} | "
              f"{o[0]:.2f} / {o[1]:.2f} / {o[2]:.2f} | {th[0]:.2f} / {th[1]:.2f} / {th[2]:.2f} | "
              f"{row['ours_cpu_p50_ms']:.2f} | {row['open3d_cpu_p50_ms']:.2f} | "
              f"**{row['ratio_cpu_p50']:.1f}x** | {row['ratio_p50']:.1f}x | {row['ratio_min']:.1f}x |")

    print("\n| frame | method | points | clusters (ours / Open3D) | noise (ours / Open3D) | identical labels | same up to relabelling | ARI | differing points (border) |")
    print("|---|---|---:|---:|---:|---|---|---:|---:|")
    for a in agreement:
        print(f"| {a['frame']} | {a['method']} | {a['points']} | {a['clusters_ours']} / {a['clusters_open3d']} | "
              f"{a['noise_ours']} / {a['noise_open3d']} | {a['identical']} | {a['same_up_to_relabelling']} | "
              f"{a['ari']:.6f} | {a['differing_points']} ({a['differing_border_points']}) |")

    print("\n| frame | points | with a normal (ours) | median cos | 1st percentile cos | cos < 0.99 |")
    print("|---|---:|---:|---:|---:|---:|")
    for row in normal_rows:
        print(f"| {row[0]} | {row[1]} | {row[2]} | {row[3]:.6f} | {row[4]:.6f} | {row[5]} |")

    (out_dir / "compare.json").write_text(json.dumps(
        {"timings": results, "agreement": agreement,
         "normals": [dict(zip(["frame", "points", "with_normal", "median_cos", "p1_cos", "below_099"], r))
                     for r in normal_rows]}, indent=2))


if __name__ == "__main__":
    main()
