"""Garden hose: 0.62 m of 19 mm hose with a fitting at each end, the two nearly alike.

A validation family (never used for tuning): the hose is a long, nearly uniform tube whose two
ends differ only in detail. Both fittings have the same envelope (46 mm long, an octagonal nut
28.6 mm across flats, a round ferrule); the female end's nut (the selected region) runs from the
end face, while the male end has a 10 mm round thread stub in front of a shorter nut. Intrinsic
matching sees a tube whose Laplacian eigenfunctions are nearly symmetric under swapping the
ends, so a map that flips the hose end to end costs little.

The surface is a generalised cylinder meshed directly (rings of a circle-to-octagon
cross-section), like the cable; configurations bend the hose in the table plane.
"""

from __future__ import annotations

import numpy as np

from fmgrasp_env.assets.families import rod
from fmgrasp_env.assets.families.base import Template

__all__ = ["Hose"]

LENGTH = 0.62  # m, end face to end face
HOSE_R = 0.0095  # m (19 mm hose)
FERRULE_R = 0.0118  # m, crimped sleeve holding the hose on each fitting
NUT_R = 0.0155  # m, circumradius of both octagonal nuts (28.6 mm across flats)
STUB_R = 0.0112  # m, the male end's thread stub
NUT_END = 0.024  # m, from the end face to the end of either nut
STUB_LEN = 0.010  # m, the male end's stub (the female nut runs the full NUT_END)
FITTING_LEN = 0.046  # m, each fitting from its end face; the selected region
STRAIGHT = FITTING_LEN + 0.01  # m, the fittings and their hose collar never bend
MIN_BEND_RADIUS = 0.06  # m, tighter and a real hose kinks
RING_POINTS = 16
N_KAPPA = 2000


def _smoothstep(x: np.ndarray, a: float, b: float) -> np.ndarray:
    u = np.clip((x - a) / (b - a), 0.0, 1.0)
    return u * u * (3 - 2 * u)


def _fitting(t: np.ndarray, stub: float) -> tuple[np.ndarray, np.ndarray]:
    """Radius and polygon weight at distance ``t`` from an end face: a round stub of length
    ``stub`` (0: none), the octagonal nut, the round ferrule and its taper onto the hose."""
    r = np.where(t < stub, STUB_R, np.where(t < NUT_END, NUT_R, FERRULE_R))
    taper = _smoothstep(t, FITTING_LEN - 0.006, FITTING_LEN)
    r = np.where(t > FITTING_LEN - 0.006, FERRULE_R + (HOSE_R - FERRULE_R) * taper, r)
    return r, ((t >= stub) & (t < NUT_END)).astype(float)


