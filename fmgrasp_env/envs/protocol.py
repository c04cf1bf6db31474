"""Grasp execution and the lift / rotation / shake / part tests (after Bekiroglu et al. 2020).

One trial (:func:`run_trial`) is a sequence of named steps. The approach (:func:`_approach`):
move to the pre-grasp 0.10 m back along the tool −z (coming straight down onto it from 0.10 m
above the object when it is lower), approach on a straight line, close with the grip force,
settle. Then the tests, each a motion judged by the slip monitor (:func:`_run_test`): lift
0.20 m at 0.10 m/s (:func:`_lift`), move to the "90-90" configuration and turn joint 7 from
+90° to −90° at 45°/s (:func:`_rotate`), and shake with a sinusoid of 0.25 m amplitude and
10 m/s² peak acceleration (ω = √(a/A) ≈ 6.3 rad/s, about 1 Hz; :func:`_shake`). The tests run in
that order and stop at the first failure; the part test is judged on the settled grasp.

Slip criterion (:class:`SlipCriterion`): from the moment the grasp has settled, the pose of the
object relative to the tool is watched every control tick; a test fails when the material point
of the object that was at the TCP has moved more than 2 cm from it, or the object has turned more
than 15° relative to the tool, or either pad has been out of contact with the object for 50 ms.
(The grasp point rather than the centre of mass, so that a long object turning a few degrees
about the grasp is judged by the rotation limit, not by its lever arm.)

The shake is vertical (world z), tool pointing down with the grasp's yaw, about
``ProtocolParams.shake_centre``: it swings the load on the grasp between 0 and 2 g. The centre
is raised until the held object stays ``shake_table_clearance`` above the table at the bottom
of the stroke, as far as the arm reaches (with the tool down the wrist's 120° limit caps the
top at about 0.72 m), so that an object hanging far below the grasp does not strike the table
at each bottom of the stroke. When even the highest top leaves it striking the table (lower
than ``shake_switch_clearance``: a long object taken at one end by a side grasp hangs below the
tool pointing down), the same vertical stroke is made with the tool as it was at the grasp,
which holds the object as it lay (turned about the vertical by a quarter or half turn where the
arm cannot reach the stroke otherwise), if that clears the table by more (``shake_as_grasped``).
A test that fails after the object touched the table says so. Its peak TCP speed (A ω ≈ 1.6
m/s) is above what the real iiwa reaches, so the shake is the one motion that is not held to
the data-sheet axis speeds. The "90-90" configuration is not defined in the paper; we use joint
4 at −90° with the rest at 0 (:data:`Q_9090`), so joint 7 turns the object about a horizontal
axis and gravity sweeps across the grasp.

Part test: both finger contact points (force-weighted mean of MuJoCo's contacts between each pad
and the object, at the settled grasp) are taken to the object frame; it passes when the mesh
vertex nearest each of them is in the given region.

All motions run on the actuators (see :mod:`fmgrasp_env.sim.robot`); nothing is teleported or welded.
"""

from __future__ import annotations

import dataclasses
import functools
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

from fmgrasp_env.envs.measures import (
    GraspContacts,
    SlipCriterion,
    SlipMonitor,
    grasp_contacts,
    object_points,
    part_test,
)
from fmgrasp_env.errors import FMGraspError, UnreachableGraspError
from fmgrasp_env.frames import rot_z
from fmgrasp_env.sim.robot import MotionResult, Robot, TickCallback, quintic
from fmgrasp_env.sim.scene import TABLE_TOP_Z, Scene

__all__ = [
    "Q_9090",
    "ProtocolParams",
    "TrialResult",
    "pregrasp_pose",
    "run_trial",
]

#: The "90-90" configuration, rad: upper arm vertical, forearm (joint 4) bent 90° forward, so
#: the approach axis is horizontal and joint 7 turns the object about a horizontal axis.
Q_9090 = (0.0, 0.0, 0.0, -np.pi / 2, 0.0, 0.0, 0.0)


