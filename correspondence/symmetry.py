"""Disambiguation of intrinsic self-symmetries.

Purely intrinsic energies cannot tell a map from its composition with a self-symmetry of the
source: a uniform tube swapped end to end, a left/right symmetric body. Reflections are
orientation-reversing and are penalised by the orientation term; orientation-preserving
self-maps are not. For those we generate candidate maps and rank them.

Candidates. A self-symmetry ``S`` of the source acts on eigenfunctions with simple eigenvalues
as ``φ_i ∘ S = ±φ_i``, so ``C_ts D`` with ``D = diag(1, ±1, ±1, ...)`` on the first few
non-constant source eigenfunctions is the functional map of the candidate composed with ``S``.
Every sign pattern of the first ``n_flips`` eigenfunctions is refined briefly with ZoomOut, which
snaps it to the nearest consistent point map (sign patterns that are not symmetries snap to poor
maps and score badly).

Criteria (``FMOptions.symmetry``):

* ``"extrinsic"`` (default): a weak extrinsic prior — both meshes are given in one world frame
  (``docs/conventions.md``: the robot base frame) and a deformation moves surface points less than a
  symmetry flip does, so the candidate with the smallest RMS displacement ``‖x_T(y) − y‖`` wins.
  No rigid alignment is fitted on purpose: a self-symmetry of the source that is also rigid (a
  straight tube turned end over end) leaves every aligned residual unchanged, so an aligned
  criterion could never see it.
* ``"landmarks"``: the smallest mean source distance between the images of the caller's target
  landmarks and their source partners (falls back to ``"extrinsic"`` without landmarks).
* ``"energy"``: the smallest descriptor residual of the point map; intrinsic only, so it cannot
  break a true symmetry, but it rejects sign patterns that are not symmetries.
* ``"upright"``: both shapes rest on a horizontal support (world z up): the smallest RMS
  difference of height above the lowest point between matched vertices, per sqrt(area). It is
  blind to yaw and to where the object stands, and it separates top from bottom.
* ``"yaw"``: both shapes rest on a horizontal support (world z up) at unknown places and
  headings: the smallest RMS residual per sqrt(area) of the matched points after the best
  turn about the vertical and translation (:func:`yaw_residual`). Unlike ``"extrinsic"`` it does
  not assume the two placements agree; unlike ``"upright"`` it sees a swap of two halves
  side by side on the support (an in-plane mirror image is no turn about the vertical). A
  turn about the vertical itself (a straight tube lying end for end) stays invisible to it.
* ``"off"``: no candidates.
"""

from __future__ import annotations

import itertools

import numpy as np

from correspondence.errors import InvalidOptionError
from correspondence.mesh import Mesh

__all__ = [
    "SYMMETRY_CRITERIA",
    "choose_candidate",
    "displacement",
    "heights",
    "kabsch",
    "rigid_residual",
    "sign_flip_candidates",
    "yaw_kabsch",
    "yaw_residual",
]

#: Valid values of ``FMOptions.symmetry``.
SYMMETRY_CRITERIA = ("extrinsic", "landmarks", "energy", "upright", "yaw", "off")


def sign_flip_candidates(C_ts: np.ndarray, evals_s: np.ndarray, n_flips: int) -> list[np.ndarray]:
    """``C_ts D`` for every sign pattern ``D`` of source eigenfunctions ``1..n_flips``.

    The unflipped map comes first. Args: ``C_ts (k_t, k_s)``, source eigenvalues ``(k,)``,
    the number of flipped eigenfunctions. Returns ``2**n_flips`` maps.
    """
    k_s = C_ts.shape[1]
    n_flips = int(min(n_flips, k_s - 1))
    out = []
    for signs in itertools.product((1.0, -1.0), repeat=n_flips):
        d = np.ones(k_s)
        d[1 : 1 + n_flips] = signs
        out.append(C_ts * d[None, :])
    return out


