"""Cross-check our PLY files with Open3D, both ways.

1. Every PLY given (our gt_mesh.ply, mesh_K.ply, cloud_bin_K.ply, fused
   meshes) is loaded by Open3D; its vertex and triangle counts must equal
   what `matchfuse ply-info` reads.
2. Open3D writes each of them back (binary, with normals/colours where
   present); `matchfuse ply-info` must read the same counts from Open3D's file.

Usage: python tools/check_ply_open3d.py MATCHFUSE_BIN FILE.ply [FILE.ply ...]
Exit code 1 on any mismatch.
"""
import json
import os
import subprocess
import sys
import tempfile

import open3d as o3d


def ours(binary, path):
    out = subprocess.run([binary, "ply-info", path], check=True, capture_output=True, text=True).stdout
    return json.loads(out)


def o3d_counts(path):
    mesh = o3d.io.read_triangle_mesh(path)
    if len(mesh.triangles) > 0:
        return len(mesh.vertices), len(mesh.triangles), mesh
    pcd = o3d.io.read_point_cloud(path)
    return len(pcd.points), 0, pcd


def main():
    binary, files = sys.argv[1], sys.argv[2:]
    bad = 0
    with tempfile.TemporaryDirectory() as tmp:
        for f in files:
            mine = ours(binary, f)
            nv, nt, geom = o3d_counts(f)
            ok1 = (mine["vertices"], mine["triangles"]) == (nv, nt)
            back = os.path.join(tmp, "o3d.ply")
            if nt:
                o3d.io.write_triangle_mesh(back, geom, write_ascii=False)
            else:
                o3d.io.write_point_cloud(back, geom, write_ascii=False)
            again = ours(binary, back)
            ok2 = (again["vertices"], again["triangles"]) == (nv, nt)
            bad += (not ok1) + (not ok2)
            print(f"{'ok ' if ok1 and ok2 else 'BAD'} {f}: ours {mine['vertices']} v / {mine['triangles']} t, "
                  f"open3d {nv} v / {nt} t, open3d-written file read by us {again['vertices']} v / {again['triangles']} t")
    sys.exit(1 if bad else 0)


if __name__ == "__main__":
    main()