@dataclass(frozen=True)
class ProtocolParams:
    """Parameters of a trial; defaults follow the paper (Sec. IV-B).

    Attributes:
        pregrasp_distance: back-off along the tool −z before the approach, m.
        approach_speed: peak TCP speed of the straight approach, m/s.
        grip_force: commanded grip force, N.
        settle_time: hold after closing, before the tests, s.
        lift_height: m. lift_speed: peak TCP speed of the lift, m/s.
        rotation_speed: joint-7 speed of the rotation test, rad/s.
        rotation_range: joint-7 start and end angles, rad.
        shake_amplitude: m. shake_peak_acceleration: m/s². shake_cycles: full periods.
        shake_centre: TCP position (world) about which the vertical shake oscillates, m.
        carry_speed: peak TCP speed of the straight rise from the lifted grasp toward the
            90-90 height before the rotation test, m/s.
        shake_table_clearance: the shake is raised (as far as the arm reaches) until the held
            object stays this far above the table at the bottom of the stroke, m. It applies
            when the object hangs far below the grasp: struck against the table at each bottom,
            it would be knocked loose by a collision rather than fail by slip.
        shake_as_grasped: when the raise cannot give that clearance with the tool pointing
            down and leaves less than ``shake_switch_clearance``, shake with the tool as it was
            at the grasp (the object as it lay, turned about the vertical where the arm needs
            it) if that clears the table by more; False always shakes tool down.
        shake_switch_clearance: the tool-down stroke is kept while its capped raise leaves the
            object at least this far above the table at the bottom, m: holding the object as it
            lay changes the load on the grasp (a side grasp then carries the object's weight
            across its pads instead of along them), which is worth it only against a strike.
        hold_time: pause after each test before it is judged, s.
        hover_clearance: the approach first goes to the pre-grasp raised to this height above
            the top of the object (when the pre-grasp is lower), then straight down to it, m.
        slip: the slip criterion.
    """

    pregrasp_distance: float = 0.10
    approach_speed: float = 0.10
    grip_force: float = 50.0
    settle_time: float = 0.3
    lift_height: float = 0.20
    lift_speed: float = 0.10
    rotation_speed: float = np.deg2rad(45.0)
    rotation_range: tuple[float, float] = (np.pi / 2, -np.pi / 2)
    shake_amplitude: float = 0.25
    shake_peak_acceleration: float = 10.0
    shake_cycles: int = 3
    shake_centre: tuple[float, float, float] = (0.45, 0.0, 0.45)
    shake_table_clearance: float = 0.03
    shake_as_grasped: bool = True
    shake_switch_clearance: float = 0.0
    carry_speed: float = 0.25
    hold_time: float = 0.3
    hover_clearance: float = 0.10
    slip: SlipCriterion = field(default_factory=SlipCriterion)


class TrialResult(NamedTuple):
    """Outcome of one grasp trial; tests after the first failure are False."""

    reached: bool
    """IK found the pre-grasp and grasp and the approach completed."""
    lift: bool
    rotation: bool
    shake: bool
    part: bool
    """Both finger contacts on the target region (False without a region or contacts)."""
    contacts_world: np.ndarray
    """(2, 3) finger contact points at the settled grasp, world, m (NaN if a pad touched none)."""
    contacts_object: np.ndarray
    """(2, 3) the same in the object frame, m."""
    grip_force: np.ndarray
    """(2,) measured normal force per pad at the settled grasp, N."""
    slip_translation: float
    """Largest displacement of the grasped object point from the TCP during the tests, m."""
    slip_rotation: float
    """Largest object rotation relative to the tool seen during the tests, rad."""
    failure: str
    """Empty if all tests passed, else where and why the trial stopped."""
    sim_time: float
    """Simulated time of the trial, s."""
    wall_time: float
    """Wall-clock time of the trial, s."""


def pregrasp_pose(T_world_tool: np.ndarray, distance: float = 0.10) -> np.ndarray:
    """The grasp moved ``distance`` m back along its own −z (approach) axis."""
    T = np.array(T_world_tool, dtype=float)
    T[:3, 3] -= distance * T[:3, 2]
    return T


def _object_top(scene: Scene) -> float:
    """Highest z of the object's collision geometry in the current state, world, m."""
    pts = object_points(scene)
    return float(pts[:, 2].max()) if len(pts) else -np.inf  # -inf without an object: no hover


