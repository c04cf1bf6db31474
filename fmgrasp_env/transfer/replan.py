"""Local re-planning of a transferred grasp (the paper's eq. 2) and the contacts it aims at.

Minimises Σ_j μ1 ‖p_c^(j)(g') − p_Y^(j)‖ + μ2 ε(g', g_Y) + Ψ(g') (plus our pad-placement and
collision terms) by a seeded cross-entropy search around g_Y. World frame, metres, radians
(``docs/conventions.md``).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation

from fmgrasp_env.grasping.contacts import face_centres, finger_contacts, points_in_gripper
from fmgrasp_env.sim.gripper import PG70, GripperGeometry

__all__ = [
    "Reachable",
    "ReplanParams",
    "ReplanResult",
    "matched_contacts",
    "replan",
    "replan_transferred",
]

Reachable = Callable[[np.ndarray], bool]
"""IK check: ``reachable(T_world_tool (4, 4)) -> bool``."""


@dataclass(frozen=True)
class ReplanParams:
    """Weights and search settings of the local re-planning (the paper's eq. 2).

    The contact term is measured in units of ``contact_scale`` and ε is the squared pose change
    in units of a trust region (``trust_translation``, ``trust_rotation``): with the paper's
    μ1 = 0.2, μ2 = 0.8 this corrects offsets of a few centimetres and keeps a good grasp
    where it is. (With linear ε the paper's weights would never move the grasp.)

    Attributes:
        mu1: weight of the finger-contact error.
        mu2: weight of the pose change ε.
        mu3: weight of the pad-placement error (ours, not the paper's; 0 gives its eq. 2):
            how far, across the pad, each ray-cast contact lands from where the source grasp
            touched its pad. Unlike the contact term it does not trust the matches, so a region
            fit that is off by a centimetre cannot leave the object under a corner of the pads.
        contact_grid: rays per pad side of the contact ray casts (:func:`finger_contacts`).
        psi: penalty Ψ added when the grasp is unreachable (IK fails).
        collision_penalty: added per target point inside the palm or finger boxes (/10).
        miss_penalty: contact error (in contact_scale units) of a pad that touches nothing.
            A miss is a certain failure, so it outweighs any collision count.
        contact_scale: m.
        trust_translation: m.
        trust_rotation: rad.
        iterations: cross-entropy iterations.
        samples: candidate poses per iteration.
        seed: sampling seed.
    """

    mu1: float = 0.2
    mu2: float = 0.8
    mu3: float = 0.2
    psi: float = 100.0
    collision_penalty: float = 1.0
    miss_penalty: float = 20.0
    contact_scale: float = 0.01
    trust_translation: float = 0.05
    trust_rotation: float = 0.6
    iterations: int = 5
    samples: int = 48
    contact_grid: int = 5
    seed: int = 0


class ReplanResult(NamedTuple):
    """Outcome of :func:`replan`."""

    T_world_tool: np.ndarray
    """(4, 4) re-planned grasp g'_Y."""
    cost: float
    """Value of the cost at g'_Y."""
    contact_error_before: float
    """Mean ‖p_c − p_Y‖ at g_Y, m (NaN if a pad missed)."""
    contact_error_after: float
    """Mean ‖p_c − p_Y‖ at g'_Y, m (NaN if a pad missed)."""
    reachable: bool
    """IK check of g'_Y."""
    evaluations: int
    """Cost evaluations spent."""


def _se3_exp(xi: np.ndarray) -> np.ndarray:
    """Pose perturbation (translation first, then rotation vector) as a 4×4 in the tool frame."""
    T = np.eye(4)
    T[:3, :3] = Rotation.from_rotvec(xi[3:]).as_matrix()
    T[:3, 3] = xi[:3]
    return T


def replan(
    T_world_tool: np.ndarray,
    target_contacts: np.ndarray,
    vertices: np.ndarray,
    faces: np.ndarray,
    opening: float,
    reachable: Reachable,
    *,
    source_contacts_tool: np.ndarray | None = None,
    params: ReplanParams = ReplanParams(),
    gripper: GripperGeometry = PG70,
) -> ReplanResult:
    """Local re-planning of a transferred grasp g_Y toward the matched contacts p_Y.

    Minimises Σ_j μ1 ‖p_c^(j)(g') − p_Y^(j)‖ + μ2 ε(g', g_Y) + Ψ(g') over poses g' = g_Y exp(ξ)
    with a seeded cross-entropy search in the tool frame; p_c are ray-cast pad contacts on Y.
    With ``source_contacts_tool`` it adds μ3 Σ_j ‖Π (p_c^(j)(g') − g' q^(j))‖, q the source
    contacts in the source tool frame and Π the projection onto the pad plane (tool x, z).

    Args:
        T_world_tool: ``(4, 4)`` transferred grasp g_Y.
        target_contacts: ``(2, 3)`` p_Y: matches of the source finger contacts on Y (−y, +y).
        source_contacts_tool: ``(2, 3)`` the source grasp's contacts in its own tool frame.
        vertices: ``(n, 3)`` target surface Y, world frame.
        faces: ``(m, 3)``.
        opening: jaw opening before closing, m.
        reachable: IK check.
    """
    p = params
    terms = _ReplanCost(T_world_tool, target_contacts, vertices, faces, opening, reachable,
                        source_contacts_tool, p, gripper)  # fmt: skip
    best_xi, mean = _cross_entropy(terms, p)
    # Ψ: walk the candidates from best to worst until one is reachable (IK is the costly part).
    candidates = [best_xi, mean, np.zeros(6)]
    scored = sorted(((terms(x, check_ik=True), i) for i, x in enumerate(candidates)))
    f_final, i_final = scored[0]
    xi_final = candidates[i_final]
    T_final = T_world_tool @ _se3_exp(xi_final)
    before = terms.contact_error(T_world_tool)[1]
    after = terms.contact_error(T_final)[1]
    return ReplanResult(
        T_world_tool=T_final,
        cost=float(f_final),
        contact_error_before=before,
        contact_error_after=after,
        reachable=terms.ik_cache.get(np.round(xi_final, 6).tobytes(), False),
        evaluations=terms.evaluations,
    )


class _ReplanCost:
    """The cost of eq. 2 (plus the pad-placement and collision terms) at g_Y exp(ξ)."""

    def __init__(
        self,
        T_world_tool: np.ndarray,
        target_contacts: np.ndarray,
        vertices: np.ndarray,
        faces: np.ndarray,
        opening: float,
        reachable: Reachable,
        source_contacts_tool: np.ndarray | None,
        params: ReplanParams,
        gripper: GripperGeometry,
    ) -> None:
        self.T_world_tool = T_world_tool
        self.target_contacts = target_contacts
        self.vertices, self.faces, self.opening = vertices, faces, opening
        self.centres = face_centres(vertices, faces)
        # Only vertices within the gripper's reach of the TCP can be inside its boxes.
        self.tree = cKDTree(vertices)
        self.reach = max(float(np.linalg.norm(np.abs(c) + h)) for c, h in gripper.boxes(opening))
        self.reachable = reachable
        self.q_pad = (
            None if source_contacts_tool is None else np.asarray(source_contacts_tool)[:, [0, 2]]
        )
        self.p, self.gripper = params, gripper
        #: Trust-region scale of ξ: translation (m) then rotation (rad).
        self.scale = np.array([params.trust_translation] * 3 + [params.trust_rotation] * 3)
        self.evaluations = 0
        self.ik_cache: dict[bytes, bool] = {}

    def contact_error(self, T: np.ndarray) -> tuple[float, float, float]:
        """Contact term (units), mean contact error (m), pad-placement term (units)."""
        p = self.p
        c, _ = finger_contacts(self.vertices, self.faces, T, self.opening, gripper=self.gripper,
                               grid=p.contact_grid, face_centres=self.centres)  # fmt: skip
        d = np.linalg.norm(c - self.target_contacts, axis=1)
        missed = ~np.isfinite(d)
        d_units = np.where(missed, p.miss_penalty, d / p.contact_scale)
        mean_m = float(np.mean(d)) if not missed.any() else float("nan")
        pad = 0.0
        if self.q_pad is not None and not missed.any():
            c_tool = (c - T[:3, 3]) @ T[:3, :3]
            pad = float(
                np.linalg.norm(c_tool[:, [0, 2]] - self.q_pad, axis=1).sum() / p.contact_scale
            )
        return float(d_units.sum()), mean_m, pad

    def __call__(self, xi: np.ndarray, check_ik: bool) -> float:
        p = self.p
        self.evaluations += 1
        T = self.T_world_tool @ _se3_exp(xi)
        c_units, _, pad_units = self.contact_error(T)
        eps = float(((xi / self.scale) ** 2).sum())
        f = p.mu1 * c_units + p.mu2 * eps + p.mu3 * pad_units
        near = self.vertices[self.tree.query_ball_point(T[:3, 3], self.reach)]
        f += p.collision_penalty * points_in_gripper(near, T, self.opening, self.gripper) / 10.0
        if check_ik:
            key = np.round(xi, 6).tobytes()
            if key not in self.ik_cache:
                self.ik_cache[key] = bool(self.reachable(T))
            f += 0.0 if self.ik_cache[key] else p.psi
        return f


def _cross_entropy(cost: _ReplanCost, p: ReplanParams) -> tuple[np.ndarray, np.ndarray]:
    """Seeded cross-entropy search of ξ without the IK term: the best sample and the final mean."""
    rng = np.random.default_rng(p.seed)
    scale = cost.scale
    mean = np.zeros(6)
    std = scale / 2
    best_xi, best_f = mean.copy(), cost(mean, check_ik=False)
    for _ in range(p.iterations):
        xs = mean + std * rng.standard_normal((p.samples, 6))
        fs = np.array([cost(x, check_ik=False) for x in xs])
        elite = xs[np.argsort(fs)[: max(4, p.samples // 8)]]
        mean, std = elite.mean(axis=0), elite.std(axis=0) + 1e-4 * scale
        k = int(np.argmin(fs))
        if fs[k] < best_f:
            best_f, best_xi = float(fs[k]), xs[k]
    return best_xi, mean


def matched_contacts(
    model, index: int, target_vertices: np.ndarray, source_to_target: np.ndarray
) -> np.ndarray:
    """p_Y: the source contacts' nearest source vertices, mapped to the target (2, 3)."""
    p_c = model.grasps.contacts_world[index]
    nearest = cKDTree(model.vertices_world).query(p_c)[1]
    return target_vertices[source_to_target[nearest]]


def replan_transferred(
    model,
    index: int,
    T_region: np.ndarray,
    target_contacts: np.ndarray,
    opening: float,
    target_vertices: np.ndarray,
    target_faces: np.ndarray,
    reachable: Reachable,
    params: ReplanParams,
) -> ReplanResult:
    """:func:`replan` of source grasp ``index`` carried by ``T_region``, toward p_Y."""
    T_src = model.grasps.T_world_tool[index]
    return replan(
        T_region @ T_src,
        target_contacts,
        target_vertices,
        target_faces,
        opening,
        reachable,
        source_contacts_tool=(model.grasps.contacts_world[index] - T_src[:3, 3]) @ T_src[:3, :3],
        params=params,
    )
