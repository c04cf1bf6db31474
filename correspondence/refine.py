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
    nearest_both_ways,
    nearest_neighbors,
    pointwise_to_fmap,
    subset_pointwise_to_fmap,
)

__all__ = [
    "REFINEMENTS",
    "Refined",
    "grow_bijective",
    "polish_bijective",
    "polish_sizes",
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
    source_subset: np.ndarray | None = None,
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
        source_subset: optional source vertices the iterations may land on (all by default);
            with ``full_result`` the final map still lands on every source vertex.
        full_result: compute the final ``target_to_source`` on every target vertex (otherwise
            only on the subset).
    """
    k_avail = min(source.evecs.shape[1], target.evecs.shape[1])
    k_final = k_avail if k_final is None else min(k_final, k_avail)
    C = C_ts
    sub = target_subset
    land = source_subset
    Phi_s = source.evecs if land is None else source.evecs[land]

    def nearest(Cm: np.ndarray) -> np.ndarray:
        idx = fmap_to_pointwise(Cm, Phi_s, target.evecs, target_subset=sub)
        return idx if land is None else land[idx]

    t2s = nearest(C)
    for k in _schedule(C.shape[1], k_final, step):
        if sub is None:
            C = pointwise_to_fmap(t2s, source.evecs, target.evecs, target.mass, k, k)
        else:
            C = subset_pointwise_to_fmap(t2s, sub, source.evecs, target.evecs, target.mass, k, k)
        t2s = nearest(C)
    if full_result and (sub is not None or land is not None):
        t2s = fmap_to_pointwise(C, source.evecs, target.evecs)
    return Refined(C, t2s, None)


class _Sampled(NamedTuple):
    """One shape's vertices used by an iteration, with what every iteration reuses."""

    rows: np.ndarray
    """``(q,)`` vertex ids."""
    basis: np.ndarray
    """``(q, K)`` eigenfunctions on them."""
    weighted: np.ndarray
    """``(q, K)`` the same times the vertices' mass."""
    gram: np.ndarray | None
    """``(K, K)`` ``weightedᵀ basis``; None on every vertex (``Φᵀ M Φ = I``)."""


def _sampled(spec: Spectrum, rows: np.ndarray | None) -> _Sampled:
    if rows is None:
        return _Sampled(
            np.arange(len(spec.mass)), spec.evecs, spec.mass[:, None] * spec.evecs, None
        )
    rows = np.asarray(rows)
    basis = spec.evecs[rows]
    weighted = spec.mass[rows, None] * basis
    return _Sampled(rows, basis, weighted, weighted.T @ basis)


def _fit(side: _Sampled, matches: np.ndarray, evecs_other: np.ndarray, k: int) -> np.ndarray:
    """``C`` from this side to the other fitted to ``matches`` (least squares on ``side``)."""
    rhs = side.weighted[:, :k].T @ evecs_other[matches, :k]
    return rhs if side.gram is None else np.linalg.solve(side.gram[:k, :k], rhs)


def _land(C_from: np.ndarray, queries: _Sampled, database: _Sampled) -> np.ndarray:
    """Vertex of ``database`` nearest each ``queries`` vertex under ``C_from (k_db, k_q)``."""
    k_db, k_q = C_from.shape
    idx = nearest_neighbors(queries.basis[:, :k_q] @ C_from.T, database.basis[:, :k_db])
    return database.rows[idx]


def _land_both(
    C_ts: np.ndarray, target: _Sampled, source: _Sampled
) -> tuple[np.ndarray, np.ndarray]:
    """``(target_to_source, source_to_target)`` of ``C_ts (k_t, k_s)`` between the two vertex
    sets, both from one matrix product (:func:`nearest_both_ways`); the same matches as
    ``_land(C_ts.T, target, source)`` and ``_land(C_ts, source, target)``."""
    k_t, k_s = C_ts.shape
    forward, backward = nearest_both_ways(
        target.basis[:, :k_t] @ C_ts, source.basis[:, :k_s], target.basis[:, :k_t]
    )
    return source.rows[forward], target.rows[backward]


def grow_bijective(
    C_ts: np.ndarray,
    source: Spectrum,
    target: Spectrum,
    *,
    k_final: int | None = None,
    step: int = 5,
    n_final: int = 0,
    target_subset: np.ndarray | None = None,
    source_subset: np.ndarray | None = None,
    sample_to_sample: bool = False,
) -> np.ndarray:
    """ZoomOut in both directions with a shared, averaged functional map (BCICP spirit).

    Each iteration recovers ``target_to_source`` from ``C_ts`` and ``source_to_target`` from
    ``C_st = C_tsᵀ`` (area-preserving maps are orthonormal), then sets ``C_ts`` to the mean of the
    map induced by the first and the transpose of the map induced by the second. Maps that are
    not bijective induce different ``C`` in the two directions, so their average is pulled
    toward a bijection; on tubes this also stops the cross-section from twisting along the
    length, which one-directional ZoomOut does not (measured on the cable: 0.026 → 0.003).

    Two phases on the subsets: growth from ``k0`` to ``k_final`` by ``step``, then ``n_final``
    iterations at ``k_final``. Returns only the functional map, so several starts can be
    compared before paying for maps on every vertex; :func:`polish_bijective` makes those.

    Args:
        C_ts: ``(k0, k0)`` initial map.
        source: source spectrum.
        target: target spectrum.
        k_final: final basis size (default all available).
        step: basis increment per iteration.
        n_final: extra iterations at ``k_final`` on the subsets, landing on every vertex
            (the default 0 stops at the last growth step: before the polish of
            :func:`polish_bijective`, two such iterations changed no error on the dev pairs
            beyond run-to-run noise and cost 0.08 s per pair, ``docs/decisions.md``).
        target_subset: optional target vertices used inside the iterations.
        source_subset: optional source vertices used inside the iterations.
        sample_to_sample: with both subsets, the growth phase matches samples to the other
            side's samples only (a third of the nearest-neighbour work at 1000 of 3000).

    Returns:
        ``C_ts (k_final, k_final)``.
    """
    k_avail = min(source.evecs.shape[1], target.evecs.shape[1])
    k_final = k_avail if k_final is None else min(k_final, k_avail)
    C = C_ts
    growth = _schedule(C.shape[1], k_final, step) if C.shape[1] < k_final else []
    all_t, all_s = _sampled(target, None), _sampled(source, None)
    sub_t, sub_s = _sampled(target, target_subset), _sampled(source, source_subset)
    s2s = sample_to_sample and target_subset is not None and source_subset is not None
    phases = [s2s] * len(growth) + [False] * n_final
    ks = growth + [k_final] * n_final
    whole = target_subset is None and source_subset is None

    def land(C: np.ndarray, samples: bool) -> tuple[np.ndarray, np.ndarray]:
        if samples or whole:  # the two directions search mirrored sets: one product
            return _land_both(C, sub_t, sub_s)
        return _land(C.T, sub_t, all_s), _land(C, sub_s, all_t)

    t2s, s2t = land(C, bool(phases) and phases[0])
    for k, samples in zip(ks, phases, strict=True):
        C = 0.5 * (_fit(sub_t, t2s, source.evecs, k) + _fit(sub_s, s2t, target.evecs, k).T)
        t2s, s2t = land(C, samples)
    return C


def polish_sizes(k_from: int, k_final: int, n_iter: int) -> list[int]:
    """Basis sizes of :func:`polish_bijective`'s iterations: ``n_iter`` equal steps from
    ``k_from`` to ``k_final`` (both included), or ``[k_final]`` for one iteration."""
    if n_iter <= 0:
        return []
    if n_iter == 1 or k_from >= k_final:
        return [k_final] * n_iter
    return np.rint(np.linspace(k_from, k_final, n_iter)).astype(int).tolist()


def polish_bijective(
    C_ts: np.ndarray,
    source: Spectrum,
    target: Spectrum,
    *,
    n_iter: int = 2,
    k_from: int | None = None,
    k_final: int | None = None,
) -> Refined:
    """Maps of ``C_ts`` on every vertex, then ``n_iter`` bijective ZoomOut iterations on every
    vertex of both shapes, growing the basis from ``k_from`` to ``k_final`` (both default to
    ``C_ts``'s size: every iteration at that size).

    Subsampled iterations fit ``C`` on ~1000 vertices per side; only fits on every vertex let
    the maps become exact where the shapes allow it (a re-ordered copy). Starting below the
    subsampled map's size drops its highest coefficients, where the samples' quantisation sits,
    and lets the fits on every vertex rebuild them.
    """
    C = C_ts
    if k_final is None:
        k_final = C.shape[1]
    k_final = min(k_final, source.evecs.shape[1], target.evecs.shape[1])
    k_from = k_final if k_from is None else k_from
    all_t, all_s = _sampled(target, None), _sampled(source, None)
    t2s, s2t = _land_both(C, all_t, all_s)
    for k in polish_sizes(k_from, k_final, n_iter):
        C = 0.5 * (_fit(all_t, t2s, source.evecs, k) + _fit(all_s, s2t, target.evecs, k).T)
        t2s, s2t = _land_both(C, all_t, all_s)
    return Refined(C, t2s, s2t)


def invert_nearest(
    target_to_source: np.ndarray, source: Spectrum, target: Spectrum, C_ts: np.ndarray
) -> np.ndarray:
    """``source_to_target (n_s,)`` from a functional map: nearest ``Φ_s C_tsᵀ`` row in ``Φ_t``."""
    k_t, k_s = C_ts.shape
    return nearest_neighbors(source.evecs[:, :k_s] @ C_ts.T, target.evecs[:, :k_t])