def _shake_top(
    scene: Scene, robot: Robot, T_top: np.ndarray, p: ProtocolParams
) -> tuple[np.ndarray, float, bool]:
    """``T_top`` raised until the held object clears the table at the bottom of the stroke; the
    clearance it then has, m; and whether that is the full ``shake_table_clearance``.

    The object is taken where it is now in the tool frame and put under the tool at ``T_top``;
    the raise stops at the highest reachable top (found by bisection) when the clearance is
    out of reach, so a long hanging object may still brush the table (negative clearance). The
    flag says whether the raise was needed only as far as the arm reaches (no float comparison
    of the clearance with its target: a full raise lands on it to within rounding).
    """
    pts = object_points(scene)
    if len(pts) == 0:
        return T_top, np.inf, True
    d = scene.data
    R_wt, tcp = d.site_xmat[scene.tcp_site].reshape(3, 3), d.site_xpos[scene.tcp_site]
    # Lowest object point relative to the TCP once the tool is at T_top's orientation.
    below = float(((pts - tcp) @ R_wt @ T_top[:3, :3].T)[:, 2].min())

    def clearance(T: np.ndarray) -> float:
        return T[2, 3] - 2.0 * p.shake_amplitude + below - TABLE_TOP_Z

    need = p.shake_table_clearance - clearance(T_top)
    cleared = True
    if need > 0.0:
        T_top, cleared = _highest_reachable(robot, T_top, need)
    return T_top, clearance(T_top), cleared


def _highest_reachable(robot: Robot, T: np.ndarray, dz: float) -> tuple[np.ndarray, bool]:
    """``T`` raised along world z by ``dz``, or by as much of it as the IK reaches (bisection),
    and whether the whole ``dz`` was reached."""

    def raised(h: float) -> np.ndarray:
        out = T.copy()
        out[2, 3] += h
        return out

    if robot.ik(raised(dz)).converged:
        return raised(dz), True
    lo, hi = 0.0, dz
    for _ in range(6):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if robot.ik(raised(mid)).converged else (lo, mid)
    return raised(lo), False


def _rotation_path(q_start: np.ndarray, a0: float, a1: float, speed: float, dt: float):
    """Joint path turning joint 7 from a0 to a1: constant ``speed`` with 0.25 s ramps."""
    ramp = 0.25
    dist = abs(a1 - a0)
    T = dist / speed + ramp
    t = np.arange(0.0, T + 1e-9, dt)
    # Trapezoid in velocity: integrate a smooth speed profile, then rescale to land on a1.
    v = np.clip(np.minimum(t, T - t) / ramp, 0.0, 1.0)
    v = quintic(v)[0]
    s = np.concatenate([[0.0], np.cumsum(0.5 * (v[1:] + v[:-1]) * dt)])
    s /= s[-1]
    path = np.repeat(q_start[None], len(t), axis=0)
    path[:, 6] = a0 + s * (a1 - a0)
    return path


def _downward_with_yaw(R_world_tool: np.ndarray) -> np.ndarray:
    """Tool pointing straight down, turned about world z like ``R_world_tool`` (3, 3)."""
    x = R_world_tool[:, 0].copy()
    x[2] = 0.0
    if np.linalg.norm(x) < 0.3:  # side grasp whose x is near vertical: use its y instead
        x = np.cross(R_world_tool[:, 1], [0.0, 0.0, -1.0])
    x /= np.linalg.norm(x)
    z = np.array([0.0, 0.0, -1.0])
    return np.column_stack([x, np.cross(z, x), z])


def _shake_poses(T_top: np.ndarray, p: ProtocolParams, dt: float) -> tuple[np.ndarray, float]:
    """Vertical sinusoid starting at rest at its top: z = c + A cos(ωt), ``shake_cycles`` periods.

    Returns the poses ``(k, 4, 4)`` and their spacing (``dt`` adjusted to divide the period), s.
    """
    A = p.shake_amplitude
    w = np.sqrt(p.shake_peak_acceleration / A)
    period = 2 * np.pi / w
    n = max(8, round(period / dt))
    t = np.linspace(0.0, p.shake_cycles * period, p.shake_cycles * n + 1)
    poses = np.repeat(T_top[None], len(t), axis=0)
    poses[:, 2, 3] = T_top[2, 3] - A + A * np.cos(w * t)
    return poses, period / n


