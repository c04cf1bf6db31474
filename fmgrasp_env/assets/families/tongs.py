"""Kitchen tongs (25 cm) lying on their side: two near-mirror arms joined by a spring hinge.

A validation family (never used for tuning): the two arms are mirror images about the x-z plane
except for the lock slider on the right handle, so the intrinsic geometry nearly swaps the left
handle (the selected region) with the right one. Meshed from a signed distance function. The
configuration parameters open or close the tongs at the hinge (each arm turns about the hinge by
half the change, blended across the spring) and bend each arm in the table plane.
"""

from __future__ import annotations

import numpy as np

from fmgrasp_env.assets import sdf
from fmgrasp_env.assets.families import rod, skin
from fmgrasp_env.assets.families.base import Family, Template, rotation_z

__all__ = ["Tongs"]

PARTS = ("left_handle", "right_handle", "left_head", "right_head", "hinge")
HALF_OPEN = np.deg2rad(11.0)  # rad, angle of each arm from the x axis at rest
MIN_TURN, MAX_TURN = -np.deg2rad(10.5), np.deg2rad(9.0)  # rad, change of each arm's angle
MAX_KAPPA = 1.5  # 1/m; an arm bent at MAX_KAPPA moves its tip about 30 mm sideways
ROOT = (0.012, 0.008)  # m, start of the left arm's axis (the right one is mirrored)
PIVOT_X = 0.012  # m, the arms turn about the vertical axis through (PIVOT_X, 0): the spring's end
ARM_LENGTH = 0.225  # m, root to tip
STRIP = (0.0025, 0.010)  # m, half thickness and half height of the steel strip
SLEEVE = (0.015, 0.105, 0.005, 0.0115)  # m: start, end, half thickness, half height of the grip
HEAD = (0.155, 0.232, 0.0045, 0.016)  # m: start, end, half thickness, half height of the head
BEND_START = 0.03  # m, arc length from the root before an arm bends
BLEND = 0.006  # m, distance scale of the hinge blend
MIN_GAP = 0.003  # m, closest the two arms' surfaces may come
N_KAPPA = 400


def _arm(side: float) -> tuple[sdf.SDF, sdf.SDF]:
    """Handle and head SDFs of the arm on ``side`` (+1 left, at +y)."""
    R = rotation_z(side * HALF_OPEN)
    root = np.array([ROOT[0], side * ROOT[1], 0.0])
    d = R[:, 0]

    def plate(u0: float, u1: float, half_t: float, half_h: float, rounding: float) -> sdf.SDF:
        c = root + 0.5 * (u0 + u1) * d
        c[2] = half_h  # every section stands on the table
        return sdf.box(c.tolist(), [0.5 * (u1 - u0), half_t, half_h], rounding=rounding, R=R)

    handle = sdf.smooth_union(
        plate(0.0, 0.14, STRIP[0], STRIP[1], 0.0024),
        plate(SLEEVE[0], SLEEVE[1], SLEEVE[2], SLEEVE[3], 0.0045),
        k=0.003,
    )
    if side < 0:  # the lock slider: the one detail that tells the two halves apart
        c = root + 0.03 * d + np.array([0.0, -SLEEVE[2] - 0.002, 0.0])
        c[2] = SLEEVE[3]
        handle = sdf.smooth_union(
            handle, sdf.box(c.tolist(), [0.009, 0.0035, 0.0075], rounding=0.0025, R=R), k=0.002
        )
    head = sdf.smooth_union(
        plate(0.13, HEAD[0] + 0.01, STRIP[0], STRIP[1], 0.0024),
        plate(HEAD[0], HEAD[1], HEAD[2], HEAD[3], 0.004),
        k=0.004,
    )
    return handle, head


def _parts() -> dict[str, sdf.SDF]:
    left_handle, left_head = _arm(1.0)
    right_handle, right_head = _arm(-1.0)
    hinge = sdf.box([0.003, 0.0, 0.011], [0.015, 0.0135, 0.011], rounding=0.006)
    return {
        "left_handle": left_handle,
        "right_handle": right_handle,
        "left_head": left_head,
        "right_head": right_head,
        "hinge": hinge,
    }


