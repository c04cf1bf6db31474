"""Rigid fits against a surface: a region's self-symmetries, and the point-to-plane refinement
of a region's fit on the target surface.

World frame, metres (``docs/conventions.md``).
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation

from correspondence.symmetry import kabsch as _kabsch_rt
from fmgrasp_env.frames import transform_points
from fmgrasp_env.transfer.rigid import fit_weights

__all__ = ["refine_region_fit", "region_symmetries"]


def region_symmetries(
    P: np.ndarray,
    normals: np.ndarray,
    *,
    step: float = np.deg2rad(30.0),
    min_angle: float = np.deg2rad(30.0),
    min_normal_agreement: float = 0.95,
    n_points: int = 300,
    iterations: int = 12,
    seed: int = 0,
) -> list[np.ndarray]:
    """Rigid self-maps of a surface patch: the turns that lay it onto itself, as ``(4, 4)``.

    A region such as a three-spoked hand-wheel is laid onto itself by a turn of 120°; its own
    matches cannot tell those turns apart. Rotations by multiples of ``step`` about each of its
    principal axes through its centroid are each refined by point-to-point ICP of ``P`` onto
    itself. A refined turn of at least ``min_angle`` is a symmetry when the moved points lie on
    the patch (point-to-plane RMS under half the median vertex spacing) with their normals
    (mean cosine at least ``min_normal_agreement``).

    Args:
        P: ``(k, 3)`` points, m.
        normals: ``(k, 3)`` their unit normals.
        step: angle between the starting turns, rad.
        min_angle: smallest turn that counts as a symmetry, rad.
        min_normal_agreement: see above.
        n_points: ICP runs on a random subset of this size.
        iterations: ICP iterations per start.
        seed: subset seed.
    """
    P = np.asarray(P, dtype=float)
    N = np.asarray(normals, dtype=float)
    if len(P) < 10:
        return []
    c = P.mean(axis=0)
    P = P - c
    tree = cKDTree(P)
    spacing = float(np.median(tree.query(P, k=2)[0][:, 1]))
    sub = np.random.default_rng(seed).choice(len(P), min(n_points, len(P)), replace=False)
    Ps, Ns = P[sub], N[sub]
    axes = np.linalg.eigh(np.cov(P.T))[1].T
    found: list[np.ndarray] = []
    for axis in axes:
        for angle in np.arange(step, 2 * np.pi - 1e-9, step):
            R = Rotation.from_rotvec(angle * axis).as_matrix()
            t = np.zeros(3)
            for _ in range(iterations):
                R, t = _kabsch_rt(Ps, P[tree.query(Ps @ R.T + t)[1]])
            turned = np.arccos(np.clip(0.5 * (np.trace(R) - 1.0), -1.0, 1.0))
            if turned < min_angle or any(np.linalg.norm(R - F[:3, :3]) < 0.2 for F in found):
                continue
            moved = Ps @ R.T + t
            j = tree.query(moved)[1]
            plane = np.einsum("ij,ij->i", moved - P[j], N[j])
            agree = float(np.einsum("ij,ij->i", Ns @ R.T, N[j]).mean())
            if np.sqrt((plane**2).mean()) > 0.5 * spacing or agree < min_normal_agreement:
                continue
            F = np.eye(4)
            F[:3, :3] = R
            F[:3, 3] = t + c - R @ c  # back to the original frame
            found.append(F)
    return found


def refine_region_fit(
    T: np.ndarray,
    P: np.ndarray,
    normals_P: np.ndarray,
    target_vertices: np.ndarray,
    target_normals: np.ndarray,
    matches: np.ndarray,
    threshold: float,
    *,
    max_distance: float = 0.01,
    min_normal_agreement: float = 0.5,
    degenerate: float = 0.01,
    iterations: int = 30,
    fixed_axis: np.ndarray | None = None,
) -> tuple[np.ndarray, int]:
    """Point-to-plane ICP of the fitted region onto the target surface, kept off its slides.

    The matches place a region only to within their own error; the target surface places it
    much better wherever its shape pins the pose. Along a direction it does not pin (a straight
    handle or a tube slides along itself), the matches keep their say: each step solves the
    point-to-plane system in the directions whose eigenvalue (rotations scaled by the region's
    RMS radius) is at least ``degenerate`` times the largest, and the Tukey-weighted match
    residual in the rest.

    Args:
        T: ``(4, 4)`` starting fit (source world -> target world).
        P: ``(k, 3)`` region points; ``normals_P`` their unit normals.
        target_vertices, target_normals: ``(n, 3)`` the target surface's vertices and normals.
        matches: ``(k, 3)`` the region's matches on the target.
        threshold: inlier distance of the matches under ``T`` (Tukey weights), m.
        max_distance: pairs further apart than this are not used, m.
        min_normal_agreement: nor pairs whose normals' cosine is below this.
        degenerate: eigenvalue ratio below which a direction is left to the matches.
        iterations: ICP iterations.
        fixed_axis: ``(3,)`` source-frame axis about which ``T``'s rotation is kept: the roll of
            a slender region taken from a prior, which a nearly round surface would otherwise
            turn freely.

    Returns:
        The refined transform and the number of directions left to the matches at the last
        step (-1 when too few pairs were found and ``T`` is returned unchanged).
    """
    P = np.asarray(P, dtype=float)
    tree = cKDTree(target_vertices)
    rho = float(np.sqrt(((P - P.mean(axis=0)) ** 2).sum(axis=1).mean()))
    D = np.diag([1.0 / max(rho, 1e-6)] * 3 + [1.0] * 3)  # rotations as displacements, m
    w = fit_weights(T, P, matches, threshold)
    w = w / w.sum() if w.sum() > 1e-9 else np.full(len(P), 1.0 / len(P))
    n_degenerate = -1
    for _ in range(iterations):
        X = transform_points(T, P)
        d, j = tree.query(X)
        ok = (d < max_distance) & (
            np.einsum("ij,ij->i", normals_P @ T[:3, :3].T, target_normals[j]) > min_normal_agreement
        )
        if ok.sum() < 6:
            break
        c = X.mean(axis=0)
        p, n = X[ok] - c, target_normals[j[ok]]
        B = _step_basis(T, fixed_axis)
        A = np.hstack([np.cross(p, n), n]) @ D @ B
        b = np.einsum("ij,ij->i", target_vertices[j[ok]] - X[ok], n)
        H, g = A.T @ A / len(A), A.T @ b / len(A)
        lam, U = np.linalg.eigh(H)
        pinned = lam > degenerate * lam[-1]
        step = U[:, pinned] @ ((U[:, pinned].T @ g) / lam[pinned])
        n_degenerate = int((~pinned).sum())
        if n_degenerate:
            free = U[:, ~pinned]
            step = step + free @ (free.T @ _match_step(X - c, matches - X, w, D, B))
        x = D @ B @ step
        dT = np.eye(4)
        dT[:3, :3] = Rotation.from_rotvec(x[:3]).as_matrix()
        dT[:3, 3] = x[3:] + c - dT[:3, :3] @ c
        T = dT @ T
        if np.linalg.norm(step) < 1e-7:
            break
    return T, n_degenerate


def _step_basis(T: np.ndarray, fixed_axis: np.ndarray | None) -> np.ndarray:
    """``(6, 6)`` or ``(6, 5)`` basis of the ICP step: all of it, or the complement of the roll
    about the region's current long axis when that roll is fixed."""
    if fixed_axis is None:
        return np.eye(6)
    roll = np.r_[T[:3, :3] @ fixed_axis, np.zeros(3)]
    return np.linalg.svd(np.eye(6) - np.outer(roll, roll) / (roll @ roll))[0][:, :5]


def _match_step(
    q: np.ndarray, residual: np.ndarray, w: np.ndarray, D: np.ndarray, B: np.ndarray
) -> np.ndarray:
    """The matches' weighted least-squares step in the basis ``D B``: x = (ω, t) with
    q + ω × q + t ≈ q + residual.

    Args:
        q: ``(k, 3)`` region points about their centroid.
        residual: ``(k, 3)`` matches minus the points.
        w: ``(k,)`` normalised Tukey weights of the matches.
        D: ``(6, 6)`` scaling of rotations to displacements; B: ``(6, b)`` the step basis.
    """
    J = np.zeros((len(q), 3, 6))
    J[:, :, :3] = -np.cross(q[:, :, None], np.eye(3)[None], axis=1)  # -[q]x
    J[:, :, 3:] = np.eye(3)
    Jd = J @ D @ B
    Hm = np.einsum("k,kij,kil->jl", w, Jd, Jd)
    gm = np.einsum("k,kij,ki->j", w, Jd, residual)
    return np.linalg.lstsq(Hm, gm, rcond=None)[0]