def _profile(s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Radius (m) and polygon weight in [0, 1] of the cross-section at arc length ``s``.

    The female end (s = 0) is all nut up to the ferrule; the male end has the thread stub in
    front of a shorter nut.
    """
    r = np.full_like(s, HOSE_R)
    polygon = np.zeros_like(s)
    a = s < FITTING_LEN
    r[a], polygon[a] = _fitting(s[a], 0.0)
    b = s > LENGTH - FITTING_LEN
    r[b], polygon[b] = _fitting(LENGTH - s[b], STUB_LEN)
    return r, polygon


def _ring(phi: np.ndarray, radius: float, polygon: float) -> tuple[np.ndarray, np.ndarray]:
    """``y, z`` of a cross-section between a circle and an octagon with flats at the bottom and
    sides: it rests on a flat, and pads closing across it press on two parallel flats."""
    sector = np.mod(phi + np.pi / 8, np.pi / 4) - np.pi / 8  # 0 at a flat's middle
    octagon = np.cos(np.pi / 8) / np.cos(sector)
    rho = radius * ((1 - polygon) + polygon * octagon)
    return rho * np.cos(phi), rho * np.sin(phi)


def _mesh() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Vertices, faces and arc length of the hose (rest: along +x, every section on the table)."""
    cap = 0.003  # m, rounding length of each end face
    # The caps end at s = cap, so the fittings' rings start one step in (a repeated ring would
    # make flat, zero-area faces across the octagon's flats).
    s_a = np.linspace(cap, FITTING_LEN, 25)[1:]
    s_hose = np.linspace(FITTING_LEN, LENGTH - FITTING_LEN, 139)[1:-1]
    s_b = np.linspace(LENGTH - FITTING_LEN, LENGTH - cap, 25)[:-1]
    cap_front = cap * (1 - np.cos(np.linspace(0.3, 1.0, 4) * np.pi / 2))
    s = np.concatenate([cap_front, s_a, s_hose, s_b, LENGTH - cap_front[::-1]])
    radius, polygon = _profile(np.clip(s, cap, LENGTH - cap))
    scale = np.ones_like(s)
    front, back = s < cap, s > LENGTH - cap
    scale[front] = np.sqrt(1 - ((cap - s[front]) / cap) ** 2)
    scale[back] = np.sqrt(1 - ((s[back] - (LENGTH - cap)) / cap) ** 2)
    phi = np.linspace(0, 2 * np.pi, RING_POINTS, endpoint=False)
    rings, heights = [], []
    for i in range(len(s)):
        twist = 0.5 * (i % 2) * (2 * np.pi / RING_POINTS)  # stagger rings: near-equilateral faces
        y, z = _ring(phi + twist, radius[i], polygon[i])
        # Every cross-section rests on the table: its lowest point (of the full section) at z = 0.
        _, z_full = _ring(np.linspace(0, 2 * np.pi, 360, endpoint=False), radius[i], polygon[i])
        heights.append(-z_full.min())
        rings.append(
            np.stack([np.full(RING_POINTS, s[i]), scale[i] * y, scale[i] * z + heights[-1]], axis=1)
        )
    poles = np.array([[0.0, 0.0, heights[0]], [LENGTH, 0.0, heights[-1]]])
    vertices = np.concatenate([*rings, poles])
    faces = rod.ring_tube_faces(len(s), RING_POINTS)
    faces_arr = np.asarray(faces, dtype=np.int64)
    t = vertices[faces_arr]
    if np.einsum("ij,ij->i", t[:, 0], np.cross(t[:, 1], t[:, 2])).sum() < 0:
        faces_arr = faces_arr[:, ::-1].copy()
    return vertices, faces_arr, np.clip(vertices[:, 0], 0.0, LENGTH)


class Hose(rod.BentRod):
    """Garden hose; parameters are the curvature (1/m) at 8 control points along the hose."""

    name = "hose"
    default_region = "female_end"
    mass = 0.19  # 0.53 m of 5/8" hose at ~0.2 kg/m plus two brass fittings (~40 g each)
    friction = 0.8
    description = "0.62 m garden hose, 19 mm, two 46 mm fittings with 29 mm octagonal nuts"
    n_ctrl = 8
    max_turning = 5.0  # rad, total absolute turning at magnitude 1 (the C4 spiral)
    length = LENGTH
    n_kappa = N_KAPPA
    clear_skip = 0.1  # m: parts more than 0.1 m apart along the hose stay a fitting apart
    clear_distance = 2.2 * NUT_R

    def build_template(self) -> Template:
        v, f, arc = _mesh()
        labels = np.where(arc <= FITTING_LEN, 0, np.where(arc >= LENGTH - FITTING_LEN, 2, 1))
        offsets = v - np.stack([arc, np.zeros_like(arc), np.zeros_like(arc)], axis=1)
        return Template(
            v,
            f,
            labels.astype(np.int64),
            ("female_end", "hose", "male_end"),
            {"arc": arc, "offsets": offsets},
        )

    def kappa(self, params: np.ndarray) -> np.ndarray:
        """Curvature profile ``(N_KAPPA,)`` 1/m: zero on the fittings, smooth along the hose."""
        s = np.linspace(0.0, LENGTH, N_KAPPA)
        k = np.interp(s, np.linspace(STRAIGHT, LENGTH - STRAIGHT, self.n_ctrl), params)
        ramp = _smoothstep(s, STRAIGHT, STRAIGHT + 0.03) * (
            1 - _smoothstep(s, LENGTH - STRAIGHT - 0.03, LENGTH - STRAIGHT)
        )
        return np.clip(k * ramp, -1 / MIN_BEND_RADIUS, 1 / MIN_BEND_RADIUS)

    def designs(self, u: np.ndarray) -> dict[int, np.ndarray]:
        n = len(u)
        return {
            1: np.full(n, 2.2),  # gentle arc, about 65 degrees
            2: 6.0 * np.cos(np.pi * u),  # S-curve
            3: 5.0 + 3.0 * u,  # U-turn tightening towards the male end
            4: 1 / np.interp(u, [0, 1], [0.14, 0.06]),  # inward spiral, about 290 degrees
        }

    def collision_chunks(self, template: Template) -> np.ndarray:
        """Each fitting in three pieces (stub or front of the nut, nut, ferrule); 15 mm sections
        of hose."""
        arc = template.rig["arc"]
        t = np.minimum(arc, LENGTH - arc)
        fitting = np.digitize(t, [STUB_LEN, NUT_END, FITTING_LEN]) + 3 * (arc > LENGTH / 2)
        hose = 6 + np.floor((arc - FITTING_LEN) / 0.015).astype(np.int64)
        return np.where(t < FITTING_LEN, fitting, hose)
