"""The environment refuses bad input where it enters and scores, never raises, after that."""

from __future__ import annotations

import gymnasium as gym
import mujoco
import numpy as np
import pytest

import fmgrasp_env
from correspondence import MapFileError
from fmgrasp_env.envs import protocol
from fmgrasp_env.envs.custom_object import SIZE_RANGE
from fmgrasp_env.envs.failures import physics_failure
from fmgrasp_env.envs.grasp_env import TESTS
from fmgrasp_env.errors import InvalidParameterError, UnknownObjectError
from fmgrasp_env.sim.scene import build_scene
from fmgrasp_env.transfer.policies import OraclePolicy


def _make(env_id="FMGrasp-Pliers-v1", **kw):
    kw.setdefault("perception", "true")
    return gym.make(env_id, **kw)


@pytest.fixture(scope="module")
def pliers_files(tmp_path_factory):
    """Pliers C0 and C1 as OBJ files, and C1 scaled to a given bounding-box diagonal."""
    d = tmp_path_factory.mktemp("pliers")
    c0, c1 = (fmgrasp_env.load_object("pliers", k).mesh for k in (0, 1))
    c0.save(d / "c0.obj")
    c1.save(d / "c1.obj")

    def scaled(diagonal: float):
        v = c1.vertices * (diagonal / np.linalg.norm(np.ptp(c1.vertices, axis=0)))
        p = d / f"c1_{diagonal:g}.obj"
        c1.copy_with(v).save(p)
        return p

    return d / "c0.obj", d / "c1.obj", scaled, c0.n_vertices, c1.n_vertices


# -- custom objects ---------------------------------------------------------------------------
@pytest.mark.parametrize("diagonal", [1e9, 2.5, 0.005])
def test_absurd_object_sizes_are_refused_when_loaded(pliers_files, diagonal):
    c0, _, scaled, _, _ = pliers_files
    with pytest.raises(InvalidParameterError) as err:
        _make("FMGrasp-v1", object=None, source_mesh=c0, target_mesh=scaled(diagonal))
    msg = str(err.value)
    assert "\n" not in msg and f"{diagonal:.3g} m" in msg
    assert f"{SIZE_RANGE[0]:g}-{SIZE_RANGE[1]:g} m" in msg


@pytest.mark.parametrize(
    ("columns", "match"),
    [
        (2, r"line 1 has 2 columns"),  # not flattened into twice the length
        ("short", r"indices, but the target has \d+ vertices"),
        ("out of range", r"line 1: source vertex \d+ outside \[0, \d+\]"),
        ("fraction", r"line 1: '0.5' is not an integer vertex index"),
    ],
)
def test_bad_ground_truth_files_are_refused(pliers_files, tmp_path, columns, match):
    c0, c1, _, n0, n1 = pliers_files
    ids = np.arange(n1) % n0
    gt = tmp_path / "gt.txt"
    if columns == 2:
        np.savetxt(gt, np.stack([ids, ids], axis=1), fmt="%d")
    elif columns == "short":
        np.savetxt(gt, ids[:-1], fmt="%d")
    elif columns == "out of range":
        np.savetxt(gt, ids + n0, fmt="%d")
    else:
        gt.write_text("0.5\n" + "\n".join(map(str, ids[1:])) + "\n")
    with pytest.raises(MapFileError, match=match) as err:
        _make("FMGrasp-v1", object=None, source_mesh=c0, target_mesh=c1, target_to_source=gt)
    assert "\n" not in str(err.value)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [({"mass": 0.0}, r"mass must be a positive number \(kg\)"), ({"friction": np.nan}, "friction")],
)
def test_custom_mass_and_friction_are_checked(pliers_files, kwargs, match):
    c0, c1, _, _, _ = pliers_files
    with pytest.raises(InvalidParameterError, match=match):
        _make("FMGrasp-v1", object=None, source_mesh=c0, target_mesh=c1, **kwargs)


@pytest.mark.parametrize("diagonal", [0.015, 1.5])
def test_tiny_and_large_accepted_objects_run_a_step(pliers_files, diagonal):
    c0, _, scaled, _, _ = pliers_files
    env = _make("FMGrasp-v1", object=None, source_mesh=c0, target_mesh=scaled(diagonal))
    _, info = env.reset(seed=0)
    top = info["T_world_object"][:3, 3] + [
        0.0,
        0.0,
        np.ptp(info["task"].target_mesh.vertices[:, 2]),
    ]
    down = [0.0, 1.0, 0.0, 0.0]  # tool z along world -z
    for action in (np.r_[top, down, 0.068], env.action_space.sample()):
        _, reward, terminated, _, step_info = env.step(action)
        assert terminated
        assert reward == sum(step_info[t] for t in TESTS)
        assert step_info["is_success"] or step_info["failure"]
        env.reset(seed=0)
    env.close()


