"""Grasp transfer: robust rigid fit, pad ray casts and local re-planning."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh
from scipy.spatial.transform import Rotation

from fmgrasp_env.caching import LRUCache
from fmgrasp_env.errors import EmptyRegionError
from fmgrasp_env.grasping.contacts import finger_contacts
from fmgrasp_env.transfer.context import TransferContext
from fmgrasp_env.transfer.params import TransferParams
from fmgrasp_env.transfer.replan import ReplanParams, replan
from fmgrasp_env.transfer.rigid import kabsch, robust_rigid_transform
from fmgrasp_env.transfer.stages import RegionFit, SymmetryTurn, context_choice
from fmgrasp_env.transfer.surface import refine_region_fit, region_symmetries


def _random_T(rng):
    T = np.eye(4)
    T[:3, :3] = Rotation.random(random_state=rng.integers(1 << 30)).as_matrix()
    T[:3, 3] = rng.uniform(-0.5, 0.5, 3)
    return T


def test_kabsch_recovers_exact_transform():
    rng = np.random.default_rng(0)
    P = rng.normal(size=(50, 3)) * 0.05
    T = _random_T(rng)
    Q = P @ T[:3, :3].T + T[:3, 3]
    np.testing.assert_allclose(kabsch(P, Q), T, atol=1e-10)


def test_kabsch_never_returns_a_reflection():
    rng = np.random.default_rng(1)
    P = rng.normal(size=(40, 3))
    Q = P * np.array([1.0, 1.0, -1.0])  # a mirror image: the best rotation, not the mirror
    R = kabsch(P, Q)[:3, :3]
    assert np.linalg.det(R) == pytest.approx(1.0)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_robust_fit_recovers_transform_with_30_percent_outliers(seed):
    rng = np.random.default_rng(seed)
    P = rng.uniform(-0.04, 0.04, size=(300, 3))
    T = _random_T(rng)
    Q = P @ T[:3, :3].T + T[:3, 3] + rng.normal(scale=5e-4, size=P.shape)
    bad = rng.choice(len(P), int(0.3 * len(P)), replace=False)
    Q[bad] = rng.uniform(-0.5, 0.5, size=(len(bad), 3))  # wrong matches anywhere
    fit = robust_rigid_transform(P, Q, seed=seed)
    ang = np.linalg.norm(Rotation.from_matrix(fit.T[:3, :3] @ T[:3, :3].T).as_rotvec())
    assert ang < np.deg2rad(0.5)
    assert np.linalg.norm(fit.T[:3, 3] - T[:3, 3]) < 1e-3
    assert fit.inliers[bad].mean() < 0.05 and fit.inliers.mean() == pytest.approx(0.7, abs=0.03)
    # Plain least squares is dragged far off by the same outliers.
    naive = kabsch(P, Q)
    assert np.linalg.norm(naive[:3, 3] - T[:3, 3]) > 5e-3


def _capsule_points(rng, n=400, length=0.07, radius=0.006):
    """A slender region: points on a horizontal cylinder along x (a pliers handle)."""
    x = rng.uniform(-length / 2, length / 2, n)
    a = rng.uniform(0, 2 * np.pi, n)
    return np.stack([x, radius * np.cos(a), radius * np.sin(a)], axis=1)


def _tilt_deg(T):
    return float(np.rad2deg(np.arccos(np.clip(T[2, 2], -1.0, 1.0))))


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_slender_region_takes_its_roll_from_the_prior(seed):
    # Matches that slid 30 deg around the handle (as noisy maps of a tube do) fit a rolled
    # handle best; the prior (the whole object's fit, here a pure yaw) settles the roll, the
    # yaw stays the data's.
    rng = np.random.default_rng(seed)
    P = _capsule_points(rng)
    T = np.eye(4)
    T[:3, :3] = Rotation.from_euler("z", 40, degrees=True).as_matrix()
    T[:3, 3] = [0.5, 0.1, 0.01]
    slid = P @ Rotation.from_euler("x", 30, degrees=True).as_matrix().T
    Q = slid @ T[:3, :3].T + T[:3, 3] + rng.normal(scale=0.002, size=P.shape)
    prior = Rotation.from_euler("z", 25, degrees=True).as_matrix()  # 15 deg off in yaw
    free = robust_rigid_transform(P, Q, seed=seed)
    fit = robust_rigid_transform(P, Q, prior_rotation=prior, seed=seed)
    assert _tilt_deg(free.T) == pytest.approx(30.0, abs=3.0)
    assert _tilt_deg(fit.T) < 4.0  # what is left is the long axis's own pitch noise
    yaw = Rotation.from_matrix(fit.T[:3, :3]).as_euler("zyx", degrees=True)[0]
    assert yaw == pytest.approx(40.0, abs=2.0)
    assert np.linalg.norm(fit.T[:3, 3] - T[:3, 3]) < 4e-3


def test_prior_leaves_a_thick_region_alone():
    rng = np.random.default_rng(3)
    P = rng.uniform(-0.03, 0.03, size=(300, 3))
    T = _random_T(rng)
    Q = P @ T[:3, :3].T + T[:3, 3] + rng.normal(scale=5e-4, size=P.shape)
    a = robust_rigid_transform(P, Q, seed=0)
    b = robust_rigid_transform(P, Q, prior_rotation=np.eye(3), seed=0)
    np.testing.assert_allclose(a.T, b.T)


@pytest.fixture(scope="module")
def pipe():
    """The dataset's pipe C0: vertices, normals and the ids of its hand-wheel (3 spokes)."""
    from fmgrasp_env.assets.dataset import load_object

    obj = load_object("pipe", 0)
    wheel = np.flatnonzero(obj.labels == obj.part_names.index("wheel"))
    return obj.mesh.vertices, obj.mesh.vertex_normals, wheel


