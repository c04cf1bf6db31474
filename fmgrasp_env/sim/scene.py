"""Compose the grasping scene: iiwa 14 + PG 70 + table + one rigid object, as one MuJoCo model.

The robot and gripper come from ``models/iiwa14`` and ``models/pg70`` (MJCF files we wrote); the
gripper is attached to the flange site with :meth:`mujoco.MjSpec.attach`. The table top is the
plane ``z = TABLE_TOP_Z`` of the world (= robot base) frame, and the robot base stands on it.
The object is either a dataset object (visual mesh, convex hulls for collision, mass, friction)
or a primitive :class:`Prop`; it gets a free joint and is placed on the table at
``T_world_object``. :func:`build_scene` then lets it come to rest there (arm at home) and starts
the scene, and every reset, from that rest pose, so the wrist cameras see the object where the
gripper will meet it (``SceneOptions.settle_time``).

Contact settings (:class:`SceneOptions`) and the measurements behind them are in
``benchmarks/results/simulation.md``.
"""

from __future__ import annotations

import functools
import os
from dataclasses import dataclass, field
from typing import Any, Literal, NamedTuple, Protocol, runtime_checkable

import mujoco
import numpy as np

from fmgrasp_env.errors import SceneError
from fmgrasp_env.frames import rot_z
from fmgrasp_env.paths import model_path
from fmgrasp_env.sim.gripper import PG70

__all__ = [
    "ARM_JOINTS",
    "HOME_Q",
    "TABLE_TOP_Z",
    "CameraIntrinsics",
    "MeshObject",
    "Placement",
    "Prop",
    "Scene",
    "SceneOptions",
    "bar_prop",
    "box_prop",
    "build_scene",
    "compose_spec",
    "cylinder_prop",
    "random_object_pose",
]

#: Height of the table top in the world frame, m (the robot base stands on the table).
TABLE_TOP_Z = 0.0
ARM_JOINTS = tuple(f"joint{i}" for i in range(1, 8))
#: Arm configuration of the ``home`` keyframe, rad: gripper above the table, pointing down.
HOME_Q = (0.0, 0.45, 0.0, -1.45, 0.0, 1.25, 0.0)

#: Vertices kept of each convex collision hull (CoACD gives up to 64). Fewer vertices give a long
#: flat hull resting on the table fewer contacts, so faster steps; too few change the hull's shape
#: enough to tip an object over at rest. At 48 the objects rest as on their full hulls
#: (measurements in ``docs/decisions.md``).
_MAX_HULL_VERTICES = 48


@runtime_checkable
class MeshObject(Protocol):
    """What :func:`compose_spec` needs from a dataset object (``fmgrasp_env.assets.dataset``)."""

    @property
    def mesh_path(self) -> object: ...
    @property
    def hull_paths(self) -> tuple[object, ...]: ...
    @property
    def mass(self) -> float: ...
    @property
    def friction(self) -> float: ...


@dataclass(frozen=True)
class Prop:
    """A primitive rigid prop; its frame is at the centre of its bottom face (like dataset meshes).

    Attributes:
        kind: ``"box"`` or ``"cylinder"`` (cylinder axis along the object z).
        size: box full extents (x, y, z) in m; cylinder (radius, height, unused) in m.
        mass: kg.
        friction: sliding friction coefficient.
        name: label used in reports.
    """

    kind: Literal["box", "cylinder"]
    size: tuple[float, float, float]
    mass: float
    friction: float = 0.8
    name: str = "prop"

    @property
    def height(self) -> float:
        """Height above the table when resting, m."""
        return self.size[2] if self.kind == "box" else self.size[1]

    def top_grasp(self, T_world_object: np.ndarray, along_x: float = 0.0) -> np.ndarray:
        """A top-down ``T_world_tool`` closing across the prop's y, ``along_x`` m off centre.

        The pads reach to 5 mm above the table (or 3 cm below the top of a tall prop).
        """
        depth = min(0.03, self.height - 0.025)
        T = np.eye(4)
        T[:3, :3] = T_world_object[:3, :3] @ np.diag([-1.0, 1.0, -1.0])
        T[:3, 3] = T_world_object[:3, :3] @ [along_x, 0.0, self.height - depth]
        T[:3, 3] += T_world_object[:3, 3]
        return T

    @property
    def footprint_radius(self) -> float:
        """Radius of the circle enclosing the footprint, m."""
        if self.kind == "box":
            return 0.5 * float(np.hypot(self.size[0], self.size[1]))
        return self.size[0]


