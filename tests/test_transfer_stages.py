"""The transfer as a pipeline of named stages: parameters, switches, diagnostics and the cache."""

from __future__ import annotations

import numpy as np
import pytest

from fmgrasp_env.assets.dataset import load_object
from fmgrasp_env.caching import LRUCache, array_digest
from fmgrasp_env.errors import InvalidParameterError
from fmgrasp_env.frames import transform_points
from fmgrasp_env.grasping.grasp_model import build_region_grasp_model
from fmgrasp_env.transfer import algorithm
from fmgrasp_env.transfer.algorithm import transfer_grasp
from fmgrasp_env.transfer.params import STAGES, TransferParams


@pytest.fixture(scope="module")
def pipe_task():
    """The pipe's wheel grasp model and its C1 target placed where C0 stood (true map: identity)."""
    T = np.eye(4)
    T[:3, 3] = (0.55, 0.0, 0.0)
    model = build_region_grasp_model(load_object("pipe", 0), T_world_object=T)
    target = load_object("pipe", 1)
    V = transform_points(T, target.mesh.vertices)
    return model, V, target.mesh.faces, np.arange(len(V))


@pytest.fixture(scope="module")
def pipe_full(pipe_task):
    """The transfer with every stage on."""
    model, V, F, s2t = pipe_task
    return transfer_grasp(model, V, F, s2t, lambda T: True, cache=LRUCache())


def test_unknown_stage_names_are_refused_with_the_valid_ones():
    with pytest.raises(InvalidParameterError, match="valid: slender_roll, symmetry_turn"):
        TransferParams(disable=("ring_votes",))
    assert TransferParams(disable="replan").disable == ("replan",)


def test_without_adds_stages_in_order():
    p = TransferParams(disable=("replan",))
    assert not p.enabled("replan") and p.enabled("surface_refine")
    assert p.without("surface_refine").disable == ("replan", "surface_refine")
    for removed in ("clear_opening", "ring_vote", "refine_guard"):  # removed by ablations
        with pytest.raises(InvalidParameterError, match=f"unknown transfer stage '{removed}'"):
            TransferParams(disable=(removed,))


@pytest.mark.parametrize("stage", STAGES)
def test_every_stage_can_be_left_out(pipe_task, pipe_full, stage):
    model, V, F, s2t = pipe_task
    full = pipe_full
    res = transfer_grasp(
        model,
        V,
        F,
        s2t,
        lambda T: True,
        params=TransferParams(disable=(stage,)),
        cache=LRUCache(),
    )
    # With the true map every variant still lays the wheel where it is (the pipe C1 bends at a
    # collar, not at the wheel): within 5 mm.
    P = model.vertices_world[model.region_vertex_ids]
    err = np.linalg.norm(transform_points(res.T_region, P) - V[model.region_vertex_ids], axis=1)
    assert err.mean() < 0.005, (stage, err.mean())
    owned = {
        "symmetry_turn": "region_symmetry",
        "surface_refine": "region_refine_shift",
        "upright_retry": "upright_retry",
    }
    if stage in owned:
        assert owned[stage] in full.info and owned[stage] not in res.info
    if stage == "replan":
        assert res.info["contact_error_before"] == res.info["contact_error_after"]
        assert np.array_equal(res.T_world_tool, res.T_region @ model.grasps.T_world_tool[0])


def test_the_transfer_fits_the_region_once_from_its_seed(pipe_task, monkeypatch):
    model, V, F, s2t = pipe_task
    seeds: list[int] = []
    real = algorithm.fit_region

    def counting(ctx, seed):
        seeds.append(seed)
        return real(ctx, seed)

    monkeypatch.setattr(algorithm, "fit_region", counting)
    transfer_grasp(model, V, F, s2t, lambda T: True, seed=7)
    assert seeds == [7]


def test_unreachable_everywhere_raises_and_names_the_grasps_tried(pipe_task):
    from fmgrasp_env.errors import UnreachableGraspError

    model, V, F, s2t = pipe_task
    n = min(50, len(model.grasps))
    with pytest.raises(UnreachableGraspError, match=f"none of the first {n} transferred grasps"):
        transfer_grasp(model, V, F, s2t, lambda T: False)
    with pytest.raises(UnreachableGraspError, match=r"turned about the table normal only\)$"):
        transfer_grasp(
            model, V, F, s2t, lambda T: False, params=TransferParams(disable=("replan",))
        )
    with pytest.raises(UnreachableGraspError, match=r"passes the IK check$"):
        transfer_grasp(
            model, V, F, s2t, lambda T: False, params=TransferParams(disable=("upright_retry",))
        )


