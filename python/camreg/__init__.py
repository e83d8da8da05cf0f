"""camreg: camera-based, markerless patient-to-image registration for surgical robotics.

The registration library behind the ``camreg`` command line, for Python. Points are N×3
float64 arrays in millimetres; a transform ``T_a_b`` is a 4×4 array that maps points in frame
``b`` into frame ``a`` (``p_a = T_a_b @ [p_b, 1]``). CT coordinates are LPS.

Bad arguments raise ``ValueError``, missing files ``FileNotFoundError``, and a numerical step
that failed ``RuntimeError``, each with camreg's message. Every call gives the numbers the CLI
gives on the same data.
"""

from __future__ import annotations

import os
from typing import Any, Optional, Sequence, Tuple, Union

import numpy as np

from . import _camreg
from ._camreg import Registration, __version__

__all__ = [
    "Registration",
    "align",
    "register",
    "read_cloud",
    "read_volume",
    "ct_skin",
    "downsample",
    "estimate_normals",
    "segment_plane",
    "calibrate_hand_eye",
    "__version__",
]

PathLike = Union[str, "os.PathLike[str]"]


def _f64(a: Any, what: str) -> np.ndarray:
    try:
        return np.ascontiguousarray(a, dtype=np.float64)
    except (TypeError, ValueError) as e:
        raise ValueError(f"{what}: not an array of numbers ({e})") from None


def _indices(a: Any, what: str) -> np.ndarray:
    arr = np.asarray(a)
    if arr.dtype.kind not in "iu":
        raise ValueError(f"{what}: expected integer vertex indices, got dtype {arr.dtype}")
    return np.ascontiguousarray(arr, dtype=np.int64)


def _path(p: Any, what: str) -> str:
    try:
        return os.fspath(p)
    except TypeError:
        raise ValueError(f"{what}: expected a path, got {type(p).__name__}") from None


def align(
    source: Any,
    target: Any,
    init: Any = None,
    method: str = "point-to-plane",
    max_correspondence_mm: float = 10.0,
    target_normals: Any = None,
    target_triangles: Any = None,
    rejection_factor: float = 2.5,
    kernel: str = "none",
    kernel_scale_mm: float = 1.0,
    max_iterations: int = 50,
    normals_k: int = 20,
) -> Registration:
    """ICP of ``source`` (N×3 mm) onto ``target`` (M×3 mm), as ``camreg align`` runs it.

    The target is a mesh when ``target_triangles`` (K×3 vertex indices) is given, a cloud
    otherwise; a cloud target without ``target_normals`` gets normals from its ``normals_k``
    nearest neighbours when the method is point-to-plane. ``init`` is the starting
    ``T_target_source`` (identity when None). ``method`` is "point-to-plane" or
    "point-to-point"; pairs farther apart than ``max_correspondence_mm`` are never formed and
    pairs beyond ``rejection_factor`` × their mean distance are dropped each iteration (0: off);
    ``kernel`` is "none", "huber" or "tukey" with scale ``kernel_scale_mm``.

    Returns a :class:`Registration`: ``T_target_source`` (4×4), ``fitness``,
    ``inlier_rmse_mm``, ``iterations``, ``converged`` and ``verdict`` ("ok", "not_converged",
    "low_overlap", "suspicious"), among others.
    """
    return _camreg.align(
        _f64(source, "source"),
        _f64(target, "target"),
        None if init is None else _f64(init, "init"),
        method,
        float(max_correspondence_mm),
        None if target_normals is None else _f64(target_normals, "target_normals"),
        None if target_triangles is None else _indices(target_triangles, "target_triangles"),
        float(rejection_factor),
        kernel,
        float(kernel_scale_mm),
        int(max_iterations),
        int(normals_k),
    )