def kabsch(
    P: np.ndarray, Q: np.ndarray, weights: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Rotation ``R (3, 3)`` and translation ``t (3,)`` minimising ``Σ w ‖R p + t − q‖²``."""
    w = np.ones(len(P)) if weights is None else np.asarray(weights, dtype=np.float64)
    w = w / w.sum()
    cp = w @ P
    cq = w @ Q
    H = (P - cp).T @ (w[:, None] * (Q - cq))
    U, _, Vt = np.linalg.svd(H)
    d = np.sign(np.linalg.det(Vt.T @ U.T))
    D = np.diag([1.0, 1.0, d if d != 0 else 1.0])
    R = Vt.T @ D @ U.T
    return R, cq - R @ cp


def yaw_kabsch(
    P: np.ndarray, Q: np.ndarray, weights: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """:func:`kabsch` with the rotation confined to turns about world z: ``R (3, 3)`` and
    ``t (3,)`` minimising ``Σ w ‖R p + t − q‖²`` (closed form: the angle of the weighted
    cross-covariance of the xy parts; the translation takes z as well). Points that coincide
    in xy leave the yaw undetermined; it is then 0."""
    w = np.ones(len(P)) if weights is None else np.asarray(weights, dtype=np.float64)
    w = w / w.sum()
    cp, cq = w @ P, w @ Q
    H = (w[:, None] * (P[:, :2] - cp[:2])).T @ (Q[:, :2] - cq[:2])
    theta = float(np.arctan2(H[0, 1] - H[1, 0], H[0, 0] + H[1, 1]))
    c, s = np.cos(theta), np.sin(theta)
    R = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    return R, cq - R @ cp


def heights(mesh: Mesh) -> np.ndarray:
    """``(n,)`` height of each vertex above the mesh's lowest point, m."""
    return mesh.vertices[:, 2] - mesh.vertices[:, 2].min()


def _matched_points(
    source: Mesh, target: Mesh, target_to_source: np.ndarray, target_ids: np.ndarray | None
) -> tuple[np.ndarray, np.ndarray]:
    """The matched source positions ``(q, 3)`` and their target vertices' ``(q, 3)``."""
    Q = target.vertices if target_ids is None else target.vertices[target_ids]
    return source.vertices[target_to_source], Q


def rigid_residual(
    source: Mesh,
    target: Mesh,
    target_to_source: np.ndarray,
    *,
    target_ids: np.ndarray | None = None,
) -> float:
    """RMS residual of the best rigid fit of matched source points onto the target, / √area.

    Args:
        source: source mesh.
        target: target mesh.
        target_to_source: ``(q,)`` matches of the target vertices ``target_ids``.
        target_ids: ``(q,)`` target vertices (default all).
    """
    P, Q = _matched_points(source, target, target_to_source, target_ids)
    R, t = kabsch(P, Q)
    res = np.mean(np.sum((P @ R.T + t - Q) ** 2, axis=1))
    return float(np.sqrt(res) / np.sqrt(target.area))


def yaw_residual(
    source: Mesh,
    target: Mesh,
    target_to_source: np.ndarray,
    *,
    target_ids: np.ndarray | None = None,
) -> float:
    """RMS residual of the best turn about world z and translation of the matched source
    points onto the target, / √area: :func:`rigid_residual` (same arguments) with the fit
    restricted to rotations about the vertical."""
    P, Q = _matched_points(source, target, target_to_source, target_ids)
    R, t = yaw_kabsch(P, Q)
    res = np.mean(np.sum((P @ R.T + t - Q) ** 2, axis=1))
    return float(np.sqrt(res) / np.sqrt(target.area))


def displacement(
    source: Mesh,
    target: Mesh,
    target_to_source: np.ndarray,
    *,
    target_ids: np.ndarray | None = None,
) -> float:
    """RMS distance between matched source and target positions (same frame), / √area.

    Args:
        source: source mesh.
        target: target mesh.
        target_to_source: ``(q,)`` matches of the target vertices ``target_ids``.
        target_ids: ``(q,)`` target vertices (default all).
    """
    P, Q = _matched_points(source, target, target_to_source, target_ids)
    d2 = np.sum((P - Q) ** 2, axis=1)
    return float(np.sqrt(np.mean(d2)) / np.sqrt(target.area))


def choose_candidate(
    target_to_source: list[np.ndarray],
    source: Mesh,
    target: Mesh,
    *,
    criterion: str = "extrinsic",
    target_ids: np.ndarray | None = None,
    landmarks: tuple[np.ndarray, np.ndarray] | None = None,
    descriptors: tuple[np.ndarray, np.ndarray] | None = None,
) -> tuple[int, list[float]]:
    """Index of the best candidate point map and every candidate's score (lower is better).

    Args:
        target_to_source: candidate maps, each ``(q,)`` for the target vertices ``target_ids``.
        source: source mesh.
        target: target mesh.
        criterion: one of :data:`SYMMETRY_CRITERIA` except ``"off"``.
        target_ids: ``(q,)`` target vertices the candidates cover (default all).
        landmarks: ``(source_ids, target_ids)`` for ``"landmarks"``; the target landmarks must
            be among ``target_ids``.
        descriptors: ``(descr_s (n_s, p), descr_t (n_t, p))`` for ``"energy"``.
    """
    if criterion not in SYMMETRY_CRITERIA or criterion == "off":
        raise InvalidOptionError(
            f"criterion {criterion!r} unknown; valid: {', '.join(SYMMETRY_CRITERIA[:-1])}"
        )
    if criterion == "landmarks" and landmarks is None:
        criterion = "extrinsic"
    if criterion == "energy" and descriptors is None:
        criterion = "extrinsic"
    ids = np.arange(target.n_vertices) if target_ids is None else np.asarray(target_ids)
    if criterion == "upright":
        h_s, h_t = heights(source), heights(target)[ids]
    scores: list[float] = []
    for t2s in target_to_source:
        if criterion == "extrinsic":
            scores.append(displacement(source, target, t2s, target_ids=ids))
        elif criterion == "yaw":
            scores.append(yaw_residual(source, target, t2s, target_ids=ids))
        elif criterion == "upright":
            d = h_s[t2s] - h_t
            scores.append(float(np.sqrt(np.mean(d**2)) / np.sqrt(source.area)))
        elif criterion == "landmarks":
            assert landmarks is not None
            ls, lt = landmarks
            where = {int(v): i for i, v in enumerate(ids)}
            rows = np.array([where[int(v)] for v in lt], dtype=np.int64)
            d = np.linalg.norm(source.vertices[t2s[rows]] - source.vertices[ls], axis=1)
            scores.append(float(d.mean() / np.sqrt(source.area)))
        else:
            assert descriptors is not None
            ds, dt = descriptors
            scores.append(float(np.mean(np.sum((ds[t2s] - dt[ids]) ** 2, axis=1))))
    return int(np.argmin(scores)), scores