def box_prop(size=(0.05, 0.05, 0.10), mass=0.3, friction=0.8, name="box") -> Prop:
    """A box prop of full extents ``size`` (m) and ``mass`` (kg)."""
    return Prop("box", (float(size[0]), float(size[1]), float(size[2])), mass, friction, name)


def cylinder_prop(radius=0.03, height=0.12, mass=0.3, friction=0.8, name="cylinder") -> Prop:
    """An upright cylinder prop, ``radius`` and ``height`` in m."""
    return Prop("cylinder", (radius, height, 0.0), mass, friction, name)


def bar_prop(length=0.3, width=0.04, height=0.04, mass=1.0, friction=0.8, name="bar") -> Prop:
    """A long bar along the object x axis, for lever-arm (torque) tests."""
    return Prop("box", (length, width, height), mass, friction, name)


@dataclass(frozen=True)
class CameraIntrinsics:
    """Pinhole intrinsics of the wrist RGB-D camera (square pixels, centred principal point).

    Attributes:
        width: image width, px.
        height: image height, px.
        fovy_deg: vertical field of view, degrees (58° like an Intel RealSense D435 depth imager).
    """

    width: int = 640
    height: int = 480
    fovy_deg: float = 58.0

    @property
    def K(self) -> np.ndarray:
        """``(3, 3)`` OpenCV camera matrix, px."""
        f = 0.5 * self.height / np.tan(0.5 * np.deg2rad(self.fovy_deg))
        return np.array([[f, 0.0, 0.5 * self.width], [0.0, f, 0.5 * self.height], [0.0, 0.0, 1.0]])


@dataclass(frozen=True)
class Placement:
    """Region of the table where objects are placed at random, world frame.

    Attributes:
        x_range: m, forward from the robot base.
        y_range: m, lateral.
        yaw_range: rad, about world z.
    """

    x_range: tuple[float, float] = (0.50, 0.65)
    y_range: tuple[float, float] = (-0.15, 0.15)
    yaw_range: tuple[float, float] = (-np.pi, np.pi)


@dataclass(frozen=True)
class SceneOptions:
    """Physics and scene settings; defaults are the measured choices (see module docstring).

    Attributes:
        timestep: s. 2 ms keeps the shake stable and the pad force within 1 % (benchmarks).
        impratio: frictional-to-normal impedance ratio. With MuJoCo's soft friction a low
            ratio lets a held object creep: under a steady torque far below the friction limit
            (an object gripped away from its centre of mass) it turns slowly in the grasp and
            can fail the lift; 100 holds such grasps.
        table_friction: sliding friction of the table top.
        camera: wrist camera intrinsics.
        grip_force: default commanded grip force, N.
        render_size: offscreen framebuffer (width, height), px; must hold every render.
        settle_time: longest simulated time given to a placed object to come to rest on the
            table before the scene starts, s; 0 starts it where it was placed. A pose sampled
            on the lowest hull point is not a rest pose: a teddy rocks by 7–8° and lies still
            3° and 1.6 mm (sunk into the soft contact) from it within 1 s, so a camera that
            looked at the placed pose saw the object 5 mm from where the gripper later met it.
        settle_speed: the object is at rest once its linear (m/s) and angular (rad/s) speeds
            are both below this.
    """

    timestep: float = 0.002
    impratio: float = 100.0
    table_friction: float = 0.6
    camera: CameraIntrinsics = field(default_factory=CameraIntrinsics)
    grip_force: float = 50.0
    render_size: tuple[int, int] = (1280, 960)
    settle_time: float = 2.0
    settle_speed: float = 1e-3


