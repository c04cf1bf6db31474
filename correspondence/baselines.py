"""Extrinsic baselines returning the same :class:`~correspondence.result.Correspondence`.

* Non-rigid coherent point drift (Myronenko & Song 2010), our own vectorised numpy version on
  well-spread vertex samples, the displacement field then evaluated on every source vertex.
* Rigid point-to-point ICP (Besl & McKay 1992) with open3d.

Both start from the aligned centroids (``init="centroid"``, the default) or from a coarse global
alignment (``init="global"``: FPFH + RANSAC + point-to-plane ICP,
:func:`~correspondence.global_registration.global_alignment`), the start a practitioner gives
them when the target may be turned any way. Both finish with 3D nearest neighbours in each
direction.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np
from scipy.spatial import cKDTree

from correspondence.errors import InvalidOptionError
from correspondence.global_registration import (
    centroid_alignment,
    check_init,
    global_alignment,
)
from correspondence.mesh import Mesh
from correspondence.pointwise import voxel_sample
from correspondence.result import Correspondence, Timer

__all__ = [
    "CPDOptions",
    "CPDResult",
    "ICPOptions",
    "Register",
    "cpd_nonrigid",
    "icp_rigid",
    "match_cpd",
    "match_icp",
]


@dataclass(frozen=True)
class CPDOptions:
    """Options of ``match(method="cpd")``."""

    beta: float = 2.0
    """Width of the Gaussian motion-coherence kernel, in units of the normalised point spread."""
    lam: float = 2.0
    """Regularisation weight λ of the displacement field (larger is smoother)."""
    w: float = 0.0
    """Outlier weight in [0, 1)."""
    max_iter: int = 100
    """EM iterations."""
    tol: float = 1e-5
    """Stop when σ² changes by less than ``tol`` (relative)."""
    n_samples: int = 1000
    """Points per set used for the registration (voxel sample); 0 uses all vertices."""
    rank: int = 60
    """Eigenpairs of the kernel ``G`` kept (low-rank fast CPD); 0 solves with the full ``G``."""
    init: str = "centroid"
    """Start: ``"centroid"`` (the sets' centroids and spreads matched by the normalisation) or
    ``"global"`` (the source first rigidly aligned by FPFH + RANSAC + point-to-plane ICP)."""
    init_voxel: float = 0.01
    """Voxel edge of the global alignment, as a fraction of the source's bounding-box diagonal."""
    init_seed: int = 0
    """Seed of the global alignment's RANSAC."""

    def __post_init__(self) -> None:
        if not 0.0 <= self.w < 1.0:
            raise InvalidOptionError(f"w must lie in [0, 1), got {self.w}")
        if self.beta <= 0 or self.lam <= 0:
            raise InvalidOptionError("beta and lam must be positive")
        check_init(self.init, self.init_voxel)


@dataclass(frozen=True)
class ICPOptions:
    """Options of ``match(method="icp")``."""

    max_correspondence: float = 0.1
    """Largest matched distance as a fraction of the source bounding-box diagonal."""
    max_iter: int = 100
    """ICP iterations."""
    init: str = "centroid"
    """Start: ``"centroid"`` (centroids aligned) or ``"global"`` (FPFH + RANSAC +
    point-to-plane ICP)."""
    init_voxel: float = 0.01
    """Voxel edge of the global alignment, as a fraction of the source's bounding-box diagonal."""
    init_seed: int = 0
    """Seed of the global alignment's RANSAC."""

    def __post_init__(self) -> None:
        check_init(self.init, self.init_voxel)


class CPDResult(NamedTuple):
    """A non-rigid CPD registration."""

    moved: np.ndarray
    """``(m, 3)`` the registered source points, metres."""
    W: np.ndarray
    """``(m, 3)`` kernel coefficients of the displacement field (normalised coordinates)."""
    sigma2: float
    """Final GMM variance (normalised coordinates)."""
    n_iter: int
    """EM iterations run."""


def _gauss_kernel(A: np.ndarray, B: np.ndarray, beta: float) -> np.ndarray:
    d2 = np.sum(A**2, axis=1)[:, None] + np.sum(B**2, axis=1)[None, :] - 2.0 * A @ B.T
    return np.exp(-np.maximum(d2, 0.0) / (2.0 * beta**2))


def cpd_nonrigid(
    source_points: np.ndarray,
    target_points: np.ndarray,
    options: CPDOptions = CPDOptions(),
) -> CPDResult:
    """Register ``source_points (m, 3)`` (GMM centroids) onto ``target_points (n, 3)``.

    Both sets are normalised to zero mean and unit RMS radius first; the EM alternates soft
    assignments ``P (m, n)`` and the coherent displacement ``G W`` with
    ``(diag(P1) G + λσ² I) W = P X − diag(P1) Y``.

    Returns:
        The moved source points in the target's (metric) frame and the EM state.
    """
    Y0 = np.asarray(source_points, dtype=np.float64)
    X0 = np.asarray(target_points, dtype=np.float64)
    my, mx = Y0.mean(axis=0), X0.mean(axis=0)
    sy = np.sqrt(np.mean(np.sum((Y0 - my) ** 2, axis=1)))
    sx = np.sqrt(np.mean(np.sum((X0 - mx) ** 2, axis=1)))
    Y = (Y0 - my) / sy
    X = (X0 - mx) / sx
    m, D = Y.shape
    n = len(X)
    G = _gauss_kernel(Y, Y, options.beta)
    low_rank = 0 < options.rank < m
    if low_rank:
        lam_g, Q = np.linalg.eigh(G)
        lam_g, Q = lam_g[-options.rank :], Q[:, -options.rank :]
        lam_g = np.maximum(lam_g, 1e-12)
    W = np.zeros((m, D))
    T = Y.copy()
    sigma2 = float(
        (m * np.sum(X**2) + n * np.sum(Y**2) - 2.0 * np.sum(X.sum(0) * Y.sum(0))) / (D * m * n)
    )
    n_iter = 0
    for _ in range(options.max_iter):
        n_iter += 1
        d2 = np.sum(T**2, axis=1)[:, None] + np.sum(X**2, axis=1)[None, :] - 2.0 * T @ X.T
        P = np.exp(-np.maximum(d2, 0.0) / (2.0 * sigma2))  # (m, n)
        c = (2.0 * np.pi * sigma2) ** (D / 2) * options.w / (1.0 - options.w) * m / n
        P /= np.maximum(P.sum(axis=0, keepdims=True) + c, 1e-300)
        P1 = P.sum(axis=1)  # (m,)
        Pt1 = P.sum(axis=0)  # (n,)
        PX = P @ X  # (m, D)
        Np = float(P1.sum())
        rhs = PX - P1[:, None] * Y
        if low_rank:
            # (diag(P1) QΛQᵀ + s I) W = rhs, s = λσ², by the Woodbury identity.
            s = options.lam * sigma2
            inner = np.diag(s / lam_g) + Q.T @ (P1[:, None] * Q)
            W = (rhs - P1[:, None] * (Q @ np.linalg.solve(inner, Q.T @ rhs))) / s
            T = Y + Q @ (lam_g[:, None] * (Q.T @ W))
        else:
            A = P1[:, None] * G + options.lam * sigma2 * np.eye(m)
            W = np.linalg.solve(A, rhs)
            T = Y + G @ W
        new_sigma2 = float(
            (
                np.sum(Pt1 * np.sum(X**2, axis=1))
                - 2.0 * np.sum(PX * T)
                + np.sum(P1 * np.sum(T**2, axis=1))
            )
            / (Np * D)
        )
        new_sigma2 = max(new_sigma2, 1e-10)
        converged = abs(new_sigma2 - sigma2) <= options.tol * sigma2
        sigma2 = new_sigma2
        if converged:
            break
    return CPDResult(T * sx + mx, W, sigma2, n_iter)


def _nearest_both(source_points: np.ndarray, target: Mesh) -> tuple[np.ndarray, np.ndarray]:
    """``(target_to_source, source_to_target)`` by 3D nearest neighbours."""
    _, t2s = cKDTree(source_points).query(target.vertices, k=1, workers=-1)
    _, s2t = cKDTree(target.vertices).query(source_points, k=1, workers=-1)
    return np.asarray(t2s, dtype=np.int64), np.asarray(s2t, dtype=np.int64)


#: What :func:`match_cpd` calls to register the samples: :func:`cpd_nonrigid`'s signature.
Register = Callable[[np.ndarray, np.ndarray, CPDOptions], CPDResult]


def _start(
    source: Mesh, target: Mesh, init: str, voxel_fraction: float, seed: int
) -> tuple[np.ndarray, dict[str, Any]]:
    """``T_target_source (4, 4)`` the registration starts from, and its diagnostics."""
    if init == "centroid":
        return centroid_alignment(source.vertices, target.vertices), {"init": init}
    g = global_alignment(
        source.vertices,
        target.vertices,
        source_normals=source.vertex_normals,
        target_normals=target.vertex_normals,
        voxel_fraction=voxel_fraction,
        seed=seed,
    )
    info = {
        "init": init,
        "T_target_source_init": g.T_target_source,
        "init_fitness": g.fitness,
        "init_inlier_rmse": g.inlier_rmse,
        "init_voxel": g.voxel_size,
    }
    return g.T_target_source, info


def match_cpd(
    source: Mesh, target: Mesh, opts: CPDOptions, *, register: Register = cpd_nonrigid
) -> Correspondence:
    """Correspondence from non-rigid CPD of the source vertices onto the target vertices.

    With ``opts.init == "global"`` the source is first moved rigidly by
    :func:`~correspondence.global_registration.global_alignment`; ``info`` then holds that
    start (``T_target_source_init``, ``init_fitness``, ``init_inlier_rmse`` in m,
    ``init_voxel`` in m). The samples are drawn from the source as given, so both starts
    register the same source points.

    Args:
        source: the model mesh X.
        target: the deformed mesh Y.
        opts: the options.
        register: the EM on the samples (default :func:`cpd_nonrigid`); another implementation
            with its signature is run on exactly the same samples and finish
            (``benchmarks/baselines.py`` runs pycpd so).
    """
    timer = Timer()
    points = source.vertices
    info: dict[str, Any] = {"init": opts.init}
    if opts.init != "centroid":
        T, info = _start(source, target, opts.init, opts.init_voxel, opts.init_seed)
        points = points @ T[:3, :3].T + T[:3, 3]
        timer.lap("init")
    if 0 < opts.n_samples < source.n_vertices:
        s_ids = voxel_sample(source.vertices, opts.n_samples)
    else:
        s_ids = np.arange(source.n_vertices)
    if 0 < opts.n_samples < target.n_vertices:
        t_ids = voxel_sample(target.vertices, opts.n_samples)
    else:
        t_ids = np.arange(target.n_vertices)
    timer.lap("sample")
    reg = register(points[s_ids], target.vertices[t_ids], opts)
    timer.lap("register")
    # Evaluate the displacement field v(y) = Σ_j G(y, y_j) W_j on every source vertex, in the
    # normalised frame used by the registration.
    Ys = points[s_ids]
    my = Ys.mean(axis=0)
    sy = np.sqrt(np.mean(np.sum((Ys - my) ** 2, axis=1)))
    Xs = target.vertices[t_ids]
    mx = Xs.mean(axis=0)
    sx = np.sqrt(np.mean(np.sum((Xs - mx) ** 2, axis=1)))
    Yall = (points - my) / sy
    moved = np.empty_like(Yall)
    for start in range(0, len(Yall), 2048):
        block = Yall[start : start + 2048]
        moved[start : start + 2048] = (
            block + _gauss_kernel(block, (Ys - my) / sy, opts.beta) @ reg.W
        )
    moved = moved * sx + mx
    timer.lap("deform")
    t2s, s2t = _nearest_both(moved, target)
    timer.lap("pointwise")
    info.update(sigma2=reg.sigma2, n_iter=reg.n_iter)
    return Correspondence(t2s, s2t, None, timer.timings, info)


def icp_rigid(
    source_points: np.ndarray,
    target_points: np.ndarray,
    options: ICPOptions = ICPOptions(),
    T_init: np.ndarray | None = None,
) -> np.ndarray:
    """``T_target_source (4, 4)`` from open3d point-to-point ICP.

    Args:
        source_points: ``(m, 3)`` metres.
        target_points: ``(n, 3)`` metres.
        options: the options (``options.init`` is :func:`match_icp`'s to act on).
        T_init: ``(4, 4)`` start ``T_target_source``; None aligns the centroids.
    """
    import open3d as o3d

    src = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(np.array(source_points, dtype=float)))
    tgt = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(np.array(target_points, dtype=float)))
    init = centroid_alignment(source_points, target_points) if T_init is None else T_init
    diag = float(np.linalg.norm(np.ptp(source_points, axis=0)))
    reg = o3d.pipelines.registration.registration_icp(
        src,
        tgt,
        options.max_correspondence * diag,
        init,
        o3d.pipelines.registration.TransformationEstimationPointToPoint(),
        o3d.pipelines.registration.ICPConvergenceCriteria(max_iteration=options.max_iter),
    )
    return np.asarray(reg.transformation)


def match_icp(source: Mesh, target: Mesh, opts: ICPOptions) -> Correspondence:
    """Correspondence from rigid ICP of the source vertices onto the target vertices.

    ``info["T_target_source"]`` is the fit; with ``opts.init == "global"`` ``info`` also holds
    its start (as :func:`match_cpd`'s).
    """
    timer = Timer()
    T_init, info = _start(source, target, opts.init, opts.init_voxel, opts.init_seed)
    if opts.init != "centroid":
        timer.lap("init")
    T = icp_rigid(source.vertices, target.vertices, opts, T_init)
    timer.lap("register")
    moved = source.vertices @ T[:3, :3].T + T[:3, 3]
    t2s, s2t = _nearest_both(moved, target)
    timer.lap("pointwise")
    return Correspondence(t2s, s2t, None, timer.timings, {**info, "T_target_source": T})