def test_region_symmetries_finds_the_turns_of_the_hand_wheel(pipe):
    V, N, ids = pipe
    syms = region_symmetries(V[ids], N[ids])
    rv = [Rotation.from_matrix(S[:3, :3]).as_rotvec() for S in syms]
    about_z = [np.rad2deg(np.linalg.norm(r)) for r in rv if abs(r[2]) > 0.99 * np.linalg.norm(r)]
    # Two turns of 120° about the wheel's axis, nothing else about it.
    assert len(about_z) == 2 and np.allclose(about_z, 120.0, atol=4.0), about_z
    # The rest of the pipe breaks the symmetry: the whole object has none, nor has the valve.
    assert region_symmetries(V, N) == []


def _symmetry_turn(T, V, ids, N, Y, s2t):
    """The symmetry stage on a bare source (V, N, region ids) matched to Y by s2t."""
    from types import SimpleNamespace

    model = SimpleNamespace(
        vertices_world=V,
        region_vertex_ids=ids,
        mesh=SimpleNamespace(vertex_normals=N),
        T_world_object=np.eye(4),
    )
    ctx = TransferContext(model, Y, np.zeros((0, 3), int), s2t, TransferParams(), LRUCache())
    fit = robust_rigid_transform(V[ids], Y[s2t[ids]])
    out = SymmetryTurn()(RegionFit(T=T, fit=fit, matches=Y[s2t[ids]]), ctx)
    return out.T, out.info["region_symmetry"]


def test_context_turns_a_wheel_whose_matches_are_turned(pipe):
    from scipy.spatial import cKDTree

    V, N, ids = pipe
    T_true = _random_T(np.random.default_rng(3))
    Y = V @ T_true[:3, :3].T + T_true[:3, 3]
    # The wheel's matches turned by 120° about its axis (what FM returned on 9 of 12
    # reconstructed pipes), the rest of the object matched right.
    c = V[ids].mean(axis=0)
    turn = Rotation.from_rotvec([0, 0, 2 * np.pi / 3]).as_matrix()
    s2t = np.arange(len(V))
    s2t[ids] = cKDTree(V).query((V[ids] - c) @ turn.T + c)[1]
    fit = robust_rigid_transform(V[ids], Y[s2t[ids]])
    T, k = _symmetry_turn(fit.T, V, ids, N, Y, s2t)

    def err(M):
        return np.linalg.norm(V[ids] @ M[:3, :3].T + M[:3, 3] - Y[ids], axis=1).mean()

    assert k >= 0 and err(fit.T) > 0.03 and err(T) < 0.003, (k, err(fit.T), err(T))
    # Right matches are left alone.
    fit = robust_rigid_transform(V[ids], Y[ids])
    T, k = _symmetry_turn(fit.T, V, ids, N, Y, np.arange(len(V)))
    assert k == -1 and np.allclose(T, fit.T)