# -- reset options and constructor arguments --------------------------------------------------
def test_reset_options_are_checked():
    env = _make()
    with pytest.raises(InvalidParameterError, match=r"config must be an integer \(0, 1, 2, 3, 4\)"):
        env.reset(seed=0, options={"config": 2.7})
    with pytest.raises(InvalidParameterError, match=r"'confg'; valid: config, magnitude"):
        env.reset(seed=0, options={"confg": 2})
    with pytest.raises(InvalidParameterError, match="not both"):
        env.reset(seed=0, options={"config": 2, "magnitude": 0.3})
    for bad in (1.5, -0.1, float("nan"), "0.3", True):
        with pytest.raises(InvalidParameterError, match=r"magnitude must be a number in \[0, 1\]"):
            env.reset(seed=0, options={"magnitude": bad})
    with pytest.raises(UnknownObjectError, match="valid: 0, 1, 2, 3, 4"):
        env.reset(seed=0, options={"config": 7})
    # An integral float is the integer it names.
    _, info = env.reset(seed=0, options={"config": 2.0})
    assert info["config"] == 2
    env.close()


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"config": 2.7}, r"config must be an integer"),
        ({"config": True}, r"config must be an integer"),
        ({"n_points": 0}, r"n_points must be a positive integer"),
        ({"n_regions": 2.5}, r"n_regions must be a positive integer"),
        ({"weights": (1.0, 1.0, 1.0)}, r"weights must be 4 finite numbers"),
        ({"weights": (1.0, 1.0, np.nan, 1.0)}, r"weights must be 4 finite numbers"),
        ({"width": 0}, r"width must be an integer in \[1, 1280\]"),
        ({"height": 2000}, r"height must be an integer in \[1, 960\]"),
        ({"render_mode": "rgb_array", "camera_name": "top"}, r"valid: scene_camera, pg70_wrist"),
    ],
)
def test_constructor_arguments_are_checked(kwargs, match):
    with pytest.raises(InvalidParameterError, match=match) as err:
        _make(**kwargs)
    assert "\n" not in str(err.value)


# -- step never raises ------------------------------------------------------------------------
def test_random_and_edge_actions_never_raise():
    env = _make(config=1)
    env.reset(seed=0)
    space = env.action_space
    space.seed(0)
    nan = np.r_[0.5, 0.0, 0.2, 1, 0, 0, 0, np.nan]
    # With finite bounds a Box contains no NaN or inf: they are outside the space, yet scored.
    assert not space.contains(nan) and not space.contains(np.r_[np.inf, np.zeros(7)])
    edges = [
        space.low,
        space.high,
        np.zeros(8),  # zero quaternion
        np.r_[0.55, 0.0, 0.1, 0, 0, 0, 0, 0.05],  # zero quaternion, in reach
        np.r_[0.55, 0.0, -0.5, 0, 1, 0, 0, 0.0],  # under the table, jaws shut
        nan,
        np.r_[np.inf, np.zeros(7)],
    ]
    for action in [space.sample() for _ in range(20)] + edges:
        _, reward, terminated, _, info = env.step(action)
        assert terminated
        assert reward == sum(info[t] for t in TESTS)
        assert info["is_success"] == all(info[t] for t in TESTS)
        assert info["is_success"] or info["failure"]
        env.reset(seed=0)
    env.close()


def test_ik_solver_failure_is_a_scored_trial(monkeypatch):
    import mink

    from fmgrasp_env.sim.robot import Robot

    env = _make(config=1)
    env.reset(seed=0)

    def no_solution(self, *a, **k):
        raise mink.NoSolutionFound("daqp")

    monkeypatch.setattr(Robot, "ik", no_solution)
    _, reward, terminated, _, info = env.step(np.r_[0.55, 0.0, 0.1, 0, 1, 0, 0, 0.05])
    assert terminated and reward == 0.0 and not info["ik_feasible"]
    assert info["failure"].startswith("ik: NoSolutionFound")
    env.close()


def test_physics_failure_reads_warnings_and_state():
    scene = build_scene(None)
    assert physics_failure(scene) == ""
    scene.data.warning[mujoco.mjtWarning.mjWARN_BADQACC].number = 2
    assert physics_failure(scene) == "physics: unstable simulation (mjWARN_BADQACC x2)"
    scene.reset()
    scene.data.warning[mujoco.mjtWarning.mjWARN_INERTIA].number = 1  # a compile-time notice
    assert physics_failure(scene) == ""
    scene.data.qvel[0] = np.nan
    assert physics_failure(scene) == "physics: non-finite state"


def test_unstable_simulation_fails_a_passing_trial(monkeypatch):
    env = _make(config=4)
    _, info = env.reset(seed=0)
    action = OraclePolicy().plan(info["task"], env.unwrapped.reachable).to_action()
    run_trial = protocol.run_trial

    def unstable(scene, *a, **k):
        result = run_trial(scene, *a, **k)
        scene.data.warning[mujoco.mjtWarning.mjWARN_BADQACC].number = 1
        return result

    _, reward, _, _, passed = env.step(action)
    assert passed["is_success"] and reward == 4.0, passed["failure"]
    monkeypatch.setattr(protocol, "run_trial", unstable)
    env.reset(seed=0)
    _, reward, _, _, failed = env.step(action)
    assert reward == 0.0 and not failed["is_success"] and not any(failed[t] for t in TESTS)
    assert failed["failure"] == "physics: unstable simulation (mjWARN_BADQACC x1)"
    env.close()


@pytest.mark.parametrize(
    "module", ["arguments", "custom_object", "failures", "grasp_env", "rendering", "scratch"]
)
def test_every_exported_name_of_the_env_modules_resolves(module):
    import importlib

    mod = importlib.import_module(f"fmgrasp_env.envs.{module}")
    assert mod.__all__ and all(hasattr(mod, n) for n in mod.__all__)
