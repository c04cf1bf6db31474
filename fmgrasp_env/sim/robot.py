"""Arm control on the real actuators: mink IK, joint and Cartesian moves, gripper open / close.

Nothing here writes ``qpos`` of the arm or the object during a motion: every move sets the PD
servo references (``pos*`` and ``vel*`` actuators) once per control tick and steps the physics.

IK runs on a separate kinematic model (robot + gripper with the jaws frozen fully open + table,
no object), compiled once per process and shared by all :class:`Robot` instances.
"""

from __future__ import annotations

import functools
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from typing import NamedTuple

import mink
import mujoco
import numpy as np

from fmgrasp_env.errors import UnreachableGraspError
from fmgrasp_env.sim.gripper import PG70
from fmgrasp_env.sim.scene import ARM_JOINTS, HOME_Q, Scene, SceneOptions, compose_spec

__all__ = [
    "VELOCITY_LIMITS",
    "IKParams",
    "IKResult",
    "MotionResult",
    "Robot",
    "TickCallback",
    "ik_model",
    "line_poses",
    "quintic",
]

#: KUKA LBR iiwa 14 R820 axis speed limits (data sheet), rad/s.
VELOCITY_LIMITS = np.deg2rad([85.0, 85.0, 100.0, 75.0, 130.0, 135.0, 135.0])

#: Called once per control tick with the elapsed time of the motion (s); return False to abort.
TickCallback = Callable[[float], bool]

#: Peak over mean speed of a minimum-jerk (quintic) profile, 15/8: a move of mean speed ``v``
#: peaks at ``1.875 v``.
_QUINTIC_PEAK = 1.875
#: Shortest joint or line motion, s.
_MIN_MOTION_TIME = 0.2
#: Peak angular speed of the TCP on a straight line, rad/s.
_LINE_ANGULAR_SPEED = 0.5
#: Waypoints of :meth:`Robot.move_line` may stop this far from the line, m.
_LINE_MAX_ERROR = 0.002
#: A joint path may exceed ``check_speed`` × the data-sheet limits by this factor (sampling).
_SPEED_TOLERANCE = 1.05
#: A Cartesian path finishes in joint space onto a known end solution only if no joint is more
#: than this from it, rad (then the TCP leaves the line by far less than the path's max error).
_JOINT_FINISH_RADIUS = 0.3

#: IK targets whose solutions are remembered (oldest dropped first).
_IK_CACHE_SIZE = 512
#: The robot-table distance below which mink's collision limit becomes active, m.
_COLLISION_DETECTION_DISTANCE = 0.05
#: IK stall test: from this iteration on, a solve whose error fell by less than
#: ``1 - _STALL_RATIO`` over the last ``_STALL_WINDOW`` recorded errors has stalled.
_STALL_START = 8
_STALL_WINDOW = 5
_STALL_RATIO = 0.98

#: Closing ends when both jaws move slower than ``_JAW_STILL_SPEED`` (m/s) for
#: ``_JAW_STILL_TICKS`` control ticks in a row, and no sooner than ``_MIN_CLOSE_TIME`` (s).
_JAW_STILL_SPEED = 1e-3
_JAW_STILL_TICKS = 5
_MIN_CLOSE_TIME = 0.1


@dataclass(frozen=True)
class IKParams:
    """Settings of the IK check.

    Attributes:
        position_tolerance: converged when the TCP is this close to the target, m.
        orientation_tolerance: and its orientation this close, rad.
        max_iterations: per seed.
        dt: integration step of the differential IK, s; with the velocity limits it bounds a
            joint's change per iteration to ``v_max * dt``.
        damping: Levenberg-Marquardt damping of the QP.
        posture_cost: weight pulling the redundant elbow toward the seed.
        table_clearance: minimum distance kept between robot geoms and the table, m; below the
            planner's 3 mm box clearance so that its grasps are not rejected here.
        release_posture_below: when the solve stalls this close to the target (m), the posture
            task is dropped for the remaining iterations.
    """

    position_tolerance: float = 1e-3
    orientation_tolerance: float = 1e-2
    max_iterations: int = 30
    dt: float = 0.5
    damping: float = 1e-3
    posture_cost: float = 1e-2
    table_clearance: float = 0.002
    release_posture_below: float = 0.02