def random_object_pose(
    rng: np.random.Generator, placement: Placement = Placement(), z: float = TABLE_TOP_Z
) -> np.ndarray:
    """A ``T_world_object`` (4, 4) resting on the table at a uniformly random xy and yaw."""
    x = rng.uniform(*placement.x_range)
    y = rng.uniform(*placement.y_range)
    yaw = rng.uniform(*placement.yaw_range)
    T = np.eye(4)
    T[:3, :3] = rot_z(yaw)
    T[:3, 3] = [x, y, z]
    return T


def _look_at_xyaxes(eye: np.ndarray, target: np.ndarray) -> np.ndarray:
    forward = (target - eye) / np.linalg.norm(target - eye)
    x = np.cross(forward, [0.0, 0.0, 1.0])
    x /= np.linalg.norm(x)
    y = np.cross(x, forward)
    return np.concatenate([x, y])


def _add_workcell(spec: mujoco.MjSpec, options: SceneOptions) -> None:
    spec.add_texture(
        name="grid",
        type=mujoco.mjtTexture.mjTEXTURE_2D,
        builtin=mujoco.mjtBuiltin.mjBUILTIN_CHECKER,
        rgb1=[0.32, 0.34, 0.36],
        rgb2=[0.26, 0.28, 0.30],
        width=256,
        height=256,
    )
    spec.add_material(name="floor", texrepeat=[6, 6], reflectance=0.1).textures[
        mujoco.mjtTextureRole.mjTEXROLE_RGB
    ] = "grid"
    world = spec.worldbody
    world.add_light(name="key", pos=[0.5, -0.8, 2.2], dir=[0.0, 0.35, -1.0], castshadow=True)
    world.add_light(name="fill", pos=[-0.5, 0.8, 2.0], dir=[0.3, -0.3, -1.0], castshadow=False)
    world.add_geom(
        name="floor",
        type=mujoco.mjtGeom.mjGEOM_PLANE,
        size=[3.0, 3.0, 0.05],
        pos=[0.0, 0.0, TABLE_TOP_Z - 0.75],
        material="floor",
        contype=0,
        conaffinity=0,
    )
    # The table top collides as a plane: plane-vs-hull contacts cost 1.5-1.8x less per step than
    # box-vs-hull (measured on all four dataset families) and objects cannot leave the table
    # anyway. A visual-only box below it gives the table its 5 cm thickness and edges.
    world.add_geom(
        name="table",
        type=mujoco.mjtGeom.mjGEOM_PLANE,
        size=[0.65, 0.7, 0.01],
        pos=[0.4, 0.0, TABLE_TOP_Z],
        rgba=[0.62, 0.52, 0.40, 1.0],
        friction=[options.table_friction, 0.005, 0.0001],
        contype=1,
        conaffinity=1,
    )
    world.add_geom(
        name="table_body",
        type=mujoco.mjtGeom.mjGEOM_BOX,
        size=[0.65, 0.7, 0.025],
        pos=[0.4, 0.0, TABLE_TOP_Z - 0.0255],
        rgba=[0.55, 0.46, 0.36, 1.0],
        contype=0,
        conaffinity=0,
        group=2,
    )
    eye, target = np.array([1.75, -1.25, 1.05]), np.array([0.42, 0.0, 0.42])
    cam = world.add_camera(name="scene_camera", pos=eye, fovy=45.0)
    cam.alt.type = mujoco.mjtOrientation.mjORIENTATION_XYAXES
    cam.alt.xyaxes = _look_at_xyaxes(eye, target)


class _Hull(NamedTuple):
    """What the scene needs of one convex hull file, read once per file version."""

    volume: float
    com: np.ndarray
    inertia: np.ndarray  # (3, 3) about ``com`` at unit density, per unit volume
    lowest: float  # lowest z of the file's mesh


