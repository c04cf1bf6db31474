"""Held-out procedural shape pairs for the correspondence benchmark (nothing is downloaded).

:func:`humanoid_pair` stands in for a FAUST / SMPL pair: a 1.7 m person with 6890 vertices in a
rest pose and in a second pose of the same mesh (same faces, same vertex order), so the ground
truth correspondence is the identity. The body is a smooth union of tapered capsules and
ellipsoids, meshed with :func:`fmgrasp_env.assets.sdf.mesh_sdf` and brought to the exact vertex
count by splitting or collapsing a few edges; the second pose is linear-blend skinning on a 17-bone skeleton with
weights diffused over the surface from each vertex's body part. The body is slightly
asymmetric, as real scans are: the left arm is longer and carries a wristwatch.

Axes: z up (feet at z = 0), the person faces -y, their left is +x. Metres.

Usage: ``python benchmarks/shapes.py OUT_DIR [--seed S] [--vertices N]`` writes
``humanoid_rest.obj`` and ``humanoid_posed.obj`` and prints counts, checks and distortion.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass
from pathlib import Path

# Run as a script, this folder (which holds benchmarks/correspondence.py) would shadow the
# correspondence package.
if __name__ == "__main__":
    sys.path[:] = [
        p for p in sys.path if Path(p or ".").resolve() != Path(__file__).resolve().parent
    ]

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

import correspondence as cr
from fmgrasp_env.assets.sdf import SDF, ellipsoid, mesh_sdf, project_to_surface

__all__ = ["Skeleton", "edge_distortion", "humanoid_pair", "render_pair", "surface_checks"]

RESULTS = Path(__file__).resolve().parent / "results"

_BLEND = 0.025  # m, smooth-union radius at the joints
_SPACING = 0.0075  # m, marching-cubes step (hands are ~4.5 cm thick)
_ARM_SPREAD = 40.0  # degrees between the hanging arms and the body in the rest pose
_SKIN_DIFFUSION = 0.05**2  # m², heat time that spreads the bone weights across a joint


# -- shape primitives ------------------------------------------------------------------------
def round_cone(a: np.ndarray, b: np.ndarray, ra: float, rb: float) -> SDF:
    """Exact SDF of the convex hull of two spheres (``a``, ``ra``) and (``b``, ``rb``), m."""
    a = np.asarray(a, dtype=float)
    ba = np.asarray(b, dtype=float) - a
    l2 = float(ba @ ba)
    rr = ra - rb
    a2 = l2 - rr * rr

    def f(p: np.ndarray) -> np.ndarray:
        pa = p - a
        y = pa @ ba
        z = y - l2
        x2 = np.sum((pa * l2 - y[:, None] * ba) ** 2, axis=1)
        y2 = y * y * l2
        z2 = z * z * l2
        k = np.sign(rr) * rr * rr * x2
        cone = (np.sqrt(x2 * a2 / l2) + y * rr) / l2 - ra
        end_b = np.sqrt(x2 + z2) / l2 - rb
        end_a = np.sqrt(x2 + y2) / l2 - ra
        d = np.where(np.sign(y) * a2 * y2 < k, end_a, cone)
        return np.where(np.sign(z) * a2 * z2 > k, end_b, d)

    return f


@dataclass(frozen=True)
class _Part:
    """One body part: its SDF, an axis-aligned box that contains it (m), and its bone."""

    sdf: SDF
    lo: np.ndarray
    hi: np.ndarray
    bone: str


def _cone_part(a, b, ra: float, rb: float, bone: str) -> _Part:
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    lo = np.minimum(a - ra, b - rb)
    hi = np.maximum(a + ra, b + rb)
    return _Part(round_cone(a, b, ra, rb), lo, hi, bone)


def _ellipsoid_part(centre, radii, bone: str, R: np.ndarray | None = None) -> _Part:
    c, r = np.asarray(centre, dtype=float), np.asarray(radii, dtype=float)
    half = r if R is None else np.sqrt(((R * r) ** 2).sum(axis=1))  # extent of R diag(r)
    return _Part(ellipsoid(c, r, R), c - half, c + half, bone)


def bounded_smooth_union(parts: list[_Part], k: float, margin: float) -> SDF:
    """:func:`~fmgrasp_env.assets.sdf.smooth_union` that evaluates a part only near its box.

    A point farther than ``margin`` (m) from a part's box skips that part. The result is exact
    wherever it is below ``margin - k`` and keeps its sign everywhere, which is all the mesher
    and the surface projection use; meshing a 28-part body this way is ~5x faster.
    """

    def f(p: np.ndarray) -> np.ndarray:
        d = np.full(len(p), 1.0)
        for part in parts:
            near = np.all((p >= part.lo - margin) & (p <= part.hi + margin), axis=1)
            idx = np.flatnonzero(near)
            if len(idx) == 0:
                continue
            e = part.sdf(p[idx])
            di = d[idx]
            h = np.clip(0.5 + 0.5 * (e - di) / k, 0.0, 1.0)
            d[idx] = e * (1 - h) + di * h - k * h * (1 - h)
        return d

    return f


def _frame(axis: np.ndarray, hint: np.ndarray) -> np.ndarray:
    """Rotation whose columns are (``axis``, a unit vector ⟂ axis near ``hint``, their cross)."""
    e0 = axis / np.linalg.norm(axis)
    e1 = hint - (hint @ e0) * e0
    e1 /= np.linalg.norm(e1)
    return np.column_stack([e0, e1, np.cross(e0, e1)])


def _rotation(axis: np.ndarray, angle: float) -> np.ndarray:
    """Rotation by ``angle`` (rad) about ``axis`` (Rodrigues)."""
    k = np.asarray(axis, dtype=float) / np.linalg.norm(axis)
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + np.sin(angle) * K + (1 - np.cos(angle)) * (K @ K)


# -- the body ----------------------------------------------------------------------------------
@dataclass(frozen=True)
class Skeleton:
    """Bones of the rest pose: a joint (pivot) per bone and its parent.

    Attributes:
        names: ``(b,)`` bone names, parents before children.
        parents: ``(b,)`` parent bone index, -1 for the root.
        joints: ``(b, 3)`` pivot of each bone in the rest pose, m.
    """

    names: tuple[str, ...]
    parents: np.ndarray
    joints: np.ndarray

    def index(self, name: str) -> int:
        return self.names.index(name)

    def pose(self, local: dict[str, np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
        """Forward kinematics: ``R (b, 3, 3)``, ``t (b, 3)`` mapping rest points to posed points.

        Args:
            local: rotation of a bone about its joint relative to its parent, in rest axes;
                bones left out keep the parent's motion.
        """
        n = len(self.names)
        R = np.empty((n, 3, 3))
        t = np.empty((n, 3))
        for b in range(n):
            Rl = local.get(self.names[b], np.eye(3))
            j = self.joints[b]
            p = self.parents[b]
            Rp, tp = (np.eye(3), np.zeros(3)) if p < 0 else (R[p], t[p])
            R[b] = Rp @ Rl
            t[b] = Rp @ (j - Rl @ j) + tp
        return R, t


def _body(rng: np.random.Generator) -> tuple[list[_Part], Skeleton]:
    """Body parts (each with the bone that carries it) and the skeleton.

    ``rng`` jitters the proportions by a few per cent; the left/right asymmetry is fixed.
    """

    def j(x: float, spread: float = 0.03) -> float:
        return x * (1.0 + spread * rng.uniform(-1.0, 1.0))

    parts: list[_Part] = []

    def ell(centre, radii, bone: str, R: np.ndarray | None = None) -> None:
        parts.append(_ellipsoid_part(centre, radii, bone, R))

    def cone(a, b, ra: float, rb: float, bone: str) -> None:
        parts.append(_cone_part(a, b, ra, rb, bone))

    # Torso, neck and head.
    hip_z = j(0.92, 0.015)
    ell([0, 0, hip_z + 0.01], [j(0.165), j(0.105), 0.11], "pelvis")
    ell([0, 0.005, hip_z + 0.15], [j(0.14), j(0.095), 0.14], "abdomen")
    chest_z = hip_z + 0.35
    ell([0, 0, chest_z], [j(0.175), j(0.11), 0.17], "chest")
    shoulder_z = chest_z + 0.125
    cone([-0.15, 0.005, shoulder_z], [0.15, 0.005, shoulder_z], 0.058, 0.058, "chest")
    neck_top = shoulder_z + 0.13
    cone([0, 0.005, shoulder_z], [0, 0.012, neck_top], 0.054, 0.048, "neck")
    head_c = np.array([0.0, -0.005, neck_top + 0.075])
    ell(head_c, [j(0.078), j(0.095), 0.11], "head")
    ell(head_c + np.array([0.0, -0.088, -0.012]), [0.013, 0.016, 0.024], "head")  # nose

    names = ["pelvis", "abdomen", "chest", "neck", "head"]
    parents = [-1, 0, 1, 2, 3]
    joints = [
        [0, 0, hip_z + 0.03],
        [0, 0, hip_z + 0.09],
        [0, 0, hip_z + 0.25],
        [0, 0, shoulder_z + 0.02],
        [0, 0, neck_top],
    ]

    def bone(name: str, parent: str, joint: np.ndarray) -> None:
        names.append(name)
        parents.append(names.index(parent))
        joints.append(list(joint))

    # Arms hanging _ARM_SPREAD out from the body; the left one is 3 % longer and wears a watch.
    upper_arm, forearm = j(0.29), j(0.25)
    for side, s, stretch in (("l", 1.0, 1.03), ("r", -1.0, 1.0)):
        d = np.array([s * np.sin(np.radians(_ARM_SPREAD)), 0.0, -np.cos(np.radians(_ARM_SPREAD))])
        shoulder = np.array([s * 0.185, 0.0, shoulder_z - 0.005 * s])  # left a bit lower
        elbow = shoulder + upper_arm * stretch * d
        wrist = elbow + forearm * stretch * d
        cone(shoulder, elbow, 0.05, 0.04, f"upper_arm_{side}")
        cone(elbow, wrist, 0.039, 0.028, f"forearm_{side}")
        palm = _frame(d, np.array([0.0, -1.0, 0.0]))  # flat in the plane of d and the front
        ell(wrist + 0.085 * d, [0.09, 0.048, 0.022], f"hand_{side}", palm)
        if side == "l":
            back = np.cross([0.0, -1.0, 0.0], d)  # outward normal of the back of the wrist
            back /= np.linalg.norm(back)
            watch = _frame(d, back)[:, [0, 2, 1]]  # thin along ``back``
            ell(wrist - 0.03 * d + 0.026 * back, [0.018, 0.018, 0.008], "forearm_l", watch)
        bone(f"upper_arm_{side}", "chest", shoulder)
        bone(f"forearm_{side}", f"upper_arm_{side}", elbow)
        bone(f"hand_{side}", f"forearm_{side}", wrist)

    # Legs in a slight A stance, and feet pointing forward.
    thigh, foot = j(0.085), j(0.12)
    for side, s in (("l", 1.0), ("r", -1.0)):
        hip = np.array([s * 0.095, 0.0, hip_z - 0.02])
        ankle = np.array([s * 0.135, 0.01, 0.085])
        knee = np.array([s * 0.115, -0.005, 0.5 * (hip[2] + ankle[2]) + 0.01])
        cone(hip, knee, thigh, 0.056, f"thigh_{side}")
        cone(knee, ankle, 0.053, 0.036, f"shin_{side}")
        ell([s * 0.14, -0.045, 0.042], [0.045, foot, 0.042], f"foot_{side}")
        bone(f"thigh_{side}", "pelvis", hip)
        bone(f"shin_{side}", f"thigh_{side}", knee)
        bone(f"foot_{side}", f"shin_{side}", ankle)

    skeleton = Skeleton(tuple(names), np.array(parents), np.array(joints, dtype=float))
    return parts, skeleton


def _second_pose(skeleton: Skeleton, rng: np.random.Generator) -> dict[str, np.ndarray]:
    """Joint rotations of the second pose, each angle jittered by up to ±3°."""

    def deg(a: float) -> float:
        return np.radians(a + rng.uniform(-3.0, 3.0))

    z = np.array([0.0, 0.0, 1.0])
    front = np.array([0.0, -1.0, 0.0])

    # Flexion axis of a limb bone: turning about it by a positive angle swings the bone's far
    # end towards the front.
    def flex(child: str) -> np.ndarray:
        b = skeleton.index(child)
        d = skeleton.joints[b] - skeleton.joints[skeleton.parents[b]]
        return np.cross(d / np.linalg.norm(d), front)

    return {
        "abdomen": _rotation(z, deg(7.0)),  # the torso twists to its left
        "chest": _rotation(z, deg(8.0)),
        "neck": _rotation(z, deg(12.0)),  # the head turns further and nods a little
        "head": _rotation(z, deg(20.0)) @ _rotation([1.0, 0.0, 0.0], deg(-8.0)),
        "upper_arm_r": _rotation([0.0, 1.0, 0.0], deg(62.0)),  # right arm raised sideways
        "forearm_r": _rotation(flex("hand_r"), deg(15.0)),
        "upper_arm_l": _rotation(flex("forearm_l"), deg(20.0)),  # left elbow bent forward
        "forearm_l": _rotation(flex("hand_l"), deg(75.0)),
        "hand_l": _rotation(flex("hand_l"), deg(-15.0)),
        "thigh_r": _rotation([-1.0, 0.0, 0.0], deg(25.0)),  # right knee lifted and bent
        "shin_r": _rotation([1.0, 0.0, 0.0], deg(55.0)),
        "foot_r": _rotation([-1.0, 0.0, 0.0], deg(15.0)),
        "thigh_l": _rotation([0.0, 1.0, 0.0], deg(-4.0)),
    }


# -- meshing ----------------------------------------------------------------------------------
def _edges(faces: np.ndarray) -> np.ndarray:
    e = np.sort(np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]]), axis=1)
    return np.unique(e, axis=0)


def _split_longest(
    vertices: np.ndarray, faces: np.ndarray, sdf: SDF
) -> tuple[np.ndarray, np.ndarray]:
    """Split the longest edge at its midpoint (projected onto the surface): one vertex more."""
    e = _edges(faces)
    a, b = e[np.argmax(np.linalg.norm(vertices[e[:, 0]] - vertices[e[:, 1]], axis=1))]
    m = len(vertices)
    mid = project_to_surface(sdf, 0.5 * (vertices[a] + vertices[b])[None])
    both = np.flatnonzero(np.any(faces == a, axis=1) & np.any(faces == b, axis=1))
    new_faces = [faces[np.setdiff1d(np.arange(len(faces)), both)]]
    for i in both:  # the two faces on the edge; keep their orientation
        f = faces[i]
        k = next(k for k in range(3) if {f[k], f[(k + 1) % 3]} == {a, b})
        u, v, w = f[k], f[(k + 1) % 3], f[(k + 2) % 3]
        new_faces.append(np.array([[u, m, w], [m, v, w]]))
    return np.vstack([vertices, mid]), np.concatenate(new_faces).astype(np.int64)


def _collapse_shortest(
    vertices: np.ndarray, faces: np.ndarray, sdf: SDF
) -> tuple[np.ndarray, np.ndarray]:
    """Collapse the shortest edge whose ends share exactly two neighbours: one vertex fewer."""
    e = _edges(faces)
    lengths = np.linalg.norm(vertices[e[:, 0]] - vertices[e[:, 1]], axis=1)

    def ring(x: int) -> set[int]:
        return set(faces[np.any(faces == x, axis=1)].ravel().tolist()) - {x}

    for i in np.argsort(lengths):
        a, b = e[i]
        if len(ring(a) & ring(b)) == 2:  # link condition: the result stays a manifold
            break
    else:
        raise RuntimeError("no collapsible edge")
    v = vertices.copy()
    v[a] = project_to_surface(sdf, 0.5 * (v[a] + v[b])[None])[0]
    f = faces[~np.any(faces == a, axis=1) | ~np.any(faces == b, axis=1)]
    f = np.where(f == b, a, f)
    last = len(v) - 1  # move the last vertex into the freed slot
    v[b] = v[last]
    f = np.where(f == last, b, f)
    return v[:last], f


def mesh_to_count(
    sdf: SDF, bounds: tuple, spacing: float, n_vertices: int
) -> tuple[np.ndarray, np.ndarray]:
    """:func:`~fmgrasp_env.assets.sdf.mesh_sdf`, then edge splits / collapses to exactly
    ``n_vertices`` (decimation usually lands on it or a few vertices off)."""
    v, f = mesh_sdf(sdf, bounds, spacing, n_vertices)
    return _fix_count(v, f, sdf, n_vertices)


def _fix_count(
    v: np.ndarray, f: np.ndarray, sdf: SDF, n_vertices: int
) -> tuple[np.ndarray, np.ndarray]:
    """Split the longest or collapse the shortest edges until there are ``n_vertices``."""
    if abs(len(v) - n_vertices) > 50:
        raise RuntimeError(f"decimation gave {len(v)} vertices, asked for {n_vertices}")
    while len(v) < n_vertices:
        v, f = _split_longest(v, f, sdf)
    while len(v) > n_vertices:
        v, f = _collapse_shortest(v, f, sdf)
    return v, f


# -- skinning ---------------------------------------------------------------------------------
def skinning_weights(
    vertices: np.ndarray, faces: np.ndarray, labels: np.ndarray, n_bones: int, heat_time: float
) -> np.ndarray:
    """Bone weights ``(n, n_bones)``: one-hot ``labels`` diffused by heat over the surface.

    One implicit heat step ``(M + heat_time L) W = M W0`` (cotangent ``L``, lumped ``M``, time
    in m²) blends the weights over a band of ~``sqrt(heat_time)`` m around each joint, measured
    along the skin.
    """
    W0 = np.zeros((len(vertices), n_bones))
    W0[np.arange(len(vertices)), labels] = 1.0
    M = sp.diags(cr.lumped_mass(vertices, faces))
    A = (M + heat_time * cr.cotangent_stiffness(vertices, faces)).tocsc()
    W = spla.splu(A).solve(np.asarray(M @ W0))
    W = np.clip(W, 0.0, None)
    return W / W.sum(axis=1, keepdims=True)


def skin(vertices: np.ndarray, weights: np.ndarray, R: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Linear-blend skinning: ``v' = Σ_b w_b (R_b v + t_b)``; ``R (b, 3, 3)``, ``t (b, 3)``."""
    per_bone = np.einsum("bij,nj->nbi", R, vertices) + t[None]
    return np.einsum("nb,nbi->ni", weights, per_bone)


