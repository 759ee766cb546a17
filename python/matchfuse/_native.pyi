"""Type stubs of the compiled extension (python/src/*.rs). The documented
API is the package's (`matchfuse/__init__.py`); `Dataset` and `Frame` are
these classes."""

import pathlib
from typing import Any, Dict, List, Optional, Sequence, Tuple, Union

import numpy as np
import numpy.typing as npt

__version__: str

_MeshArrays = Tuple[
    npt.NDArray[np.float32],
    npt.NDArray[np.int64],
    Optional[npt.NDArray[np.uint8]],
    Optional[npt.NDArray[np.float32]],
]
_Trajectory = Union[str, npt.ArrayLike, Tuple[npt.ArrayLike, npt.ArrayLike]]

class Frame:
    """One decoded frame of a :class:`Dataset`."""

    index: int
    name: str
    depth: npt.NDArray[np.float32]
    """(H, W) depth along the optical axis in metres; 0 where there is none."""
    colour: Optional[npt.NDArray[np.uint8]]
    """(H, W, 3) RGB as stored, or None when the dataset has no colour."""
    pose: Optional[npt.NDArray[np.float64]]
    """(4, 4) camera-to-world, or None when the dataset has no pose for it."""
    timestamp: Optional[float]

class Dataset:
    """An indexed RGB-D dataset folder; frames are decoded when indexed."""

    def __len__(self) -> int: ...
    def __getitem__(self, index: int) -> Frame: ...
    @property
    def layout(self) -> str: ...
    @property
    def root(self) -> pathlib.Path: ...
    @property
    def intrinsics(self) -> Dict[str, float]:
        """{width, height, fx, fy, cx, cy} of the depth camera."""
    @property
    def K(self) -> npt.NDArray[np.float64]:
        """The 3x3 camera matrix."""
    @property
    def has_poses(self) -> bool: ...
    @property
    def names(self) -> List[str]: ...
    def poses(self) -> Optional[npt.NDArray[np.float64]]:
        """(N, 4, 4) camera-to-world poses of every frame, or None."""
    def summary(self) -> Dict[str, Any]:
        """What ``matchfuse info --json`` prints."""

def read_dataset(path: str, layout: Optional[str] = None) -> Dataset: ...
def read_ply(path: str) -> _MeshArrays: ...
def write_ply(
    path: str,
    vertices: npt.ArrayLike,
    faces: Optional[npt.ArrayLike] = None,
    colours: Optional[npt.ArrayLike] = None,
    normals: Optional[npt.ArrayLike] = None,
    ascii: bool = False,
) -> None: ...
def fuse(
    depths: Union[npt.ArrayLike, Sequence[npt.ArrayLike]],
    colours: Optional[Union[npt.ArrayLike, Sequence[npt.ArrayLike]]],
    poses: npt.ArrayLike,
    intrinsics: Union[npt.ArrayLike, Dict[str, float]],
    voxel: Optional[float] = None,
    trunc: Optional[float] = None,
    depth_scale: float = 1000.0,
    depth_min: Optional[float] = None,
    depth_max: Optional[float] = None,
) -> Tuple[_MeshArrays, npt.NDArray[np.float32]]: ...
def sample_keypoints(points: npt.ArrayLike, count: int, seed: int = 1) -> npt.NDArray[np.float32]: ...
def describe(
    points: npt.ArrayLike, keypoints: npt.ArrayLike, method: str = "3dmatch", weights: Optional[str] = None
) -> npt.NDArray[np.float32]: ...
def register(
    a: Union[str, npt.ArrayLike],
    b: Union[str, npt.ArrayLike],
    method: str = "3dmatch",
    keypoints: int = 5000,
    seed: int = 1,
    sampling: str = "random",
    correspondences: str = "both",
    cameras_a: Optional[npt.ArrayLike] = None,
    cameras_b: Optional[npt.ArrayLike] = None,
    intrinsics: Optional[Union[npt.ArrayLike, Dict[str, float]]] = None,
    weights: Optional[str] = None,
) -> Tuple[npt.NDArray[np.float64], Dict[str, Any]]: ...
def evaluate_registration(
    result: Union[str, Dict[Tuple[int, int], npt.ArrayLike]], ground_truth: str
) -> Dict[str, Any]: ...
def ate(
    estimated: _Trajectory, reference: _Trajectory, offset: float = 0.0, max_difference: float = 0.02
) -> Dict[str, Any]: ...
def run(scene: str, mode: Optional[str] = None) -> Tuple[str, str]:
    """(the report as JSON text, the run's summary line)."""
def export(
    scene: str, formats: Optional[List[str]] = None, result: Optional[str] = None, out: Optional[str] = None
) -> List[Tuple[str, pathlib.Path]]: ...
def _borrow_probe(points: npt.ArrayLike) -> Tuple[int, bool]:
    """(address of the data the library reads, whether it was copied)."""