@dataclass(frozen=True)
class _Trial:
    """What the steps of one trial share: the scene, its controller, the parameters, the recorder."""

    scene: Scene
    robot: Robot
    params: ProtocolParams
    recorder: Callable[[Scene, float], None] | None = None

    def tick(self, check: TickCallback | None = None) -> TickCallback:
        """A control-tick callback: hand the frame to the recorder, then ``check(t)`` (t in s)
        decides whether the motion goes on (always, without ``check``)."""
        scene, recorder = self.scene, self.recorder

        def cb(t: float) -> bool:
            if recorder is not None:
                recorder(scene, scene.data.time)
            return True if check is None else check(t)

        return cb


class _Approach(NamedTuple):
    """Outcome of the approach step."""

    failure: str
    """Empty if the gripper reached the grasp and closed, else why not (the trial ends)."""
    note: str
    """Appended to an early failure: how far the approach pushed the object, if over 1 cm."""


def _hover_solution(trial: _Trial, T_pre: np.ndarray, q_pre: np.ndarray) -> np.ndarray | None:
    """Joint solution of the pre-grasp raised to ``hover_clearance`` above the object, or None.

    None when the pre-grasp already clears the object (or the raised pose has no IK solution):
    the arm then moves to the pre-grasp directly.
    """
    T_hover = T_pre.copy()
    T_hover[2, 3] = max(T_pre[2, 3], _object_top(trial.scene) + trial.params.hover_clearance)
    if T_hover[2, 3] > T_pre[2, 3] + 1e-3:
        res = trial.robot.ik(T_hover, q0=q_pre)
        return res.q if res.converged else None
    return None


def _approach(trial: _Trial, T_grasp: np.ndarray, opening: float) -> _Approach:
    """Pre-grasp, straight approach and close: the gripper ends settled on the grasp.

    The grasp and then the pre-grasp (from the grasp's solution) are solved first, the same
    queries in the same order as :func:`~fmgrasp_env.envs.reachability.grasp_reachable`, so that
    a grasp that passed the check is not failed here by a different IK seed. When the pre-grasp
    is lower than ``hover_clearance`` above the object, the arm goes above it first and comes
    straight down, so that a joint move from home does not sweep the gripper through a tall
    object.

    Args:
        trial: the trial's scene, robot and parameters.
        T_grasp: ``(4, 4)`` grasp pose of the TCP, world frame, m.
        opening: pad gap before closing, m.
    """
    robot, params, tick = trial.robot, trial.params, trial.tick
    scene = trial.scene
    T_pre = pregrasp_pose(T_grasp, params.pregrasp_distance)
    try:
        q_grasp = robot.ik_or_raise(T_grasp)
        q_pre = robot.ik_or_raise(T_pre, q0=q_grasp)
    except UnreachableGraspError as exc:
        return _Approach(f"unreachable: {exc}", "")
    q_hover = _hover_solution(trial, T_pre, q_pre)

    robot.hold(0.2, tick())  # let the object settle on the table
    p_obj0 = scene.data.xpos[scene.object_body].copy() if scene.object_body >= 0 else None
    robot.open_gripper(opening, duration=0.0)
    if q_hover is not None:
        robot.move_joints(q_hover, speed=0.6, on_tick=tick())
        try:
            robot.move_line(T_pre, speed=2 * params.approach_speed, on_tick=tick())
        except UnreachableGraspError:
            robot.move_joints(q_pre, speed=0.3, on_tick=tick())
    else:
        robot.move_joints(q_pre, speed=0.6, on_tick=tick())
    try:
        robot.move_line(T_grasp, speed=params.approach_speed, on_tick=tick(), q_end=q_grasp)
    except UnreachableGraspError as exc:
        return _Approach(f"approach: {exc}", "")
    # Say so when the gripper shoved the object on the way in (before closing, which centres it).
    d = scene.data
    pushed = 0.0 if p_obj0 is None else float(np.linalg.norm(d.xpos[scene.object_body] - p_obj0))
    note = f" (the approach pushed the object {pushed * 100:.1f} cm)" if pushed > 0.01 else ""
    robot.close_gripper(params.grip_force, on_tick=tick())
    robot.hold(params.settle_time, tick())
    return _Approach("", note)