def edge_distortion(rest: np.ndarray, posed: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """``(e,)`` relative edge-length change ``|l'/l - 1|`` of every edge."""
    e = _edges(faces)
    l0 = np.linalg.norm(rest[e[:, 0]] - rest[e[:, 1]], axis=1)
    l1 = np.linalg.norm(posed[e[:, 0]] - posed[e[:, 1]], axis=1)
    return np.abs(l1 / l0 - 1.0)


# -- the pair ---------------------------------------------------------------------------------
def humanoid_pair(n_vertices: int = 6890, seed: int = 0) -> tuple[cr.Mesh, cr.Mesh]:
    """A person in a rest pose and in a second pose, same faces and vertex order.

    The rest pose stands with arms 40° out from the body; the second pose raises the right arm,
    bends the left elbow forward, lifts and bends the right knee, turns the head and twists the
    torso a little. Both are closed genus-0 manifolds, 1.7 m tall, with exactly ``n_vertices``
    vertices and ``2 (n_vertices - 2)`` faces.

    Args:
        n_vertices: vertex count of both meshes (FAUST / SMPL: 6890).
        seed: jitters proportions (±3 %) and joint angles (±3°); the same seed gives the same
            pair.

    Returns:
        ``(rest, posed)`` :class:`correspondence.Mesh`; vertex ``i`` of one is vertex ``i`` of the
        other (the ground truth is the identity).
    """
    if not 1000 <= n_vertices <= 30_000:
        raise ValueError(f"n_vertices must be in [1000, 30000], got {n_vertices}")
    rng = np.random.default_rng(seed)
    parts, skeleton = _body(rng)
    sdf = bounded_smooth_union(parts, k=_BLEND, margin=_BLEND + 0.025)
    lo = np.min([p.lo for p in parts], axis=0) - 0.02
    hi = np.max([p.hi for p in parts], axis=0) + 0.02
    rest, faces = mesh_to_count(sdf, (lo, hi), _SPACING, n_vertices)

    inside = np.stack([p.sdf(rest) for p in parts], axis=1)
    bone_of_part = np.array([skeleton.index(p.bone) for p in parts])
    labels = bone_of_part[np.argmin(inside, axis=1)]
    W = skinning_weights(rest, faces, labels, len(skeleton.names), _SKIN_DIFFUSION)
    R, t = skeleton.pose(_second_pose(skeleton, rng))
    posed = skin(rest, W, R, t)
    return cr.Mesh(rest, faces, name="humanoid_rest"), cr.Mesh(posed, faces, name="humanoid_posed")


# -- figure -----------------------------------------------------------------------------------
def render_pair(rest: cr.Mesh, posed: cr.Mesh, path: Path) -> None:
    """Front and side views of both poses, coloured by the rest pose's x (left-right) coordinate
    and banded every 10 cm of its height, so corresponding vertices have the same colour."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    centre = rest.vertices[rest.faces].mean(axis=1)
    x, z = centre[:, 0], centre[:, 2]
    rank = np.argsort(np.argsort(x)) / len(x)  # by rank, so the torso gets colours too
    base = matplotlib.colormaps["turbo"](0.05 + 0.9 * rank)[:, :3]
    base = base * np.where(np.floor(z / 0.1) % 2 == 0, 1.0, 0.7)[:, None]
    light = np.array([-0.4, -1.0, 0.6])
    light /= np.linalg.norm(light)
    views = [
        (rest, -70.0, "rest, front"),
        (posed, -70.0, "posed, front"),
        (rest, -20.0, "rest, from its left"),
        (posed, -20.0, "posed, from its left"),
    ]
    fig = plt.figure(figsize=(16, 5.2))
    for i, (mesh, azim, label) in enumerate(views):
        ax = fig.add_subplot(1, len(views), i + 1, projection="3d")
        tri = mesh.vertices[mesh.faces]
        n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
        n /= np.linalg.norm(n, axis=1, keepdims=True)
        a = np.radians(azim)
        view_light = _rotation([0, 0, 1], a + np.pi / 2) @ light  # light from the camera side
        shade = 0.35 + 0.65 * np.clip(n @ view_light, 0.0, 1.0)
        ax.add_collection3d(
            Poly3DCollection(tri, facecolors=base * shade[:, None], edgecolors="none")
        )
        c = 0.5 * (mesh.vertices.min(axis=0) + mesh.vertices.max(axis=0))
        r = 0.9
        ax.set(xlim=(c[0] - r, c[0] + r), ylim=(c[1] - r, c[1] + r), zlim=(c[2] - r, c[2] + r))
        ax.set_box_aspect((1, 1, 1), zoom=1.6)
        ax.view_init(elev=10.0, azim=azim)
        ax.set_proj_type("ortho")
        ax.set_axis_off()
        fig.text((i + 0.5) / len(views), 0.03, label, ha="center", fontsize=12)
    fig.suptitle(
        f"{rest.n_vertices} vertices, {rest.n_faces} faces, same vertex order; colour: rest-pose x"
        " (left-right), bands: rest-pose height (10 cm)"
    )
    fig.subplots_adjust(left=0, right=1, bottom=0, top=0.92, wspace=0)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)


# -- checks -----------------------------------------------------------------------------------
def surface_checks(mesh: cr.Mesh) -> dict[str, object]:
    """Closed-surface checks: Euler genus, watertightness, orientation, self-intersections."""
    import open3d as o3d
    import trimesh

    v, f = np.asarray(mesh.vertices), np.asarray(mesh.faces)
    tm = trimesh.Trimesh(v, f, process=False)
    o3 = o3d.geometry.TriangleMesh(
        o3d.utility.Vector3dVector(v.copy()), o3d.utility.Vector3iVector(f.astype(np.int32))
    )
    chi = len(v) - len(_edges(f)) + len(f)
    return {
        "genus": (2 - chi) // 2,
        "watertight": mesh.is_watertight and tm.is_watertight,
        "edge_manifold": o3.is_edge_manifold(allow_boundary_edges=False),
        "vertex_manifold": o3.is_vertex_manifold(),
        "winding_consistent": tm.is_winding_consistent,
        "volume_m3": float(tm.volume),
        "self_intersecting_faces": len(np.asarray(o3.get_self_intersecting_triangles())),
    }


def _match_accuracy(rest: cr.Mesh, posed: cr.Mesh, seed: int) -> None:
    """``match(rest, shuffled posed, "fm")``: time and share of targets near the truth."""
    import time

    perm = np.random.default_rng(seed).permutation(posed.n_vertices)
    target = posed.permuted(perm)  # target vertex i is posed (and rest) vertex perm[i]
    t0 = time.perf_counter()
    res = cr.match(rest, target, method="fm")
    elapsed = time.perf_counter() - t0
    d = cr.GeodesicOracle(rest).pairwise(res.target_to_source, perm)
    scale = np.sqrt(rest.area)
    print(f"fm match: {elapsed:.1f} s; mean geodesic error {d.mean() / scale:.4f} √area")
    for r in (0.025, 0.05, 0.10):
        print(f"  targets within {100 * r:.1f} cm of the truth: {np.mean(d <= r):.3f}")


def main(argv: list[str] | None = None) -> None:
    import argparse
    import time

    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("out_dir", type=Path, help="folder for the two OBJ files")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--vertices", type=int, default=6890)
    parser.add_argument("--figure", type=Path, default=RESULTS / "humanoid_pair.png")
    parser.add_argument("--match", action="store_true", help="also run match(..., 'fm') once")
    args = parser.parse_args(argv)

    t0 = time.perf_counter()
    rest, posed = humanoid_pair(args.vertices, args.seed)
    elapsed = time.perf_counter() - t0
    args.out_dir.mkdir(parents=True, exist_ok=True)
    for mesh in (rest, posed):
        mesh.save(args.out_dir / f"{mesh.name}.obj")
    ext = np.ptp(rest.vertices, axis=0)
    print(f"generated in {elapsed:.1f} s (seed {args.seed}); wrote {args.out_dir}/")
    print(f"rest extent x/y/z: {ext[0]:.3f} / {ext[1]:.3f} / {ext[2]:.3f} m")
    for mesh in (rest, posed):
        checks = ", ".join(f"{k} {v}" for k, v in surface_checks(mesh).items())
        print(f"{mesh.name}: {mesh.n_vertices} vertices, {mesh.n_faces} faces; {checks}")
    print(f"same faces: {np.array_equal(rest.faces, posed.faces)}")
    d = edge_distortion(rest.vertices, posed.vertices, rest.faces)
    print(
        f"edge-length distortion |l'/l - 1|: median {np.median(d):.4f}, "
        f"95th percentile {np.percentile(d, 95):.4f}, max {d.max():.3f}, "
        f"share above 5 % {np.mean(d > 0.05):.3f}"
    )
    if args.figure:
        render_pair(rest, posed, args.figure)
        print(f"figure: {args.figure}")
    if args.match:
        _match_accuracy(rest, posed, args.seed)


if __name__ == "__main__":
    main()
