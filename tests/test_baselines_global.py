"""CPD and ICP from a global rigid start (``init="global"``), and the policies that use it."""

from __future__ import annotations

import math

import numpy as np
import open3d as o3d
import pytest

import correspondence as cr
from correspondence.global_registration import global_alignment
from fmgrasp_env.assets import dataset
from fmgrasp_env.evaluation.records import TESTS, attribute_failures, format_row
from fmgrasp_env.transfer.policies import (
    POLICIES,
    CPDGlobalPolicy,
    ICPGlobalPolicy,
    check_policy_name,
    make_policy,
    split_policy_name,
)

TURN = np.deg2rad(120.0)
R_TURN = np.array(
    [[np.cos(TURN), -np.sin(TURN), 0.0], [np.sin(TURN), np.cos(TURN), 0.0], [0.0, 0.0, 1.0]]
)
SHIFT = np.array([0.3, -0.2, 0.05])  # m


@pytest.fixture(scope="module")
def turned() -> tuple[cr.Mesh, cr.Mesh, np.ndarray]:
    """Teddy C0 and a copy turned 120° about z, shifted and shuffled; ``perm`` is the truth."""
    src = dataset.load_object("teddy", 0).mesh
    perm = np.random.default_rng(3).permutation(src.n_vertices)
    tgt = src.copy_with(src.vertices @ R_TURN.T + SHIFT).permuted(perm)
    return src, tgt, perm


def _info(res: cr.Correspondence) -> dict:
    assert res.info is not None
    return res.info


def _error(src: cr.Mesh, t2s: np.ndarray, perm: np.ndarray) -> float:
    """Mean distance of the matched source vertex from the true one / bounding-box diagonal."""
    diag = float(np.linalg.norm(np.ptp(src.vertices, axis=0)))
    return float(np.linalg.norm(src.vertices[t2s] - src.vertices[perm], axis=1).mean() / diag)


def test_the_global_start_finds_a_turn_the_centroid_start_misses(turned) -> None:
    src, tgt, perm = turned
    g = global_alignment(
        src.vertices,
        tgt.vertices,
        source_normals=src.vertex_normals,
        target_normals=tgt.vertex_normals,
    )
    cos = (np.trace(g.T_target_source[:3, :3] @ R_TURN.T) - 1.0) / 2.0
    assert math.degrees(math.acos(min(1.0, cos))) < 1.0
    assert np.abs(g.T_target_source[:3, 3] - SHIFT).max() < 2e-3
    assert g.fitness > 0.99 and g.inlier_rmse < g.voxel_size

    icp_c = cr.match(src, tgt, method="icp")
    icp_g = cr.match(src, tgt, method="icp", init="global")
    assert _info(icp_c)["init"] == "centroid" and _error(src, icp_c.target_to_source, perm) > 0.1
    T = _info(icp_g)["T_target_source"]
    assert np.abs(T[:3, :3] - R_TURN).max() < 1e-6 and np.abs(T[:3, 3] - SHIFT).max() < 1e-6
    assert np.array_equal(icp_g.target_to_source, perm)  # an exact copy: every vertex recovered
    assert _info(icp_g)["init_fitness"] > 0.99 and _info(icp_g)["T_target_source_init"].shape == (
        4,
        4,
    )

    cpd_c = cr.match(src, tgt, method="cpd", n_samples=500)
    cpd_g = cr.match(src, tgt, method="cpd", n_samples=500, init="global")
    assert _error(src, cpd_c.target_to_source, perm) > 0.1
    assert _error(src, cpd_g.target_to_source, perm) < 0.01
    assert "init" in cpd_g.timings and _info(cpd_g)["init_voxel"] == pytest.approx(
        0.01 * np.linalg.norm(np.ptp(src.vertices, axis=0))
    )


def test_the_voxel_follows_the_object_size(turned) -> None:
    src, tgt, _ = turned
    small = global_alignment(src.vertices * 0.1, tgt.vertices * 0.1)
    large = global_alignment(src.vertices, tgt.vertices)
    assert small.voxel_size == pytest.approx(0.1 * large.voxel_size)
    # Scaled by 0.1 about the origin, the shift scales and the turn stays.
    assert np.allclose(small.T_target_source[:3, :3], large.T_target_source[:3, :3], atol=1e-2)


