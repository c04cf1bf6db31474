"""Sitting teddy bear (27 cm): head with ears and snout, torso, two arms, two legs.

Meshed from a signed distance function. The bear faces +x, so its right side is −y. A skeleton of
five bones (head, arms, legs) hangs off the torso; each vertex follows the bone it belongs to with
a weight that fades smoothly across the joint, and the rotation angle is scaled by that weight
(no linear-blend collapse).
"""

from __future__ import annotations

import numpy as np

from fmgrasp_env.assets import sdf
from fmgrasp_env.assets.families import skin
from fmgrasp_env.assets.families.base import Family, Template

__all__ = ["Teddy"]

PARTS = ("torso", "head", "right_arm", "left_arm", "right_leg", "left_leg")
BLEND = 0.008  # m, distance scale of the joint blend
BONES = ("head", "right_arm", "left_arm", "right_leg", "left_leg")
PIVOTS = {
    "head": np.array([0.0, 0.0, 0.152]),
    "right_arm": np.array([0.008, -0.052, 0.132]),
    "left_arm": np.array([0.008, 0.052, 0.132]),
    "right_leg": np.array([0.025, -0.036, 0.032]),
    "left_leg": np.array([0.025, 0.036, 0.032]),
}
# Parameter vector: (name, bone, axis, lo, hi) with angles in rad.
PARAMS = (
    ("right_arm_raise", "right_arm", (-1.0, 0.0, 0.0), 0.0, np.deg2rad(45)),
    ("right_arm_forward", "right_arm", (0.0, -1.0, 0.0), 0.0, np.deg2rad(45)),
    ("left_arm_raise", "left_arm", (1.0, 0.0, 0.0), 0.0, np.deg2rad(45)),
    ("left_arm_forward", "left_arm", (0.0, -1.0, 0.0), 0.0, np.deg2rad(45)),
    ("head_turn", "head", (0.0, 0.0, 1.0), -np.deg2rad(45), np.deg2rad(45)),
    ("head_tilt", "head", (1.0, 0.0, 0.0), -np.deg2rad(25), np.deg2rad(25)),
    ("right_leg_spread", "right_leg", (0.0, 0.0, -1.0), -np.deg2rad(10), np.deg2rad(25)),
    ("left_leg_spread", "left_leg", (0.0, 0.0, 1.0), -np.deg2rad(10), np.deg2rad(25)),
)
_LO = np.array([p[3] for p in PARAMS])  # rad, lower end of each range
_HI = np.array([p[4] for p in PARAMS])  # rad, upper end


def _parts() -> dict[str, sdf.SDF]:
    k = 0.006
    torso = sdf.ellipsoid([0.0, 0.0, 0.086], [0.056, 0.064, 0.082])
    head = sdf.smooth_union(
        sdf.ellipsoid([0.004, 0.0, 0.205], [0.052, 0.056, 0.05]),
        sdf.ellipsoid([0.048, 0.0, 0.193], [0.026, 0.026, 0.021]),  # snout
        sdf.ellipsoid([0.073, 0.0, 0.199], [0.008, 0.01, 0.007]),  # nose
        sdf.ellipsoid([-0.004, -0.04, 0.249], [0.009, 0.019, 0.018]),  # ears
        sdf.ellipsoid([-0.004, 0.04, 0.249], [0.009, 0.019, 0.018]),
        k=k,
    )
    arms = {
        side: sdf.smooth_union(
            sdf.capsule([0.008, s * 0.056, 0.13], [0.04, s * 0.098, 0.066], 0.021),
            sdf.ellipsoid([0.043, s * 0.101, 0.058], [0.024, 0.023, 0.025]),  # paw
            k=k,
        )
        for side, s in (("right", -1.0), ("left", 1.0))
    }
    legs = {
        side: sdf.smooth_union(
            sdf.capsule([0.02, s * 0.038, 0.028], [0.11, s * 0.05, 0.026], 0.025),
            sdf.ellipsoid([0.125, s * 0.052, 0.033], [0.017, 0.027, 0.031]),  # foot pad
            k=k,
        )
        for side, s in (("right", -1.0), ("left", 1.0))
    }
    return {
        "torso": torso,
        "head": head,
        "right_arm": arms["right"],
        "left_arm": arms["left"],
        "right_leg": legs["right"],
        "left_leg": legs["left"],
    }


class Teddy(Family):
    """Teddy bear; parameters are eight joint angles (see ``PARAMS``)."""

    name = "teddy"
    default_region = "right_arm"
    mass = 0.22
    friction = 1.0
    description = "27 cm sitting teddy bear (arms 42 mm thick)"

    def build_template(self) -> Template:
        parts = _parts()
        f = sdf.smooth_union(*parts.values(), k=0.012)
        v, faces = sdf.mesh_sdf(f, ([-0.08, -0.15, -0.02], [0.17, 0.15, 0.3]), 0.0018, 3000)
        d = np.stack([parts[n](v) for n in PARTS], axis=1)
        labels = d.argmin(axis=1).astype(np.int64)
        # Bone weights: a softmax over all six parts of the negative distance, so a vertex
        # follows the part it lies on and blends only across a joint (BLEND wide).
        logits = -(d - d.min(axis=1, keepdims=True)) / BLEND
        soft = np.exp(logits)
        soft /= soft.sum(axis=1, keepdims=True)
        weights = soft[:, [PARTS.index(b) for b in BONES]]
        return Template(v, faces, labels, PARTS, {"weights": weights})

    def deform(self, template: Template, params: np.ndarray) -> np.ndarray:
        # Each bone adds the displacement of its weight-scaled rotation, so vertices between
        # two bones (torso between arm and leg) move smoothly with both.
        rotvecs = np.zeros((len(BONES), 3))
        for (_, bone, axis, _, _), a in zip(PARAMS, params, strict=True):
            rotvecs[BONES.index(bone)] += a * np.asarray(axis)
        pivots = np.array([PIVOTS[b] for b in BONES])
        return skin.rotate_limbs(template.vertices, template.rig["weights"], pivots, rotvecs)

    def magnitude(self, params: np.ndarray) -> float:
        return skin.ranged_magnitude(params, _LO, _HI)

    def config_params(self, config: int, rng: np.random.Generator | None) -> np.ndarray:
        designs = {
            1: [0.25, 0.0, 0.0, 0.1, 0.2, 0.0, 0.0, 0.0],  # right arm out a little, head turned
            2: [0.5, 0.3, 0.2, 0.0, -0.3, 0.2, 0.3, 0.0],
            3: [0.2, 0.75, 0.6, 0.5, 0.5, -0.4, 0.0, 0.5],  # arms forward, head tilted
            4: [1.0, 0.5, 0.0, 1.0, -0.8, 0.6, 0.8, 0.8],  # right arm up, legs spread
        }
        if config not in designs:
            raise ValueError(f"config must be 1..4, got {config}")
        return skin.from_range_fractions(np.asarray(designs[config]), _LO, _HI, rng)

    def sample_params(self, magnitude: float, rng: np.random.Generator) -> np.ndarray:
        lo, hi = _LO, _HI
        u = rng.uniform(0.0, 1.0, len(PARAMS))
        u[rng.integers(len(PARAMS))] = 1.0
        sign = np.where(lo < 0, rng.choice([-1.0, 1.0], len(PARAMS)), 1.0)
        return magnitude * u * np.where(sign > 0, hi, -lo) * sign