class IKResult(NamedTuple):
    """Outcome of one IK query."""

    q: np.ndarray
    """(7,) arm joint angles of the best iterate, rad."""
    converged: bool
    """Within both tolerances, joint limits and collision free."""
    position_error: float
    """Distance from TCP to target, m."""
    orientation_error: float
    """Angle between TCP and target orientation, rad."""
    within_limits: bool
    """Joint limits respected."""
    collision_free: bool
    """No robot geom penetrates the table."""
    iterations: int
    """Differential IK iterations used (all seeds)."""


class MotionResult(NamedTuple):
    """Outcome of one motion on the actuators."""

    completed: bool
    """False if a tick callback aborted the motion."""
    duration: float
    """Simulated time spent, s."""
    tracking_error: float
    """Largest |q_ref - q| over the motion, rad."""


def _ik_spec() -> mujoco.MjSpec:
    spec = compose_spec(None, options=SceneOptions())
    for name in ("pg70_grip",):
        spec.delete(spec.actuator(name))
    spec.delete(spec.tendon("pg70_opening"))
    spec.delete(spec.equality("pg70_jaw_coupling"))
    for side, sign in (("left", -1.0), ("right", 1.0)):
        spec.delete(spec.joint(f"pg70_{side}_jaw"))
        spec.body(f"pg70_{side}_jaw").pos = [0.0, sign * PG70.stroke, 0.08]  # frozen fully open
    return spec


@functools.lru_cache(maxsize=1)
def ik_model() -> mujoco.MjModel:
    """The shared kinematic model used for IK (arm joints only, jaws frozen open)."""
    return _ik_spec().compile()


def _as_slice(ids: np.ndarray) -> slice | np.ndarray:
    ids = np.asarray(ids)
    if len(ids) and np.all(np.diff(ids) == 1):
        return slice(int(ids[0]), int(ids[-1]) + 1)
    return ids