def test_global_starts_are_deterministic_and_leave_open3d_threads_as_they_were(turned) -> None:
    src, tgt, _ = turned
    threads = o3d.utility.get_max_threads()
    a = cr.match(src, tgt, method="icp", init="global")
    b = cr.match(src, tgt, method="icp", init="global")
    assert np.array_equal(a.target_to_source, b.target_to_source)
    assert np.array_equal(_info(a)["T_target_source_init"], _info(b)["T_target_source_init"])
    assert _info(a)["init_fitness"] == _info(b)["init_fitness"]
    c = cr.match(src, tgt, method="cpd", n_samples=300, max_iter=20, init="global")
    d = cr.match(src, tgt, method="cpd", n_samples=300, max_iter=20, init="global")
    assert np.array_equal(c.target_to_source, d.target_to_source)
    assert np.array_equal(c.source_to_target, d.source_to_target)
    assert o3d.utility.get_max_threads() == threads


def test_an_unknown_init_is_refused_with_the_valid_ones(turned) -> None:
    src, tgt, _ = turned
    for options in (cr.CPDOptions, cr.ICPOptions):
        with pytest.raises(
            cr.InvalidOptionError, match="init 'ransac' unknown; valid: centroid, global"
        ):
            options(init="ransac")
        with pytest.raises(cr.InvalidOptionError, match=r"init_voxel must lie in \(0, 1\)"):
            options(init="global", init_voxel=0.0)
    with pytest.raises(cr.InvalidOptionError, match="valid: centroid, global"):
        cr.match(src, tgt, method="icp", init="fpfh")
    assert cr.CPDOptions().init == cr.ICPOptions().init == "centroid"  # results stay as they were


def test_the_global_policies_are_provided_names() -> None:
    assert POLICIES["cpd_global"] is CPDGlobalPolicy and POLICIES["icp_global"] is ICPGlobalPolicy
    for name, cls in (("cpd_global", CPDGlobalPolicy), ("icp_global", ICPGlobalPolicy)):
        check_policy_name(name)
        check_policy_name(f"{name}-surface_refine")
        policy = make_policy(name, seed=2)
        assert isinstance(policy, cls)
        assert type(policy) is cls and policy.name == name and policy.seed == 2
        assert policy.match_options == {"init": "global"}
        variant = make_policy(f"{name}-surface_refine", seed=0)
        assert isinstance(variant, cls)
        assert variant.name == f"{name}-surface_refine" and not variant.transfer.enabled(
            "surface_refine"
        )
        assert split_policy_name(f"{name}-surface_refine") == (name, ("surface_refine",))
    # The caller's options still win over the defaults.
    tuned = make_policy("cpd_global", init_voxel=0.02)
    assert isinstance(tuned, CPDGlobalPolicy)
    assert tuned.match_options == {
        "init": "global",
        "init_voxel": 0.02,
    }


def _row(policy: str, passed: tuple[int, ...]) -> dict[str, str]:
    values = {"object": "pliers", "config": 1, "magnitude": math.nan, "policy": policy}
    values.update(seed=0, depth_noise=False, ik_feasible=True, reached=True, failure="")
    values.update({t: bool(p) for t, p in zip(TESTS, passed, strict=True)})
    if not all(passed):
        values["failure"] = "lift: slipped"
    return format_row(values)


def test_a_global_variant_is_attributed_against_its_oracle() -> None:
    rows = [
        _row("oracle", (1, 1, 1, 1)),
        _row("oracle-surface_refine", (0, 0, 0, 0)),
        _row("cpd_global", (0, 0, 0, 0)),
        _row("icp_global-surface_refine", (0, 0, 0, 0)),
        _row("icp_global", (1, 1, 1, 1)),
    ]
    attribute_failures(rows)
    causes = {r["policy"]: r["cause"] for r in rows}
    assert causes["cpd_global"] == "correspondence"  # the full oracle passed
    assert causes["icp_global-surface_refine"] == "planning/physics"  # its oracle failed too
    assert causes["icp_global"] == "none"