class Tongs(Family):
    """Tongs; parameters: each arm's turn at the hinge (rad), left and right inward curvature (1/m)."""

    name = "tongs"
    default_region = "left_handle"
    mass = 0.12  # 24 cm steel tongs with silicone grips and heads
    friction = 0.9
    description = "25 cm tongs on their side: 5 mm steel arms, 10 x 23 mm grips, 32 mm heads"

    def build_template(self) -> Template:
        parts = _parts()
        f = sdf.smooth_union(*parts.values(), k=0.003)
        v, faces = sdf.mesh_sdf(f, ([-0.02, -0.07, -0.01], [0.26, 0.07, 0.045]), 0.0007, 3000)
        d = np.stack([parts[n](v) for n in PARTS], axis=1)
        d_left = d[:, [0, 2]].min(axis=1)
        d_right = d[:, [1, 3]].min(axis=1)
        # +1 on the left arm, -1 on the right one, blended across the hinge so it flexes.
        side = np.tanh((d_right - d_left) / BLEND)
        return Template(v, faces, skin.part_labels(d), PARTS, {"side": side})

    def collision_chunks(self, template: Template) -> np.ndarray:
        """Each part cut into 25 mm bands of distance from the hinge; the hinge whole.

        Every hull then stays on one arm, however close the arms come (CoACD has nothing that
        keeps a hull from spanning the gap; on a first, narrower design it left about the same
        excess volume on C0, 0.07 against 0.08).
        """
        r = np.linalg.norm(template.vertices[:, :2], axis=1)
        band = np.floor(r / 0.025).astype(np.int64)
        hinge = template.labels == template.part_names.index("hinge")
        return template.labels * 16 + np.where(hinge, 0, band)

    def _split(self, params: np.ndarray) -> tuple[float, float, float]:
        turn = float(np.clip(params[0], MIN_TURN, MAX_TURN))
        k_left, k_right = np.clip(params[1:3], -MAX_KAPPA, MAX_KAPPA)
        return turn, float(k_left), float(k_right)

    def kappa(self, inward: float, side: float) -> np.ndarray:
        """Curvature profile ``(N_KAPPA,)`` 1/m of the arm on ``side``, bending ``inward``."""
        s = np.linspace(0.0, ARM_LENGTH, N_KAPPA)
        ramp = np.clip((s - BEND_START) / 0.03, 0.0, 1.0)
        return -side * inward * ramp  # inward is clockwise for the left arm

    def deform(self, template: Template, params: np.ndarray) -> np.ndarray:
        turn, k_left, k_right = self._split(params)
        v = template.vertices
        side = template.rig["side"]
        bent = np.zeros_like(v)
        for s, k in ((1.0, k_left), (-1.0, k_right)):
            w = (0.5 * (1.0 + s * side))[:, None]
            root = np.array([ROOT[0], s * ROOT[1]])
            bent += w * skin.bend_in_plane(v, root, s * HALF_OPEN, self.kappa(k, s), ARM_LENGTH)
        ang = side * turn
        c, s_ = np.cos(ang), np.sin(ang)
        x, y = bent[:, 0] - PIVOT_X, bent[:, 1]
        return np.stack([c * x - s_ * y + PIVOT_X, s_ * x + c * y, bent[:, 2]], axis=1)

    def axes(self, params: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Deformed axes ``(N_KAPPA, 2)`` m of the left and right arm, root to tip."""
        turn, k_left, k_right = self._split(params)
        out = []
        for s, k in ((1.0, k_left), (-1.0, k_right)):
            _, _, c = rod.centreline(self.kappa(k, s), ARM_LENGTH)
            h = s * (HALF_OPEN + turn)
            R = rotation_z(h)[:2, :2]
            pivot = np.array([PIVOT_X, 0.0])
            root = rotation_z(s * turn)[:2, :2] @ (np.array([ROOT[0], s * ROOT[1]]) - pivot) + pivot
            out.append(c @ R.T + root)
        return out[0], out[1]

    def clearance(self, params: np.ndarray) -> float:
        """Smallest gap (m) between the arms' surfaces beyond the hinge (widest sections)."""
        left, right = self.axes(params)
        keep = np.linspace(0.0, ARM_LENGTH, N_KAPPA) > SLEEVE[0]
        d = np.linalg.norm(left[keep, None] - right[None, keep], axis=2)
        return float(d.min() - 2 * max(SLEEVE[2], HEAD[2]))

    def magnitude(self, params: np.ndarray) -> float:
        turn, k_left, k_right = self._split(params)
        t = turn / MAX_TURN if turn >= 0 else turn / MIN_TURN
        return float(min(1.0, max(t, abs(k_left) / MAX_KAPPA, abs(k_right) / MAX_KAPPA)))

    def config_params(self, config: int, rng: np.random.Generator | None) -> np.ndarray:
        # (turn fraction: + opens towards MAX_TURN, - closes towards MIN_TURN; left and right
        # inward curvature as fractions of MAX_KAPPA, - bends outward).
        designs = {
            1: (0.25, 0.0, 0.0),  # a little wider
            2: (-0.5, -0.3, 0.5),  # half closed, arms bent one way
            3: (0.75, 0.3, -0.6),  # wide open, arms bent the other way
            4: (-0.5, -1.0, 0.8),  # half closed, the left arm bowed out, the right bent in
        }
        if config not in designs:
            raise ValueError(f"config must be 1..4, got {config}")
        t, a, b = designs[config]
        if rng is not None:
            t, a, b = np.array([t, a, b]) * (1.0 + 0.02 * rng.standard_normal(3))
        turn = t * MAX_TURN if t >= 0 else -t * MIN_TURN
        return np.array([turn, a * MAX_KAPPA, b * MAX_KAPPA])

    def sample_params(self, magnitude: float, rng: np.random.Generator) -> np.ndarray:
        for _ in range(200):
            u = rng.uniform(-1.0, 1.0, 3)
            u[rng.integers(3)] = rng.choice([-1.0, 1.0])
            turn = u[0] * (MAX_TURN if u[0] >= 0 else -MIN_TURN)
            params = magnitude * np.array([turn, u[1] * MAX_KAPPA, u[2] * MAX_KAPPA])
            if self.clearance(params) >= MIN_GAP:
                return params
        raise RuntimeError(f"no tongs shape with clear arms found for magnitude {magnitude}")
