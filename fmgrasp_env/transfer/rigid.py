"""Rigid fits of matched point sets: Kabsch, Tukey weights, a RANSAC + IRLS robust fit, and the
roll of a slender region taken from a prior rotation.

World frame, metres; transforms are 4×4 ``T_target_source`` (``docs/conventions.md``).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from correspondence.symmetry import kabsch as _kabsch_rt
from correspondence.symmetry import yaw_kabsch as _yaw_kabsch_rt
from fmgrasp_env.errors import EmptyRegionError, InvalidParameterError
from fmgrasp_env.frames import rot_z, transform_points

__all__ = [
    "SLENDER_RATIO",
    "RigidFit",
    "default_threshold",
    "fit_weights",
    "kabsch",
    "long_axis",
    "refit_statistics",
    "robust_rigid_transform",
    "roll_from_prior",
    "tukey_weights",
    "yaw_fit",
    "yaw_rotation",
]

#: A point set is slender when the variance across its long axis is below this share of the
#: variance along it (a plug or a tool handle: about 0.2; a hand-wheel or a limb: well above).
SLENDER_RATIO = 0.25


def kabsch(P: np.ndarray, Q: np.ndarray, weights: np.ndarray | None = None) -> np.ndarray:
    """Rigid ``T (4, 4)`` minimising Σ w_i ‖R P_i + t − Q_i‖² (no scale, det R = +1).

    The 4×4 form of :func:`correspondence.symmetry.kabsch`.

    Args:
        P: ``(k, 3)`` source points.
        Q: ``(k, 3)`` their matches.
        weights: ``(k,)`` non-negative weights (default uniform).
    """
    R, t = _kabsch_rt(P, Q, weights)
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = t
    return T


def tukey_weights(residuals: np.ndarray, threshold: float) -> np.ndarray:
    """Tukey's biweight ``(1 − (r / c)²)²`` of ``residuals (k,)``, zero beyond ``threshold`` c."""
    return (1 - np.clip(residuals / threshold, 0.0, 1.0) ** 2) ** 2


def fit_weights(T: np.ndarray, P: np.ndarray, Q: np.ndarray, threshold: float) -> np.ndarray:
    """Tukey weights ``(k,)`` of the matches ``P → Q`` under the fit ``T (4, 4)``."""
    return tukey_weights(np.linalg.norm(transform_points(T, P) - Q, axis=1), threshold)


class RigidFit(NamedTuple):
    """A robust rigid fit of matched point sets."""

    T: np.ndarray
    """(4, 4) transform from source to target, world frame."""
    inliers: np.ndarray
    """(k,) bool: matches within the inlier threshold after refinement."""
    rms: float
    """RMS residual of the inliers, m."""
    threshold: float
    """Inlier threshold used, m."""


def default_threshold(P: np.ndarray, share: float = 0.15, floor: float = 0.003) -> float:
    """Inlier distance for matches of ``P (k, 3)``: ``share`` of its RMS radius, at least ``floor`` m."""
    radius = np.sqrt(((P - P.mean(axis=0)) ** 2).sum(axis=1).mean())
    return max(floor, share * radius)


def _fit_of(T: np.ndarray, P: np.ndarray, Q: np.ndarray, threshold: float) -> RigidFit:
    r = np.linalg.norm(transform_points(T, P) - Q, axis=1)
    inl = r < threshold
    rms = float(np.sqrt((r[inl] ** 2).mean())) if inl.any() else float("inf")
    return RigidFit(T, inl, rms, float(threshold))


def robust_rigid_transform(
    P: np.ndarray,
    Q: np.ndarray,
    *,
    threshold: float | None = None,
    n_hypotheses: int = 200,
    refine_iters: int = 10,
    prior_rotation: np.ndarray | None = None,
    slender: float = SLENDER_RATIO,
    seed: int = 0,
) -> RigidFit:
    """Rigid transform of matched points that tolerates a large fraction of wrong matches.

    RANSAC over minimal 3-point samples scored by inlier count (a wrong match from a flipped or
    drifting correspondence is an outlier of any size, so least squares alone would be dragged
    off), then iteratively reweighted Kabsch with Tukey's biweight at the inlier threshold.
    Breakdown is well beyond 50 % outliers when the inliers are consistent.

    Args:
        P: ``(k, 3)`` source points (k >= 3).
        Q: ``(k, 3)`` matches.
        threshold: inlier distance, m; default :func:`default_threshold`.
        n_hypotheses: RANSAC samples.
        refine_iters: IRLS iterations.
        prior_rotation: ``(3, 3)``: when given, :func:`roll_from_prior` sets the roll of a
            slender ``P`` about its long axis from it (its own matches leave that roll open).
        slender: see :func:`long_axis`.
        seed: RANSAC sampling seed.

    Raises:
        EmptyRegionError: fewer than 3 points, or ``P`` and ``Q`` of different lengths.
    """
    P = np.asarray(P, dtype=float)
    Q = np.asarray(Q, dtype=float)
    if len(P) < 3 or len(P) != len(Q):
        raise EmptyRegionError(f"need at least 3 matched points, got {len(P)} and {len(Q)}")
    if threshold is None:
        threshold = default_threshold(P)
    rng = np.random.default_rng(seed)
    best_T, best_count = kabsch(P, Q), -1
    for _ in range(n_hypotheses):
        idx = rng.choice(len(P), 3, replace=False)
        a = P[idx]
        if np.linalg.norm(np.cross(a[1] - a[0], a[2] - a[0])) < 1e-8:
            continue
        T = kabsch(a, Q[idx])
        count = int((np.linalg.norm(transform_points(T, P) - Q, axis=1) < threshold).sum())
        if count > best_count:
            best_T, best_count = T, count
    T = best_T
    for _ in range(refine_iters):
        w = fit_weights(T, P, Q, threshold)
        if w.sum() < 1e-9:
            break
        T = kabsch(P, Q, w)
    if prior_rotation is not None:
        T = roll_from_prior(T, P, Q, threshold, np.asarray(prior_rotation), slender)
    return _fit_of(T, P, Q, threshold)


