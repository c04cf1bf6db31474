"""Conversions between functional maps and point-to-point maps, and fast nearest neighbours.

Direction conventions: ``C_ts (k_t, k_s)`` maps source spectral coefficients to target ones, and
``Φ_t C_ts ≈ Π Φ_s`` where ``Π (n_t, n_s)`` is the pull-back of ``target_to_source``.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

__all__ = [
    "farthest_point_sampling",
    "fmap_to_pointwise",
    "nearest_both_ways",
    "nearest_neighbors",
    "pointwise_to_fmap",
    "random_sample",
    "subset_pointwise_to_fmap",
    "voxel_sample",
]

#: Rows of the query block in the GEMM nearest-neighbour search: a 256 × 3000 float32 score
#: block (3 MB) stays in cache; 1024 rows measured 2.3x slower (1000 × 3000 queries at k = 100).
_BLOCK = 256


def nearest_neighbors(queries: np.ndarray, database: np.ndarray) -> np.ndarray:
    """Index of the nearest database row for every query row (Euclidean).

    Low dimensions (``d <= 8``) use a KD-tree; higher ones one float32 GEMM per query block on
    augmented rows, ``[q, 1] · [-2x, |x|²]ᵀ = |x|² - 2 q·x`` (``|q|²`` is constant per row, so
    it does not change the argmin), so no ``(q, n)`` matrix is ever held at once.

    Args:
        queries: ``(q, d)`` points.
        database: ``(n, d)`` points.

    Returns:
        ``(q,)`` int64 indices into ``database``.
    """
    d = queries.shape[1]
    if d <= 8:
        tree = cKDTree(np.asarray(database, dtype=np.float64))
        _, idx = tree.query(np.asarray(queries, dtype=np.float64), k=1, workers=-1)
        return np.asarray(idx, dtype=np.int64)
    db = np.empty((len(database), d + 1), dtype=np.float32)
    db[:, :d] = database
    db[:, d] = np.einsum("ij,ij->i", db[:, :d], db[:, :d])
    db[:, :d] *= -2.0
    q = np.empty((len(queries), d + 1), dtype=np.float32)
    q[:, :d] = queries
    q[:, d] = 1.0
    out = np.empty(len(q), dtype=np.int64)
    scores = np.empty((min(_BLOCK, len(q)), len(db)), dtype=np.float32)
    for start in range(0, len(q), _BLOCK):
        block = q[start : start + _BLOCK]
        np.matmul(block, db.T, out=scores[: len(block)])
        out[start : start + _BLOCK] = scores[: len(block)].argmin(axis=1)
    return out


def nearest_both_ways(
    mapped: np.ndarray, database: np.ndarray, own: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Nearest neighbours of a map in both directions from one matrix product.

    With ``mapped = Φ_a C`` (the rows of shape ``a`` carried into ``b``'s basis), ``database =
    Φ_b`` and ``own = Φ_a`` (truncated to ``C``'s rows), the forward match of row ``y`` of ``a``
    is ``argmin_x ‖mapped_y − database_x‖²`` and the backward match of row ``x`` of ``b``
    (carried by ``Cᵀ``) is ``argmin_y ‖database_x Cᵀ − own_y‖²``. Both distances share the cross
    term ``mapped_y · database_x``, so the one score matrix ``‖own_y‖² + ‖database_x‖² −
    2 mapped_y · database_x`` (one GEMM on rows augmented by two columns) serves both: each
    argmin ignores the norm that is constant along it. Bijective ZoomOut needs both directions
    every iteration; this saves one of its two products.

    Args:
        mapped: ``(n_a, k_b)`` rows of ``a`` mapped into ``b``'s basis.
        database: ``(n_b, k_b)`` rows of ``b``.
        own: ``(n_a, k_a)`` rows of ``a`` in its own basis.

    Returns:
        ``(forward (n_a,), backward (n_b,))`` int64 indices into ``database`` and ``mapped``.
    """
    d = mapped.shape[1]
    db = np.empty((len(database), d + 2), dtype=np.float32)
    db[:, :d] = database
    db[:, d] = np.einsum("ij,ij->i", db[:, :d], db[:, :d])
    db[:, d + 1] = 1.0
    db[:, :d] *= -2.0
    q = np.empty((len(mapped), d + 2), dtype=np.float32)
    q[:, :d] = mapped
    q[:, d] = 1.0
    own32 = np.asarray(own, dtype=np.float32)
    q[:, d + 1] = np.einsum("ij,ij->i", own32, own32)
    forward = np.empty(len(q), dtype=np.int64)
    best = np.full(len(db), np.inf, dtype=np.float32)
    backward = np.zeros(len(db), dtype=np.int64)
    scores = np.empty((min(_BLOCK, len(q)), len(db)), dtype=np.float32)
    for start in range(0, len(q), _BLOCK):
        block = q[start : start + _BLOCK]
        rows = scores[: len(block)]
        np.matmul(block, db.T, out=rows)
        forward[start : start + _BLOCK] = rows.argmin(axis=1)
        # A column's minimum is cheap along the rows; its position is looked up only where it
        # beats the blocks before (a column argmin over the whole block is 5x slower).
        low = rows.min(axis=0)
        better = np.flatnonzero(low < best)
        if len(better):
            best[better] = low[better]
            backward[better] = start + rows[:, better].argmin(axis=0)
    return forward, backward