def register(
    cloud: Any,
    colors: Any = None,
    ct: Optional[PathLike] = None,
    position: Optional[str] = None,
    coarse: str = "auto",
    targets: Any = None,
    *,
    normals: Any = None,
    template: Optional[int] = None,
    mark_colour: str = "violet",
    seed: int = 0,
    skin_threshold: float = -500.0,
    max_tre_mm: float = 2.0,
    manifest: Optional[PathLike] = None,
    unit: str = "mm",
    quiet: bool = True,
) -> dict:
    """Registers the CT skin to the intra-operative head surface, as ``camreg register`` does.

    ``cloud`` is an N×3 array in the robot base frame (mm) with ``colors`` (N×3 uint8 RGB,
    which the drawn mark is found by) and ``normals`` (N×3 unit) when known, or the path of a cloud file (``unit`` "mm" or "m") or of
    a capture folder (reconstructed first: depth fusion for RGB-D, multi-view stereo for RGB).
    ``ct`` is the path of a CT volume (NIfTI, MetaImage, NRRD, DICOM), whose skin is extracted
    at ``skin_threshold`` HU, or of a skin mesh in LPS mm (PLY, STL, OBJ). ``position``
    ("supine", "prone", "left-lateral", "right-lateral") picks the mark's template;
    ``coarse`` is "auto", "mark", "global", "pca", "bbox" or "curvature". ``targets`` (CT, LPS
    mm: an N×3 array, a CSV or a Slicer ``.mrk.json``) are where the error budget is stated;
    without them it is stated at 13 interior points of the skin. ``manifest`` (with an array
    or file cloud) is the capture manifest it came from, for the error budget's views.

    Returns the content of ``result.json``: ``T_base_ct`` and ``T_ct_base`` (4×4 arrays),
    ``verdict``, ``warnings``, ``fine`` (fitness, inlier RMSE, SRE, iterations, converged),
    ``predicted_error``, ``anatomy``, ``candidates``, ``timings_s``, …
    """
    if ct is None:
        raise ValueError("ct: the CT volume or skin mesh path is required")
    if isinstance(cloud, (str, os.PathLike)):
        cloud_arg: Any = _path(cloud, "cloud")
    else:
        cloud_arg = _f64(cloud, "cloud")
    if colors is not None:
        c = np.asarray(colors)
        if c.dtype.kind == "f":
            raise ValueError("colors: expected uint8 RGB (0–255), got floats")
        colors = np.ascontiguousarray(c, dtype=np.uint8)
    if targets is not None:
        if isinstance(targets, (str, os.PathLike)):
            targets = _path(targets, "targets")
        else:
            targets = _f64(targets, "targets")
    return _camreg.register(
        cloud_arg,
        colors,
        _path(ct, "ct"),
        position,
        coarse,
        targets,
        normals=None if normals is None else _f64(normals, "normals"),
        template=template,
        mark_colour=mark_colour,
        seed=int(seed),
        skin_threshold=float(skin_threshold),
        max_tre_mm=float(max_tre_mm),
        manifest=None if manifest is None else _path(manifest, "manifest"),
        unit=unit,
        quiet=bool(quiet),
    )


def read_cloud(path: PathLike, unit: str = "mm") -> dict:
    """Reads a cloud (PLY, PCD, XYZ…) into mm: a dict with ``points`` (N×3), ``normals`` and
    ``colors`` (N×3 uint8) or None, and ``scalars`` (name → N array)."""
    return _camreg.read_cloud(_path(path, "path"), unit)


def read_volume(path: PathLike) -> Tuple[np.ndarray, np.ndarray]:
    """Reads a volume (NIfTI, MetaImage, NRRD, DICOM series folder or file): ``(data,
    affine)`` with ``data[k, j, i]`` float32 and ``affine`` the 4×4 that maps voxel index
    ``(i, j, k, 1)`` to LPS mm."""
    return _camreg.read_volume(_path(path, "path"))


def ct_skin(path: PathLike, threshold: float = -500.0) -> Tuple[np.ndarray, np.ndarray]:
    """The CT skin as ``(vertices, triangles)`` in LPS mm: a mesh file as it is, a volume
    through camreg's skin extraction at ``threshold`` HU (what ``register`` uses)."""
    return _camreg.ct_skin(_path(path, "path"), float(threshold))


def downsample(points: Any, leaf_mm: float) -> np.ndarray:
    """One centroid per occupied ``leaf_mm`` cube (a voxel-grid downsampling)."""
    return _camreg.downsample(_f64(points, "points"), float(leaf_mm))


def estimate_normals(
    points: Any,
    k: int = 20,
    viewpoint: Optional[Sequence[float]] = None,
    outward: bool = False,
) -> np.ndarray:
    """Unit normals (N×3) by PCA of each point's ``k`` nearest neighbours, oriented toward
    ``viewpoint`` (x, y, z mm), away from the centroid (``outward``) or as PCA leaves them."""
    vp = None if viewpoint is None else [float(v) for v in viewpoint]
    if vp is not None and len(vp) != 3:
        raise ValueError(f"viewpoint: expected 3 coordinates, got {len(vp)}")
    return _camreg.estimate_normals(_f64(points, "points"), int(k), vp, bool(outward))


def segment_plane(
    points: Any, threshold_mm: float = 1.0, iterations: int = 1000, seed: int = 0
) -> Tuple[np.ndarray, float, np.ndarray]:
    """RANSAC plane (e.g. the table): ``(normal, d, inliers)`` with ``normal · p + d = 0``
    and the inlier indices ascending. Deterministic for a given ``seed``."""
    return _camreg.segment_plane(
        _f64(points, "points"), float(threshold_mm), int(iterations), int(seed)
    )


def calibrate_hand_eye(T_base_flange: Any, T_cam_target: Any, method: Optional[str] = None) -> dict:
    """Hand-eye calibration ``AX = XB`` from N flange poses ``T_base_flange`` and N board
    poses ``T_cam_target`` (N×4×4 each, mm). Every classic solver (tsai, park, horaud,
    daniilidis, andreff) runs and is compared; the dict is what ``camreg calibrate hand-eye
    --robot-poses … --target-poses …`` writes: ``T_flange_cam`` (4×4) of the recommended solver
    (or of ``method``), ``T_base_target``, each method's residuals, a diagnosis and a verdict."""
    return _camreg.calibrate_hand_eye(
        _f64(T_base_flange, "T_base_flange"), _f64(T_cam_target, "T_cam_target"), method
    )
