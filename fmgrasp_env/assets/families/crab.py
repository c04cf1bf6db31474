"""Plush crab (29 cm span): a flat carapace with eye stalks, two claws and three legs a side.

A validation family (never used for tuning): the template is mirror-symmetric about the x-z
plane, so its intrinsic geometry cannot tell the right claw (the selected region) from the left
one; only orientation (which side of the facing direction a claw is on) can. Meshed from a signed
distance function and rigged like the teddy bear: each limb rotates about its root with a weight
that fades across the joint. The crab faces +x, so its right side is −y.
"""

from __future__ import annotations

import numpy as np

from fmgrasp_env.assets import sdf
from fmgrasp_env.assets.families import skin
from fmgrasp_env.assets.families.base import Family, Template

__all__ = ["Crab"]

BLEND = 0.006  # m, distance scale of the joint blend
CARAPACE = (0.05, 0.07, 0.022)  # m, semi-axes; the carapace rests on the table
LEG_ANGLES = np.deg2rad([72.0, 97.0, 122.0])  # rim angle of each leg root from +x (left side)
CLAW_ANGLE = np.deg2rad(38.0)
LIMBS = (
    "right_claw",
    "left_claw",
    "right_leg_1",
    "right_leg_2",
    "right_leg_3",
    "left_leg_1",
    "left_leg_2",
    "left_leg_3",
)
PARTS = ("carapace", *LIMBS)
# Parameter vector: (name, limb, kind, lo, hi) with angles in rad. "yaw" turns a claw outward
# (away from the midline) and a leg forward, about the vertical axis at its root; "raise" lifts a
# claw about the horizontal axis across it.
PARAMS = (
    ("right_claw_yaw", "right_claw", "yaw", -np.deg2rad(20), np.deg2rad(35)),
    ("right_claw_raise", "right_claw", "raise", 0.0, np.deg2rad(40)),
    ("left_claw_yaw", "left_claw", "yaw", -np.deg2rad(20), np.deg2rad(35)),
    ("left_claw_raise", "left_claw", "raise", 0.0, np.deg2rad(40)),
    *((f"{limb}_yaw", limb, "yaw", -np.deg2rad(12), np.deg2rad(12)) for limb in LIMBS[2:]),
)
_LO = np.array([p[3] for p in PARAMS])  # rad, lower end of each range
_HI = np.array([p[4] for p in PARAMS])  # rad, upper end


def _rim(angle: float, side: float, scale: float = 0.88) -> np.ndarray:
    """Point on the carapace outline at ``angle`` from +x, mirrored to ``side`` (+1 left)."""
    return np.array([CARAPACE[0] * np.cos(angle), side * CARAPACE[1] * np.sin(angle)]) * scale


def _leg(side: float, i: int) -> tuple[sdf.SDF, np.ndarray]:
    """SDF and root (pivot) of leg ``i`` (0 front) on ``side``."""
    a = LEG_ANGLES[i]
    root = _rim(a, side)
    knee = root + 0.044 * np.array([np.cos(a + 0.12), side * np.sin(a + 0.12)])
    foot = knee + 0.038 * np.array([np.cos(a + 0.3), side * np.sin(a + 0.3)])
    f = sdf.smooth_union(
        sdf.capsule([*root, 0.018], [*knee, 0.027], 0.0095),
        sdf.capsule([*knee, 0.027], [*foot, 0.0072], 0.0072),
        k=0.005,
    )
    return f, np.array([*root, 0.018])


def _claw(side: float) -> tuple[sdf.SDF, np.ndarray]:
    """SDF and shoulder (pivot) of the claw on ``side``."""
    shoulder = _rim(CLAW_ANGLE, side, 0.85)
    elbow = np.array([0.078, side * 0.078])
    heading = side * np.deg2rad(-28.0)  # the hand points forward and inward
    d = np.array([np.cos(heading), np.sin(heading)])
    hand = elbow + 0.03 * d
    c, s = np.cos(heading), np.sin(heading)
    R = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    f = sdf.smooth_union(
        sdf.capsule([*shoulder, 0.017], [*elbow, 0.016], 0.0095),
        sdf.ellipsoid([*hand, 0.016], [0.03, 0.017, 0.016], R=R),
        sdf.capsule([*(hand + 0.022 * d), 0.016], [*(hand + 0.047 * d), 0.016], 0.0058),
        k=0.006,
    )
    return f, np.array([*shoulder, 0.017])


def _eye(side: float) -> sdf.SDF:
    """Eye stalk on ``side`` (part of the carapace)."""
    return sdf.smooth_union(
        sdf.capsule([0.036, side * 0.016, 0.03], [0.052, side * 0.019, 0.045], 0.0042),
        sdf.ellipsoid([0.054, side * 0.0195, 0.048], [0.0062, 0.0062, 0.0062]),
        k=0.003,
    )


