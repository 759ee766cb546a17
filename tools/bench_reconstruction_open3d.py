"""Helpers of tools/bench_reconstruction_open3d (Open3D's reconstruction
system beside `matchfuse run` on the same RGB-D frames).

  prepare DATASET OUT FRAMES   lay the 3DMatch-layout sequence out as Open3D
                               reads it (color/, depth/ symlinks,
                               intrinsic.json, config.json)
  ate TRAJ.log DATASET         ATE (RMSE / median / max, cm) of a trajectory
                               (.log, camera-to-world per frame) against the
                               dataset's poses, after a rigid alignment
                               (Horn/Umeyama without scale), over the frames
                               both have
"""
import json
import os
import sys

import numpy as np


def frames_of(dataset):
    seq = sorted(d for d in os.listdir(dataset) if d.startswith("seq-"))
    if not seq:
        sys.exit(f"{dataset}: expected a seq-XX folder (3DMatch RGB-D layout)")
    d = os.path.join(dataset, seq[0])
    names = sorted(f[: -len(".color.jpg")] for f in os.listdir(d) if f.endswith(".color.jpg"))
    return d, names


def intrinsics(dataset):
    k = np.loadtxt(os.path.join(dataset, "camera-intrinsics.txt"))
    return k[0, 0], k[1, 1], k[0, 2], k[1, 2]


def prepare(dataset, out, frames):
    d, names = frames_of(dataset)
    names = names[:frames]
    for sub in ("color", "depth"):
        os.makedirs(os.path.join(out, sub), exist_ok=True)
    for k, n in enumerate(names):
        for sub, ext, src in (("color", "jpg", ".color.jpg"), ("depth", "png", ".depth.png")):
            dst = os.path.join(out, sub, f"{k:06d}.{ext}")
            if not os.path.lexists(dst):
                os.symlink(os.path.abspath(os.path.join(d, n + src)), dst)
    fx, fy, cx, cy = intrinsics(dataset)
    with open(os.path.join(out, "intrinsic.json"), "w") as f:
        json.dump({"width": 640, "height": 480, "intrinsic_matrix": [fx, 0, 0, 0, fy, 0, cx, cy, 1]}, f)
    # The settings of the reference run in CRATES.md: tutorial.json with
    # depth_max 3.5 (Kinect range), 100 frames a fragment, RANSAC global
    # registration, colour ICP refinement.
    config = {
        "name": "matchfuse peer run",
        "path_dataset": os.path.abspath(out) + "/",
        "path_intrinsic": os.path.abspath(os.path.join(out, "intrinsic.json")),
        "depth_max": 3.5,
        "voxel_size": 0.05,
        "depth_diff_max": 0.07,
        "preference_loop_closure_odometry": 0.1,
        "preference_loop_closure_registration": 5.0,
        "tsdf_cubic_size": 3.0,
        "icp_method": "color",
        "global_registration": "ransac",
        "python_multi_threading": True,
    }
    with open(os.path.join(out, "config.json"), "w") as f:
        json.dump(config, f, indent=2)
    print(len(names))


def read_log(path):
    """Frame index → 4×4 camera-to-world, from a .log (`i j n` + 4 rows)."""
    with open(path) as f:
        lines = [l.split() for l in f if l.strip()]
    poses = {}
    for k in range(0, len(lines) - 4, 5):
        head = lines[k]
        m = np.array([[float(v) for v in r] for r in lines[k + 1 : k + 5]])
        poses[int(head[0]) if len(head) == 3 else k // 5] = m
    return poses


def ate(traj, dataset):
    d, names = frames_of(dataset)
    est = read_log(traj)
    idx = sorted(i for i in est if i < len(names))
    gt = np.array([np.loadtxt(os.path.join(d, names[i] + ".pose.txt"))[:3, 3] for i in idx])
    x = np.array([est[i][:3, 3] for i in idx])
    mx, mg = x.mean(0), gt.mean(0)
    u, _, vt = np.linalg.svd((gt - mg).T @ (x - mx))
    s = np.diag([1, 1, np.sign(np.linalg.det(u @ vt))])
    r = u @ s @ vt
    e = np.linalg.norm((x - mx) @ r.T + mg - gt, axis=1)
    print(f"{100 * np.sqrt((e ** 2).mean()):.2f} {100 * np.median(e):.2f} {100 * e.max():.2f} {len(idx)}")


if __name__ == "__main__":
    if len(sys.argv) == 5 and sys.argv[1] == "prepare":
        prepare(sys.argv[2], sys.argv[3], int(sys.argv[4]))
    elif len(sys.argv) == 4 and sys.argv[1] == "ate":
        ate(sys.argv[2], sys.argv[3])
    else:
        sys.exit(__doc__)
