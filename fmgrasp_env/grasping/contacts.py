"""Where a parallel-jaw grasp touches a surface: pad ray casts and gripper box counts.

Used on the source (the planner's pad patches must stay inside the region) and on the target
(the transfer's contact error and collision term). World frame, metres; the tool frame is the
one of ``docs/conventions.md`` (z approach, y closing).
"""

from __future__ import annotations

import numpy as np

from fmgrasp_env.sim.gripper import PG70, GripperGeometry

__all__ = [
    "count_in_boxes",
    "face_centres",
    "finger_contacts",
    "pad_patches",
    "points_in_gripper",
]


def face_centres(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """``(m, 3)`` centroid of each triangle, m."""
    return vertices[faces].mean(axis=1)


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``a × b`` over the last axis (3), without ``np.cross``'s axis handling (hot loop)."""
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    b0, b1, b2 = b[..., 0], b[..., 1], b[..., 2]
    return np.stack([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0], axis=-1)


def _ray_hits(
    origins: np.ndarray, direction: np.ndarray, tri: np.ndarray, max_t: float
) -> np.ndarray:
    """Distance along ``direction`` to the first triangle hit for each origin (inf if none).

    Möller–Trumbore with one direction for all rays: every per-ray quantity is an affine
    function of the origin, ``u = o·a - a0`` and so on, so the ``(rays, triangles)`` tables are
    three small matrix products instead of ``(rays, triangles, 3)`` temporaries.
    """
    v0 = tri[:, 0]
    e1 = tri[:, 1] - v0
    e2 = tri[:, 2] - v0
    pvec = _cross(np.broadcast_to(direction, e2.shape), e2)  # (m, 3)
    det = np.einsum("ij,ij->i", e1, pvec)
    ok = np.abs(det) > 1e-14
    inv = np.where(ok, 1.0 / np.where(ok, det, 1.0), 0.0)
    # u = (o - v0)·pvec; v = ((o - v0) × e1)·d = (o - v0)·(e1 × d); t = (o - v0)·(e1 × e2).
    a = np.stack([pvec, _cross(e1, np.broadcast_to(direction, e1.shape)), _cross(e1, e2)])
    a *= inv[None, :, None]
    offset = np.einsum("mk,jmk->jm", v0, a)  # (3, m)
    u, v, t = (origins @ a[j].T - offset[j] for j in range(3))
    hit = ok[None] & (u >= 0) & (v >= 0) & (u + v <= 1) & (t >= 0) & (t <= max_t)
    return np.where(hit, t, np.inf).min(axis=1)


def pad_patches(
    vertices: np.ndarray,
    faces: np.ndarray,
    T_world_tool: np.ndarray,
    opening: float,
    *,
    gripper: GripperGeometry = PG70,
    grid: int = 3,
    within: float = 1e-3,
    face_centres: np.ndarray | None = None,
) -> tuple[list[np.ndarray], np.ndarray]:
    """The patch each pad touches when closing from ``opening``: its ray hits near the first.

    Rays start on a ``grid × grid`` lattice over each pad and travel along the closing axis
    toward the other finger; a pad's patch is the hits within ``within`` of its earliest one.
    ``face_centres`` (``(m, 3)``, :func:`face_centres`) saves recomputing them when one surface
    is probed many times.

    Returns:
        ``patches``, two ``(k, 3)`` arrays of world points (−y finger, +y finger; empty when
        the pad hits nothing), and ``travel (2,)``, each finger's closing distance before it
        touches, m (inf: no hit).
    """
    R, p = T_world_tool[:3, :3], T_world_tool[:3, 3]
    half_w = 0.4 * gripper.finger_size[0]
    half_l = 0.4 * gripper.pad_length
    gx, gz = np.meshgrid(np.linspace(-half_w, half_w, grid), np.linspace(-half_l, half_l, grid))
    lattice = np.stack([gx.ravel(), np.zeros(gx.size), gz.ravel()], axis=1)
    # Only triangles near the jaws matter: a hit lies within hypot(travel, half_w, half_l) of
    # the TCP, and a triangle's centre within its circumradius of any of its points (2 cm
    # allowed for that).
    reach = float(np.linalg.norm([0.5 * opening + 0.005, half_w, half_l])) + 0.02
    centres = face_centres if face_centres is not None else vertices[faces].mean(axis=1)
    d = centres - p
    near = np.einsum("ij,ij->i", d, d) < reach * reach
    tri = vertices[faces[near]]
    patches = [np.zeros((0, 3)), np.zeros((0, 3))]
    travel = np.full(2, np.inf)
    if len(tri) == 0:
        return patches, travel
    for j, sign in enumerate((-1.0, 1.0)):
        start_tool = lattice + np.array([0.0, sign * 0.5 * opening, 0.0])
        origins = start_tool @ R.T + p
        direction = -sign * R[:, 1]
        t = _ray_hits(origins, direction, tri, max_t=0.5 * opening + 0.005)
        t_min = float(t.min())
        if np.isfinite(t_min):
            first = t <= t_min + within
            travel[j] = t_min
            patches[j] = origins[first] + t[first, None] * direction
    return patches, travel


def finger_contacts(
    vertices: np.ndarray,
    faces: np.ndarray,
    T_world_tool: np.ndarray,
    opening: float,
    *,
    gripper: GripperGeometry = PG70,
    grid: int = 3,
    face_centres: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Where the two pads would first touch the surface when closing from ``opening``.

    The centroid of each pad's patch (:func:`pad_patches`, hits within 1 mm of the first
    touch): a flat pad touches a patch, not a point. ``face_centres``: see :func:`pad_patches`.

    Returns:
        ``contacts (2, 3)`` (−y finger, +y finger; NaN where the pad hits nothing) and
        ``travel (2,)`` closing distance of each finger before touching, m (inf: no hit).
    """
    patches, travel = pad_patches(
        vertices, faces, T_world_tool, opening, gripper=gripper, grid=grid,
        face_centres=face_centres,
    )  # fmt: skip
    contacts = np.full((2, 3), np.nan)
    for j, patch in enumerate(patches):
        if len(patch):
            contacts[j] = patch.mean(axis=0)
    return contacts, travel


def points_in_gripper(
    points: np.ndarray, T_world_tool: np.ndarray, opening: float, gripper: GripperGeometry = PG70
) -> int:
    """Points inside the palm and finger boxes at ``opening``."""
    local = (points - T_world_tool[:3, 3]) @ T_world_tool[:3, :3]
    return count_in_boxes(local, gripper.boxes(opening))


def count_in_boxes(local: np.ndarray, boxes: list[tuple[np.ndarray, np.ndarray]]) -> int:
    """Tool-frame points inside any of the ``(centre, half_extents)`` boxes, counted per box."""
    return sum(int(np.all(np.abs(local - c) < h, axis=1).sum()) for c, h in boxes)
