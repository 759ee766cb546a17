"""Open3D peer for `matchfuse bench registration`: FPFH + RANSAC and FGR with
the reconstruction system's defaults (voxel 0.05 m, normals over 2 voxels,
FPFH radius 5 voxels / max 100 neighbours, RANSAC distance 1.4 voxels,
1 000 000 iterations / 0.999 confidence, edge-length 0.9 and distance
checkers; FGR with its option at distance 0.5 * 1.4 voxels), ICP refinement
as in the system's finest scale (point-to-plane at 1.4 × voxel/4 on clouds
downsampled to voxel/4, 30 iterations), on a scene's fragments
(cloud_bin_K.ply). Writes open3d_ransac.log and open3d_fgr.log beside them
(pairs reported when the aligned overlap exceeds 0.30: the fraction of A's
points within 0.03 m of the aligned B, the same rule as ours) and prints the time per pair of each method.

Usage: python bench_registration_open3d.py FRAGMENT_DIR
"""
import glob
import json
import os
import sys
import time

import numpy as np
import open3d as o3d

VOXEL = 0.05
# Refinement and overlap run on clouds at a quarter of the registration
# voxel (the finest scale of the reconstruction system's multi-scale ICP).
FINE = VOXEL / 4


def load(d, k):
    pcd = o3d.io.read_point_cloud(os.path.join(d, f"cloud_bin_{k}.ply"))
    down = pcd.voxel_down_sample(VOXEL)
    down.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(radius=2 * VOXEL, max_nn=30))
    fpfh = o3d.pipelines.registration.compute_fpfh_feature(
        down, o3d.geometry.KDTreeSearchParamHybrid(radius=5 * VOXEL, max_nn=100))
    fine = pcd.voxel_down_sample(FINE)
    fine.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(radius=0.05, max_nn=30))
    return down, fpfh, fine


def overlap(a, b, t):
    # Fraction of a's points within 0.03 m of b moved by t (our overlap rule,
    # the ground truth's): evaluate a against b in b's frame.
    return o3d.pipelines.registration.evaluate_registration(a, b, 0.03, np.linalg.inv(t)).fitness


def refine(a, b, t):
    r = o3d.pipelines.registration.registration_icp(
        b, a, 1.4 * FINE, t, o3d.pipelines.registration.TransformationEstimationPointToPlane(),
        o3d.pipelines.registration.ICPConvergenceCriteria(max_iteration=30))
    return r.transformation


def main(d):
    o3d.utility.set_verbosity_level(o3d.utility.VerbosityLevel.Error)
    n = len(glob.glob(os.path.join(d, "cloud_bin_*.ply")))
    frags = [load(d, k) for k in range(n)]
    dist = 1.4 * VOXEL
    out = {"ransac": [], "fgr": []}
    secs = {"ransac": 0.0, "fgr": 0.0}
    pairs = 0
    for i in range(n):
        for j in range(i + 1, n):
            (ai, fi, xi), (aj, fj, xj) = frags[i], frags[j]
            pairs += 1
            t0 = time.perf_counter()
            r = o3d.pipelines.registration.registration_ransac_based_on_feature_matching(
                aj, ai, fj, fi, True, dist,
                o3d.pipelines.registration.TransformationEstimationPointToPoint(False), 3,
                [o3d.pipelines.registration.CorrespondenceCheckerBasedOnEdgeLength(0.9),
                 o3d.pipelines.registration.CorrespondenceCheckerBasedOnDistance(dist)],
                o3d.pipelines.registration.RANSACConvergenceCriteria(1000000, 0.999))
            secs["ransac"] += time.perf_counter() - t0
            t1 = time.perf_counter()
            g = o3d.pipelines.registration.registration_fgr_based_on_feature_matching(
                aj, ai, fj, fi,
                o3d.pipelines.registration.FastGlobalRegistrationOption(maximum_correspondence_distance=0.5 * dist))
            secs["fgr"] += time.perf_counter() - t1
            for name, res in (("ransac", r), ("fgr", g)):
                t = refine(xi, xj, res.transformation)
                if overlap(xi, xj, t) > 0.3:
                    out[name].append((i, j, t))
    for name, rows in out.items():
        with open(os.path.join(d, f"open3d_{name}.log"), "w") as f:
            for i, j, t in rows:
                f.write(f"{i}\t{j}\t{n}\n")
                for r in t:
                    f.write(" ".join(f"{v:.10e}" for v in r) + "\n")
    print(json.dumps({"pairs": pairs, "ransac_s_per_pair": secs["ransac"] / max(pairs, 1),
                      "fgr_s_per_pair": secs["fgr"] / max(pairs, 1)}))


if __name__ == "__main__":
    main(sys.argv[1])
