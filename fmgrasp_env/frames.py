"""Poses and points in the frames of ``docs/conventions.md`` (4×4 ``T_<to>_<from>``)."""

from __future__ import annotations

import numpy as np

__all__ = ["rot_z", "transform_points"]


def transform_points(T: np.ndarray, points: np.ndarray) -> np.ndarray:
    """``points (k, 3)`` mapped by the 4×4 pose ``T``: ``R p + t`` for each row."""
    return points @ T[:3, :3].T + T[:3, 3]


def rot_z(angle: float) -> np.ndarray:
    """``(3, 3)`` rotation by ``angle`` (rad) about z."""
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
