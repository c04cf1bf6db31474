"""Planar bending of a rod-like template along its rest centreline (the x axis).

Each vertex carries an arc-length coordinate ``s`` on the rest centreline and an offset
``(x - s, y, z)`` in the rest frame. A curvature profile ``kappa(s)`` (1/m) defines a planar
centreline by integration; the vertex moves with the centreline's Frenet frame at ``s``. Arc
length along the centreline is preserved exactly, so the map is isometric up to the ratio of the
rod radius to the bend radius.
"""

from __future__ import annotations

from abc import abstractmethod

import numpy as np

from fmgrasp_env.assets.families.base import Family, Template

__all__ = ["BentRod", "bend", "centreline", "ring_tube_faces", "self_clearance"]


def centreline(kappa: np.ndarray, length: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Integrate a sampled curvature profile.

    Args:
        kappa: ``(k,)`` curvature at ``k`` uniform samples of ``[0, length]``, 1/m.
        length: rod length, m.

    Returns:
        ``s (k,)``, heading ``theta (k,)`` rad and positions ``c (k, 2)`` m, with c(0) = 0 and
        theta(0) = 0.
    """
    s = np.linspace(0.0, length, len(kappa))
    ds = np.diff(s)
    theta = np.concatenate([[0.0], np.cumsum(0.5 * (kappa[1:] + kappa[:-1]) * ds)])
    # Midpoint rule on the heading keeps |c'| = 1 to second order.
    mid = 0.5 * (theta[1:] + theta[:-1])
    steps = np.stack([np.cos(mid), np.sin(mid)], axis=1) * ds[:, None]
    c = np.concatenate([[[0.0, 0.0]], np.cumsum(steps, axis=0)])
    return s, theta, c


def bend(arc: np.ndarray, offsets: np.ndarray, kappa: np.ndarray, length: float) -> np.ndarray:
    """Deformed positions ``(n, 3)`` of vertices with arc length ``arc (n,)`` and rest
    ``offsets (n, 3)`` (along the centreline, sideways, up) under curvature ``kappa``."""
    s, theta, c = centreline(kappa, length)
    th = np.interp(arc, s, theta)
    cx = np.interp(arc, s, c[:, 0])
    cy = np.interp(arc, s, c[:, 1])
    t = np.stack([np.cos(th), np.sin(th)], axis=1)
    nrm = np.stack([-np.sin(th), np.cos(th)], axis=1)
    xy = np.stack([cx, cy], axis=1) + offsets[:, :1] * t + offsets[:, 1:2] * nrm
    return np.concatenate([xy, offsets[:, 2:3]], axis=1)


def self_clearance(kappa: np.ndarray, length: float, skip: float) -> float:
    """Smallest distance (m) between centreline points more than ``skip`` m apart in arc length."""
    s, _, c = centreline(kappa, length)
    step = max(1, len(s) // 400)
    s, c = s[::step], c[::step]
    d = np.linalg.norm(c[:, None] - c[None], axis=2)
    far = np.abs(s[:, None] - s[None]) > skip
    return float(d[far].min()) if far.any() else float("inf")


def ring_tube_faces(n_rings: int, ring_points: int) -> list[list[int]]:
    """CCW faces of a closed tube of ``n_rings`` rings of ``ring_points`` vertices (ring-major),
    capped by two poles that follow the rings (ids ``n_rings * ring_points`` and ``+ 1``).

    Odd rings are taken as rotated half a step forward, so the diagonals alternate.
    """
    m = ring_points
    faces = []
    for i in range(n_rings - 1):
        for j in range(m):
            j1 = (j + 1) % m
            v00, v01 = i * m + j, i * m + j1
            v10, v11 = (i + 1) * m + j, (i + 1) * m + j1
            if i % 2 == 0:  # ring i+1 is rotated by half a step forward
                faces += [[v00, v01, v10], [v01, v11, v10]]
            else:
                faces += [[v00, v11, v10], [v00, v01, v11]]
    front_pole, back_pole, last = n_rings * m, n_rings * m + 1, (n_rings - 1) * m
    for j in range(m):
        j1 = (j + 1) % m
        faces.append([front_pole, j1, j])
        faces.append([back_pole, last + j, last + j1])
    return faces


class BentRod(Family):
    """A rod family bent along its centreline; parameters are the curvature (1/m) at
    ``n_ctrl`` control points, and the magnitude is the total absolute turning over
    ``max_turning``.

    Subclasses set the rod's ``length`` (m), ``n_kappa`` (centreline samples),
    ``clear_skip`` / ``clear_distance`` (m: parts further apart than ``clear_skip`` along the
    rod must stay ``clear_distance`` apart) and implement :meth:`kappa` and :meth:`designs`.
    The template's rig holds ``arc`` and ``offsets`` for :func:`bend`.
    """

    length: float
    n_kappa: int
    n_ctrl: int = 8
    max_turning: float  # rad, total absolute turning at magnitude 1
    clear_skip: float
    clear_distance: float

    @abstractmethod
    def kappa(self, params: np.ndarray) -> np.ndarray:
        """Curvature profile ``(n_kappa,)`` 1/m of the parameters."""

    @abstractmethod
    def designs(self, u: np.ndarray) -> dict[int, np.ndarray]:
        """The named configurations' parameters at control positions ``u`` in [0, 1]."""

    def deform(self, template: Template, params: np.ndarray) -> np.ndarray:
        return bend(template.rig["arc"], template.rig["offsets"], self.kappa(params), self.length)

    def _turning(self, params: np.ndarray) -> float:
        return float(np.abs(self.kappa(params)).sum() * self.length / (self.n_kappa - 1))

    def magnitude(self, params: np.ndarray) -> float:
        return float(min(1.0, self._turning(params) / self.max_turning))

    def config_params(self, config: int, rng: np.random.Generator | None) -> np.ndarray:
        n = self.n_ctrl
        designs = self.designs(np.linspace(0, 1, n))
        if config not in designs:
            raise ValueError(f"config must be 1..4, got {config}")
        jitter = 1.0 + 0.03 * rng.standard_normal(n) if rng is not None else 1.0
        return designs[config] * jitter

    def clear(self, params: np.ndarray) -> bool:
        """Whether the bent rod keeps clear of itself (see the class docstring)."""
        clearance = self_clearance(self.kappa(params), self.length, skip=self.clear_skip)
        return clearance > self.clear_distance

    def sample_params(self, magnitude: float, rng: np.random.Generator) -> np.ndarray:
        target = magnitude * self.max_turning
        if target == 0:
            return np.zeros(self.n_ctrl)
        for _ in range(200):
            shape = rng.choice([-1.0, 1.0]) * rng.uniform(0.3, 1.0)
            shape = shape + rng.standard_normal(self.n_ctrl) * rng.uniform(0.0, 1.0)
            lo, hi = 0.0, 200.0  # bisection on the scale: clipping makes the turning non-linear
            for _ in range(40):
                mid = 0.5 * (lo + hi)
                lo, hi = (mid, hi) if self._turning(mid * shape) < target else (lo, mid)
            params = hi * shape
            if abs(self._turning(params) - target) < 0.02 * self.max_turning and self.clear(params):
                return params
        raise RuntimeError(f"no self-avoiding {self.name} shape found for magnitude {magnitude}")