def quintic(s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Minimum-jerk time scaling: value and derivative (per unit of s) at ``s`` in [0, 1]."""
    s = np.clip(s, 0.0, 1.0)
    return 10 * s**3 - 15 * s**4 + 6 * s**5, 30 * s**2 - 60 * s**3 + 30 * s**4


class Robot:
    """Drives the arm and gripper of one :class:`~fmgrasp_env.sim.scene.Scene`.

    Args:
        scene: the scene to control.
        ik_params: IK settings.
        control_period: servo reference update period, s (a multiple of the timestep).
    """

    def __init__(
        self, scene: Scene, ik_params: IKParams = IKParams(), control_period: float = 0.01
    ) -> None:
        self.scene = scene
        self.params = ik_params
        self.nsub = max(1, round(control_period / scene.model.opt.timestep))
        self.control_period = self.nsub * scene.model.opt.timestep
        m = ik_model()
        self._cfg = mink.Configuration(m)
        self._frame_task = mink.FrameTask(
            "pg70_tcp", "site", position_cost=1.0, orientation_cost=1.0, lm_damping=1e-3
        )
        self._posture = mink.PostureTask(m, cost=ik_params.posture_cost)
        robot_geoms = [
            g
            for g in range(m.ngeom)
            if m.geom_contype[g] == 2 and m.body(m.geom_bodyid[g]).name not in ("link1", "link2")
        ]
        self._robot_geoms = np.array(robot_geoms)
        self._table = m.geom("table").id
        self._limits = [
            mink.ConfigurationLimit(m),
            mink.VelocityLimit(m, dict(zip(ARM_JOINTS, VELOCITY_LIMITS, strict=True))),
            mink.CollisionAvoidanceLimit(
                m,
                [(robot_geoms, ["table"])],
                minimum_distance_from_collisions=ik_params.table_clearance,
                collision_detection_distance=_COLLISION_DETECTION_DISTANCE,
            ),
        ]
        self._lower = m.jnt_range[:7, 0]
        self._upper = m.jnt_range[:7, 1]
        self._last_q = np.array(HOME_Q)
        self._solved: dict[bytes, np.ndarray] = {}
        self._fromto = np.zeros(6)
        # Basic slices instead of index arrays where the ids are contiguous (cheaper per tick).
        self._pos_idx = _as_slice(scene.pos_actuators)
        self._vel_idx = _as_slice(scene.vel_actuators)
        self._q_idx = _as_slice(scene.arm_qpos)

    # ------------------------------------------------------------------ IK
    def ik(
        self, T_world_tool: np.ndarray, q0: np.ndarray | None = None, seeds: int = 2
    ) -> IKResult:
        """Joint angles that put the TCP at ``T_world_tool`` (4, 4), starting from ``q0``.

        Tries ``q0`` if given, then a seed aimed at the target (home turned by joint 1 toward
        the target and by joint 7 to its yaw), then the previous solution, until one converges.
        Without ``q0``, a target solved before starts from its solution, so asking again gives
        the same answer whatever was asked in between: the previous solution depends on the
        last query, and the aimed seed alone can converge to a branch that collides with the
        table where an earlier seed had found a free one.
        """
        T_world_tool = np.asarray(T_world_tool, dtype=float)
        key = np.round(T_world_tool, 6).tobytes()
        starts = [np.asarray(q0, dtype=float)] if q0 is not None else []
        if q0 is None and key in self._solved:
            starts.append(self._solved[key])
        aimed = self._aimed_seed(T_world_tool)
        starts.append(aimed)
        if not np.allclose(self._last_q, aimed):
            starts.append(self._last_q)
        target = mink.SE3.from_matrix(T_world_tool)
        self._frame_task.set_target(target)
        best: IKResult | None = None
        total = 0
        for start in starts[:seeds]:
            res = self._solve(start)
            total += res.iterations
            if (
                best is None
                or (res.converged and not best.converged)
                or (res.converged == best.converged and res.position_error < best.position_error)
            ):
                best = res
            if res.converged:
                break
        assert best is not None
        if best.converged:
            self._last_q = best.q.copy()
            if q0 is None:
                if len(self._solved) >= _IK_CACHE_SIZE:
                    self._solved.pop(next(iter(self._solved)))
                self._solved[key] = best.q.copy()
        return best._replace(iterations=total)

    @contextmanager
    def isolated(self) -> Iterator[Robot]:
        """IK queries inside leave the solver's memory as they found it.

        Every converged :meth:`ik` moves the warm start (the previous solution) and may add a
        solved target, so later answers depend on what was asked before. Work that asks IK
        questions of its own (the wrist capture's viewpoints) runs inside this block, so the
        grasp queries after it get the same answers whether that work ran or was skipped
        (a capture served from a cache).
        """
        last_q, solved = self._last_q.copy(), dict(self._solved)
        try:
            yield self
        finally:
            self._last_q, self._solved = last_q, solved

    def _aimed_seed(self, T_world_tool: np.ndarray) -> np.ndarray:
        q = np.array(HOME_Q)
        x, y = T_world_tool[:2, 3]
        q[0] = np.arctan2(y, x)
        cfg = self._cfg
        cfg.update(q)
        R = cfg.get_transform_frame_to_world("pg70_tcp", "site").as_matrix()[:3, :3]
        # Turn joint 7 (parallel to the tool z here) so the tool x axes line up about tool z.
        xt = R.T @ T_world_tool[:3, 0]
        q[6] = float(np.clip(np.arctan2(xt[1], xt[0]), self._lower[6], self._upper[6]))
        return q

    def _solve(self, q_start: np.ndarray) -> IKResult:
        p = self.params
        cfg = self._cfg
        cfg.update(np.clip(q_start, self._lower, self._upper))
        self._posture.set_target(cfg.q.copy())
        tasks = [self._frame_task, self._posture]
        it = 0
        err = self._frame_task.compute_error(cfg)
        history = [float(np.linalg.norm(err))]
        while it < p.max_iterations:
            it += 1
            vel = mink.solve_ik(cfg, tasks, p.dt, "daqp", damping=p.damping, limits=self._limits)
            cfg.integrate_inplace(vel, p.dt)
            err = self._frame_task.compute_error(cfg)
            if np.linalg.norm(err[:3]) < p.position_tolerance and (
                np.linalg.norm(err[3:]) < p.orientation_tolerance
            ):
                break
            history.append(float(np.linalg.norm(err)))
            if (
                it >= _STALL_START
                and len(history) >= _STALL_WINDOW
                and history[-1] > _STALL_RATIO * history[-_STALL_WINDOW]
            ):
                if len(tasks) > 1 and np.linalg.norm(err[:3]) < p.release_posture_below:
                    # The posture pull can balance the frame task just outside the tolerance,
                    # where neither task makes progress: finish without it.
                    tasks = [self._frame_task]
                    history.clear()
                    history.append(float(np.linalg.norm(err)))
                    continue
                break  # stalled at a limit, the table or the workspace boundary
        q = cfg.q.copy()
        pos_err, rot_err = float(np.linalg.norm(err[:3])), float(np.linalg.norm(err[3:]))
        within = bool(np.all(q >= self._lower - 1e-6) and np.all(q <= self._upper + 1e-6))
        free = self._collision_free(cfg)
        ok = pos_err < p.position_tolerance and rot_err < p.orientation_tolerance
        return IKResult(q, ok and within and free, pos_err, rot_err, within, free, it)

    def _collision_free(self, cfg: mink.Configuration) -> bool:
        m, d = cfg.model, cfg.data
        for g in self._robot_geoms:
            if mujoco.mj_geomDistance(m, d, int(g), self._table, 0.01, self._fromto) < 0.0:
                return False
        return True

    def ik_or_raise(self, T_world_tool: np.ndarray, q0: np.ndarray | None = None) -> np.ndarray:
        """Like :meth:`ik` but returns only ``q`` and raises if it does not converge.

        Raises:
            UnreachableGraspError: with the residual errors in the message.
        """
        res = self.ik(T_world_tool, q0)
        if not res.converged:
            raise UnreachableGraspError(
                f"IK did not converge: position error {res.position_error * 1e3:.1f} mm, "
                f"orientation error {np.rad2deg(res.orientation_error):.1f} deg, "
                f"within limits {res.within_limits}, collision free {res.collision_free}"
            )
        return res.q

    # ------------------------------------------------------------- motions
    def _run(
        self, refs: Callable[[float], tuple[np.ndarray, np.ndarray]], duration: float,
        on_tick: TickCallback | None,
    ) -> MotionResult:  # fmt: skip
        sc = self.scene
        m, d = sc.model, sc.data
        n = max(1, int(np.ceil(duration / self.control_period - 1e-9)))
        worst = 0.0
        pos, vel, qs = self._pos_idx, self._vel_idx, self._q_idx
        for k in range(1, n + 1):
            t = min(k * self.control_period, duration)
            q_ref, qd_ref = refs(t)
            d.ctrl[pos] = q_ref
            d.ctrl[vel] = qd_ref
            mujoco.mj_step(m, d, nstep=self.nsub)
            worst = max(worst, float(np.abs(q_ref - d.qpos[qs]).max()))
            if on_tick is not None and not on_tick(k * self.control_period):
                return MotionResult(False, k * self.control_period, worst)
        return MotionResult(True, n * self.control_period, worst)

    def hold(self, duration: float, on_tick: TickCallback | None = None) -> MotionResult:
        """Keep the current servo references for ``duration`` s."""
        d, sc = self.scene.data, self.scene
        q_ref = d.ctrl[sc.pos_actuators].copy()
        zero = np.zeros(7)
        return self._run(lambda t: (q_ref, zero), duration, on_tick)

    def move_joints(
        self,
        q_target: np.ndarray,
        speed: float = 0.5,
        on_tick: TickCallback | None = None,
    ) -> MotionResult:
        """Minimum-jerk joint move; peak joint speed is ``speed`` × the data-sheet limit."""
        sc = self.scene
        q0 = sc.data.ctrl[sc.pos_actuators].copy()
        q1 = np.asarray(q_target, dtype=float)
        T = max(
            _MIN_MOTION_TIME,
            float(np.max(np.abs(q1 - q0) / (speed * VELOCITY_LIMITS))) * _QUINTIC_PEAK,
        )

        def refs(t: float) -> tuple[np.ndarray, np.ndarray]:
            s, ds = quintic(np.array(t / T))
            return q0 + s * (q1 - q0), ds / T * (q1 - q0)

        return self._run(refs, T, on_tick)

    def follow(
        self, q_path: np.ndarray, dt: float, on_tick: TickCallback | None = None
    ) -> MotionResult:
        """Track a joint path ``(k, 7)`` sampled every ``dt`` s (piecewise-linear references).

        Raises:
            UnreachableGraspError: if the path needs more than the data-sheet joint speed × 1.05.
        """
        q_path = np.asarray(q_path, dtype=float)
        qd = np.gradient(q_path, dt, axis=0)
        duration = (len(q_path) - 1) * dt

        def refs(t: float) -> tuple[np.ndarray, np.ndarray]:
            x = t / dt
            i = min(int(x), len(q_path) - 2)
            a = x - i
            return q_path[i] + a * (q_path[i + 1] - q_path[i]), qd[i] + a * (qd[i + 1] - qd[i])

        return self._run(refs, duration, on_tick)

    def cartesian_path(
        self, poses: np.ndarray, q0: np.ndarray | None = None, check_speed: float | None = None,
        dt: float = 0.0, max_error: float | None = None, exact_end: bool = True,
        q_end: np.ndarray | None = None,
    ) -> np.ndarray:  # fmt: skip
        """IK along a sequence of TCP poses ``(k, 4, 4)``, each warm-started from the last.

        ``max_error`` (m) accepts waypoints that stop within that distance of their pose (still
        within limits and collision free) — for test excitations such as the shake, where a few
        millimetres off the ideal sinusoid do not matter. With ``exact_end`` the last pose is
        retried from other seeds when the warm start does not converge; only if none does is it,
        too, held to ``max_error`` (near the table the collision limit can stall a warm start
        just past the tolerance on a pose the IK check had solved). ``q_end``, a known solution
        of the last pose: when a waypoint fails (or the end does not converge) and no joint is
        more than :data:`_JOINT_FINISH_RADIUS` from it, the rest of the path goes there in joint
        space (a warm start held off its line by the table's collision limit can be millimetres
        from the pose yet milliradians from its known solution).

        Returns:
            ``(k, 7)`` joint path.

        Raises:
            UnreachableGraspError: if a waypoint does not converge, or (with ``check_speed``, a
                fraction of the data-sheet limits, and ``dt``) the path is too fast.
        """
        sc = self.scene
        q = sc.data.ctrl[sc.pos_actuators].copy() if q0 is None else np.asarray(q0, float)
        out: list[np.ndarray] = []
        last = len(poses) - 1
        for i, T in enumerate(poses):
            res = self.ik(T, q, seeds=1)
            end = exact_end and i == last
            if end and not res.converged:  # the end pose must be exact: try other seeds
                res = self.ik(T, q, seeds=3)
            close_enough = self._close_enough(res, max_error)
            if (end or not close_enough) and not res.converged and q_end is not None:
                finish = _joint_space_finish(q, q_end, len(poses) - i)
                if finish is not None:
                    out.extend(finish)
                    break
            if not (res.converged or close_enough):
                raise UnreachableGraspError(
                    f"Cartesian path leaves the workspace at {np.round(T[:3, 3], 3)} "
                    f"(error {res.position_error * 1e3:.1f} mm, collision free "
                    f"{res.collision_free})"
                )
            q = res.q
            out.append(q)
        path = np.array(out)
        if check_speed is not None and dt > 0 and len(path) > 1:
            _check_joint_speed(path, dt, check_speed)
        return path

    def _close_enough(self, res: IKResult, max_error: float | None) -> bool:
        """Whether a non-converged waypoint is still acceptable: within ``max_error`` (m) and
        ten times the orientation tolerance of its pose, within limits and collision free."""
        return (
            max_error is not None
            and res.position_error < max_error
            and res.orientation_error < 10 * self.params.orientation_tolerance
            and res.within_limits
            and res.collision_free
        )

    def move_line(
        self,
        T_target: np.ndarray,
        speed: float = 0.1,
        on_tick: TickCallback | None = None,
        waypoint_dt: float = 0.05,
        q_end: np.ndarray | None = None,
    ) -> MotionResult:
        """Straight-line TCP move to ``T_target`` at peak ``speed`` m/s (orientation slerped).

        Intermediate waypoints may miss the line by up to 2 mm (near the table the collision
        limit slows IK convergence); the end pose is reached within the IK tolerances when any
        seed converges on it, else within those 2 mm. ``q_end``, a known solution of
        ``T_target``, ends the path when the warm-started IK stalls short of it and the joints
        need not jump to get there (see :meth:`cartesian_path`).

        Raises:
            UnreachableGraspError: if some pose on the line has no IK solution.
        """
        poses, dt = line_poses(self.tcp_reference(), T_target, speed, waypoint_dt)
        path = self.cartesian_path(poses, max_error=_LINE_MAX_ERROR, q_end=q_end)
        return self.follow(path, dt, on_tick)

    def line_reach(
        self, T_target: np.ndarray, speed: float = 0.1, waypoint_dt: float = 0.05
    ) -> np.ndarray:
        """The farthest pose ``(4, 4)`` of :meth:`move_line`'s line to ``T_target`` up to which
        its warm-started IK follows the line (``T_target`` when it follows all of it; the
        current pose when not even the first waypoint is followed).

        A fresh seed can solve the end of a line whose waypoints, each started from the last,
        run into a joint limit on the way: the branch the arm is on does not reach it.
        """
        reached = self.tcp_reference()
        poses, _ = line_poses(reached, T_target, speed, waypoint_dt)
        sc = self.scene
        q = sc.data.ctrl[sc.pos_actuators].copy()
        for T in poses:
            res = self.ik(T, q, seeds=1)
            if not (res.converged or self._close_enough(res, _LINE_MAX_ERROR)):
                break
            q, reached = res.q, T
        return np.array(reached)

    def tcp_pose(self, q: np.ndarray) -> np.ndarray:
        """(4, 4) TCP pose at arm configuration ``q`` (forward kinematics on the IK model)."""
        cfg = self._cfg
        cfg.update(np.asarray(q, dtype=float))
        return cfg.get_transform_frame_to_world("pg70_tcp", "site").as_matrix()

    def tcp_reference(self) -> np.ndarray:
        """(4, 4) TCP pose at the current servo references (forward kinematics on the IK model)."""
        sc = self.scene
        return self.tcp_pose(sc.data.ctrl[sc.pos_actuators].copy())

    # ------------------------------------------------------------- gripper
    def open_gripper(
        self,
        width: float = PG70.max_opening,
        duration: float = 0.5,
        on_tick: TickCallback | None = None,
    ) -> MotionResult:
        """Command the pad gap ``width`` (m) and wait ``duration`` s."""
        sc = self.scene
        sc.data.ctrl[sc.grip_actuator] = float(np.clip(width, 0.0, PG70.max_opening))
        return self.hold(duration, on_tick)

    def close_gripper(
        self,
        force: float | None = None,
        timeout: float = 1.0,
        on_tick: TickCallback | None = None,
    ) -> MotionResult:
        """Squeeze with ``force`` N per pad (default: the scene's) until the jaws stop moving."""
        sc = self.scene
        m, d = sc.model, sc.data
        f = sc.options.grip_force if force is None else float(force)
        m.actuator_forcerange[sc.grip_actuator] = (-f, f)
        d.ctrl[sc.grip_actuator] = m.actuator_ctrlrange[sc.grip_actuator, 0]
        still = 0
        t = 0.0
        dofs = [m.jnt_dofadr[m.joint(n).id] for n in ("pg70_left_jaw", "pg70_right_jaw")]
        while t < timeout:
            res = self.hold(self.control_period, on_tick)
            t += res.duration
            if not res.completed:
                return MotionResult(False, t, res.tracking_error)
            still = still + 1 if np.all(np.abs(d.qvel[dofs]) < _JAW_STILL_SPEED) else 0
            if still >= _JAW_STILL_TICKS and t > _MIN_CLOSE_TIME:
                break
        return MotionResult(True, t, 0.0)


def _joint_space_finish(q: np.ndarray, q_end: np.ndarray, n: int) -> np.ndarray | None:
    """``(n, 7)`` straight joint-space steps from ``q`` onto the known end solution ``q_end``
    (the last one is ``q_end``); None if some joint is :data:`_JOINT_FINISH_RADIUS` or more
    away."""
    qe = np.asarray(q_end, dtype=float)
    if not np.max(np.abs(qe - q)) < _JOINT_FINISH_RADIUS:
        return None
    frac = np.linspace(0.0, 1.0, n + 1)[1:, None]
    return q + frac * (qe - q)


def _check_joint_speed(path: np.ndarray, dt: float, check_speed: float) -> None:
    """Raise :class:`UnreachableGraspError` if the ``(k, 7)`` joint path sampled every ``dt``
    s needs more than ``check_speed`` × the data-sheet limits (with :data:`_SPEED_TOLERANCE`)."""
    peak = np.max(np.abs(np.diff(path, axis=0)) / dt, axis=0)
    if np.any(peak > check_speed * VELOCITY_LIMITS * _SPEED_TOLERANCE):
        raise UnreachableGraspError(
            f"Cartesian path needs joint speeds {np.round(np.rad2deg(peak))} deg/s, "
            f"above the limits {np.round(np.rad2deg(VELOCITY_LIMITS))}"
        )


def line_poses(
    T_start: np.ndarray, T_end: np.ndarray, speed: float, dt: float
) -> tuple[np.ndarray, float]:
    """TCP poses ``(k, 4, 4)`` every ``dt`` s on a minimum-jerk straight line at peak ``speed``."""
    p0, p1 = T_start[:3, 3], T_end[:3, 3]
    dist = float(np.linalg.norm(p1 - p0))
    R0 = mink.SO3.from_matrix(T_start[:3, :3])
    R1 = mink.SO3.from_matrix(T_end[:3, :3])
    dR = (R0.inverse() @ R1).log()
    ang = float(np.linalg.norm(dR))
    T = max(
        _MIN_MOTION_TIME, _QUINTIC_PEAK * dist / speed, _QUINTIC_PEAK * ang / _LINE_ANGULAR_SPEED
    )
    n = max(2, int(np.ceil(T / dt)) + 1)
    dt = T / (n - 1)
    s, _ = quintic(np.linspace(0.0, 1.0, n))
    poses = np.repeat(np.eye(4)[None], n, axis=0)
    for i, si in enumerate(s):
        poses[i, :3, 3] = p0 + si * (p1 - p0)
        poses[i, :3, :3] = (R0 @ mink.SO3.exp(si * dR)).as_matrix()
    return poses, dt
