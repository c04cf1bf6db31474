"""Power cable: a 0.7 m flexible cord (9 mm) with a moulded plug at one end (the selected region).

The surface is a generalised cylinder meshed directly (rings of a superellipse cross-section), which
gives regular triangles along the thin cord; configurations bend the cord in the table plane.
"""

from __future__ import annotations

import numpy as np

from fmgrasp_env.assets.families import rod
from fmgrasp_env.assets.families.base import Template

__all__ = ["Cable"]

LENGTH = 0.70  # m, plug face to cord end
CORD_RADIUS = 0.0045  # m (9 mm cord)
PLUG_HALF = (0.013, 0.009)  # m, half width (y) and half height (z) of the plug body
PLUG_END = 0.042  # m, end of the plug body
RELIEF_END = 0.062  # m, end of the strain relief taper
PLUG_REGION_END = 0.052  # m, arc length up to which vertices are labelled "plug"
STRAIGHT = RELIEF_END + 0.01  # m, the plug and relief never bend
MIN_BEND_RADIUS = 0.04  # m
RING_POINTS = 12
N_RINGS = 236
N_KAPPA = 2000


def _profile(s: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Half width, half height and superellipse exponent of the cross-section at ``s``."""
    a = np.full_like(s, CORD_RADIUS)
    b = np.full_like(s, CORD_RADIUS)
    p = np.full_like(s, 2.0)
    plug = s <= PLUG_END
    a[plug], b[plug], p[plug] = PLUG_HALF[0], PLUG_HALF[1], 4.0
    taper = (s > PLUG_END) & (s < RELIEF_END)
    u = (s[taper] - PLUG_END) / (RELIEF_END - PLUG_END)
    w = 0.5 - 0.5 * np.cos(np.pi * u)
    a[taper] = (1 - w) * PLUG_HALF[0] * 0.62 + w * CORD_RADIUS
    b[taper] = (1 - w) * PLUG_HALF[1] * 0.75 + w * CORD_RADIUS
    p[taper] = 4.0 - 2.0 * w
    return a, b, p


def _mesh() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Vertices, faces and arc length of the generalised-cylinder cable (rest: along +x)."""
    cap = 0.004  # m, rounding length of each end
    # Denser rings on the plug, where the cross-section is large.
    s_plug = np.linspace(cap, PLUG_END, 18)
    s_relief = np.linspace(PLUG_END, RELIEF_END, 8)[1:]
    s_cord = np.linspace(RELIEF_END, LENGTH - cap, N_RINGS - 25 - 4)[1:]
    cap_front = cap * (1 - np.cos(np.linspace(0.35, 1.0, 3) * np.pi / 2))
    cap_back = LENGTH - cap_front[::-1]
    s = np.concatenate([cap_front, s_plug, s_relief, s_cord, cap_back])
    a, b, p = _profile(np.clip(s, cap, LENGTH - cap))
    scale = np.ones_like(s)
    front = s < cap
    back = s > LENGTH - cap
    scale[front] = np.sqrt(1 - ((cap - s[front]) / cap) ** 2)
    scale[back] = np.sqrt(1 - ((s[back] - (LENGTH - cap)) / cap) ** 2)
    phi = np.linspace(0, 2 * np.pi, RING_POINTS, endpoint=False)
    ring = []
    for i in range(len(s)):
        twist = 0.5 * (i % 2) * (2 * np.pi / RING_POINTS)  # stagger rings: near-equilateral faces
        c, sn = np.cos(phi + twist), np.sin(phi + twist)
        y = a[i] * scale[i] * np.sign(c) * np.abs(c) ** (2 / p[i])
        z = b[i] * scale[i] * np.sign(sn) * np.abs(sn) ** (2 / p[i])
        # Every cross-section rests on the table: its centre sits at its half height.
        ring.append(np.stack([np.full(RING_POINTS, s[i]), y, z + b[i]], axis=1))
    body = np.concatenate(ring)
    poles = np.array([[0.0, 0.0, b[0]], [LENGTH, 0.0, b[-1]]])
    vertices = np.concatenate([body, poles])
    faces = rod.ring_tube_faces(len(s), RING_POINTS)
    faces_arr = np.asarray(faces, dtype=np.int64)
    # Orient outward: x runs along the cable and ring angle runs y -> z, so fix by volume sign.
    t = vertices[faces_arr]
    vol = np.einsum("ij,ij->i", t[:, 0], np.cross(t[:, 1], t[:, 2])).sum()
    if vol < 0:
        faces_arr = faces_arr[:, ::-1].copy()
    arc = np.clip(vertices[:, 0], 0.0, LENGTH)
    return vertices, faces_arr, arc


class Cable(rod.BentRod):
    """Power cable with a plug; parameters are the curvature at 8 control points of the cord."""

    name = "cable"
    default_region = "plug"
    mass = 0.10
    friction = 0.9
    description = "0.70 m power cord, 9 mm, with a 26 x 18 x 42 mm moulded plug"
    n_ctrl = 8
    max_turning = 10.0  # rad, total absolute turning at magnitude 1 (the C4 coil)
    length = LENGTH
    n_kappa = N_KAPPA
    clear_skip = 0.06  # m
    clear_distance = 4 * CORD_RADIUS

    def build_template(self) -> Template:
        v, f, arc = _mesh()
        labels = (arc > PLUG_REGION_END).astype(np.int64)  # 0 plug, 1 cable
        offsets = v - np.stack([arc, np.zeros_like(arc), np.zeros_like(arc)], axis=1)
        return Template(v, f, labels, ("plug", "cable"), {"arc": arc, "offsets": offsets})

    def kappa(self, params: np.ndarray) -> np.ndarray:
        """Curvature profile ``(N_KAPPA,)`` 1/m: zero on the plug, smooth along the cord."""
        s = np.linspace(0.0, LENGTH, N_KAPPA)
        ctrl_s = np.linspace(STRAIGHT, LENGTH, self.n_ctrl)
        k = np.interp(s, ctrl_s, params)
        ramp = np.clip((s - STRAIGHT) / 0.03, 0.0, 1.0)
        k = k * ramp
        return np.clip(k, -1 / MIN_BEND_RADIUS, 1 / MIN_BEND_RADIUS)

    def designs(self, u: np.ndarray) -> dict[int, np.ndarray]:
        n = len(u)
        return {
            1: np.full(n, 2.6),  # gentle arc, about 95 degrees
            2: 7.0 * np.cos(np.pi * u * 1.15),  # S-curve
            3: np.full(n, 9.0),  # loop, about 320 degrees
            4: 1 / np.interp(u, [0, 1], [0.09, 0.04]),  # inward spiral coil, about 1.6 turns
        }

    def collision_chunks(self, template: Template) -> np.ndarray:
        """Plug body, strain relief, then 15 mm sections of cord."""
        arc = template.rig["arc"]
        cord = 2 + np.floor((arc - RELIEF_END) / 0.015).astype(np.int64)
        return np.where(arc <= PLUG_END, 0, np.where(arc <= RELIEF_END, 1, cord))
