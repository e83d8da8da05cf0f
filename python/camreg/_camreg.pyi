"""Type stubs of the extension module ``camreg._camreg`` (wrapped by ``camreg``)."""

from typing import Any, Optional, Sequence, Tuple, Union

import numpy as np
import numpy.typing as npt

F64 = npt.NDArray[np.float64]
__version__: str

class Registration:
    """The quality of a registration: ``T_target_source`` and how good it is."""

    T_target_source: F64
    fitness: float
    inlier_rmse_mm: float
    correspondences: int
    iterations: int
    converged: bool
    degenerate: bool
    verdict: str
    max_correspondence_mm: float
    rmse_history_mm: list[float]

def align(
    source: F64,
    target: F64,
    init: Optional[F64],
    method: str,
    max_correspondence_mm: float,
    target_normals: Optional[F64],
    target_triangles: Optional[npt.NDArray[np.int64]],
    rejection_factor: float,
    kernel: str,
    kernel_scale_mm: float,
    max_iterations: int,
    normals_k: int,
) -> Registration: ...
def register(
    cloud: Union[F64, str],
    colors: Optional[npt.NDArray[np.uint8]],
    ct: str,
    position: Optional[str] = ...,
    coarse: str = ...,
    targets: Union[F64, str, None] = ...,
    *,
    normals: Optional[F64] = ...,
    template: Optional[int] = ...,
    mark_colour: str = ...,
    seed: int = ...,
    skin_threshold: float = ...,
    max_tre_mm: float = ...,
    manifest: Optional[str] = ...,
    unit: str = ...,
    quiet: bool = ...,
) -> dict[str, Any]: ...
def read_cloud(path: str, unit: str = ...) -> dict[str, Any]: ...
def read_volume(path: str) -> Tuple[npt.NDArray[np.float32], F64]: ...
def ct_skin(path: str, threshold: float = ...) -> Tuple[F64, npt.NDArray[np.int64]]: ...
def downsample(points: F64, leaf_mm: float) -> F64: ...
def estimate_normals(
    points: F64, k: int = ..., viewpoint: Optional[Sequence[float]] = ..., outward: bool = ...
) -> F64: ...
def segment_plane(
    points: F64, threshold_mm: float = ..., iterations: int = ..., seed: int = ...
) -> Tuple[F64, float, npt.NDArray[np.int64]]: ...
def calibrate_hand_eye(
    T_base_flange: F64, T_cam_target: F64, method: Optional[str] = ...
) -> dict[str, Any]: ...
