"""IK with mink and motions on the actuators."""

from __future__ import annotations

import time

import numpy as np
import pytest

from fmgrasp_env.errors import UnreachableGraspError
from fmgrasp_env.sim import robot as rb
from fmgrasp_env.sim import scene as scn


@pytest.fixture(scope="module")
def setup():
    sc = scn.build_scene(scn.box_prop(), seed=0)
    return sc, rb.Robot(sc)


def _down(x, y, z, yaw=0.0, tilt=0.0):
    c, s = np.cos(yaw), np.sin(yaw)
    Rz = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
    Rx = np.array([[1, 0, 0], [0, np.cos(tilt), -np.sin(tilt)], [0, np.sin(tilt), np.cos(tilt)]])
    T = np.eye(4)
    T[:3, :3] = Rz @ np.diag([1.0, -1.0, -1.0]) @ Rx
    T[:3, 3] = [x, y, z]
    return T


def _settled_at(sc: scn.Scene, r: rb.Robot, T: np.ndarray) -> np.ndarray:
    """Reset the scene, move the arm to ``T`` and let it settle; returns ``T``."""
    sc.reset()
    r.move_joints(r.ik_or_raise(T))
    r.hold(0.3)
    return T


def _fk(r: rb.Robot, q: np.ndarray) -> np.ndarray:
    r._cfg.update(q)
    return r._cfg.get_transform_frame_to_world("pg70_tcp", "site").as_matrix()


def _targets(n, seed=0):
    rng = np.random.default_rng(seed)
    return [
        _down(
            rng.uniform(0.45, 0.7),
            rng.uniform(-0.2, 0.2),
            rng.uniform(0.03, 0.3),
            rng.uniform(-np.pi, np.pi),
            rng.uniform(-0.5, 0.5),
        )
        for _ in range(n)
    ]


def test_ik_reaches_pose_within_tolerance_and_limits(setup):
    _, r = setup
    for T in _targets(10):
        res = r.ik(T)
        assert res.converged and res.within_limits and res.collision_free
        T_fk = _fk(r, res.q)
        assert np.linalg.norm(T_fk[:3, 3] - T[:3, 3]) < r.params.position_tolerance
        cos = 0.5 * (np.trace(T_fk[:3, :3].T @ T[:3, :3]) - 1)
        assert np.arccos(min(1.0, cos)) < r.params.orientation_tolerance
        assert np.all(np.abs(res.q) <= np.deg2rad([170, 120, 170, 120, 170, 120, 175]) + 1e-6)


def test_ik_converges_on_a_side_grasp_where_the_posture_pull_stalled_it(setup):
    # Approach +x, closing along y, 0.15 m above the table: with the posture task on to the end
    # the solve balanced at 1.01 mm from the target, just outside the 1 mm tolerance.
    _, r = setup
    T = np.eye(4)
    T[:3, :3] = np.column_stack([[0.0, 0.0, -1.0], [0.0, 1.0, 0.0], [1.0, 0.0, 0.0]])
    T[:3, 3] = [0.60, 0.0, 0.15]
    res = r.ik(T)
    assert res.converged, res
    assert np.linalg.norm(_fk(r, res.q)[:3, 3] - T[:3, 3]) < r.params.position_tolerance


def test_ik_reports_unreachable_and_table_collision(setup):
    _, r = setup
    far = r.ik(_down(1.6, 0.0, 0.3))
    assert not far.converged and far.position_error > 0.1
    under = r.ik(_down(0.55, 0.0, -0.02))  # fingertips 4 cm into the table
    assert not under.converged
    with pytest.raises(UnreachableGraspError, match="position error"):
        r.ik_or_raise(_down(1.6, 0.0, 0.3))