def test_upright_retry_turns_a_tilted_region_about_the_table_normal_only(pipe_task):
    """A target region tilted 50 degrees, and an IK check that accepts only the source grasps'
    own tilts (the world-z row of a pose is what a turn about z leaves alone): the free fit's
    grasps all fail, the yaw-only retry's pass; without the stage the transfer gives up."""
    from fmgrasp_env.errors import UnreachableGraspError
    from fmgrasp_env.frames import rot_z

    model, V, F, s2t = pipe_task
    ids = model.region_vertex_ids
    centre = V[ids].mean(axis=0)
    c, s = np.cos(np.deg2rad(50.0)), np.sin(np.deg2rad(50.0))
    R = rot_z(0.5) @ np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])
    V_tilted = (V - centre) @ R.T + centre + (0.02, -0.03, 0.0)
    rows = model.grasps.T_world_tool[:, 2, :3]

    def reachable(T):
        return bool(np.min(np.linalg.norm(rows - T[2, :3], axis=1)) < 0.02)

    res = transfer_grasp(model, V_tilted, F, s2t, reachable, cache=LRUCache())
    assert res.info["upright_retry"] == 1.0
    n = min(50, len(model.grasps))  # both walks' IK checks
    assert res.info["grasps_tried"] == n + res.grasp_index + 1
    Rz = res.T_region[:3, :3]
    assert abs(Rz[2, 2] - 1.0) < 1e-9 and np.allclose(Rz[2, :2], 0.0, atol=1e-9)
    # The free fit is exact here, so every match weighs fully: the plain yaw-only fit.
    from fmgrasp_env.transfer.rigid import yaw_fit

    P = model.vertices_world[ids]
    assert np.allclose(res.T_region, yaw_fit(P, V_tilted[ids]), atol=1e-6)
    with pytest.raises(UnreachableGraspError, match=r"passes the IK check$"):
        transfer_grasp(
            model, V_tilted, F, s2t, reachable, cache=LRUCache(),
            params=TransferParams(disable=("upright_retry",)),
        )  # fmt: skip


def test_yaw_fit_recovers_a_turn_about_z_and_ignores_zero_weights():
    from fmgrasp_env.frames import rot_z
    from fmgrasp_env.transfer.rigid import yaw_fit

    rng = np.random.default_rng(3)
    P = rng.normal(size=(60, 3))
    Q = P @ rot_z(2.5).T + (0.3, -0.1, 0.05)
    T = yaw_fit(P, Q)
    assert np.allclose(T[:3, :3], rot_z(2.5)) and np.allclose(T[:3, 3], (0.3, -0.1, 0.05))
    Q[:10] += rng.normal(scale=1.0, size=(10, 3))  # outliers, weighted out
    w = np.r_[np.zeros(10), np.ones(50)]
    assert np.allclose(yaw_fit(P, Q, w)[:3, :3], rot_z(2.5))
    with pytest.raises(InvalidParameterError, match="positive sum"):
        yaw_fit(P, Q, np.zeros(60))


def test_source_cache_is_bounded_and_least_recently_used_goes_first():
    cache = LRUCache(maxsize=2)
    calls: list[str] = []
    for k in ("a", "b", "a", "c", "b"):
        cache.get("kind", k, lambda k=k: calls.append(k) or k.upper())
    # "a" was used again before "c" came, so "b" went first and was computed twice.
    assert calls == ["a", "b", "c", "b"] and len(cache) == 2
    assert (cache.hits, cache.misses) == (1, 4)
    with pytest.raises(InvalidParameterError):
        LRUCache(maxsize=0)


def test_array_digest_sees_content_shape_and_dtype():
    a = np.arange(6, dtype=np.int64)
    assert array_digest(a) == array_digest(a.copy())
    assert array_digest(a) != array_digest(a.reshape(2, 3))
    assert array_digest(a) != array_digest(a.astype(np.int32))
    assert array_digest(a, 0.05) != array_digest(a, 0.06)


def test_a_policy_name_can_leave_stages_out():
    from fmgrasp_env.transfer.policies import FunctionalMapPolicy, make_policy, split_policy_name

    p = make_policy("fm-surface_refine-replan", seed=3)
    assert isinstance(p, FunctionalMapPolicy) and p.name == "fm-surface_refine-replan"
    assert p.transfer.disable == ("surface_refine", "replan") and p.replan is None and p.seed == 3
    assert make_policy("oracle").transfer == TransferParams()
    assert split_policy_name("cpd") == ("cpd", ())
    with pytest.raises(InvalidParameterError, match="unknown transfer stage 'ringvote'"):
        make_policy("fm-ringvote")


def test_variant_failures_are_attributed_against_the_oracle_of_the_same_variant():
    from fmgrasp_env.evaluation.records import attribute_failures

    def row(policy, *tests):
        r = dict(object="pipe", config="1", magnitude="", seed="0", depth_noise="0")
        r.update(policy=policy, failure="", ik_feasible="1", cause="")
        r.update(zip(("lift", "rotate", "shake", "part"), tests, strict=True))
        return r

    rows = [
        row("oracle", "1", "1", "1", "1"),
        row("oracle-surface_refine", "1", "0", "0", "1"),
        row("fm-surface_refine", "1", "0", "0", "1"),
        row("fm-replan", "1", "0", "0", "1"),
    ]
    attribute_failures(rows)
    assert [r["cause"] for r in rows] == [
        "none",
        "planning/physics",
        "planning/physics",
        "correspondence",
    ]