@functools.lru_cache(maxsize=256)
def _read_hull(path: str, version: tuple[int, ...]) -> _Hull:
    import trimesh

    mesh = trimesh.load(path, force="mesh", process=True)
    hull = mesh.convex_hull  # type: ignore[attr-defined]
    com = np.array(hull.center_mass, dtype=np.float64)
    inertia = np.array(hull.moment_inertia, dtype=np.float64) / max(float(hull.volume), 1e-12)
    com.flags.writeable = inertia.flags.writeable = False  # shared by every caller
    return _Hull(float(hull.volume), com, inertia, float(mesh.bounds[0][2]))  # type: ignore[attr-defined]


def _hull(path: object) -> _Hull:
    """The hull file at ``path``, from the cache while the file is unchanged (every reset
    rebuilds the scene around the same few files; reading them cost 0.1 s per reset). A file
    counts as changed when its inode, size, modification or status-change time does (an atomic
    replace gives a new inode; ``ctime`` cannot be set back)."""
    real = os.path.realpath(str(path))
    st = os.stat(real)
    return _read_hull(real, (st.st_dev, st.st_ino, st.st_size, st.st_mtime_ns, st.st_ctime_ns))


def _hull_inertia(paths: tuple[object, ...], mass: float) -> tuple[np.ndarray, np.ndarray]:
    """Centre of mass (3,) and inertia (3, 3) about it of the hulls at uniform density."""
    hulls = [_hull(p) for p in paths]
    v = np.array([h.volume for h in hulls])
    coms = [h.com for h in hulls]
    inertias = [h.inertia for h in hulls]
    if v.sum() <= 0.0:
        raise SceneError(f"object hulls have no volume: {[str(p) for p in paths]}")
    rho = mass / v.sum()
    com = (np.array(coms) * v[:, None]).sum(0) / v.sum()
    inertia = np.zeros((3, 3))
    for vi, ci, Ii in zip(v, coms, inertias, strict=True):
        d = np.asarray(ci) - com
        inertia += rho * vi * (Ii + (d @ d) * np.eye(3) - np.outer(d, d))
    return com, inertia


def _lowest_point(obj: Prop | MeshObject) -> float:
    """Lowest z of the collision geometry in the object frame, m."""
    if isinstance(obj, Prop):
        return 0.0
    if not obj.hull_paths:
        raise SceneError("dataset object has no convex hulls; rebuild the dataset")
    return min(_hull(p).lowest for p in obj.hull_paths)


def _add_object(
    spec: mujoco.MjSpec,
    obj: Prop | MeshObject,
    T_world_object: np.ndarray,
    timestep: float,
    hull_vertices: int = _MAX_HULL_VERTICES,
) -> None:
    """Add the object body with a free joint at ``T_world_object``: visual and collision geoms,
    and for a dataset object the inertia of its hulls."""
    quat = np.zeros(4)
    mujoco.mju_mat2Quat(quat, np.ascontiguousarray(T_world_object[:3, :3]).ravel())
    body = spec.worldbody.add_body(name="object", pos=T_world_object[:3, 3], quat=quat)
    body.add_freejoint(name="object_free")
    friction = [float(obj.friction), 0.005, 0.0001]
    # Stiff contacts (time constant 2 timesteps) like the pads'; see models/pg70/pg70.xml.
    collision = dict(contype=1, conaffinity=1, group=3, friction=friction, condim=4,
                     solref=[2.0 * timestep, 1.0])  # fmt: skip
    visual = dict(contype=0, conaffinity=0, group=2, density=0.0, rgba=[0.2, 0.55, 0.8, 1.0])
    if isinstance(obj, Prop):
        _add_prop_geoms(body, obj, visual, collision)
    else:
        _add_mesh_geoms(spec, body, obj, visual, collision, hull_vertices)


