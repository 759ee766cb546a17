"""Open3D side of tools/bench_tsdf: integrate the same frames with Open3D's
legacy ScalableTSDFVolume and its tensor VoxelBlockGrid (CPU), time them,
extract meshes, and compare every mesh (ours included) by Chamfer distance
and by accuracy against the ground-truth mesh.

Usage: python bench_tsdf.py DATASET_DIR FIRST LAST VOXEL TRUNC OUR_MESH OUR_JSON
(DATASET_DIR in the 3DMatch RGB-D layout written by `matchfuse synth`, with
gt_mesh.ply). Prints one JSON object.
"""
import glob
import json
import os
import sys
import time

import numpy as np
import open3d as o3d
import open3d.core as o3c


def load_frames(root, first, last):
    k = np.loadtxt(os.path.join(root, "camera-intrinsics.txt"))
    seq = sorted(glob.glob(os.path.join(root, "seq-*")))[0]
    frames = []
    for i in range(first, last):
        stem = os.path.join(seq, "frame-%06d" % i)
        depth = np.asarray(o3d.io.read_image(stem + ".depth.png"))
        color = np.asarray(o3d.io.read_image(stem + ".color.png"))
        pose = np.loadtxt(stem + ".pose.txt")
        frames.append((depth, color, pose))
    return k, frames


def legacy(k, frames, voxel, trunc, depth_max):
    h, w = frames[0][0].shape
    intr = o3d.camera.PinholeCameraIntrinsic(w, h, k[0, 0], k[1, 1], k[0, 2], k[1, 2])
    vol = o3d.pipelines.integration.ScalableTSDFVolume(
        voxel_length=voxel, sdf_trunc=trunc, color_type=o3d.pipelines.integration.TSDFVolumeColorType.RGB8)
    times = []
    for depth, color, pose in frames:
        rgbd = o3d.geometry.RGBDImage.create_from_color_and_depth(
            o3d.geometry.Image(color), o3d.geometry.Image(depth), depth_scale=1000.0,
            depth_trunc=depth_max, convert_rgb_to_intensity=False)
        t = time.perf_counter()
        vol.integrate(rgbd, intr, np.linalg.inv(pose))
        times.append(time.perf_counter() - t)
    t = time.perf_counter()
    mesh = vol.extract_triangle_mesh()
    mc = time.perf_counter() - t
    return mesh, times, mc


def vbg(k, frames, voxel, trunc, depth_max):
    dev = o3c.Device("CPU:0")
    grid = o3d.t.geometry.VoxelBlockGrid(
        attr_names=("tsdf", "weight", "color"), attr_dtypes=(o3c.float32, o3c.float32, o3c.float32),
        attr_channels=((1), (1), (3)), voxel_size=voxel, block_resolution=8, block_count=100000, device=dev)
    intr = o3c.Tensor(k, o3c.Dtype.Float64)
    times = []
    for depth, color, pose in frames:
        d = o3d.t.geometry.Image(o3c.Tensor(depth))
        c = o3d.t.geometry.Image(o3c.Tensor(np.ascontiguousarray(color)))
        extr = o3c.Tensor(np.linalg.inv(pose), o3c.Dtype.Float64)
        t = time.perf_counter()
        blocks = grid.compute_unique_block_coordinates(d, intr, extr, 1000.0, depth_max, trunc / voxel)
        grid.integrate(blocks, d, c, intr, intr, extr, 1000.0, depth_max, trunc / voxel)
        times.append(time.perf_counter() - t)
    t = time.perf_counter()
    mesh = grid.extract_triangle_mesh().to_legacy()
    mc = time.perf_counter() - t
    return mesh, times, mc


def pcd_of(mesh):
    p = o3d.geometry.PointCloud()
    p.points = mesh.vertices
    return p


def chamfer(a, b):
    pa, pb = pcd_of(a), pcd_of(b)
    d1 = np.asarray(pa.compute_point_cloud_distance(pb))
    d2 = np.asarray(pb.compute_point_cloud_distance(pa))
    return float(0.5 * (d1.mean() + d2.mean()))


def accuracy(mesh, gt):
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(o3d.t.geometry.TriangleMesh.from_legacy(gt))
    pts = o3c.Tensor(np.asarray(mesh.vertices, dtype=np.float32))
    d = scene.compute_distance(pts).numpy()
    return float(np.median(d)), float(np.percentile(d, 95))


def main():
    root, first, last, voxel, trunc, ours_mesh, ours_json = sys.argv[1:8]
    first, last, voxel, trunc = int(first), int(last), float(voxel), float(trunc)
    depth_max = 6.0
    k, frames = load_frames(root, first, last)
    gt = o3d.io.read_triangle_mesh(os.path.join(root, "gt_mesh.ply"))
    ours = o3d.io.read_triangle_mesh(ours_mesh)
    res = {"voxel_m": voxel, "trunc_m": trunc, "frames": len(frames)}
    with open(ours_json) as f:
        oj = json.load(f)
    res["ours"] = {"ms_per_frame_median": oj["integrate_ms_median"], "marching_cubes_s": oj["marching_cubes_seconds"],
                   "vertices": len(ours.vertices), "accuracy_median_m": accuracy(ours, gt)[0],
                   "accuracy_p95_m": accuracy(ours, gt)[1]}
    for name, fn in (("open3d_scalable", legacy), ("open3d_vbg", vbg)):
        mesh, times, mc = fn(k, frames, voxel, trunc, depth_max)
        med = float(np.median(times) * 1e3)
        acc = accuracy(mesh, gt) if len(mesh.vertices) else (float("nan"), float("nan"))
        res[name] = {"ms_per_frame_median": med, "marching_cubes_s": mc, "vertices": len(mesh.vertices),
                     "chamfer_to_ours_m": chamfer(mesh, ours) if len(mesh.vertices) else float("nan"),
                     "accuracy_median_m": acc[0], "accuracy_p95_m": acc[1],
                     "ratio_open3d_over_ours": med / oj["integrate_ms_median"]}
    print(json.dumps(res))


if __name__ == "__main__":
    main()