def long_axis(P: np.ndarray, slender: float = SLENDER_RATIO) -> np.ndarray | None:
    """Unit long axis of a slender point set ``P (k, 3)``, or None when it is not slender.

    Slender: the variance across the long axis is below ``slender`` times the variance along it.
    """
    evals, evecs = np.linalg.eigh(np.cov(np.asarray(P, dtype=float).T))
    return evecs[:, 2] if evals[0] + evals[1] < slender * evals[2] else None


def roll_from_prior(
    T: np.ndarray,
    P: np.ndarray,
    Q: np.ndarray,
    threshold: float,
    R0: np.ndarray,
    slender: float = SLENDER_RATIO,
) -> np.ndarray:
    """Keep ``T``'s image of the long axis of a slender ``P``, take the roll about it from ``R0``.

    A slender region whose matches scatter by about its own diameter leaves its roll about its
    long axis to chance; the prior ``R0 (3, 3)`` settles it. The translation is refit to the
    Tukey-weighted matches. ``T`` is returned unchanged when ``P`` is not slender.
    """
    e = long_axis(P, slender)
    if e is None:
        return T
    w = fit_weights(T, P, Q, threshold)
    if w.sum() < 1e-9:
        w = np.ones(len(P))
    w = w / w.sum()
    cp = w @ P
    a, b = R0 @ e, T[:3, :3] @ e
    # The smallest rotation taking the prior's long axis onto the fitted one.
    v, c = np.cross(a, b), float(a @ b)
    K = np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])
    align = np.eye(3) + K + K @ K / (1.0 + c) if c > -1 + 1e-9 else T[:3, :3] @ R0.T
    out = np.eye(4)
    out[:3, :3] = align @ R0
    out[:3, 3] = w @ Q - out[:3, :3] @ cp
    return out


def refit_statistics(T: np.ndarray, P: np.ndarray, Q: np.ndarray, threshold: float) -> RigidFit:
    """The :class:`RigidFit` of ``T`` on the matches ``P → Q`` at ``threshold`` (inliers, RMS)."""
    return _fit_of(T, np.asarray(P, dtype=float), np.asarray(Q, dtype=float), threshold)


def yaw_fit(P: np.ndarray, Q: np.ndarray, weights: np.ndarray | None = None) -> np.ndarray:
    """Rigid ``T (4, 4)`` turning only about world z: Σ w_i ‖R_z P_i + t − Q_i‖² minimised.

    The 4×4 form of :func:`correspondence.symmetry.yaw_kabsch` (points that coincide in xy
    leave the yaw undetermined; it is then 0).

    Args:
        P: ``(k, 3)`` source points.
        Q: ``(k, 3)`` their matches.
        weights: ``(k,)`` non-negative weights, not all zero (default uniform).

    Raises:
        InvalidParameterError: weights that sum to zero or less.
    """
    P, Q = np.asarray(P, dtype=np.float64), np.asarray(Q, dtype=np.float64)
    w = np.ones(len(P)) if weights is None else np.asarray(weights, dtype=np.float64)
    if not w.sum() > 0.0:
        raise InvalidParameterError("yaw_fit needs weights with a positive sum")
    R, t = _yaw_kabsch_rt(P, Q, w)
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = t
    return T


def yaw_rotation(R: np.ndarray) -> np.ndarray:
    """The rotation about world z closest in yaw to ``R (3, 3)`` (its tilt dropped)."""
    return rot_z(float(np.arctan2(R[1, 0] - R[0, 1], R[0, 0] + R[1, 1])))