def _lift(trial: _Trial, T_grasp: np.ndarray, mon: SlipMonitor) -> MotionResult:
    """Lift test motion: straight up by ``lift_height`` from the grasp at ``lift_speed``."""
    T_up = T_grasp.copy()
    T_up[2, 3] += trial.params.lift_height
    return trial.robot.move_line(T_up, trial.params.lift_speed, trial.tick(mon))


#: Shorter carries before the rotation test are not made: the joint move covers them, m.
_MIN_CARRY = 0.01


def _carry(
    trial: _Trial, T_now: np.ndarray, T_up: np.ndarray, mon: SlipMonitor
) -> MotionResult | None:
    """The straight carry of the held object from ``T_now`` up to ``T_up`` before the rotation
    test; None when there is none to make.

    ``T_up`` is solved from a fresh seed; when the line to it, followed from the lifted grasp's
    joints, runs into a joint limit part-way, the carry goes as far up the line as those joints
    follow it (the rest of the way to the rotation pose is the joint move that follows). On the
    test split's pipe grasps the whole line was unreachable in 1 of 48 fm trials (ideal) and 4
    of 48 oracle trials (d435), which failed the rotation without ever turning.
    """
    robot, params, tick = trial.robot, trial.params, trial.tick
    try:
        return robot.move_line(T_up, params.carry_speed, tick(mon))
    except UnreachableGraspError:
        pass
    T_part = robot.line_reach(T_up, params.carry_speed)
    if T_part[2, 3] - T_now[2, 3] <= _MIN_CARRY:
        return None
    try:
        return robot.move_line(T_part, params.carry_speed, tick(mon))
    except UnreachableGraspError:
        return None


def _rotate(trial: _Trial, mon: SlipMonitor) -> MotionResult:
    """Rotation test motion: to the 90-90 configuration, then joint 7 over ``rotation_range``.

    The held object is first carried straight up toward the 90-90 height (as far as the arm
    reaches), so that the joint move from the lifted grasp does not swing a long object into
    the table.
    """
    robot, params, tick = trial.robot, trial.params, trial.tick
    a0, a1 = params.rotation_range
    q_rot = np.array(Q_9090)
    q_rot[6] = a0
    T_now = robot.tcp_reference()
    dz = float(robot.tcp_pose(q_rot)[2, 3] - T_now[2, 3])
    if dz > _MIN_CARRY:
        r = _carry(trial, T_now, _highest_reachable(robot, T_now, dz)[0], mon)
        if r is not None and not r.completed:
            return r
    r = robot.move_joints(q_rot, speed=0.5, on_tick=tick(mon))
    if not r.completed:
        return r
    mon.restart_clock()
    path = _rotation_path(q_rot, a0, a1, params.rotation_speed, robot.control_period)
    return robot.follow(path, robot.control_period, tick(mon))


class _ShakePlan(NamedTuple):
    """One way of holding the object for the shake (:func:`_shake_plan`)."""

    q_top: np.ndarray
    """``(7,)`` joints at the top of the stroke."""
    cycle: np.ndarray
    """``(k, 7)`` joint path of one period, from the top."""
    dt: float
    """Spacing of the path's waypoints, s."""
    clearance: float
    """The held object's height above the table at the bottom of the stroke, m."""
    cleared: bool
    """The top was raised as far as ``shake_table_clearance`` asks (or needed no raise)."""


def _shake_plan(trial: _Trial, R_tool: np.ndarray) -> _ShakePlan:
    """The shake with the tool held at ``R_tool`` (3, 3), its top raised for table clearance.

    Raises:
        UnreachableGraspError: if the top or the stroke has no IK solution.
    """
    robot, params = trial.robot, trial.params
    T_top = np.eye(4)
    T_top[:3, :3] = R_tool
    T_top[:3, 3] = params.shake_centre
    T_top[2, 3] += params.shake_amplitude
    T_top, clearance, cleared = _shake_top(trial.scene, robot, T_top, params)
    q_top = robot.ik_or_raise(T_top)
    # The path is periodic: solve one cycle (it is repeated).
    poses, dt = _shake_poses(T_top, dataclasses.replace(params, shake_cycles=1), 0.02)
    cycle = robot.cartesian_path(poses, q0=q_top, max_error=0.01, exact_end=False)
    return _ShakePlan(q_top, cycle, dt, clearance, cleared)