def _parts() -> tuple[dict[str, sdf.SDF], dict[str, np.ndarray]]:
    """Part SDFs and limb pivots (m)."""
    shell = sdf.ellipsoid([0.0, 0.0, CARAPACE[2]], CARAPACE)
    carapace = sdf.smooth_union(shell, _eye(-1.0), _eye(1.0), k=0.005)
    parts: dict[str, sdf.SDF] = {"carapace": carapace}
    pivots: dict[str, np.ndarray] = {}
    for name, side in (("right", -1.0), ("left", 1.0)):
        parts[f"{name}_claw"], pivots[f"{name}_claw"] = _claw(side)
    for name, side in (("right", -1.0), ("left", 1.0)):
        for i in range(3):
            parts[f"{name}_leg_{i + 1}"], pivots[f"{name}_leg_{i + 1}"] = _leg(side, i)
    return parts, pivots


def _axes(limb: str, pivot: np.ndarray) -> dict[str, np.ndarray]:
    """Unit rotation axes of ``limb``: positive yaw outward (claws) or forward (legs), raise up."""
    side = -1.0 if limb.startswith("right") else 1.0
    z = np.array([0.0, 0.0, 1.0])
    if limb.endswith("claw"):
        out = np.array([0.078, side * 0.078]) - pivot[:2]
        d = np.array([*out, 0.0]) / np.linalg.norm(out)
        return {"yaw": side * z, "raise": np.cross(d, z)}
    return {"yaw": -side * z}


class Crab(Family):
    """Crab; parameters are ten limb angles (see ``PARAMS``)."""

    name = "crab"
    default_region = "right_claw"
    mass = 0.16  # plush toy of this size: ~290 kg/m³ over its 5.6e-4 m³
    friction = 1.0
    description = "29 cm-span plush crab: 100 x 140 mm carapace, two 34 mm claws, six legs"

    def build_template(self) -> Template:
        parts, _ = _parts()
        f = sdf.smooth_union(*parts.values(), k=0.008)
        v, faces = sdf.mesh_sdf(f, ([-0.11, -0.17, -0.012], [0.17, 0.17, 0.07]), 0.0011, 3000)
        d = np.stack([parts[n](v) for n in PARTS], axis=1)
        weights = skin.part_weights(d, BLEND)[:, 1:]  # the carapace is the root: no weight
        return Template(v, faces, skin.part_labels(d), PARTS, {"weights": weights})

    def deform(self, template: Template, params: np.ndarray) -> np.ndarray:
        _, pivots = _parts()
        piv = np.stack([pivots[limb] for limb in LIMBS])
        rotvecs = np.zeros((len(LIMBS), 3))
        for (_, limb, kind, _, _), a in zip(PARAMS, params, strict=True):
            j = LIMBS.index(limb)
            rotvecs[j] += a * _axes(limb, piv[j])[kind]
        return skin.rotate_limbs(template.vertices, template.rig["weights"], piv, rotvecs)

    def magnitude(self, params: np.ndarray) -> float:
        return skin.ranged_magnitude(params, _LO, _HI)

    def config_params(self, config: int, rng: np.random.Generator | None) -> np.ndarray:
        # Fractions of each parameter's range (sign picks lo or hi): the two sides differ in every
        # configuration, so no extrinsic mirror maps one onto another.
        designs = {
            1: [0.25, 0.0, 0.0, 0.1, 0.2, 0.0, 0.0, 0.0, 0.0, -0.2],
            2: [0.5, 0.3, -0.3, 0.0, 0.4, 0.2, -0.3, -0.4, 0.0, 0.3],
            3: [-0.75, 0.5, 0.6, 0.2, -0.6, 0.5, 0.6, 0.5, -0.5, 0.0],
            4: [1.0, 1.0, -0.8, 0.5, 0.8, -0.8, 0.8, -0.6, 0.8, -0.8],
        }
        if config not in designs:
            raise ValueError(f"config must be 1..4, got {config}")
        return skin.from_range_fractions(np.asarray(designs[config]), _LO, _HI, rng)

    def sample_params(self, magnitude: float, rng: np.random.Generator) -> np.ndarray:
        lo, hi = _LO, _HI
        u = rng.uniform(-1.0, 1.0, len(PARAMS))
        u[rng.integers(len(PARAMS))] = rng.choice([-1.0, 1.0])
        u = np.where(lo < 0, u, np.abs(u))  # the raises only go up
        return magnitude * np.where(u >= 0, u * hi, -u * lo)
