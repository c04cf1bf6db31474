"""Refinement of functional maps: spectral ICP, ZoomOut, and a bijective ZoomOut.

All functions take the two :class:`~correspondence.laplacian.Spectrum` objects and return
``(C_ts, target_to_source)``.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from correspondence.errors import InvalidOptionError
from correspondence.laplacian import Spectrum
from correspondence.pointwise import (
    fmap_to_pointwise,
    nearest_neighbors,
    pointwise_to_fmap,
    subset_pointwise_to_fmap,
)

__all__ = [
    "REFINEMENTS",
    "Refined",
    "bijective_zoomout",
    "spectral_icp",
    "zoomout",
]

#: Valid refinement names for :func:`correspondence.match`.
REFINEMENTS = ("zoomout", "bijective", "icp", "none")


class Refined(NamedTuple):
    """A refined map."""

    C_ts: np.ndarray
    """``(k_t, k_s)`` functional map."""
    target_to_source: np.ndarray
    """``(n_t,)`` source vertex of every target vertex."""
    source_to_target: np.ndarray | None
    """``(n_s,)`` target vertex of every source vertex, when the method computes it."""


def _schedule(k_start: int, k_final: int, step: int) -> list[int]:
    if step < 1:
        raise InvalidOptionError(f"step must be >= 1, got {step}")
    ks = list(range(k_start + step, k_final + 1, step))
    if not ks or ks[-1] != k_final:
        ks.append(k_final)
    return [k for k in ks if k > k_start] or [k_final]


def spectral_icp(
    C_ts: np.ndarray, source: Spectrum, target: Spectrum, *, n_iter: int = 10
) -> Refined:
    """Orthogonal ICP in the spectral domain (Ovsjanikov et al. 2012), fixed basis size.

    Alternates nearest neighbours in the spectral embedding and the orthogonal Procrustes
    projection of the induced map, ``C ← U Vᵀ`` for ``U Σ Vᵀ = Φ_tᵀ M_t Π Φ_s``.
    """
    k_t, k_s = C_ts.shape
    C = C_ts.copy()
    t2s = fmap_to_pointwise(C, source.evecs, target.evecs)
    for _ in range(n_iter):
        P = pointwise_to_fmap(t2s, source.evecs, target.evecs, target.mass, k_s, k_t)
        U, _, Vt = np.linalg.svd(P, full_matrices=False)
        C = U @ Vt
        new = fmap_to_pointwise(C, source.evecs, target.evecs)
        if np.array_equal(new, t2s):
            break
        t2s = new
    return Refined(C, t2s, None)


def zoomout(
    C_ts: np.ndarray,
    source: Spectrum,
    target: Spectrum,
    *,
    k_final: int | None = None,
    step: int = 5,
    target_subset: np.ndarray | None = None,
    full_result: bool = True,
) -> Refined:
    """ZoomOut (Melzi et al. 2019): grow the basis while alternating map ↔ functional map.

    Args:
        C_ts: ``(k0, k0)`` initial map (square).
        source: source spectrum with at least ``k_final`` pairs.
        target: target spectrum.
        k_final: final basis size (default: all available eigenpairs of both).
        step: basis increment per iteration.
        target_subset: optional ``(q,)`` target vertices used for the iterations (the
            functional map is then fitted by least squares on them); a sample of ~1000 vertices
            gives the same map for a third of the nearest-neighbour cost.
        full_result: compute the final ``target_to_source`` on every target vertex (otherwise
            only on the subset).
    """
    k_avail = min(source.evecs.shape[1], target.evecs.shape[1])
    k_final = k_avail if k_final is None else min(k_final, k_avail)
    C = C_ts
    sub = target_subset
    t2s = fmap_to_pointwise(C, source.evecs, target.evecs, target_subset=sub)
    for k in _schedule(C.shape[1], k_final, step):
        if sub is None:
            C = pointwise_to_fmap(t2s, source.evecs, target.evecs, target.mass, k, k)
        else:
            C = subset_pointwise_to_fmap(t2s, sub, source.evecs, target.evecs, target.mass, k, k)
        t2s = fmap_to_pointwise(C, source.evecs, target.evecs, target_subset=sub)
    if sub is not None and full_result:
        t2s = fmap_to_pointwise(C, source.evecs, target.evecs)
    return Refined(C, t2s, None)


def bijective_zoomout(
    C_ts: np.ndarray,
    source: Spectrum,
    target: Spectrum,
    *,
    k_final: int | None = None,
    step: int = 5,
    n_final: int = 2,
    target_subset: np.ndarray | None = None,
    source_subset: np.ndarray | None = None,
) -> Refined:
    """ZoomOut in both directions with a shared, averaged functional map (BCICP spirit).

    Each iteration recovers ``target_to_source`` from ``C_ts`` and ``source_to_target`` from
    ``C_st = C_tsᵀ`` (area-preserving maps are orthonormal), then sets ``C_ts`` to the mean of the
    map induced by the first and the transpose of the map induced by the second. Maps that are
    not bijective induce different ``C`` in the two directions, so their average is pulled
    toward a bijection; on tubes this also stops the cross-section from twisting along the
    length, which one-directional ZoomOut does not (measured on the cable: 0.026 → 0.003).
    ``n_final`` extra iterations run at the final size.

    Args:
        C_ts: ``(k0, k0)`` initial map.
        source: source spectrum.
        target: target spectrum.
        k_final: final basis size (default all available).
        step: basis increment per iteration.
        n_final: iterations at ``k_final``.
        target_subset: optional target vertices used inside the iterations.
        source_subset: optional source vertices used inside the iterations.
    """
    k_avail = min(source.evecs.shape[1], target.evecs.shape[1])
    k_final = k_avail if k_final is None else min(k_final, k_avail)
    C = C_ts
    ks = _schedule(C.shape[1], k_final, step) + [k_final] * n_final
    ts, ss = target_subset, source_subset

    def fit(t2s: np.ndarray, s2t: np.ndarray, k: int) -> np.ndarray:
        if ts is None:
            C_a = pointwise_to_fmap(t2s, source.evecs, target.evecs, target.mass, k, k)
        else:
            C_a = subset_pointwise_to_fmap(t2s, ts, source.evecs, target.evecs, target.mass, k, k)
        if ss is None:
            C_b = pointwise_to_fmap(s2t, target.evecs, source.evecs, source.mass, k, k)
        else:
            C_b = subset_pointwise_to_fmap(s2t, ss, target.evecs, source.evecs, source.mass, k, k)
        return 0.5 * (C_a + C_b.T)

    t2s = fmap_to_pointwise(C, source.evecs, target.evecs, target_subset=ts)
    s2t = fmap_to_pointwise(C.T, target.evecs, source.evecs, target_subset=ss)
    for k in ks:
        C = fit(t2s, s2t, k)
        t2s = fmap_to_pointwise(C, source.evecs, target.evecs, target_subset=ts)
        s2t = fmap_to_pointwise(C.T, target.evecs, source.evecs, target_subset=ss)
    if ts is not None:
        t2s = fmap_to_pointwise(C, source.evecs, target.evecs)
    if ss is not None:
        s2t = fmap_to_pointwise(C.T, target.evecs, source.evecs)
    return Refined(C, t2s, s2t)


def invert_nearest(
    target_to_source: np.ndarray, source: Spectrum, target: Spectrum, C_ts: np.ndarray
) -> np.ndarray:
    """``source_to_target (n_s,)`` from a functional map: nearest ``Φ_s C_tsᵀ`` row in ``Φ_t``."""
    k_t, k_s = C_ts.shape
    return nearest_neighbors(source.evecs[:, :k_s] @ C_ts.T, target.evecs[:, :k_t])
