"""Believable grasp physics: the protocol's verdicts on props whose outcome is known."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from fmgrasp_env.envs import measures as ms
from fmgrasp_env.envs import protocol as pr
from fmgrasp_env.frames import rot_z
from fmgrasp_env.sim import scene as scn


def _trial(prop, along_x=0.0, seed=0, **kw):
    sc = scn.build_scene(prop, seed=seed)
    return pr.run_trial(sc, prop.top_grasp(sc.T_world_object0, along_x), 0.068, **kw), sc


@pytest.fixture(scope="module")
def box_trial():
    return _trial(scn.box_prop())


def test_centred_box_grasp_passes_all_tests(box_trial):
    res, sc = box_trial
    assert res.reached and res.lift and res.rotation and res.shake, res.failure
    assert res.failure == ""
    assert res.slip_translation < ms.SlipCriterion().max_translation
    # The object really travelled with the gripper (after the shake it is held in the air).
    assert sc.T_world_object()[2, 3] > 0.3
    assert not sc.warnings()


def test_measured_grip_force_matches_command(box_trial):
    res, _ = box_trial
    np.testing.assert_allclose(res.grip_force, 50.0, rtol=0.10)


def test_contacts_are_on_the_pads_across_the_box(box_trial):
    res, _ = box_trial
    prop = scn.box_prop()
    # Finger contact points (object frame) are on the two side faces y = ∓w/2, ordered −y, +y.
    np.testing.assert_allclose(res.contacts_object[:, 1], [-0.025, 0.025], atol=3e-3)
    assert np.all(np.abs(res.contacts_object[:, 0]) < 0.015)
    assert np.all(res.contacts_object[:, 2] < prop.height)


def test_part_test_uses_true_contacts(box_trial):
    res, _ = box_trial
    verts = np.array([[0.0, -0.025, 0.07], [0.0, 0.025, 0.07], [0.0, 0.0, 0.10], [0.0, 0.0, 0.0]])
    assert ms.part_test(res.contacts_object, verts, np.array([0, 1]))
    assert not ms.part_test(res.contacts_object, verts, np.array([0, 2]))
    assert not ms.part_test(res.contacts_object, verts, np.array([2, 3]))


def test_closing_on_air_fails_the_lift():
    box = scn.box_prop()
    sc = scn.build_scene(box, seed=0)
    T = box.top_grasp(sc.T_world_object0)
    T[:3, 3] += [0.0, 0.0, 0.2]  # 20 cm above the box
    res = pr.run_trial(sc, T, 0.068)
    assert res.reached and not res.lift and not res.rotation and not res.shake
    assert "without holding" in res.failure
    np.testing.assert_array_equal(res.grip_force, [0.0, 0.0])


def test_centred_cylinder_grasp_passes_all_tests():
    res, _ = _trial(scn.cylinder_prop(), seed=1)
    assert res.lift and res.rotation and res.shake, res.failure
    np.testing.assert_allclose(res.grip_force, 50.0, rtol=0.10)


def test_bar_far_end_grasp_fails_under_torque_while_centred_passes():
    bar = scn.bar_prop()  # 0.3 m, 1 kg
    centred, _ = _trial(bar)
    tip, _ = _trial(bar, along_x=0.13)  # 2 cm from the far end
    assert centred.lift and centred.rotation and centred.shake, centred.failure
    assert tip.lift, tip.failure
    assert not (tip.rotation and tip.shake)
    assert "turned" in tip.failure or "slid" in tip.failure
    assert tip.slip_rotation > centred.slip_rotation


def test_same_seed_same_trial():
    a, _ = _trial(scn.box_prop(size=(0.04, 0.06, 0.08)), seed=5)
    b, _ = _trial(scn.box_prop(size=(0.04, 0.06, 0.08)), seed=5)
    assert a[:5] == b[:5]
    np.testing.assert_array_equal(a.contacts_world, b.contacts_world)
    assert a.slip_translation == b.slip_translation and a.sim_time == b.sim_time


def test_unreachable_grasp_is_reported_not_raised():
    box = scn.box_prop()
    sc = scn.build_scene(box, seed=0)
    T = box.top_grasp(sc.T_world_object0)
    T[:3, 3] = [1.5, 0.0, 0.1]
    res = pr.run_trial(sc, T, 0.068)
    assert not res.reached and res.failure.startswith("unreachable")


#: A side grasp of a bar: the tool pointing along the bar (object x), closing across it.
_R_SIDE = np.column_stack([[0.0, 0.0, -1.0], [0.0, 1.0, 0.0], [1.0, 0.0, 0.0]])


def _held_bar(R_object_tool: np.ndarray, tcp_object: np.ndarray, length: float = 0.5):
    """A bar (``length`` m, default 0.5) in the gripper: the arm 0.25 m above a grasp of the bar
    lying along world y at x = 0.55 m, the bar placed so that the tool holds it at
    ``tcp_object`` with orientation ``R_object_tool`` (no physics step)."""
    import mujoco

    from fmgrasp_env.sim.robot import Robot

    bar = scn.bar_prop(length=length, width=0.03, height=0.03, mass=0.3)
    sc = scn.build_scene(bar, seed=0)
    robot = Robot(sc)
    T_ot = np.eye(4)
    T_ot[:3, :3], T_ot[:3, 3] = R_object_tool, tcp_object
    T_lying = np.eye(4)
    T_lying[:3, :3] = [[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]]
    T_lying[:3, 3] = [0.55, 0.0, 0.015]
    T_grasp = T_lying @ T_ot
    T_lifted = T_grasp.copy()
    T_lifted[2, 3] += 0.25
    sc.data.qpos[sc.arm_qpos] = robot.ik_or_raise(T_lifted)
    T_wo = T_lifted @ np.linalg.inv(T_ot)
    a = sc.object_qpos
    sc.data.qpos[a : a + 3] = T_wo[:3, 3]
    quat = np.zeros(4)
    mujoco.mju_mat2Quat(quat, T_wo[:3, :3].ravel())
    sc.data.qpos[a + 3 : a + 7] = quat
    mujoco.mj_forward(sc.model, sc.data)
    trial = pr._Trial(sc, robot, pr.ProtocolParams(), None)
    return trial, T_grasp


def test_shake_holds_a_long_object_as_grasped_when_tool_down_would_strike_the_table():
    # Side grasp 2 cm in from one end, the tool pointing along the bar (object x): tool down,
    # the bar would hang 0.48 m below the TCP, past what the highest reachable stroke clears.
    trial, T_grasp = _held_bar(_R_SIDE, np.array([-0.23, 0.0, 0.0]))
    down = pr._shake_plan(trial, pr._downward_with_yaw(T_grasp[:3, :3]))
    assert not down.cleared and down.clearance < trial.params.shake_table_clearance
    q_top, cycle, _, clearance, _ = pr._shake_choice(trial, T_grasp)
    assert clearance > trial.params.shake_table_clearance and clearance > down.clearance
    T_top = trial.robot.tcp_pose(q_top)
    np.testing.assert_allclose(T_top[:3, :3], T_grasp[:3, :3], atol=1e-2)
    # The same vertical stroke: the cycle's TCP heights span twice the amplitude.
    z = [trial.robot.tcp_pose(q)[2, 3] for q in cycle]
    assert max(z) - min(z) == pytest.approx(2 * trial.params.shake_amplitude, abs=0.01)
    # Switched off, the shake stays tool down however low the bar hangs.
    off = dataclasses.replace(trial, params=pr.ProtocolParams(shake_as_grasped=False))
    q_off, _, _, clearance_off, _ = pr._shake_choice(off, T_grasp)
    np.testing.assert_allclose(trial.robot.tcp_pose(q_off)[:3, 2], [0.0, 0.0, -1.0], atol=1e-2)
    assert clearance_off == pytest.approx(down.clearance, abs=2e-3)


def test_turning_the_object_as_it_lay_about_the_vertical_keeps_its_clearance():
    # The fallback turns the as-grasped tool about world z until the arm reaches the stroke:
    # every turn it reaches gives the object the same clearance (heights do not change; a turn
    # about any other axis would tilt the side-held bar and change them).
    trial, T_grasp = _held_bar(_R_SIDE, np.array([-0.23, 0.0, 0.0]))
    clearances = []
    for turn in pr._AS_GRASPED_TURNS:
        try:
            plan = pr._shake_plan(trial, rot_z(turn) @ T_grasp[:3, :3])
        except pr.UnreachableGraspError:
            continue
        clearances.append(plan.clearance)
    assert len(clearances) >= 2
    assert max(clearances) - min(clearances) < 2e-3  # the raise's bisection and IK: ~1 mm


def test_shake_stays_tool_down_when_the_raise_reaches_the_clearance():
    # A 0.205 m bar held 2 cm from its end by a side grasp hangs 0.18 m below the tool pointing
    # down: the stroke is raised by about 1 cm, which the arm reaches, and its clearance lands on
    # the 3 cm target only to within rounding (0.029999999999999943 m here). That is a cleared
    # stroke: the shake stays tool down rather than switching to the as-grasped hold.
    trial, T_grasp = _held_bar(_R_SIDE, np.array([-0.0825, 0.0, 0.0]), length=0.205)
    q_top, _, _, clearance, cleared = pr._shake_choice(trial, T_grasp)
    assert cleared and clearance == pytest.approx(trial.params.shake_table_clearance, abs=1e-3)
    np.testing.assert_allclose(trial.robot.tcp_pose(q_top)[:3, 2], [0.0, 0.0, -1.0], atol=1e-2)


def test_shake_stays_tool_down_when_the_capped_raise_still_clears_the_table():
    # A 0.23 m bar held 2 cm from its end by a side grasp: the arm cannot raise the tool-down
    # stroke the whole way to the 3 cm clearance, but its bottom still leaves the bar about 1 cm
    # above the table, so no strike is predicted and the grasp keeps the load along its pads.
    # Asked to switch below the full clearance instead, the shake holds the bar as it lay.
    trial, T_grasp = _held_bar(_R_SIDE, np.array([-0.095, 0.0, 0.0]), length=0.23)
    q_top, _, _, clearance, cleared = pr._shake_choice(trial, T_grasp)
    assert not cleared and 0.0 < clearance < trial.params.shake_table_clearance
    np.testing.assert_allclose(trial.robot.tcp_pose(q_top)[:3, 2], [0.0, 0.0, -1.0], atol=1e-2)
    p = trial.params
    eager = dataclasses.replace(
        trial, params=dataclasses.replace(p, shake_switch_clearance=p.shake_table_clearance)
    )
    q_alt, _, _, clearance_alt, _ = pr._shake_choice(eager, T_grasp)
    assert clearance_alt > clearance
    np.testing.assert_allclose(trial.robot.tcp_pose(q_alt)[:3, :3], T_grasp[:3, :3], atol=1e-2)


def test_shake_stays_tool_down_when_that_clears_the_table():
    # A top grasp at the bar's centre: tool down it lies flat, well clear of the table.
    R_top = np.diag([-1.0, 1.0, -1.0])
    trial, T_grasp = _held_bar(R_top, np.array([0.0, 0.0, 0.005]))
    q_top, _, _, clearance, cleared = pr._shake_choice(trial, T_grasp)
    assert cleared and clearance > trial.params.shake_table_clearance
    T_top = trial.robot.tcp_pose(q_top)
    np.testing.assert_allclose(T_top[:3, 2], [0.0, 0.0, -1.0], atol=1e-2)


def test_object_top_is_the_box_height():
    sc = scn.build_scene(scn.box_prop(size=(0.05, 0.05, 0.10)), seed=0)
    # At rest the box has sunk into the soft table contact by a few hundredths of a millimetre.
    assert pr._object_top(sc) == pytest.approx(0.10, abs=1e-4)
    assert pr._object_top(scn.build_scene(None)) == -np.inf


@pytest.mark.parametrize("height", [0.10, 0.20, 0.34])
def test_shake_is_raised_until_a_hanging_object_clears_the_table(height):
    import mujoco

    from fmgrasp_env.sim.robot import Robot

    box = scn.box_prop(size=(0.04, 0.04, height), mass=0.2)
    sc = scn.build_scene(box, seed=0)
    robot = Robot(sc)
    # The TCP 2 cm under the top of the box: the box hangs height - 0.02 below the tool.
    T_grasp = box.top_grasp(sc.T_world_object0, 0.0)
    T_grasp[2, 3] = height - 0.02
    sc.data.qpos[sc.arm_qpos] = robot.ik_or_raise(T_grasp)
    mujoco.mj_forward(sc.model, sc.data)
    p = pr.ProtocolParams()
    T_top = np.eye(4)
    T_top[:3, :3] = pr._downward_with_yaw(T_grasp[:3, :3])
    T_top[:3, 3] = np.add(p.shake_centre, [0.0, 0.0, p.shake_amplitude])  # bottom at 0.20 m
    top, clearance, cleared = pr._shake_top(sc, robot, T_top, p)
    np.testing.assert_array_equal(top[:3, :3], T_top[:3, :3])
    assert cleared == (height < 0.3)
    lowest = top[2, 3] - 2 * p.shake_amplitude - (height - 0.02)
    assert clearance == pytest.approx(lowest, abs=1e-3)  # collision geometry vs nominal box

    def up(dz):
        T = top.copy()
        T[2, 3] += dz
        return T

    if height == 0.10:  # clears the table by 12 cm already
        assert top[2, 3] == T_top[2, 3]
    elif height == 0.20:  # 2 cm above the table at the default bottom: raised by 1 cm
        assert lowest == pytest.approx(p.shake_table_clearance, abs=1.5e-3)  # IK: 1 mm
        # Raised exactly as far as asked, the shake stays tool down (its clearance lands on
        # the target only to within rounding, which must not trigger the as-grasped hold).
        trial = pr._Trial(sc, robot, p, None)
        q_top, _, _, _, kept = pr._shake_choice(trial, T_grasp)
        assert kept
        np.testing.assert_allclose(robot.tcp_pose(q_top)[:3, 2], [0.0, 0.0, -1.0], atol=1e-2)
    else:  # would need 0.85 m, past the wrist's reach with the tool down: as high as it goes
        assert top[2, 3] > T_top[2, 3] and robot.ik(top).converged
        assert not robot.ik(up(0.01)).converged and lowest < 0.0


def _drift(sc, seconds=0.5):
    """How far the scene's object moves from its start in ``seconds`` with the arm at home:
    (rotation, deg; translation, m)."""
    import mujoco

    sc.reset()
    T0 = sc.T_world_object()
    mujoco.mj_step(sc.model, sc.data, nstep=round(seconds / sc.model.opt.timestep))
    T1 = sc.T_world_object()
    cos = 0.5 * (np.trace(T0[:3, :3].T @ T1[:3, :3]) - 1.0)
    return np.rad2deg(np.arccos(np.clip(cos, -1.0, 1.0))), np.linalg.norm(T1[:3, 3] - T0[:3, 3])


def test_a_placed_object_starts_where_it_lies_still():
    """A pose sampled on the lowest hull point is not a rest pose (the teddy rocks by degrees);
    the scene starts from the pose it comes to rest at, which the cameras then see."""
    from fmgrasp_env.assets import dataset

    teddy = dataset.load_object("teddy", 1)
    placed = scn.build_scene(teddy, seed=0, options=scn.SceneOptions(settle_time=0.0))
    rested = scn.build_scene(teddy, seed=0)
    turned, _ = _drift(placed)
    assert turned > 1.0
    turned, moved = _drift(rested)
    assert turned < 0.05 and moved < 1e-4
    # Same placement, then the rest: the two start poses differ by the settling alone.
    assert np.linalg.norm(rested.T_world_object0[:2, 3] - placed.T_world_object0[:2, 3]) < 0.01
