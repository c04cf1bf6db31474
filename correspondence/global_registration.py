"""Coarse global rigid alignment: FPFH features, RANSAC on their matches, point-to-plane ICP.

The start a practitioner gives CPD or ICP when the target may be turned any way: both
:class:`~correspondence.baselines.CPDOptions` and :class:`~correspondence.baselines.ICPOptions`
take ``init="global"`` (:data:`INITS`). Sizes are fractions of the source's bounding-box
diagonal, so the same options serve a 20 cm pair of pliers and a 70 cm cable.

Deterministic, bit for bit: open3d's RANSAC draws from its process-global generator, seeded
with the caller's seed right before the call, under fixed convergence criteria; and the whole
alignment runs on one open3d thread, since with several the threads' RANSAC draws interleave,
and the ICP's sums add up, in an order that changes from run to run. The thread limit in force
before is restored after.
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterator
from typing import Any, NamedTuple

import numpy as np

from correspondence.errors import InvalidOptionError

__all__ = [
    "INITS",
    "RANSAC_CONFIDENCE",
    "RANSAC_MAX_ITER",
    "GlobalAlignment",
    "centroid_alignment",
    "check_init",
    "global_alignment",
]

#: Valid ``init`` values of the CPD and ICP options: centroids aligned, or :func:`global_alignment`.
INITS = ("centroid", "global")

#: RANSAC's iteration cap and the confidence at which it stops early (fixed, for determinism).
RANSAC_MAX_ITER = 100_000
RANSAC_CONFIDENCE = 0.999

_NORMAL_RADIUS = 2.0  # voxels; only for points given without normals
_FPFH_RADIUS = 5.0  # voxels
_INLIER_DISTANCE = 1.5  # voxels: RANSAC's and the refinement's correspondence distance
_EDGE_SIMILARITY = 0.9  # RANSAC's pruning: matched triangles' edges agree to 10 %
_REFINE_ITER = 30


class GlobalAlignment(NamedTuple):
    """A coarse rigid alignment of a source onto a target."""

    T_target_source: np.ndarray
    """``(4, 4)`` takes source points to the target's frame."""
    fitness: float
    """Fraction of the voxel-sampled source points with a target point within 1.5 voxels
    after alignment; 0 if no RANSAC hypothesis passed (``T_target_source`` then aligns the
    centroids)."""
    inlier_rmse: float
    """RMS distance of those inlier pairs, m."""
    voxel_size: float
    """Voxel edge used, m."""


def check_init(init: str, voxel_fraction: float) -> None:
    """Raise :class:`InvalidOptionError` unless ``init`` is one of :data:`INITS` and the voxel
    fraction lies in (0, 1)."""
    if init not in INITS:
        raise InvalidOptionError(f"init {init!r} unknown; valid: {', '.join(INITS)}")
    if not 0.0 < voxel_fraction < 1.0:
        raise InvalidOptionError(
            f"init_voxel must lie in (0, 1) (a fraction of the bounding-box diagonal), "
            f"got {voxel_fraction}"
        )


def centroid_alignment(source_points: np.ndarray, target_points: np.ndarray) -> np.ndarray:
    """``T_target_source (4, 4)``: the translation taking the source centroid to the target's."""
    T = np.eye(4)
    T[:3, 3] = np.mean(target_points, axis=0) - np.mean(source_points, axis=0)
    return T


@contextlib.contextmanager
def _one_open3d_thread() -> Iterator[None]:
    import open3d as o3d

    get = getattr(o3d.utility, "get_max_threads", None)
    put = getattr(o3d.utility, "set_max_threads", None)
    if get is None or put is None:  # open3d < 0.20: the seed alone, as deterministic as it gets
        yield
        return
    before = int(get())
    put(1)
    try:
        yield
    finally:
        put(before)


