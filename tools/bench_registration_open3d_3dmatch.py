"""Open3D peer for `matchfuse bench registration --benchmark`: Open3D 0.19's
FPFH + RANSAC with the reconstruction system's settings (voxel 0.05 m,
normals over 2 voxels / 30 neighbours, FPFH radius 5 voxels / 100
neighbours, mutual filter off, RANSAC distance 1.4 voxels, edge-length 0.9
and distance checkers, confidence 0.999) and Open3D's default iteration
budget, 100 000 (O3D_ITERATIONS; the reconstruction system uses 1 000 000),
then
point-to-plane ICP as bench_registration_open3d.py does (clouds at voxel/4,
1.4 × voxel/4, 30 iterations), on
every pair listed in a scene's gt.log and 3DLoMatch gt.log. Every estimate
is written (the registration-recall protocol reports every pair):
OUT/<scene>/open3d_ransac.log beside a copy of gt.log / gt.info, and the
same for 3DLoMatch in OUT/<scene>-3dlomatch/ (unless O3D_SKIP_3DLOMATCH is
set), so that
`matchfuse bench registration --eval open3d_ransac.log` scores them (its
recall is then the registration recall).

Usage: python bench_registration_open3d_3dmatch.py CLOUDS_SCENE_DIR GT_ROOT OUT
"""
import json
import os
import shutil
import sys
import time

import open3d as o3d

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from bench_registration_open3d import VOXEL, load, refine  # noqa: E402

ITERATIONS = int(os.environ.get("O3D_ITERATIONS", "100000"))


def pairs_of(log):
    rows = [l.split() for l in open(log) if l.strip()]
    return [(int(rows[k][0]), int(rows[k][1]), int(rows[k][2])) for k in range(0, len(rows), 5)]


def register(a, b):
    (ai, fi, xi), (aj, fj, xj) = a, b
    dist = 1.4 * VOXEL
    r = o3d.pipelines.registration.registration_ransac_based_on_feature_matching(
        aj, ai, fj, fi, False, dist,
        o3d.pipelines.registration.TransformationEstimationPointToPoint(False), 3,
        [o3d.pipelines.registration.CorrespondenceCheckerBasedOnEdgeLength(0.9),
         o3d.pipelines.registration.CorrespondenceCheckerBasedOnDistance(dist)],
        o3d.pipelines.registration.RANSACConvergenceCriteria(ITERATIONS, 0.999))
    return refine(xi, xj, r.transformation)


def main(d, gt_root, out):
    o3d.utility.set_verbosity_level(o3d.utility.VerbosityLevel.Error)
    scene = os.path.basename(os.path.normpath(d))
    sets = [(os.path.join(gt_root, f"{scene}-evaluation"), os.path.join(out, scene))]
    lo = os.path.join(gt_root, "3DLoMatch", scene)
    if os.path.isfile(os.path.join(lo, "gt.log")) and not os.environ.get("O3D_SKIP_3DLOMATCH"):
        sets.append((lo, os.path.join(out, f"{scene}-3dlomatch")))
    frags = {}
    t_describe = 0.0
    t_pairs = 0.0
    n_pairs = 0
    for gt, dst in sets:
        os.makedirs(dst, exist_ok=True)
        for f in ("gt.log", "gt.info"):
            shutil.copy(os.path.join(gt, f), os.path.join(dst, f))
        rows = []
        for i, j, n in pairs_of(os.path.join(gt, "gt.log")):
            for k in (i, j):
                if k not in frags:
                    t0 = time.perf_counter()
                    frags[k] = load(d, k)
                    t_describe += time.perf_counter() - t0
            t0 = time.perf_counter()
            rows.append((i, j, n, register(frags[i], frags[j])))
            t_pairs += time.perf_counter() - t0
            n_pairs += 1
        with open(os.path.join(dst, "open3d_ransac.log"), "w") as f:
            for i, j, n, t in rows:
                f.write(f"{i}\t{j}\t{n}\n")
                for r in t:
                    f.write(" ".join(f"{v:.10e}" for v in r) + "\n")
    print(json.dumps({"scene": scene, "iterations": ITERATIONS, "pairs": n_pairs, "s_per_pair": t_pairs / max(n_pairs, 1),
                      "describe_s_per_fragment": t_describe / max(len(frags), 1)}))


if __name__ == "__main__":
    main(*sys.argv[1:4])
