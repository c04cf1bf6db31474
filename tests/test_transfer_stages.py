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
    with pytest.raises(InvalidParameterError, match="n_fits"):
        TransferParams(ring_vote=type(TransferParams().ring_vote)(n_fits=0))
    assert TransferParams(disable="replan").disable == ("replan",)


def test_without_adds_stages_in_order():
    p = TransferParams(disable=("replan",))
    assert not p.enabled("replan") and p.enabled("ring_vote")
    assert p.without("ring_vote").disable == ("replan", "ring_vote")
    with pytest.raises(InvalidParameterError, match="unknown transfer stage 'clear_opening'"):
        TransferParams(disable=("clear_opening",))  # removed by the ablation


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
    owned = {"symmetry_turn": "region_symmetry", "surface_refine": "region_refine_shift"}
    if stage in owned:
        assert owned[stage] in full.info and owned[stage] not in res.info
    if stage == "replan":
        assert res.info["contact_error_before"] == res.info["contact_error_after"]
        assert np.array_equal(res.T_world_tool, res.T_region @ model.grasps.T_world_tool[0])


def test_ring_vote_off_fits_once(pipe_task, monkeypatch):
    model, V, F, s2t = pipe_task
    seeds: list[int] = []
    real = algorithm.fit_region

    def counting(ctx, seed):
        seeds.append(seed)
        return real(ctx, seed)

    monkeypatch.setattr(algorithm, "fit_region", counting)
    transfer_grasp(model, V, F, s2t, lambda T: True, seed=7)
    assert seeds == [7, 8, 9, 10]
    seeds.clear()
    transfer_grasp(
        model, V, F, s2t, lambda T: True, seed=7, params=TransferParams(disable=("ring_vote",))
    )
    assert seeds == [7]


def test_unreachable_everywhere_raises_and_names_the_grasps_tried(pipe_task):
    from fmgrasp_env.errors import UnreachableGraspError

    model, V, F, s2t = pipe_task
    n = min(50, len(model.grasps))
    with pytest.raises(UnreachableGraspError, match=f"none of the first {n} transferred grasps"):
        transfer_grasp(model, V, F, s2t, lambda T: False)
    with pytest.raises(UnreachableGraspError, match=r"passes the IK check$"):
        transfer_grasp(
            model, V, F, s2t, lambda T: False, params=TransferParams(disable=("replan",))
        )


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

    p = make_policy("fm-ring_vote-replan", seed=3)
    assert isinstance(p, FunctionalMapPolicy) and p.name == "fm-ring_vote-replan"
    assert p.transfer.disable == ("ring_vote", "replan") and p.replan is None and p.seed == 3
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
        row("oracle-ring_vote", "1", "0", "0", "1"),
        row("fm-ring_vote", "1", "0", "0", "1"),
        row("fm-replan", "1", "0", "0", "1"),
    ]
    attribute_failures(rows)
    assert [r["cause"] for r in rows] == [
        "none",
        "planning/physics",
        "planning/physics",
        "correspondence",
    ]
