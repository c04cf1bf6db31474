"""Rigging helpers shared by the articulated families: soft part weights, limb rotations and
planar bending of a straight limb.

A limb rotates about its pivot; each vertex follows with the limb's weight, and the rotation angle
(not the displaced position) is scaled by that weight, so vertices across a joint bend smoothly
instead of collapsing as in linear blend skinning. A straight limb lying in the table plane bends
with :func:`fmgrasp_env.assets.families.rod.bend` in its own frame.
"""

from __future__ import annotations

import numpy as np

from fmgrasp_env.assets.families import rod
from fmgrasp_env.assets.families.base import rotation_axis_angle

__all__ = ["bend_in_plane", "part_labels", "part_weights", "rotate_limbs"]


def part_labels(distances: np.ndarray) -> np.ndarray:
    """``(n,) int64`` index of the nearest part per vertex from ``distances (n, p)`` (m)."""
    return distances.argmin(axis=1).astype(np.int64)


def part_weights(distances: np.ndarray, blend: float) -> np.ndarray:
    """Softmax weights ``(n, p)`` over parts of the negative signed distances ``(n, p)`` (m).

    A vertex follows the part it lies on and blends only where two parts are within ``blend``
    (m) of each other: across a joint.
    """
    logits = -(distances - distances.min(axis=1, keepdims=True)) / blend
    w = np.exp(logits)
    return w / w.sum(axis=1, keepdims=True)


def rotate_limbs(
    vertices: np.ndarray, weights: np.ndarray, pivots: np.ndarray, rotvecs: np.ndarray
) -> np.ndarray:
    """Displace ``vertices (n, 3)`` by weight-scaled limb rotations.

    Args:
        vertices: rest positions, m.
        weights: ``(n, b)`` weight of each vertex on each limb.
        pivots: ``(b, 3)`` joint centres, m.
        rotvecs: ``(b, 3)`` rotation vector of each limb, rad.

    Returns:
        ``(n, 3)`` positions: the rest position plus each limb's displacement.
    """
    out = vertices.copy()
    for j in range(len(pivots)):
        sel = weights[:, j] > 1e-4
        if not np.any(rotvecs[j]) or not sel.any():
            continue
        R = rotation_axis_angle(weights[sel, j : j + 1] * rotvecs[j][None])
        moved = np.einsum("nij,nj->ni", R, vertices[sel] - pivots[j]) + pivots[j]
        out[sel] += moved - vertices[sel]
    return out


def ranged_magnitude(params: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> float:
    """Largest fraction of its range any parameter reaches (``hi`` above 0, ``-lo`` below), in
    [0, 1]."""
    span = np.where(params >= 0, hi, -lo)
    return float(min(1.0, np.max(np.abs(params) / np.maximum(span, 1e-9))))


def from_range_fractions(
    fractions: np.ndarray, lo: np.ndarray, hi: np.ndarray, rng: np.random.Generator | None
) -> np.ndarray:
    """Parameters from fractions of their ranges (the sign picks ``hi`` or ``lo``), each nonzero
    fraction jittered by 2 % when ``rng`` is given (``dataset build --seed``)."""
    u = np.asarray(fractions, dtype=float)
    if rng is not None:
        u = u + 0.02 * rng.standard_normal(len(u)) * (u != 0)
    return np.where(u >= 0, u * hi, -u * lo)


def bend_in_plane(
    vertices: np.ndarray,
    root: np.ndarray,
    heading: float,
    kappa: np.ndarray,
    length: float,
) -> np.ndarray:
    """Bend a straight limb lying along ``heading`` from ``root`` in the table plane.

    Vertices project onto the limb's axis (arc length clipped to ``[0, length]``) and ride on the
    bent axis as in :func:`~fmgrasp_env.assets.families.rod.bend`; vertices behind the root
    (negative arc length) move rigidly with the axis at the root, which stays put when
    ``kappa`` is zero there.

    Args:
        vertices: ``(n, 3)`` rest positions, m.
        root: ``(2,)`` or ``(3,)`` start of the axis in the table plane, m (z ignored).
        heading: direction of the axis, rad about +z from +x.
        kappa: ``(k,)`` curvature at ``k`` uniform samples of ``[0, length]``, 1/m (positive
            turns left, towards +heading).
        length: axis length, m.

    Returns:
        ``(n, 3)`` bent positions, m.
    """
    c, s = np.cos(heading), np.sin(heading)
    q = vertices[:, :2] - np.asarray(root, dtype=float)[:2]
    u = q[:, 0] * c + q[:, 1] * s
    w = -q[:, 0] * s + q[:, 1] * c
    arc = np.clip(u, 0.0, length)
    local = rod.bend(arc, np.stack([u - arc, w, vertices[:, 2]], axis=1), kappa, length)
    x = local[:, 0] * c - local[:, 1] * s + root[0]
    y = local[:, 0] * s + local[:, 1] * c + root[1]
    return np.stack([x, y, local[:, 2]], axis=1)