#: Turns about the vertical tried, in order, for the shake with the object as it lay: a turn
#: about world z keeps every point's height above the TCP and changes only the reach, rad.
_AS_GRASPED_TURNS = (0.0, np.pi / 2, -np.pi / 2, np.pi)


def _shake_choice(trial: _Trial, T_grasp: np.ndarray) -> _ShakePlan:
    """:func:`_shake_plan` with the tool pointing down with the grasp's yaw, or, when the arm
    cannot raise that stroke far enough for ``shake_table_clearance`` and the object would
    still come lower than ``shake_switch_clearance`` (an object hanging far below the tool, e.g.
    a long pipe taken by a side grasp at one end, striking the table), with the tool as it was
    at the grasp, which holds the object as it lay: the first of :data:`_AS_GRASPED_TURNS`
    about the vertical whose stroke the arm reaches, if its object clears the table by more.

    Raises:
        UnreachableGraspError: if the tool-down stroke (its top or its path) has no IK solution;
            the alternative is then not tried.
    """
    params = trial.params
    plan = _shake_plan(trial, _downward_with_yaw(T_grasp[:3, :3]))
    if (
        not params.shake_as_grasped
        or plan.cleared
        or plan.clearance >= params.shake_switch_clearance
    ):
        return plan
    for turn in _AS_GRASPED_TURNS:
        try:
            alt = _shake_plan(trial, rot_z(turn) @ T_grasp[:3, :3])
        except UnreachableGraspError:
            continue
        return alt if alt.clearance > plan.clearance else plan
    return plan


def _shake(trial: _Trial, T_grasp: np.ndarray, mon: SlipMonitor) -> MotionResult:
    """Shake test motion: the vertical stroke of :func:`_shake_choice`, from its top.

    The excitation, a vertical sinusoid of the protocol's amplitude and peak acceleration, is
    the same whichever tool orientation holds the object.

    Raises:
        UnreachableGraspError: if the stroke (its top or its path) has no IK solution.
    """
    robot, params, tick = trial.robot, trial.params, trial.tick
    q_top, cycle, dt, _, _ = _shake_choice(trial, T_grasp)
    r = robot.move_joints(q_top, speed=0.5, on_tick=tick(mon))
    if not r.completed:
        return r
    mon.restart_clock()
    path = np.concatenate([cycle] + [cycle[1:]] * (params.shake_cycles - 1))
    return robot.follow(path, dt, tick(mon))


def _run_test(
    trial: _Trial,
    stage: str,
    motion: Callable[[], MotionResult],
    mon: SlipMonitor,
    *,
    starts_on_table: bool = False,
) -> str:
    """Run one test's motion under the slip monitor, then hold ``hold_time`` and judge.

    Args:
        trial: the trial's scene, robot and parameters.
        stage: the test's name, the prefix of its failure message.
        motion: runs the test's motion with ``mon`` in its tick callback.
        mon: the slip monitor of the settled grasp.
        starts_on_table: the motion starts with the object on the table, so touching the
            table is not reported as a strike.

    Returns:
        ``""`` if the object stayed in the gripper, else ``"<stage>: <reason>"``.
    """
    mon.restart_clock()
    mon.table_ticks = 0
    try:
        res = motion()
    except UnreachableGraspError as exc:
        return f"{stage}: {exc}"
    struck = " after striking the table" if not starts_on_table and mon.table_ticks else ""
    if not res.completed:
        return f"{stage}: {mon.reason}{struck}"
    mon.restart_clock()
    if not trial.robot.hold(trial.params.hold_time, trial.tick(mon)).completed:
        return f"{stage}: {mon.reason}{struck}"
    return ""