def _add_prop_geoms(
    body: mujoco.MjsBody, obj: Prop, visual: dict[str, Any], collision: dict[str, Any]
) -> None:
    """One primitive geom for display and one, carrying the mass, for collision."""
    if obj.kind == "box":
        half = 0.5 * np.array(obj.size)
        kw = dict(type=mujoco.mjtGeom.mjGEOM_BOX, size=half, pos=[0.0, 0.0, half[2]])
    elif obj.kind == "cylinder":
        r, h = obj.size[0], obj.size[1]
        kw = dict(type=mujoco.mjtGeom.mjGEOM_CYLINDER, size=[r, 0.5 * h, 0], pos=[0, 0, h / 2])
    else:
        raise SceneError(f"unknown prop kind {obj.kind!r}; valid: 'box', 'cylinder'")
    body.add_geom(name="object_visual", **kw, **visual)
    body.add_geom(name="object_collision_0", mass=obj.mass, **kw, **collision)


def _add_mesh_geoms(
    spec: mujoco.MjSpec,
    body: mujoco.MjsBody,
    obj: MeshObject,
    visual: dict[str, Any],
    collision: dict[str, Any],
    hull_vertices: int,
) -> None:
    """The surface mesh for display, its convex hulls for collision and their inertia."""
    if not obj.hull_paths:
        raise SceneError("dataset object has no convex hulls; rebuild the dataset")
    com, inertia = _hull_inertia(obj.hull_paths, float(obj.mass))
    body.explicitinertial = True
    body.mass = float(obj.mass)
    body.ipos = com
    body.fullinertia = [
        inertia[0, 0],
        inertia[1, 1],
        inertia[2, 2],
        inertia[0, 1],
        inertia[0, 2],
        inertia[1, 2],
    ]
    spec.add_mesh(name="object_mesh", file=str(obj.mesh_path))
    body.add_geom(name="object_visual", type=mujoco.mjtGeom.mjGEOM_MESH, meshname="object_mesh",
                  **visual)  # fmt: skip
    for i, p in enumerate(obj.hull_paths):
        spec.add_mesh(name=f"object_hull_{i}", file=str(p), maxhullvert=hull_vertices)
        body.add_geom(
            name=f"object_collision_{i}",
            type=mujoco.mjtGeom.mjGEOM_MESH,
            meshname=f"object_hull_{i}",
            density=0.0,
            rgba=[0.9, 0.3, 0.3, 0.5],
            **collision,
        )


def compose_spec(
    obj: Prop | MeshObject | None,
    T_world_object: np.ndarray | None = None,
    options: SceneOptions = SceneOptions(),
    with_robot: bool = True,
) -> mujoco.MjSpec:
    """The scene as an editable :class:`mujoco.MjSpec` (robot, gripper, table, object).

    Args:
        obj: a :class:`Prop`, a dataset object, or None for a scene without object.
        T_world_object: (4, 4) resting pose of the object frame; identity xy at 0.55 m if None.
        options: physics and camera settings.
        with_robot: False gives only table and object (the benchmark's baseline model).
    """
    if with_robot:
        spec = mujoco.MjSpec.from_file(str(model_path("iiwa14", "iiwa14.xml")))
        gripper = mujoco.MjSpec.from_file(str(model_path("pg70", "pg70.xml")))
        for s in (spec, gripper):  # keyframes would not match the composed qpos; reset() homes
            for key in list(s.keys):
                s.delete(key)
        spec.attach(gripper, site=spec.site("attachment_site"), prefix="pg70_")
        spec.modelname = "fmgrasp_scene"
    else:
        spec = mujoco.MjSpec()
        spec.modelname = "fmgrasp_bare"
    spec.option.timestep = options.timestep
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    spec.option.cone = mujoco.mjtCone.mjCONE_ELLIPTIC
    spec.option.impratio = options.impratio
    spec.visual.global_.offwidth = int(options.render_size[0])
    spec.visual.global_.offheight = int(options.render_size[1])
    spec.visual.quality.shadowsize = 2048
    if with_robot:
        spec.actuator("pg70_grip").forcerange = [-options.grip_force, options.grip_force]
        cam = spec.camera("pg70_wrist_camera")
        cam.fovy = float(options.camera.fovy_deg)
        cam.resolution = [options.camera.width, options.camera.height]
    _add_workcell(spec, options)
    if obj is not None:
        if T_world_object is None:
            T_world_object = np.eye(4)
            T_world_object[:3, 3] = [0.55, 0.0, TABLE_TOP_Z]
        _add_object(spec, obj, np.asarray(T_world_object, dtype=float), options.timestep)
    return spec