def farthest_point_sampling(points: np.ndarray, n_samples: int, *, start: int = 0) -> np.ndarray:
    """``(n_samples,)`` indices of a greedy farthest-point sample of ``points (n, d)``."""
    n = len(points)
    n_samples = int(min(n_samples, n))
    out = np.empty(n_samples, dtype=np.int64)
    out[0] = start
    dist = np.sum((points - points[start]) ** 2, axis=1)
    for i in range(1, n_samples):
        out[i] = int(dist.argmax())
        np.minimum(dist, np.sum((points - points[out[i]]) ** 2, axis=1), out=dist)
    return out


def voxel_sample(points: np.ndarray, n_samples: int) -> np.ndarray:
    """Roughly ``n_samples`` well-spread indices: the point nearest each occupied voxel's centre.

    The voxel edge is chosen from the bounding box so about ``n_samples`` voxels are occupied
    (one refinement step); the result is sorted and deterministic. Spread like farthest-point
    sampling at O(n log n) cost.
    """
    n = len(points)
    if n_samples >= n:
        return np.arange(n)
    lo = points.min(axis=0)
    span = np.maximum(points.max(axis=0) - lo, 1e-12)
    h = float(
        np.sqrt(np.sum(span[0] * span[1] + span[1] * span[2] + span[0] * span[2]) / n_samples)
    )
    for _ in range(4):
        cell = np.floor((points - lo) / h).astype(np.int64)
        key = (cell[:, 0] * 1_000_003 + cell[:, 1]) * 1_000_033 + cell[:, 2]
        _, inverse, counts = np.unique(key, return_inverse=True, return_counts=True)
        ratio = len(counts) / n_samples
        if 0.85 < ratio < 1.15:
            break
        h *= np.sqrt(ratio)  # occupied voxels of a surface scale like 1 / h²
    centre = lo + (cell + 0.5) * h
    d = np.sum((points - centre) ** 2, axis=1)
    order = np.lexsort((d, inverse))
    first = np.r_[True, inverse[order][1:] != inverse[order][:-1]]
    return np.sort(order[first])


def random_sample(n: int, n_samples: int, *, seed: int = 0) -> np.ndarray:
    """``(n_samples,)`` sorted distinct indices in ``[0, n)`` drawn with a fixed seed."""
    rng = np.random.default_rng(seed)
    return np.sort(rng.choice(n, size=int(min(n_samples, n)), replace=False))


def fmap_to_pointwise(
    C_ts: np.ndarray,
    evecs_source: np.ndarray,
    evecs_target: np.ndarray,
    *,
    target_subset: np.ndarray | None = None,
) -> np.ndarray:
    """Point-to-point map recovered from a functional map by spectral nearest neighbours.

    Args:
        C_ts: ``(k_t, k_s)`` functional map.
        evecs_source: ``(n_s, >= k_s)`` source eigenfunctions.
        evecs_target: ``(n_t, >= k_t)`` target eigenfunctions.

        target_subset: optional ``(q,)`` target vertices; only their matches are computed.

    Returns:
        ``target_to_source (n_t,)`` (or ``(q,)`` for a subset): row ``y`` of ``Φ_t C`` matched to
        the nearest row of ``Φ_s``.
    """
    k_t, k_s = C_ts.shape
    rows = evecs_target[:, :k_t] if target_subset is None else evecs_target[target_subset, :k_t]
    return nearest_neighbors(rows @ C_ts, evecs_source[:, :k_s])


def pointwise_to_fmap(
    target_to_source: np.ndarray,
    evecs_source: np.ndarray,
    evecs_target: np.ndarray,
    mass_target: np.ndarray,
    k_source: int,
    k_target: int,
) -> np.ndarray:
    """Functional map ``C_ts = Φ_tᵀ M_t Π Φ_s`` of a point-to-point map.

    Args:
        target_to_source: ``(n_t,)`` source vertex of each target vertex.
        evecs_source: ``(n_s, >= k_source)``.
        evecs_target: ``(n_t, >= k_target)``, ``M_t``-orthonormal.
        mass_target: ``(n_t,)`` lumped mass.
        k_source: columns of the result.
        k_target: rows of the result.

    Returns:
        ``C_ts (k_target, k_source)``.
    """
    pulled = evecs_source[target_to_source, :k_source]
    return evecs_target[:, :k_target].T @ (mass_target[:, None] * pulled)


def subset_pointwise_to_fmap(
    subset_to_source: np.ndarray,
    target_subset: np.ndarray,
    evecs_source: np.ndarray,
    evecs_target: np.ndarray,
    mass_target: np.ndarray,
    k_source: int,
    k_target: int,
) -> np.ndarray:
    """``C_ts`` fitted by weighted least squares on a subset of target vertices.

    Solves ``min_C Σ_{y∈S} m_y ‖Φ_t(y) C − Φ_s(T(y))‖²``, the projection of the map in the inner
    product the subset induces (for the full set it equals :func:`pointwise_to_fmap`).
    """
    w = mass_target[target_subset][:, None]
    basis = evecs_target[target_subset, :k_target]
    weighted = w * basis
    gram = weighted.T @ basis  # (k_t, k_t), well conditioned for a sample ≫ k_t
    rhs = weighted.T @ evecs_source[subset_to_source, :k_source]
    return np.linalg.solve(gram, rhs)
