"""Register two point clouds and write a coloured overlay PLY.

    python register_overlay.py A.ply B.ply [overlay.ply] [--method fpfh]

B is moved onto A with the transform matchfuse finds; A is written orange,
B blue, in one PLY that any viewer opens (MeshLab, Open3D, CloudCompare).
"""

import argparse

import numpy as np

import matchfuse


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("a")
    ap.add_argument("b")
    ap.add_argument("out", nargs="?", default="overlay.ply")
    ap.add_argument("--method", default="3dmatch", choices=["3dmatch", "fpfh", "spin"])
    ap.add_argument("--keypoints", type=int, default=5000)
    args = ap.parse_args()

    a = matchfuse.read_ply(args.a).vertices
    b = matchfuse.read_ply(args.b).vertices
    T, report = matchfuse.register(a, b, method=args.method, keypoints=args.keypoints)
    b_in_a = b @ T[:3, :3].T.astype(np.float32) + T[:3, 3].astype(np.float32)

    points = np.concatenate([a, b_in_a])
    colours = np.concatenate([
        np.tile(np.array([[255, 140, 0]], np.uint8), (len(a), 1)),
        np.tile(np.array([[30, 110, 255]], np.uint8), (len(b), 1)),
    ])
    matchfuse.write_ply(args.out, points, colours=colours)
    print(
        f"{report['verdict']}: {report['inliers']} inliers of {report['correspondences']} correspondences, "
        f"overlap {100 * report['overlap']:.1f} %, {report['seconds']['total']:.1f} s -> {args.out}"
    )
    print(np.array2string(T, precision=6, suppress_small=True))


if __name__ == "__main__":
    main()
