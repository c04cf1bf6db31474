"""The Gymnasium environments: API conformance, determinism, scored failures, policies."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import fmgrasp_env
from fmgrasp_env.transfer.policies import Grasp, OraclePolicy, TransferPolicy


def _make(env_id="FMGrasp-v1", **kw):
    kw.setdefault("perception", "true")
    return gym.make(env_id, **kw)


@pytest.mark.parametrize("env_id", fmgrasp_env.ENV_IDS)
def test_check_env_passes(env_id):
    env = _make(env_id, config=1)
    check_env(env.unwrapped, skip_render_check=True)
    env.close()


@pytest.mark.slow
@pytest.mark.parametrize("env_id", fmgrasp_env.ENV_IDS)
def test_check_env_passes_with_reconstruction(env_id):
    env = gym.make(env_id, config=1)
    check_env(env.unwrapped, skip_render_check=True)
    env.close()


def test_default_make_and_documented_arguments():
    env = gym.make("FMGrasp-v1")
    base = env.unwrapped
    assert (base.family, base.config, base.perception) == ("teddy", 1, "reconstruct")
    env.close()
    env = gym.make(
        "FMGrasp-v1", object="teddy", config=2, render_mode="rgb_array", perception="true"
    )
    _, info = env.reset(seed=0)
    assert info["config"] == 2
    frame = env.render()
    assert frame.shape == (480, 640, 3) and frame.std() > 5  # a real picture, not a blank
    env.close()


def test_random_and_unreachable_actions_are_scored_failures():
    env = _make(config=1)
    env.reset(seed=3)
    rng = np.random.default_rng(0)
    for action in [
        env.action_space.sample(),
        np.array([1.4, 1.4, 1.4, 1, 0, 0, 0, 0.05]),  # out of reach
        np.array([0.5, 0.0, 0.2, 0, 0, 0, 0, 0.05]),  # zero quaternion
        np.r_[np.array([0.55, 0.0, 0.0]) + rng.uniform(-0.1, 0.1, 3), 1, 0, 0, 0, 0.05],
    ]:
        _, reward, terminated, truncated, info = env.step(action)
        assert terminated and truncated  # truncated by gym.make's TimeLimit of one step
        assert reward == 0.0 and not info["lift"] and not info["is_success"]
        assert info["failure"]
        env.reset(seed=3)
    env.close()


def test_registered_ids_end_after_one_step():
    env = _make(config=1)
    assert env.spec.max_episode_steps == 1
    assert isinstance(env, gym.wrappers.TimeLimit) and env.unwrapped.reachable  # README usage
    env.reset(seed=0)
    out_of_reach = np.array([1.4, 1.4, 1.4, 1, 0, 0, 0, 0.05])
    _, _, terminated, truncated, _ = env.step(out_of_reach)
    assert terminated and truncated
    # The environment itself ends the episode by termination, not by a time limit.
    _, _, terminated, truncated, _ = env.unwrapped.step(out_of_reach)
    assert terminated and not truncated
    env.close()


def test_render_size_and_camera_are_arguments():
    env = _make(
        object="pliers",
        render_mode="rgb_array",
        width=320,
        height=200,
        camera_name="pg70_wrist_camera",
    )
    env.reset(seed=0)
    wrist = env.render()
    assert wrist.shape == (200, 320, 3) and wrist.dtype == np.uint8 and wrist.std() > 5
    env.close()
    env = _make(object="pliers", render_mode="depth_array", width=160, height=120)
    env.reset(seed=0)
    depth = env.render()
    assert depth.shape == (120, 160) and depth.dtype == np.float32
    # The scene camera stands about 2 m from the robot and the table it looks at.
    assert 1.0 < depth.min() < 3.0
    env.close()
    with pytest.raises(fmgrasp_env.InvalidParameterError) as err:
        _make(render_mode="rgb_array", camera_name="overhead")
    assert str(err.value) == (
        "unknown camera_name 'overhead'; valid: scene_camera, pg70_wrist_camera"
    )


def test_same_seed_same_trial():
    results = []
    for _ in range(2):
        env = _make(config=2)
        obs, info = env.reset(seed=11)
        grasp = OraclePolicy().plan(info["task"], env.unwrapped.reachable)
        _, reward, _, _, step_info = env.step(grasp.to_action())
        results.append(
            (obs["points"], reward, step_info["contacts_world"], step_info["slip_translation"])
        )
        env.close()
    np.testing.assert_array_equal(results[0][0], results[1][0])
    assert results[0][1] == results[1][1]
    np.testing.assert_array_equal(results[0][2], results[1][2])
    assert results[0][3] == results[1][3]


class ShiftedOracle:
    """A user's policy in a few lines: the oracle's grasp, backed off 2 mm along the approach."""

    name = "shifted-oracle"

    def plan(self, task, reachable):
        g = OraclePolicy().plan(task, reachable)
        T = g.T_world_tool.copy()
        T[:3, 3] -= 0.002 * T[:3, 2]
        return Grasp(T, g.opening, {"note": "user policy"})


def test_user_policy_plugs_in_and_runs():
    policy = ShiftedOracle()
    assert isinstance(policy, TransferPolicy)
    env = _make(object="pliers", config=1)
    _, info = env.reset(seed=0)
    grasp = policy.plan(info["task"], env.unwrapped.reachable)
    _, _, terminated, _, step_info = env.step(grasp.to_action())
    assert terminated
    assert step_info["reached"], step_info["failure"]
    env.close()


@pytest.mark.parametrize("family", fmgrasp_env.FAMILIES)
def test_oracle_lifts_every_configuration(family):
    lifted = []
    for config in (1, 2, 3, 4):
        env = _make(object=family, config=config)
        _, info = env.reset(seed=config)
        grasp = OraclePolicy().plan(info["task"], env.unwrapped.reachable)
        _, _, _, _, step_info = env.step(grasp.to_action())
        lifted.append((config, step_info["lift"], step_info["failure"]))
        env.close()
    assert all(ok for _, ok, _ in lifted), lifted


def test_async_vector_env_runs_trials_in_parallel_processes():
    from fmgrasp_env.envs.reachability import ReachabilityCheck

    envs = gym.make_vec(
        "FMGrasp-Pliers-v1", num_envs=2, vectorization_mode="async", config=1, perception="true"
    )
    _, infos = envs.reset(seed=[0, 1])
    check = ReachabilityCheck()
    actions = np.stack([OraclePolicy().plan(infos["task"][i], check).to_action() for i in range(2)])
    _, rewards, terminated, _, step_infos = envs.step(actions)
    assert terminated.all()
    assert step_infos["lift"].all(), step_infos["failure"]
    envs.close()
    # Same seeds in one process give the same outcome.
    single = _make(object="pliers", config=1)
    _, info = single.reset(seed=1)
    g = OraclePolicy().plan(info["task"], single.unwrapped.reachable)
    _, reward, _, _, _ = single.step(g.to_action())
    assert reward == rewards[1]


@pytest.mark.parametrize("old", ["FMGrasp-v0", "FMGrasp-Cable-v0"])
def test_retired_v0_ids_name_the_current_version(old):
    """v0 started every scene where the object was placed, before it came to rest."""
    with pytest.warns(DeprecationWarning), pytest.raises(gym.error.DeprecatedEnv, match="-v1"):
        gym.make(old)