def test_queries_inside_isolated_leave_the_ik_memory_as_they_found_it(setup):
    sc, _ = setup
    r = rb.Robot(sc)
    assert r.ik(_down(0.6, 0.1, 0.2)).converged
    last_q, solved = r._last_q.copy(), set(r._solved)
    with r.isolated():
        for T in _targets(5, seed=1):
            assert r.ik(T).converged
        assert not np.array_equal(r._last_q, last_q)  # the block did move the warm start
    assert np.array_equal(r._last_q, last_q)
    assert set(r._solved) == solved


def test_ik_is_cheap(setup):
    _, r = setup
    targets = _targets(40, seed=1)
    r.ik(targets[0])
    t0 = time.perf_counter()
    ok = sum(r.ik(T).converged for T in targets)
    per_query = (time.perf_counter() - t0) / len(targets)
    assert ok == len(targets)
    assert per_query < 0.010  # target 5 ms on an idle core; headroom for a loaded CI machine


def test_joint_move_tracks_target_within_speed_limits(setup):
    sc, r = setup
    sc.reset()
    q_goal = np.array(scn.HOME_Q) + np.array([0.4, -0.2, 0.3, 0.3, -0.3, 0.2, 1.0])
    peak = np.zeros(7)

    def watch(t):
        np.maximum(peak, np.abs(sc.data.qvel[sc.arm_dof]), out=peak)
        return True

    res = r.move_joints(q_goal, speed=0.5, on_tick=watch)
    r.hold(0.5)
    assert res.completed
    np.testing.assert_allclose(sc.q, q_goal, atol=5e-3)
    assert np.all(peak <= 0.5 * rb.VELOCITY_LIMITS * 1.15)
    # The object was left alone: nothing teleported.
    assert np.linalg.norm(sc.T_world_object()[:3, 3] - sc.T_world_object0[:3, 3]) < 1e-3


def test_straight_line_move_stays_on_the_line(setup):
    sc, r = setup
    T0 = _settled_at(sc, r, _down(0.5, -0.1, 0.25))
    T1 = T0.copy()
    T1[:3, 3] += [0.1, 0.15, -0.1]
    off_line = []
    a, b = T0[:3, 3], T1[:3, 3]
    u = (b - a) / np.linalg.norm(b - a)

    def watch(t):
        p = sc.data.site_xpos[sc.tcp_site] - a
        off_line.append(np.linalg.norm(p - (p @ u) * u))
        return True

    assert r.move_line(T1, speed=0.1, on_tick=watch).completed
    r.hold(0.3)
    assert max(off_line) < 5e-3
    assert np.linalg.norm(sc.T_world_tool()[:3, 3] - b) < 3e-3


def test_line_reach_stops_where_the_line_leaves_the_workspace(setup):
    # A reachable line is followed to its end; one that runs out of the arm's reach ends at the
    # last waypoint the warm-started IK follows, which move_line then reaches.
    sc, r = setup
    T0 = _settled_at(sc, r, _down(0.5, -0.1, 0.25))
    T1 = T0.copy()
    T1[2, 3] += 0.1
    np.testing.assert_allclose(r.line_reach(T1), T1, atol=1e-9)
    far = T0.copy()
    far[0, 3] += 1.5  # 2 m from the base: beyond an 0.8 m arm
    with pytest.raises(UnreachableGraspError):
        r.move_line(far, speed=0.1)
    part = r.line_reach(far)
    gained = part[0, 3] - T0[0, 3]
    assert 0.05 < gained < 1.5
    start = r.tcp_reference()  # the line starts where the arm is (T0 to the IK tolerance)
    np.testing.assert_allclose(part[1:3, 3], start[1:3, 3], atol=1e-3)
    assert r.move_line(part, speed=0.1).completed


def test_gripper_opens_to_width_and_closes_on_air(setup):
    sc, r = setup
    sc.reset()
    r.open_gripper(0.03, duration=0.6)
    assert sc.opening() == pytest.approx(0.03, abs=1e-3)
    r.close_gripper(50.0)
    assert sc.opening() < 1e-3