class Scene:
    """A compiled scene with the ids that robot control and the protocol need.

    Attributes:
        model, data: MuJoCo model and its data.
        obj: the object (Prop or dataset object) or None.
        T_world_object0: (4, 4) initial resting pose of the object.
        options: settings it was built with.
    """

    def __init__(
        self,
        model: mujoco.MjModel,
        obj: Prop | MeshObject | None,
        T_world_object0: np.ndarray | None,
        options: SceneOptions,
    ) -> None:
        self.model = model
        self.data = mujoco.MjData(model)
        self.obj = obj
        self.T_world_object0 = T_world_object0
        self.options = options
        m = model
        jid = [m.joint(n).id for n in ARM_JOINTS]
        self.arm_qpos = np.array([m.jnt_qposadr[j] for j in jid])
        self.arm_dof = np.array([m.jnt_dofadr[j] for j in jid])
        self.pos_actuators = np.array([m.actuator(f"pos{i}").id for i in range(1, 8)])
        self.vel_actuators = np.array([m.actuator(f"vel{i}").id for i in range(1, 8)])
        self.grip_actuator = m.actuator("pg70_grip").id
        self.jaw_qpos = np.array(
            [m.jnt_qposadr[m.joint(n).id] for n in ("pg70_left_jaw", "pg70_right_jaw")]
        )
        self.tcp_site = m.site("pg70_tcp").id
        self.pad_geoms = (m.geom("pg70_left_pad").id, m.geom("pg70_right_pad").id)
        self.finger_geoms = (m.geom("pg70_left_finger").id, m.geom("pg70_right_finger").id)
        self.table_geom = m.geom("table").id
        self.wrist_camera = m.camera("pg70_wrist_camera").id
        self.scene_camera = m.camera("scene_camera").id
        self.gripper_body = m.body("pg70_base").id
        self.object_body = m.body("object").id if obj is not None else -1
        self.object_geoms = (
            np.flatnonzero(
                (m.geom_bodyid == self.object_body) & (m.geom_contype > 0)
            )  # collision geoms only
            if obj is not None
            else np.zeros(0, dtype=int)
        )
        self.is_object_geom = np.zeros(m.ngeom, dtype=bool)
        self.is_object_geom[self.object_geoms] = True
        self.object_qpos = int(m.jnt_qposadr[m.joint("object_free").id]) if obj is not None else -1
        self.arm_geoms = np.flatnonzero(
            (m.geom_contype == 2) & np.isin(m.geom_bodyid, self._robot_bodies())
        )
        self.reset()

    def _robot_bodies(self) -> np.ndarray:
        m = self.model
        return np.array([b for b in range(m.nbody) if b != self.object_body and b != 0])

    def reset(self) -> None:
        """Arm at home, gripper open, object at its initial pose, at rest; t = 0."""
        m, d = self.model, self.data
        mujoco.mj_resetData(m, d)
        d.qpos[self.arm_qpos] = HOME_Q
        d.ctrl[self.pos_actuators] = HOME_Q
        d.qpos[self.jaw_qpos] = 0.5 * PG70.max_opening
        d.ctrl[self.grip_actuator] = PG70.max_opening
        if self.obj is not None and self.T_world_object0 is not None:
            a = self.object_qpos
            d.qpos[a : a + 3] = self.T_world_object0[:3, 3]
            quat = np.zeros(4)
            mujoco.mju_mat2Quat(quat, np.ascontiguousarray(self.T_world_object0[:3, :3]).ravel())
            d.qpos[a + 3 : a + 7] = quat
        mujoco.mj_forward(m, d)

    @property
    def q(self) -> np.ndarray:
        """(7,) arm joint angles, rad."""
        return self.data.qpos[self.arm_qpos].copy()

    def T_world_tool(self) -> np.ndarray:
        """(4, 4) current pose of the TCP site."""
        T = np.eye(4)
        T[:3, :3] = self.data.site_xmat[self.tcp_site].reshape(3, 3)
        T[:3, 3] = self.data.site_xpos[self.tcp_site]
        return T

    def T_world_object(self) -> np.ndarray:
        """(4, 4) current pose of the object frame (bottom centre at rest)."""
        if self.object_body < 0:
            raise SceneError("this scene has no object")
        T = np.eye(4)
        T[:3, :3] = self.data.xmat[self.object_body].reshape(3, 3)
        T[:3, 3] = self.data.xpos[self.object_body]
        return T

    def opening(self) -> float:
        """Current pad-to-pad gap, m."""
        return float(self.data.qpos[self.jaw_qpos].sum())

    def warnings(self) -> dict[str, int]:
        """MuJoCo warnings raised so far, by name (empty if none)."""
        out = {}
        for i, w in enumerate(self.data.warning):
            if w.number > 0:
                out[mujoco.mjtWarning(i).name] = int(w.number)
        return out


