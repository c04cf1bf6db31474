"""The table-top prior: heights above the support tell a flat object's top from its bottom."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial import cKDTree

import correspondence as cr
from correspondence.symmetry import choose_candidate, yaw_residual
from fmgrasp_env import load_object


def _yawed_shuffled(mesh: cr.Mesh, yaw: float, seed: int) -> tuple[cr.Mesh, np.ndarray]:
    c, s = np.cos(yaw), np.sin(yaw)
    R = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])
    moved = mesh.copy_with(mesh.vertices @ R.T + np.array([0.3, -0.1, 0.0]))
    order = np.random.default_rng(seed).permutation(mesh.n_vertices)
    return moved.permuted(order), order


def test_upright_prior_keeps_top_on_top_for_flat_pliers():
    src = load_object("pliers", 0).mesh
    tgt_true = load_object("pliers", 2).mesh
    tgt, order = _yawed_shuffled(tgt_true, yaw=2.1, seed=0)
    res = cr.match(src, tgt, method="fm", upright=5.0, symmetry="upright")
    truth = order  # target vertex i is true-target (= source) vertex order[i]
    mid = 0.5 * (src.vertices[:, 2].min() + src.vertices[:, 2].max())
    top_src = src.vertices[:, 2] > mid
    side_ok = top_src[res.target_to_source] == top_src[truth]
    assert side_ok.mean() > 0.9
    err = np.linalg.norm(src.vertices[res.target_to_source] - src.vertices[truth], axis=1)
    assert np.median(err) < 0.01


def test_upright_options_are_validated():
    with pytest.raises(cr.InvalidOptionError, match="upright"):
        cr.match(
            load_object("pliers", 0).mesh,
            load_object("pliers", 1).mesh,
            method="fm",
            symmetry="sideways",
        )


def test_yaw_residual_ignores_heading_and_place_but_sees_a_turned_over_object():
    src = load_object("pliers", 0).mesh
    tgt, order = _yawed_shuffled(src, yaw=2.1, seed=1)
    truth = order
    assert yaw_residual(src, tgt, truth) < 1e-9  # a turn about z and a shift: no residual
    # The pliers turned over about its long axis (its halves swapped, top to bottom): a proper
    # rotation, so a free rigid fit undoes it, while a turn about the vertical cannot.
    v = src.vertices - src.vertices.mean(axis=0)
    axis = np.linalg.svd(v, full_matrices=False)[2][0]
    R = 2.0 * np.outer(axis, axis) - np.eye(3)  # half turn about the long axis
    over = cKDTree(v @ R.T).query(v[truth])[1]  # each target vertex -> its turned-over partner
    assert yaw_residual(src, tgt, over) > 10 * yaw_residual(src, tgt, truth) + 0.05
    best, _ = choose_candidate([over, truth], src, tgt, criterion="yaw")
    assert best == 1
    # The fixed-frame "extrinsic" score of the same two candidates is dominated by the
    # placement: both are far off, and it cannot be trusted to rank them.
    _, far = choose_candidate([over, truth], src, tgt, criterion="extrinsic")
    assert min(far) > 0.2