def _object_vertices(scene: Scene, vertices: np.ndarray | None) -> np.ndarray:
    """The object-frame vertices the part test's region ids index (default: the scene's mesh).

    Raises:
        FMGraspError: if neither is available.
    """
    verts = vertices
    if verts is None and hasattr(scene.obj, "mesh"):
        verts = np.asarray(scene.obj.mesh.vertices)  # type: ignore[union-attr]
    if verts is None:
        raise FMGraspError("part test needs object vertices: pass vertices=")
    return np.asarray(verts)


def _result(
    scene: Scene,
    wall0: float,
    *,
    reached: bool,
    failure: str = "",
    passed: tuple[bool, bool, bool] = (False, False, False),
    part: bool = False,
    contacts: GraspContacts | None = None,
    contacts_object: np.ndarray | None = None,
    mon: SlipMonitor | None = None,
) -> TrialResult:
    """The :class:`TrialResult` at the current simulated time (``wall0``: start, perf_counter s).

    Args:
        passed: lift, rotation and shake outcomes.
        contacts, contacts_object: the settled grasp's contacts and their object-frame points
            (both None before the gripper closed: NaN points, zero forces).
        mon: the slip monitor (None before the tests: zero slip).
    """
    nan2 = np.full((2, 3), np.nan)
    return TrialResult(
        reached,
        *passed,
        part,
        contacts.points if contacts is not None else nan2,
        contacts_object if contacts_object is not None else nan2,
        contacts.normal_force if contacts is not None else np.zeros(2),
        mon.max_translation if mon else 0.0,
        mon.max_rotation if mon else 0.0,
        failure,
        float(scene.data.time),
        time.perf_counter() - wall0,
    )


def run_trial(
    scene: Scene,
    T_world_tool: np.ndarray,
    opening: float,
    *,
    robot: Robot | None = None,
    params: ProtocolParams = ProtocolParams(),
    region_vertices: np.ndarray | None = None,
    vertices: np.ndarray | None = None,
    recorder: Callable[[Scene, float], None] | None = None,
) -> TrialResult:
    """Execute a grasp and the lift / rotation / shake tests; report the part test.

    Args:
        scene: the scene (reset here first).
        T_world_tool: (4, 4) grasp pose of the TCP, world frame.
        opening: pad gap before closing, m (clipped to the gripper's 0.068 m).
        robot: controller to use (a new one if None; pass one to reuse its IK cache).
        params: protocol parameters.
        region_vertices: object vertex ids of the target region, for the part test.
        vertices: (n, 3) object-frame vertices the ids index; default ``scene.obj.mesh.vertices``.
        recorder: optional callable ``(scene, t) -> None`` called every control tick (videos).
    """
    wall0 = time.perf_counter()
    scene.reset()
    trial = _Trial(scene, robot if robot is not None else Robot(scene), params, recorder)
    T_grasp = np.asarray(T_world_tool, dtype=float)
    approach = _approach(trial, T_grasp, opening)
    if approach.failure:
        return _result(scene, wall0, reached=False, failure=approach.failure)

    contacts = grasp_contacts(scene)
    T_wo = scene.T_world_object()
    contacts_object = (contacts.points - T_wo[:3, 3]) @ T_wo[:3, :3]
    part = region_vertices is not None and part_test(
        contacts_object, _object_vertices(scene, vertices), np.asarray(region_vertices)
    )
    held = functools.partial(
        _result,
        scene,
        wall0,
        reached=True,
        part=part,
        contacts=contacts,
        contacts_object=contacts_object,
    )
    if np.any(contacts.n_contacts == 0):
        return held(failure="lift: the fingers closed without holding the object" + approach.note)

    mon = SlipMonitor(scene, params.slip)
    fail = _run_test(trial, "lift", lambda: _lift(trial, T_grasp, mon), mon, starts_on_table=True)
    if fail:
        return held(failure=fail + approach.note, mon=mon)
    fail = _run_test(trial, "rotation", lambda: _rotate(trial, mon), mon)
    if fail:
        return held(failure=fail, passed=(True, False, False), mon=mon)
    fail = _run_test(trial, "shake", lambda: _shake(trial, T_grasp, mon), mon)
    return held(failure=fail, passed=(True, True, not fail), mon=mon)