def _plug_surface(n=24):
    """Points and outward normals on the faces of a 40 x 25 x 18 mm box (a cable's plug)."""
    half = np.array([0.020, 0.0125, 0.009])
    pts, nrm = [], []
    u = np.linspace(-1.0, 1.0, n)
    a, b = np.meshgrid(u, u)
    for axis in range(3):
        for sign in (-1.0, 1.0):
            p = np.zeros((a.size, 3))
            others = [k for k in range(3) if k != axis]
            p[:, others[0]] = a.ravel() * half[others[0]]
            p[:, others[1]] = b.ravel() * half[others[1]]
            p[:, axis] = sign * half[axis]
            pts.append(p)
            nrm.append(np.tile(np.eye(3)[axis] * sign, (len(p), 1)))
    return np.concatenate(pts), np.concatenate(nrm)


def _tube_surface(length, radius=0.006, n_len=200, n_around=24):
    x, a = np.meshgrid(
        np.linspace(-length / 2, length / 2, n_len),
        np.linspace(0, 2 * np.pi, n_around, endpoint=False),
    )
    nrm = np.stack([np.zeros(x.size), np.cos(a.ravel()), np.sin(a.ravel())], axis=1)
    return np.column_stack([x.ravel(), radius * nrm[:, 1:]]), nrm


def _place(T, P):
    return P @ T[:3, :3].T + T[:3, 3]


def test_region_refinement_lays_matches_that_slid_1_cm_onto_the_surface():
    # Matches of a plug 8 mm off along it and 4 mm across (a map's typical error on a
    # reconstructed cable); the target surface pins a box's pose completely.
    P, N = _plug_surface()
    T_true = np.eye(4)
    T_true[:3, :3] = Rotation.from_euler("z", 35, degrees=True).as_matrix()
    T_true[:3, 3] = [0.6, 0.1, 0.009]
    rng = np.random.default_rng(0)
    Q = _place(T_true, P) + T_true[:3, :3] @ [0.008, 0.004, 0.0] + rng.normal(0, 1e-3, P.shape)
    V, NV = _place(T_true, P), N @ T_true[:3, :3].T
    fit = robust_rigid_transform(P, Q, seed=0)
    before = np.linalg.norm(_place(fit.T, P) - V, axis=1).mean()
    T, free = refine_region_fit(fit.T, P, N, V, NV, Q, fit.threshold)
    after = np.linalg.norm(_place(T, P) - V, axis=1).mean()
    assert before > 0.008 and after < 5e-4 and free == 0


def test_region_refinement_leaves_a_tube_where_its_matches_put_it_along_itself():
    # The middle 7 cm of a straight 30 cm tube: its surface pins the cross-section, not where
    # along the tube it is, nor its roll; there the matches (6 mm down the tube) keep their say.
    V, NV = _tube_surface(0.30)
    inside = np.abs(V[:, 0]) < 0.035
    P, N = V[inside], NV[inside]
    Q = P + np.array([0.006, 0.0, 0.003])  # 6 mm along, 3 mm off the axis
    T0 = kabsch(P, Q)
    T, free = refine_region_fit(T0, P, N, V, NV, Q, 0.003)
    moved = _place(T, P)
    shift = (moved - P).mean(axis=0)
    assert free >= 1
    assert shift[0] == pytest.approx(0.006, abs=5e-4)  # along: the matches'
    assert np.abs(shift[1:]).max() < 5e-4  # across: back on the tube


def test_context_picks_the_fit_that_lays_the_surroundings_on_their_matches():
    # A plug at the end of a cord: the cord's first 5 cm is the ring around the region.
    rng = np.random.default_rng(4)
    ring = np.column_stack([np.linspace(0.02, 0.07, 60), np.zeros(60), np.zeros(60)])
    T_true = np.eye(4)
    T_true[:3, 3] = [0.5, 0.1, 0.0]
    matches = _place(T_true, ring) + rng.normal(0, 0.003, ring.shape)
    turned = T_true.copy()
    turned[:3, :3] = Rotation.from_euler("z", 180, degrees=True).as_matrix()  # plug reversed
    nudged = T_true.copy()
    nudged[:3, 3] += 0.001
    # The turned first fit loses to the right one; a right first fit keeps its place against
    # one barely better (the factor-2 margin).
    assert context_choice([turned, nudged, T_true], ring, matches, 0.5) in (1, 2)
    assert context_choice([nudged, T_true, turned], ring, matches, 0.5) == 0
    assert context_choice([T_true], ring, matches, 0.5) == 0


def test_robust_fit_rejects_too_few_points():
    with pytest.raises(EmptyRegionError):
        robust_rigid_transform(np.zeros((2, 3)), np.zeros((2, 3)))


def _box():
    box = trimesh.creation.box(extents=(0.04, 0.06, 0.10))
    box.apply_translation([0.6, 0.0, 0.05])
    return np.asarray(box.vertices), np.asarray(box.faces)


