"""matchfuse: offline RGB-D reconstruction around the 3DMatch descriptor.

The library of the ``matchfuse`` command line on numpy arrays. Conventions
follow numpy and Open3D: points are row-major ``(N, 3)`` float arrays in
metres, poses ``(4, 4)`` camera-to-world (or B-into-A) float64 matrices,
images ``(H, W)`` depth in metres (float32; uint16 in sensor units with a
``depth_scale``) and ``(H, W, 3)`` uint8 RGB. Input arrays that are already
C-contiguous float32 (points) are read in place; anything else is converted
once. Every call releases the GIL while it works.

    >>> import matchfuse, numpy as np
    >>> ds = matchfuse.read_dataset("frames/")            # layout detected
    >>> f = ds[0]; f.depth.shape, f.pose.shape
    >>> mesh, points = matchfuse.fuse([ds[i].depth for i in range(50)], None,
    ...                               ds.poses()[:50], ds.intrinsics)
    >>> T, report = matchfuse.register(points_a, points_b)
    >>> report["accepted"], report["inliers"]

Errors raise :class:`InputError` (bad arguments, files, configs; a
``ValueError``), :class:`FileError` (an ``OSError``) or
:class:`MatchfuseError`, with the command line's messages.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from typing import Any, Dict, Optional, Sequence, Tuple, Union

import numpy as np

from . import _native
from ._errors import FileError, InputError, MatchfuseError
from ._native import Dataset, Frame

__version__ = _native.__version__

__all__ = [
    "Dataset",
    "FileError",
    "Frame",
    "InputError",
    "MatchfuseError",
    "Mesh",
    "ate",
    "describe",
    "evaluate_registration",
    "export",
    "fuse",
    "read_dataset",
    "read_ply",
    "register",
    "run",
    "sample_keypoints",
    "write_ply",
]

PathLike = Union[str, "os.PathLike[str]"]


@dataclass
class Mesh:
    """A triangle mesh or (with no faces) a point cloud.

    vertices: (N, 3) float32; faces: (M, 3) int64 vertex indices (M may be 0);
    colours: (N, 3) uint8 or None; normals: (N, 3) float32 or None.
    """

    vertices: np.ndarray
    faces: np.ndarray
    colours: Optional[np.ndarray] = None
    normals: Optional[np.ndarray] = None

    def write(self, path: PathLike, ascii: bool = False) -> None:
        """Write as PLY (binary little-endian unless ``ascii``)."""
        write_ply(path, self, ascii=ascii)


def read_dataset(path: PathLike, layout: Optional[str] = None) -> Dataset:
    """Index an RGB-D dataset folder (3DMatch/7-Scenes, SUN3D, TUM, Redwood,
    APC, TUM pairs; detected unless ``layout`` is given).

    Frames are decoded when indexed: ``ds[i]`` is a :class:`Frame` with
    ``depth`` (H, W) float32 metres, ``colour`` (H, W, 3) uint8 or None (as
    stored; the pipeline registers 7-Scenes colour to depth at ingest),
    ``pose`` (4, 4) camera-to-world or None, ``name``, ``timestamp``.
    ``ds.intrinsics`` is a dict (width, height, fx, fy, cx, cy), ``ds.K``
    the 3x3 matrix, ``ds.poses()`` every pose as (N, 4, 4) without decoding
    images, ``ds.summary()`` what ``matchfuse info --json`` prints.
    """
    return _native.read_dataset(os.fspath(path), layout)


def read_ply(path: PathLike) -> Mesh:
    """Read a PLY mesh or point cloud (ASCII or binary little-endian)."""
    v, f, c, n = _native.read_ply(os.fspath(path))
    return Mesh(v, f, c, n)


def write_ply(
    path: PathLike,
    vertices: Union[Mesh, np.ndarray],
    faces: Optional[np.ndarray] = None,
    colours: Optional[np.ndarray] = None,
    normals: Optional[np.ndarray] = None,
    ascii: bool = False,
) -> None:
    """Write a mesh (a :class:`Mesh`, or its arrays) as PLY, atomically."""
    if isinstance(vertices, Mesh):
        m = vertices
        vertices, faces, colours, normals = m.vertices, m.faces, m.colours, m.normals
    _native.write_ply(os.fspath(path), vertices, faces, colours, normals, ascii)


def fuse(
    depths: Union[np.ndarray, Sequence[np.ndarray]],
    colours: Optional[Union[np.ndarray, Sequence[np.ndarray]]],
    poses: np.ndarray,
    intrinsics: Union[np.ndarray, Dict[str, float]],
    voxel: Optional[float] = None,
    trunc: Optional[float] = None,
    depth_scale: float = 1000.0,
    depth_min: Optional[float] = None,
    depth_max: Optional[float] = None,
) -> Tuple[Mesh, np.ndarray]:
    """Fuse depth frames with known camera-to-world poses into one TSDF.

    depths: (N, H, W) or a sequence of (H, W): float32 metres, or uint16
    sensor units divided by ``depth_scale``. colours: the same with a last
    axis of 3 (uint8 RGB), or None. poses: (N, 4, 4). intrinsics: a 3x3 K or
    a dict with fx, fy, cx, cy. ``voxel`` / ``trunc`` (metres) and the depth
    range default to the pipeline's (``configs/default.yaml``: tsdf, ingest).

    Returns the marching-cubes mesh (vertices, faces, colours, normals) and
    the surface points (|tsdf| < 0.2 of the truncation, 3DMatch's fragment
    clouds) as (P, 3) float32.
    """
    (v, f, c, n), points = _native.fuse(
        depths, colours, poses, intrinsics, voxel, trunc, depth_scale, depth_min, depth_max
    )
    return Mesh(v, f, c, n), points


def sample_keypoints(points: np.ndarray, count: int, seed: int = 1) -> np.ndarray:
    """``count`` distinct points of the cloud drawn at random (seeded), (count, 3)
    float32: the keypoints ``register`` and ``matchfuse describe`` use."""
    return _native.sample_keypoints(points, count, seed)


def describe(
    points: np.ndarray,
    keypoints: np.ndarray,
    method: str = "3dmatch",
    weights: Optional[PathLike] = None,
) -> np.ndarray:
    """Describe ``keypoints`` (K, 3) of the cloud ``points`` (N, 3).

    method: "3dmatch" (the shipped network, or ``weights``: a .mfnet or
    Marvin file), "fpfh" or "spin" (normals oriented towards the origin: the
    cloud in the coordinates of the camera that saw it). Returns (K, D)
    float32 (D: the network's output, 64 for the shipped model; 33 for
    FPFH; 153 for spin images).
    """
    return _native.describe(points, keypoints, method, None if weights is None else os.fspath(weights))


def register(
    a: Union[np.ndarray, PathLike],
    b: Union[np.ndarray, PathLike],
    method: str = "3dmatch",
    keypoints: int = 5000,
    seed: int = 1,
    sampling: str = "random",
    correspondences: str = "both",
    cameras_a: Optional[np.ndarray] = None,
    cameras_b: Optional[np.ndarray] = None,
    intrinsics: Optional[Union[np.ndarray, Dict[str, float]]] = None,
    weights: Optional[PathLike] = None,
) -> Tuple[np.ndarray, Dict[str, Any]]:
    """Register B onto A: keypoints, descriptors, matches, RANSAC, ICP and
    the verifier, as ``matchfuse register``.

    a, b: (N, 3) clouds, or PLY paths (then each fragment's cameras and
    sensor come from its ``fragment_K.log`` and ``camera.txt`` as the command
    line reads them). cameras_a / cameras_b: (M, 4, 4) fragment-from-camera
    poses of the frames a cloud was fused from, with ``intrinsics`` (dict or
    3x3 K with the image size in the dict): the verifier's free-space check.

    Returns the 4x4 transform mapping B into A and a report: ``accepted``,
    ``verdict``, ``matches``, ``correspondences``, ``inliers``, ``trials``,
    ``overlap``, ``inlier_rmse_m``, ``free_space``, ``seconds`` (describe_a,
    describe_b, matching, ransac, verify, total).
    """
    def arg(x: Any) -> Any:
        return os.fspath(x) if isinstance(x, (str, os.PathLike)) else x

    return _native.register(
        arg(a), arg(b), method, keypoints, seed, sampling, correspondences,
        cameras_a, cameras_b, intrinsics, None if weights is None else os.fspath(weights),
    )


def evaluate_registration(
    result: Union[PathLike, Dict[Tuple[int, int], np.ndarray]],
    ground_truth: PathLike,
) -> Dict[str, Any]:
    """Score a registration result the 3DMatch benchmark's way (Choi et al.):
    a pair counts when the RMSE of its transform against the truth, under
    the pair's information matrix, is below 0.2 m; pairs of consecutive
    fragments are left out.

    result: a ``.log`` of pairs (i, j, n + 4x4 B-into-A), or a dict
    {(i, j): 4x4}. ground_truth: the scene's folder with gt.log and gt.info.
    Returns scene, gt_pairs, reported, successes, recall (the registration
    recall, RR) and precision (None when nothing was reported), as
    ``matchfuse bench registration --eval NAME --json`` prints per scene.
    """
    r = os.fspath(result) if isinstance(result, (str, os.PathLike)) else result
    return _native.evaluate_registration(r, os.fspath(ground_truth))


def ate(
    estimated: Union[PathLike, np.ndarray, Tuple[np.ndarray, np.ndarray]],
    reference: Union[PathLike, np.ndarray, Tuple[np.ndarray, np.ndarray]],
    offset: float = 0.0,
    max_difference: float = 0.02,
) -> Dict[str, Any]:
    """The TUM RGB-D benchmark's ATE and RPE of a trajectory, as ``matchfuse ate``.

    Each trajectory: a TUM file (``timestamp tx ty tz qx qy qz qw``), an
    (N, 4, 4) array of camera-to-world poses (the index is the timestamp),
    or (timestamps (N,), poses (N, 4, 4)). Poses are associated by
    timestamp (within ``max_difference`` s after adding ``offset``), aligned
    rigidly (Horn), and ``ate_m`` holds rmse, mean, median, std, min, max in
    metres; ``rpe_trans_m`` / ``rpe_rot_deg`` the relative errors over 1 s.
    """
    def arg(x: Any) -> Any:
        return os.fspath(x) if isinstance(x, (str, os.PathLike)) else x

    return _native.ate(arg(estimated), arg(reference), offset, max_difference)


def run(scene: PathLike, mode: Optional[str] = None) -> Dict[str, Any]:
    """Run the pipeline on a scene file, as ``matchfuse run`` (stages that are
    up to date are skipped; progress is shown on stderr). ``mode`` overrides
    ``matching.mode`` ("geometry", "colour", "both").

    Returns the run's report (what it wrote to ``<output>/report.json``).
    """
    report, line = _native.run(os.fspath(scene), mode)
    print(line)
    return json.loads(report)


def export(
    scene: PathLike,
    formats: Optional[Sequence[str]] = None,
    result: Optional[PathLike] = None,
    out: Optional[PathLike] = None,
) -> Dict[str, "os.PathLike[str]"]:
    """Export a finished run for other tools, as ``matchfuse export``:
    "colmap" (cameras.txt, images.txt with world-to-camera qw-first poses,
    points3D.txt), "nerfstudio" (transforms.json in OpenGL axes with depth
    files) and "open3d" (pose graphs of fragments and frames); all three by
    default. ``result``: the run's folder (default the scene's output);
    ``out``: where to write (default ``<result>/export``).

    Returns {format: the folder written (a pathlib.Path)}.
    """
    fs = None if formats is None else list(formats)
    r = None if result is None else os.fspath(result)
    o = None if out is None else os.fspath(out)
    return dict(_native.export(os.fspath(scene), fs, r, o))