def build_scene(
    obj: Prop | MeshObject | None = None,
    *,
    T_world_object: np.ndarray | None = None,
    seed: int | None = None,
    rng: np.random.Generator | None = None,
    placement: Placement = Placement(),
    options: SceneOptions = SceneOptions(),
) -> Scene:
    """Compile a scene; the object goes at ``T_world_object`` or a random pose from seed/rng.

    Raises:
        SceneError: if MuJoCo cannot compile the composed model (message has MuJoCo's reason).
    """
    if obj is not None and T_world_object is None:
        if rng is None:
            rng = np.random.default_rng(seed)
        T_world_object = random_object_pose(rng, placement)
        # Rest the lowest hull point on the table (hulls may reach a few mm below the mesh).
        T_world_object[2, 3] += max(0.0, -_lowest_point(obj))
    elif obj is not None:
        T_world_object = np.asarray(T_world_object, dtype=float)
    spec = compose_spec(obj, T_world_object, options)
    try:
        model = spec.compile()
    except ValueError as exc:
        raise SceneError(f"MuJoCo could not compile the scene: {exc}") from exc
    scene = Scene(model, obj, T_world_object, options)
    if obj is not None and options.settle_time > 0.0:
        scene.T_world_object0 = _rest_pose(scene)
        scene.reset()
    return scene


#: How often the settling object's speed is checked, s, and the least time it is given, s.
_SETTLE_CHECK = 0.05
_SETTLE_MIN = 0.1


def _rest_pose(scene: Scene) -> np.ndarray:
    """``(4, 4)`` pose the scene's object comes to rest at on the table from its placed pose,
    with the arm held at home (``SceneOptions.settle_time``, ``settle_speed``).

    Raises:
        SceneError: if the simulation of the drop went unstable.
    """
    m, d, opt = scene.model, scene.data, scene.options
    scene.reset()
    dof = int(m.jnt_dofadr[m.joint("object_free").id])
    nstep = max(1, round(_SETTLE_CHECK / m.opt.timestep))
    t = 0.0
    while t < opt.settle_time:
        mujoco.mj_step(m, d, nstep=nstep)
        t += nstep * m.opt.timestep
        v = d.qvel[dof : dof + 6]
        if (
            t >= _SETTLE_MIN
            and max(np.linalg.norm(v[:3]), np.linalg.norm(v[3:])) < opt.settle_speed
        ):
            break
    T = scene.T_world_object()
    if not np.all(np.isfinite(T)):
        raise SceneError("the simulation went unstable while the placed object came to rest")
    return T