def _top_grasp(y_offset=0.0, yaw=0.0):
    # Approach straight down (tool z = world -z), closing along world x.
    T = np.eye(4)
    R = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])  # x_t=y_w, y_t=x_w, z_t=-z_w
    T[:3, :3] = Rotation.from_euler("z", yaw).as_matrix() @ R
    T[:3, 3] = [0.6, y_offset, 0.08]
    return T


def test_pad_ray_casts_hit_the_box_faces():
    v, f = _box()
    contacts, travel = finger_contacts(v, f, _top_grasp(), opening=0.068)
    # -y tool finger sits at world -x: it lands on the x = 0.58 face, the other on x = 0.62.
    np.testing.assert_allclose(contacts[:, 0], [0.58, 0.62], atol=1e-9)
    np.testing.assert_allclose(travel, [0.014, 0.014], atol=1e-9)
    contacts, travel = finger_contacts(v, f, _top_grasp(y_offset=0.2), opening=0.068)
    assert np.isinf(travel).all() and np.isnan(contacts).all()


def test_replanning_lowers_contact_error_of_a_perturbed_grasp():
    v, f = _box()
    good = _top_grasp()
    grid = ReplanParams().contact_grid
    target, _ = finger_contacts(v, f, good, opening=0.068, grid=grid)
    perturbed = _top_grasp(y_offset=0.015, yaw=np.deg2rad(12))
    before, _ = finger_contacts(v, f, perturbed, opening=0.068, grid=grid)
    err_before = np.linalg.norm(before - target, axis=1).mean()
    r = replan(perturbed, target, v, f, 0.068, lambda T: True, params=ReplanParams(seed=3))
    assert r.reachable
    assert r.contact_error_before == pytest.approx(err_before)
    assert r.contact_error_after < 0.5 * r.contact_error_before
    assert r.contact_error_after < 0.006


def test_pad_placement_term_centres_a_thin_bar_the_matches_leave_at_the_pad_edge():
    # A 10 mm bar under the edge of the 30 mm pads; the matches say "right here" (as a map that
    # slid with the fit would), the source grasp held its contact at the pad's centre.
    bar = trimesh.creation.box(extents=(0.02, 0.01, 0.10))
    bar.apply_translation([0.6, 0.0, 0.05])
    v, f = np.asarray(bar.vertices), np.asarray(bar.faces)
    grid = ReplanParams().contact_grid
    edge = _top_grasp(y_offset=0.01)
    here, _ = finger_contacts(v, f, edge, opening=0.068, grid=grid)
    assert np.allclose(((here - edge[:3, 3]) @ edge[:3, :3])[:, 0], -0.009)
    centre = np.zeros((2, 3))

    def across(r):
        c, _ = finger_contacts(v, f, r.T_world_tool, opening=0.068, grid=grid)
        return np.abs(((c - r.T_world_tool[:3, 3]) @ r.T_world_tool[:3, :3])[:, 0]).max()

    kw = dict(source_contacts_tool=centre)
    paper = replan(edge, here, v, f, 0.068, lambda T: True, params=ReplanParams(mu3=0.0), **kw)
    ours = replan(edge, here, v, f, 0.068, lambda T: True, params=ReplanParams(), **kw)
    assert across(paper) > 0.008  # eq. 2 alone trusts the matches and stays at the edge
    assert across(ours) < 0.004


def test_replanning_keeps_an_already_good_grasp_and_respects_psi():
    v, f = _box()
    good = _top_grasp()
    target, _ = finger_contacts(v, f, good, opening=0.068)
    r = replan(good, target, v, f, 0.068, lambda T: True)
    assert np.linalg.norm(r.T_world_tool[:3, 3] - good[:3, 3]) < 0.004
    # Only the unperturbed pose is reachable: Ψ must keep it.
    only_start = lambda T: bool(np.allclose(T, good))  # noqa: E731
    perturbed = _top_grasp(y_offset=0.015)
    r = replan(perturbed, target, v, f, 0.068, only_start)
    assert not r.reachable or np.allclose(r.T_world_tool, perturbed)


def test_replanning_is_deterministic_for_a_seed():
    v, f = _box()
    target, _ = finger_contacts(v, f, _top_grasp(), opening=0.068)
    a = replan(_top_grasp(0.01), target, v, f, 0.068, lambda T: True, params=ReplanParams(seed=5))
    b = replan(_top_grasp(0.01), target, v, f, 0.068, lambda T: True, params=ReplanParams(seed=5))
    np.testing.assert_array_equal(a.T_world_tool, b.T_world_tool)
