#!/usr/bin/env python3
"""Read `matchfuse export`'s files with the other tools' own readers and
compare them with the run's poses.

usage: tools/check_exports.py RESULT_DIR   (the run's folder: trajectory.log,
       fragments_optimised.log and export/ from `matchfuse export`)

Needs pycolmap, open3d and numpy (.ci/run installs them into
target/venv-exports; Open3D's wheel needs Debian's libusb-1.0-0). Prints, per format, how many poses were read and the largest
difference to ours; exits 1 when one exceeds 1e-6.
"""
import json
import sys
from pathlib import Path

import numpy as np


def read_log(path):
    """A `.log` trajectory: blocks of a header line and 4 matrix rows."""
    lines = [l for l in Path(path).read_text().splitlines() if l.strip()]
    return [np.array([[float(x) for x in lines[i + r].split()] for r in range(1, 5)]) for i in range(0, len(lines), 5)]


def nearest_rigid(m):
    """`m` with its rotation block replaced by the nearest rotation (SVD),
    as matchfuse's reader takes a `.log` matrix."""
    u, _, vt = np.linalg.svd(m[:3, :3])
    r = u @ np.diag([1.0, 1.0, np.linalg.det(u @ vt)]) @ vt
    out = m.copy()
    out[:3, :3] = r
    return out


def main(result):
    result = Path(result)
    raw = read_log(result / "trajectory.log")
    off = max(float(np.abs(m[:3, :3].T @ m[:3, :3] - np.eye(3)).max()) for m in raw)
    print(f"trajectory.log: {len(raw)} poses, rotation blocks at most {off:.1e} from orthonormal (compared below as the nearest rotation)")
    ours = [nearest_rigid(m) for m in raw]
    worst = {}

    import pycolmap
    rec = pycolmap.Reconstruction()
    rec.read_text(str(result / "export" / "colmap"))
    images = sorted(rec.images.values(), key=lambda im: im.image_id)
    d = 0.0
    for im, m in zip(images, ours):
        cam_from_world = im.cam_from_world() if callable(im.cam_from_world) else im.cam_from_world
        m34 = np.asarray(cam_from_world.matrix())  # 3×4 world to camera
        w = np.linalg.inv(np.vstack([m34, [0.0, 0.0, 0.0, 1.0]]))
        d = max(d, float(np.abs(w - m).max()))
    # Tracks: every element names an image and a 2-D point there that names the track back.
    tracked = [(pid, p) for pid, p in rec.points3D.items() if p.track.length() > 0]
    for pid, p in tracked:
        for el in p.track.elements:
            assert rec.images[el.image_id].points2D[el.point2D_idx].point3D_id == pid, (pid, el.image_id)
    if tracked:
        rec.update_point_3d_errors()
        err = np.array([p.error for _, p in tracked])
        print(f"pycolmap tracks: {len(tracked)} points with observations, {np.mean([p.track.length() for _, p in tracked]):.1f} images each, reprojection error at our poses median {np.median(err):.2f} px, mean {err.mean():.2f} px")
    cam = rec.cameras[1]
    print(f"pycolmap {pycolmap.__version__}: {len(images)} images, {len(rec.points3D)} points, camera {cam.model.name} {cam.width}x{cam.height} params {list(cam.params)}; largest pose difference {d:.2e}")
    assert len(images) == len(ours)
    worst["colmap"] = d

    t = json.loads((result / "export" / "nerfstudio" / "transforms.json").read_text())
    flip = np.diag([1.0, -1.0, -1.0, 1.0])
    d = max(float(np.abs(np.array(f["transform_matrix"]) @ flip - m).max()) for f, m in zip(t["frames"], ours))
    print(f"nerfstudio transforms.json: {len(t['frames'])} frames (OpenGL camera to world · diag(1,-1,-1,1) against ours); largest difference {d:.2e}")
    worst["nerfstudio"] = d

    import open3d as o3d
    g = o3d.io.read_pose_graph(str(result / "export" / "open3d" / "pose_graph_fragments.json"))
    frags = [nearest_rigid(m) for m in read_log(result / "fragments_optimised.log")]
    d = max(float(np.abs(np.asarray(n.pose) - m).max()) for n, m in zip(g.nodes, frags))
    loops = sum(1 for e in g.edges if e.uncertain)
    print(f"open3d {o3d.__version__} read_pose_graph: {len(g.nodes)} nodes, {len(g.edges)} edges ({loops} loop closures); largest node difference {d:.2e}")
    assert len(g.nodes) == len(frags)
    worst["open3d"] = d
    f = o3d.io.read_pose_graph(str(result / "export" / "open3d" / "pose_graph_frames.json"))
    d = max(float(np.abs(np.asarray(n.pose) - m).max()) for n, m in zip(f.nodes, ours))
    print(f"open3d frames graph: {len(f.nodes)} nodes; largest node difference {d:.2e}")
    worst["open3d-frames"] = d
    bad = {k: v for k, v in worst.items() if v > 1e-6}
    if bad:
        print("FAILED:", bad)
        sys.exit(1)
    print("all poses within 1e-6")


if __name__ == "__main__":
    main(sys.argv[1])