def _features(points: np.ndarray, normals: np.ndarray | None, voxel: float) -> tuple[Any, Any]:
    """A voxel-downsampled open3d cloud with unit normals, and its FPFH features."""
    import open3d as o3d

    cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(np.array(points, dtype=np.float64)))
    if normals is not None:
        cloud.normals = o3d.utility.Vector3dVector(np.array(normals, dtype=np.float64))
    down = cloud.voxel_down_sample(voxel)
    if normals is not None:
        down.normalize_normals()  # the voxel's mean of unit normals
    else:
        down.estimate_normals(
            o3d.geometry.KDTreeSearchParamHybrid(radius=_NORMAL_RADIUS * voxel, max_nn=30)
        )
    # open3d's stub lacks the default of indices (None: every point; [] would mean none).
    fpfh = o3d.pipelines.registration.compute_fpfh_feature(  # type: ignore[call-arg]
        down, o3d.geometry.KDTreeSearchParamHybrid(radius=_FPFH_RADIUS * voxel, max_nn=100)
    )
    return down, fpfh


def global_alignment(
    source_points: np.ndarray,
    target_points: np.ndarray,
    *,
    source_normals: np.ndarray | None = None,
    target_normals: np.ndarray | None = None,
    voxel_fraction: float = 0.01,
    refine: bool = True,
    seed: int = 0,
) -> GlobalAlignment:
    """Align ``source_points (m, 3)`` onto ``target_points (n, 3)`` from scratch.

    Both sets are voxel-downsampled (edge ``voxel_fraction`` × the source's bounding-box
    diagonal), described by FPFH (radius 5 voxels) and registered by RANSAC on mutual feature
    matches (3 per hypothesis, edge-length and distance checks); point-to-plane ICP then
    refines the fit (``refine``). Outward normals (a mesh's) make the features sharper than
    normals estimated from the points, whose signs are arbitrary.

    Args:
        source_points: metres.
        target_points: metres.
        source_normals: ``(m, 3)`` unit normals, or None to estimate them.
        target_normals: ``(n, 3)`` unit normals, or None to estimate them.
        voxel_fraction: voxel edge over the source's bounding-box diagonal. 0.01 resolves a
            9 mm cable 0.7 m long and the 14 mm-thick pliers; at 0.015 RANSAC turned the
            pliers end over end on some starts.
        refine: run the point-to-plane ICP after RANSAC.
        seed: seed of RANSAC's draws.

    Returns:
        The alignment, its fitness and inlier RMSE on the voxel samples.

    Raises:
        InvalidOptionError: ``voxel_fraction`` outside (0, 1).
    """
    import open3d as o3d

    check_init("global", voxel_fraction)
    reg = o3d.pipelines.registration
    src_pts = np.asarray(source_points, dtype=np.float64)
    tgt_pts = np.asarray(target_points, dtype=np.float64)
    voxel = voxel_fraction * float(np.linalg.norm(np.ptp(src_pts, axis=0)))
    distance = _INLIER_DISTANCE * voxel
    quiet = o3d.utility.VerbosityContextManager(o3d.utility.VerbosityLevel.Error)
    with quiet, _one_open3d_thread():
        src, f_src = _features(src_pts, source_normals, voxel)
        tgt, f_tgt = _features(tgt_pts, target_normals, voxel)
        o3d.utility.random.seed(int(seed))
        coarse = reg.registration_ransac_based_on_feature_matching(
            src,
            tgt,
            f_src,
            f_tgt,
            True,
            distance,
            reg.TransformationEstimationPointToPoint(False),
            3,
            [
                reg.CorrespondenceCheckerBasedOnEdgeLength(_EDGE_SIMILARITY),
                reg.CorrespondenceCheckerBasedOnDistance(distance),
            ],
            reg.RANSACConvergenceCriteria(RANSAC_MAX_ITER, RANSAC_CONFIDENCE),
        )
        if coarse.fitness <= 0.0:
            T = centroid_alignment(src_pts, tgt_pts)
            return GlobalAlignment(T, 0.0, 0.0, voxel)
        best = coarse
        if refine:
            fine = reg.registration_icp(
                src,
                tgt,
                distance,
                coarse.transformation,
                reg.TransformationEstimationPointToPlane(),
                reg.ICPConvergenceCriteria(max_iteration=_REFINE_ITER),
            )
            # An ICP left without pairs reports the identity; keep RANSAC's fit then.
            if fine.fitness > 0.0:
                best = fine
    return GlobalAlignment(
        np.array(best.transformation, dtype=np.float64),
        float(best.fitness),
        float(best.inlier_rmse),
        voxel,
    )
