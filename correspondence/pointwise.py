"""Conversions between functional maps and point-to-point maps, and fast nearest neighbours.

Direction conventions: ``C_ts (k_t, k_s)`` maps source spectral coefficients to target ones, and
``Φ_t C_ts ≈ Π Φ_s`` where ``Π (n_t, n_s)`` is the pull-back of ``target_to_source``.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

__all__ = [
    "fmap_to_pointwise",
    "nearest_neighbors",
    "pointwise_to_fmap",
]

#: Rows of the query block in the GEMM nearest-neighbour search (block × n_database floats).
_BLOCK = 1024


def nearest_neighbors(queries: np.ndarray, database: np.ndarray) -> np.ndarray:
    """Index of the nearest database row for every query row (Euclidean).

    Low dimensions (``d <= 8``) use a KD-tree; higher ones a float32 blocked GEMM
    ``|q|² - 2 q·x + |x|²`` so no ``(q, n)`` matrix is ever held at once.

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
    db = np.ascontiguousarray(database, dtype=np.float32)
    q = np.ascontiguousarray(queries, dtype=np.float32)
    db_sq = np.einsum("ij,ij->i", db, db)
    out = np.empty(len(q), dtype=np.int64)
    for start in range(0, len(q), _BLOCK):
        block = q[start : start + _BLOCK]
        # |q|² is constant per row, so it does not change the argmin.
        scores = db_sq[None, :] - 2.0 * (block @ db.T)
        out[start : start + _BLOCK] = scores.argmin(axis=1)
    return out


def fmap_to_pointwise(
    C_ts: np.ndarray, evecs_source: np.ndarray, evecs_target: np.ndarray
) -> np.ndarray:
    """Point-to-point map recovered from a functional map by spectral nearest neighbours.

    Args:
        C_ts: ``(k_t, k_s)`` functional map.
        evecs_source: ``(n_s, >= k_s)`` source eigenfunctions.
        evecs_target: ``(n_t, >= k_t)`` target eigenfunctions.

    Returns:
        ``target_to_source (n_t,)``: row ``y`` of ``Φ_t C`` matched to the nearest row of ``Φ_s``.
    """
    k_t, k_s = C_ts.shape
    return nearest_neighbors(evecs_target[:, :k_t] @ C_ts, evecs_source[:, :k_s])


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
