"""Wrist-camera view planning and capture: candidate camera poses around look-at points, the
IK solution that reaches each, and the depth frames rendered there.

Each viewpoint is a camera pose looking at the object whose tool pose has a collision-free IK
solution (found with :class:`fmgrasp_env.sim.robot.Robot`). The arm is placed kinematically at
that solution for the render, so the object never moves.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from fmgrasp_env.errors import PerceptionError
from fmgrasp_env.frames import rot_z
from fmgrasp_env.perception.camera import DepthNoise, DepthView, intrinsics, noisy_depth

if TYPE_CHECKING:
    import mujoco

    from fmgrasp_env.sim.robot import Robot
    from fmgrasp_env.sim.scene import Scene

__all__ = [
    "CaptureParams",
    "capture_views",
    "view_candidates",
    "view_targets",
]


@dataclass(frozen=True)
class CaptureParams:
    """Where the wrist camera looks from.

    Attributes:
        n_views: number of reachable viewpoints to use (the paper: 15).
        distance: camera-to-target distance, m.
        elevations_deg: elevation rings of the candidate viewpoints, degrees above the table.
        n_azimuths: candidate azimuths per ring.
        min_depth: pixels nearer than this (the gripper's own fingers) are dropped, m.
        max_depth: pixels farther than this are dropped, m.
        rgb: also render colour images. Off by default: on a software renderer (llvmpipe) a
            640×480 colour frame costs ~0.12 s against ~0.02 s for depth.
        noise: depth noise model.
        pixel_stride: back-project every n-th pixel (at 0.4 m a pixel spans ~0.9 mm, so 2
            still over-samples the 2 mm voxels).
        target_spacing: long objects get one look-at point per this length, m.
        ik_iterations: differential-IK iterations per viewpoint attempt (reachable views
            converge in 4–6; unreachable ones fail faster with a small budget).
    """

    n_views: int = 15
    distance: float = 0.40
    elevations_deg: tuple[float, ...] = (88.0, 62.0, 42.0, 25.0)
    n_azimuths: int = 12
    min_depth: float = 0.15
    max_depth: float = 1.2
    rgb: bool = False
    noise: DepthNoise = DepthNoise()  # noqa: RUF009 (frozen, so one shared default is safe)
    pixel_stride: int = 2
    target_spacing: float = 0.25
    ik_iterations: int = 12


def view_candidates(target_world: np.ndarray, params: CaptureParams) -> np.ndarray:
    """MuJoCo camera poses looking at the target from the candidate rings.

    Order: farthest-point order of the viewing directions (starting from the top), so any
    prefix covers the object as evenly as possible.

    Args:
        target_world: ``(3,)`` look-at point, m.
        params: distance, elevation rings and azimuths.

    Returns:
        ``T_world_cam (c, 4, 4)``, each at ``params.distance`` from the target, its −z toward it.
    """
    dirs = []
    for ring, elev in enumerate(params.elevations_deg):
        n_az = 1 if elev >= 85.0 else params.n_azimuths
        for k in range(n_az):
            az = 2 * np.pi * (k + 0.5 * (ring % 2)) / n_az
            e = np.deg2rad(elev)
            dirs.append([np.cos(e) * np.cos(az), np.cos(e) * np.sin(az), np.sin(e)])
    D = np.asarray(dirs)
    order = [int(np.argmax(D[:, 2]))]
    dmin = np.linalg.norm(D - D[order[0]], axis=1)
    while len(order) < len(D):
        nxt = int(np.argmax(dmin))
        order.append(nxt)
        dmin = np.minimum(dmin, np.linalg.norm(D - D[nxt], axis=1))
    poses = []
    for u in D[order]:
        eye = np.asarray(target_world) + params.distance * u
        back = u  # camera z points away from the target
        ref = np.array([1.0, 0.0, 0.0]) if abs(back[2]) > 0.99 else np.array([0.0, 0.0, 1.0])
        x = np.cross(ref, back)
        x /= np.linalg.norm(x)
        T = np.eye(4)
        T[:3, 0], T[:3, 1], T[:3, 2], T[:3, 3] = x, np.cross(back, x), back, eye
        poses.append(T)
    return np.asarray(poses)


def view_targets(points: np.ndarray, *, spacing: float = 0.25) -> np.ndarray:
    """Look-at points spread along the major horizontal axis of an outline.

    Args:
        points: ``(k, 3)`` outline of the object (e.g. bounding-box corners), world frame, m.
        spacing: one target per this length along the major axis, m.

    Returns:
        ``(t, 3)`` look-at points at half the outline's height, m.
    """
    xy = points[:, :2]
    centre = 0.5 * (xy.min(axis=0) + xy.max(axis=0))
    _, _, vt = np.linalg.svd(xy - xy.mean(axis=0), full_matrices=False)
    axis = vt[0]
    s = (xy - centre) @ axis
    n = max(1, int(np.ceil((s.max() - s.min()) / spacing)))
    along = (
        np.linspace(s.min(), s.max(), n + 2)[1:-1]
        if n > 1
        else np.array([0.5 * (s.min() + s.max())])
    )
    z = 0.5 * (points[:, 2].min() + points[:, 2].max())
    return np.column_stack([centre + along[:, None] * axis, np.full(n, z)])


def capture_views(
    scene: Scene,
    *,
    target_world: np.ndarray,
    params: CaptureParams = CaptureParams(),
    robot: Robot | None = None,
    rng: np.random.Generator | None = None,
) -> tuple[DepthView, ...]:
    """Render the wrist camera at ``params.n_views`` reachable viewpoints around the target(s).

    The candidate views of all targets are interleaved so long objects are seen along their
    whole length. Each candidate camera pose is tried at a few rolls about the optical axis;
    the first with a converged, collision-free IK solution is used. The arm is set to that
    solution (forward kinematics only) and the actual camera pose is read back for the
    back-projection; afterwards the arm is put back where it was, and ``robot``'s IK memory
    (warm start, solved targets) is as before the capture (:meth:`Robot.isolated`).

    Args:
        scene: the scene to render (its object is not moved).
        target_world: one look-at point ``(3,)`` or several ``(t, 3)``, m.
        params: viewpoints and depth noise.
        robot: IK solver to reuse; default a new one with ``params.ik_iterations``.
        rng: draws the depth noise; ``None`` = noise-free depth.

    Returns:
        ``params.n_views`` frames, in candidate order.

    Raises:
        PerceptionError: fewer than ``n_views`` candidates are reachable.
    """
    import mujoco

    m, d = scene.model, scene.data
    if robot is None:
        robot = _view_robot(scene, params.ik_iterations)
    cam = scene.wrist_camera
    mujoco.mj_forward(m, d)
    T_tool_cam = np.linalg.inv(scene.T_world_tool()) @ _camera_pose(d, cam)
    T_cam_tool = np.linalg.inv(T_tool_cam)
    width, height = (int(x) for x in m.cam_resolution[cam])
    K = intrinsics(width, height, float(m.cam_fovy[cam]))
    candidates = _interleaved_candidates(target_world, params)
    renderer = _capture_renderer(m, width, height)
    q_home = scene.q
    views: list[DepthView] = []
    # The viewpoints' IK leaves the solver's memory untouched (Robot.isolated): the grasp IK
    # after a capture answers as after a cached capture.
    with robot.isolated():
        try:
            for T_world_cam in candidates:
                q = _reach(robot, T_world_cam, T_cam_tool, q_home)
                if q is None:
                    continue
                d.qpos[scene.arm_qpos] = q
                mujoco.mj_forward(m, d)
                rgb, depth = _render(renderer, d, cam, rgb=params.rgb)
                if rng is not None:
                    depth = noisy_depth(depth, params.noise, rng, K, max_depth=params.max_depth)
                views.append(DepthView(depth, rgb, _camera_pose(d, cam), K, q))
                if len(views) == params.n_views:
                    break
        finally:
            renderer.close()
            d.qpos[scene.arm_qpos] = q_home
            mujoco.mj_forward(m, d)
    if len(views) < params.n_views:
        raise PerceptionError(
            f"only {len(views)} of {params.n_views} viewpoints are reachable at distance "
            f"{params.distance} m around {np.round(target_world, 3).tolist()}; move the object "
            f"closer or lower CaptureParams.distance"
        )
    return tuple(views)


def _view_robot(scene: Scene, ik_iterations: int) -> Robot:
    """IK solver with the loose tolerances a viewpoint needs (3 mm, 0.03 rad)."""
    from fmgrasp_env.sim.robot import IKParams, Robot

    return Robot(
        scene,
        IKParams(
            position_tolerance=0.003,
            orientation_tolerance=0.03,
            max_iterations=ik_iterations,
        ),
    )


def _interleaved_candidates(target_world: np.ndarray, params: CaptureParams) -> list[np.ndarray]:
    """``(4, 4)`` candidate camera poses of every target, interleaved."""
    targets = np.atleast_2d(np.asarray(target_world, dtype=np.float64))
    per_target = [view_candidates(t, params) for t in targets]
    # Interleave the targets' farthest-point orders, so any prefix covers every target.
    return [c[k] for k in range(max(map(len, per_target))) for c in per_target if k < len(c)]


def _capture_renderer(m: mujoco.MjModel, width: int, height: int) -> mujoco.Renderer:
    """A renderer for the wrist camera's depth images, made without the buffers they never use.

    A renderer's GL context allocates the offscreen framebuffer at the model's ``offwidth`` ×
    ``offheight`` (the video size, 1280 × 960) and a shadow map of ``shadowsize``; the capture
    renders only ``width`` × ``height`` with shadows off. Both are set to what the capture uses
    while the context is made and restored afterwards, so the model is left as it was. The
    depth images are the same bit for bit (tests/test_perception.py), and the context costs
    ~0.02 s instead of ~0.13 s, once per capture.
    """
    import mujoco

    vis = m.vis
    saved = (vis.global_.offwidth, vis.global_.offheight, vis.quality.shadowsize)
    vis.global_.offwidth, vis.global_.offheight, vis.quality.shadowsize = width, height, 0
    try:
        return mujoco.Renderer(m, height=height, width=width)
    finally:
        vis.global_.offwidth, vis.global_.offheight, vis.quality.shadowsize = saved


def _reach(
    robot: Robot, T_world_cam: np.ndarray, T_cam_tool: np.ndarray, q_home: np.ndarray
) -> np.ndarray | None:
    """``(7,)`` joint angles, rad, that put the camera at ``T_world_cam`` up to a roll about its
    optical axis (0, π, ±π/2 tried in turn), or ``None`` if no roll is reachable."""
    for roll in (0.0, np.pi, np.pi / 2, -np.pi / 2):
        res = robot.ik(T_world_cam @ _rotz(roll) @ T_cam_tool, q0=q_home)
        if res.converged:
            return res.q
    return None


def _render(
    renderer: mujoco.Renderer, data: mujoco.MjData, cam: int, *, rgb: bool
) -> tuple[np.ndarray | None, np.ndarray]:
    """The camera's colour image ``(h, w, 3)`` (``None`` unless ``rgb``) and depth ``(h, w)``, m."""
    import mujoco

    off = (mujoco.mjtRndFlag.mjRND_SHADOW, mujoco.mjtRndFlag.mjRND_REFLECTION)
    colour = None
    if rgb:
        renderer.update_scene(data, camera=cam)
        for flag in off:  # not needed for a point cloud; halves the software render
            renderer.scene.flags[flag] = False
        colour = renderer.render().copy()
    renderer.enable_depth_rendering()
    renderer.update_scene(data, camera=cam)
    for flag in off:
        renderer.scene.flags[flag] = False
    depth = renderer.render().copy()
    renderer.disable_depth_rendering()
    return colour, depth


def _rotz(angle: float) -> np.ndarray:
    """``(4, 4)`` rotation by ``angle`` (rad) about z."""
    T = np.eye(4)
    T[:3, :3] = rot_z(angle)
    return T


def _camera_pose(data: mujoco.MjData, cam: int) -> np.ndarray:
    """``T_world_cam (4, 4)`` of camera ``cam`` in the MuJoCo convention (looks along −z)."""
    T = np.eye(4)
    T[:3, :3] = data.cam_xmat[cam].reshape(3, 3)
    T[:3, 3] = data.cam_xpos[cam]
    return T
