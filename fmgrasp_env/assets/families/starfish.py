"""Soft starfish toy (22 cm): a central disc and five tapered arms, one arm with a small knob.

A validation family (never used for tuning): without the knob the template has a five-fold
rotational symmetry (and five mirror planes), so the Laplacian spectrum comes in near-degenerate
pairs and intrinsic matching can pick any of the arms; only the 4 mm high knob on ``arm_1`` (the
selected region) tells them apart. Meshed from a signed distance function; configurations curl
each arm in the table plane, with two curvatures per arm (root and tip) so an arm can take an arc
or an S.
"""

from __future__ import annotations

import numpy as np

from fmgrasp_env.assets import sdf
from fmgrasp_env.assets.families import skin
from fmgrasp_env.assets.families.base import Family, Template

__all__ = ["Starfish"]

N_ARMS = 5
ARMS = tuple(f"arm_{i + 1}" for i in range(N_ARMS))
PARTS = ("disc", *ARMS)
HEADINGS = 2 * np.pi * np.arange(N_ARMS) / N_ARMS  # rad, arm_1 along +x
DISC = (0.038, 0.018, 0.013)  # m, radius, half height and centre height
# m: distance of the arm's centre from the disc's, semi-axes (along, across, up), centre height.
ARM_CENTRE, ARM_HALF, ARM_Z = 0.05, (0.068, 0.018, 0.016), 0.012
ROOT = 0.03  # m, distance from the centre where an arm starts to bend
ARM_LENGTH = 0.09  # m, from the root to beyond the tip
RAMP = 0.02  # m, arc length over which the curvature fades in from the root
KNOB = (0.088, 0.005)  # m, distance from the centre and radius of arm_1's knob
MAX_KAPPA = 12.0  # 1/m; an arm curled at both control points turns about 55 degrees
BLEND = 0.006  # m, distance scale of the arm / disc blend
N_KAPPA = 400


def _flat_bottom(f: sdf.SDF) -> sdf.SDF:
    """``f`` cut by the table plane z = 0: the toy's flat underside, so it lies without rocking."""

    def g(p: np.ndarray) -> np.ndarray:
        return np.maximum(f(p), -p[:, 2])

    return g


def _parts() -> dict[str, sdf.SDF]:
    parts: dict[str, sdf.SDF] = {
        "disc": sdf.ellipsoid([0.0, 0.0, DISC[2]], [DISC[0], DISC[0], DISC[1]])
    }
    for name, h in zip(ARMS, HEADINGS, strict=True):
        c, s = np.cos(h), np.sin(h)
        R = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
        arm = sdf.ellipsoid([ARM_CENTRE * c, ARM_CENTRE * s, ARM_Z], ARM_HALF, R=R)
        if name == "arm_1":
            u = (KNOB[0] - ARM_CENTRE) / ARM_HALF[0]
            top = ARM_Z + ARM_HALF[2] * np.sqrt(1.0 - u * u)
            knob = sdf.ellipsoid([KNOB[0], 0.0, top - 0.0008], [KNOB[1]] * 3)
            arm = sdf.smooth_union(arm, knob, k=0.003)
        parts[name] = arm
    return parts


class Starfish(Family):
    """Starfish; parameters are the curvatures (1/m) at the root and tip of each arm in turn."""

    name = "starfish"
    default_region = "arm_1"
    mass = 0.09  # soft PU foam toy: ~240 kg/m³ over its 3.8e-4 m³
    friction = 0.9
    description = "22 cm soft starfish: 76 mm disc, five 36 x 28 mm arms, a 10 mm knob on arm_1"

    def build_template(self) -> Template:
        parts = _parts()
        f = _flat_bottom(sdf.smooth_union(*parts.values(), k=0.01))
        v, faces = sdf.mesh_sdf(f, ([-0.12, -0.125, -0.01], [0.13, 0.125, 0.04]), 0.001, 3000)
        d = np.stack([parts[n](v) for n in PARTS], axis=1)
        return Template(
            v, faces, skin.part_labels(d), PARTS, {"weights": skin.part_weights(d, BLEND)}
        )

    def collision_chunks(self, template: Template) -> np.ndarray:
        """The disc whole; each arm in 20 mm bands of distance from the disc's rim.

        CoACD's hulls reached 1.5 mm below the flat underside, so the toy floated on them; hulls
        of the surface's own vertices cannot.
        """
        r = np.linalg.norm(template.vertices[:, :2], axis=1)
        # Arm vertices inside the rim join the first band, so no band is a sliver of the flat
        # underside (whose hull would be flat).
        band = np.floor(np.maximum(r - DISC[0], 0.0) / 0.02).astype(np.int64)
        return template.labels * 8 + np.where(template.labels == 0, 0, band)

    def kappa(self, root: float, tip: float) -> np.ndarray:
        """Curvature profile ``(N_KAPPA,)`` 1/m of one arm: fades in, then root to tip."""
        s = np.linspace(0.0, ARM_LENGTH, N_KAPPA)
        k = np.interp(s, [RAMP, ARM_LENGTH], [root, tip])
        ramp = np.clip(s / RAMP, 0.0, 1.0)
        return k * (3 * ramp**2 - 2 * ramp**3)

    def deform(self, template: Template, params: np.ndarray) -> np.ndarray:
        v = template.vertices
        w = template.rig["weights"]
        out = w[:, :1] * v  # the disc stays
        k = np.clip(np.asarray(params, dtype=float).reshape(N_ARMS, 2), -MAX_KAPPA, MAX_KAPPA)
        for i, h in enumerate(HEADINGS):
            root = ROOT * np.array([np.cos(h), np.sin(h)])
            bent = skin.bend_in_plane(v, root, h, self.kappa(*k[i]), ARM_LENGTH)
            out += w[:, i + 1 : i + 2] * bent
        return out

    def magnitude(self, params: np.ndarray) -> float:
        return float(min(1.0, np.abs(params).max() / MAX_KAPPA))

    def config_params(self, config: int, rng: np.random.Generator | None) -> np.ndarray:
        # Fractions of MAX_KAPPA, (root, tip) per arm: every configuration curls several arms
        # differently, so no rotation of the star maps one configuration onto another.
        designs = {
            1: [0.25, 0.25, 0.0, 0.0, -0.15, -0.2, 0.0, 0.0, 0.1, 0.2],
            2: [0.5, 0.3, -0.4, -0.4, 0.0, 0.3, 0.4, 0.4, -0.2, 0.0],
            3: [-0.5, -0.75, 0.6, 0.2, -0.5, 0.5, 0.0, -0.6, 0.7, 0.7],
            4: [1.0, 0.8, -0.8, -1.0, 0.9, -0.6, -0.7, 0.9, 0.6, 1.0],
        }
        if config not in designs:
            raise ValueError(f"config must be 1..4, got {config}")
        u = np.asarray(designs[config], dtype=float)
        if rng is not None:
            u = u + 0.02 * rng.standard_normal(len(u)) * (u != 0)
        return np.clip(u, -1.0, 1.0) * MAX_KAPPA

    def sample_params(self, magnitude: float, rng: np.random.Generator) -> np.ndarray:
        u = rng.uniform(-1.0, 1.0, 2 * N_ARMS)
        u[rng.integers(2 * N_ARMS)] = rng.choice([-1.0, 1.0])
        return magnitude * MAX_KAPPA * u
