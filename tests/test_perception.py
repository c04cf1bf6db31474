"""Perception: back-projection, table removal, noise, metrics, and reconstruction in the simulator."""

from __future__ import annotations

import os

import numpy as np
import pytest
import trimesh

from fmgrasp_env.errors import PerceptionError
from fmgrasp_env.perception.camera import DepthNoise, backproject, intrinsics, noisy_depth
from fmgrasp_env.perception.cloud import remove_table_plane, voxel_downsample
from fmgrasp_env.perception.quality import chamfer_distance, map_to_ground_truth
from fmgrasp_env.perception.reconstruct import reconstruct_surface
from fmgrasp_env.perception.views import CaptureParams, view_candidates


def look_down_camera(eye):
    """MuJoCo camera pose at ``eye`` looking straight down (camera −z = world −z)."""
    T = np.eye(4)
    T[:3, 3] = eye
    return T


def test_backprojection_of_a_flat_floor_lands_on_the_floor():
    K = intrinsics(64, 48, 58.0)
    T = look_down_camera([0.5, 0.1, 0.8])
    depth = np.full((48, 64), 0.8, dtype=np.float32)  # floor at z = 0 seen from 0.8 m
    P = backproject(depth, K, T)
    assert P.shape == (48 * 64, 3)
    assert np.allclose(P[:, 2], 0.0, atol=1e-6)  # float32 depth
    # The footprint is centred under the camera and spans the field of view.
    half_h = 0.8 * np.tan(np.deg2rad(29.0))
    assert np.allclose(P[:, :2].mean(axis=0), [0.5, 0.1], atol=1e-6)
    assert np.ptp(P[:, 1]) == pytest.approx(2 * half_h * (47 / 48), rel=1e-6)
    # Row 0 is the top of the image = camera +y = world +y for this pose.
    top = backproject(depth[:1], K, T)
    assert np.all(top[:, 1] > 0.1)
    # Depth limits and stride.
    assert len(backproject(depth, K, T, max_depth=0.5)) == 0
    assert len(backproject(depth, K, T, stride=2)) == 24 * 32


def test_voxel_downsample_averages_points_and_extras():
    rng = np.random.default_rng(0)
    P = rng.random((5000, 3)) * 0.01  # a 1 cm cube
    E = np.tile([1.0, 2.0, 3.0], (len(P), 1))
    Q, F = voxel_downsample(P, 0.005, E)
    assert len(Q) == 8
    assert np.allclose(F, [1.0, 2.0, 3.0])
    assert np.all((Q > 0) & (Q < 0.01))


def table_and_box_cloud(rng, table_z=0.0):
    g = np.arange(-0.3, 0.3, 0.004)
    X, Y = np.meshgrid(g, g)
    table = np.column_stack([X.ravel() + 0.5, Y.ravel(), np.full(X.size, table_z)])
    table[:, 2] += rng.normal(0.0, 0.0005, len(table))
    box = trimesh.creation.box((0.05, 0.05, 0.1))
    box.apply_translation([0.5, 0.0, table_z + 0.05])
    pts = box.sample(3000, seed=1) if hasattr(box, "sample") else box.vertices
    return table, np.asarray(pts)


def test_plane_removal_leaves_no_table_points():
    rng = np.random.default_rng(1)
    for table_z in (0.0, 0.12):
        table, box = table_and_box_cloud(rng, table_z)
        P = np.concatenate([table, box])
        keep, plane = remove_table_plane(P, table_height=table_z, seed=0)
        assert plane[2] > 0.999 and -plane[3] == pytest.approx(table_z, abs=1e-3)
        assert not keep[: len(table)].any()
        # Everything of the box more than 3 mm above the table survives.
        high = box[:, 2] > table_z + 0.003
        assert keep[len(table) :][high].all()
        assert keep.sum() == pytest.approx(high.sum(), rel=0.02)


def test_plane_removal_refuses_a_wall():
    rng = np.random.default_rng(2)
    g = np.arange(0.0, 0.3, 0.005)
    Y, Z = np.meshgrid(g, g)
    wall = np.column_stack([np.full(Y.size, 0.5), Y.ravel(), Z.ravel()])
    with pytest.raises(PerceptionError, match="no table plane"):
        remove_table_plane(wall + rng.normal(0, 1e-4, wall.shape), table_height=0.0)


def test_depth_noise_is_seeded_and_has_the_stated_sigma():
    depth = np.full((200, 200), 0.5, dtype=np.float32)
    noise = DepthNoise(sigma_constant=0.001, sigma_quadratic=0.004)
    a = noisy_depth(depth, noise, np.random.default_rng(3))
    b = noisy_depth(depth, noise, np.random.default_rng(3))
    assert np.array_equal(a, b)
    assert np.std(a - depth) == pytest.approx(0.001 + 0.004 * 0.25, rel=0.03)
    q = noisy_depth(depth, DepthNoise(quantum=0.002), np.random.default_rng(0))
    assert np.allclose(q / 0.002, np.round(q / 0.002), atol=1e-3)
    assert np.array_equal(noisy_depth(depth, DepthNoise(), np.random.default_rng(0)), depth)


def test_chamfer_of_concentric_spheres_is_their_gap():
    a = trimesh.creation.icosphere(5, radius=0.05)
    b = trimesh.creation.icosphere(5, radius=0.052)
    same = chamfer_distance(a.vertices, a.faces, a.vertices, a.faces, n_samples=5000)
    assert same.mean < 1e-4
    gap = chamfer_distance(a.vertices, a.faces, b.vertices, b.faces, n_samples=5000)
    assert gap.mean == pytest.approx(0.002, abs=2e-4)


def test_ground_truth_map_recovers_the_vertices_of_a_jittered_copy():
    gt = trimesh.creation.icosphere(4, radius=0.05)
    rng = np.random.default_rng(4)
    jittered = gt.vertices + rng.normal(0.0, 2e-4, gt.vertices.shape)
    rec_to_gt, dist = map_to_ground_truth(jittered, gt.vertices, gt.faces)
    assert np.mean(rec_to_gt == np.arange(len(gt.vertices))) > 0.97
    assert dist.max() < 1e-3


def test_view_candidates_look_at_the_target_from_above():
    target = np.array([0.55, 0.0, 0.05])
    params = CaptureParams()
    T = view_candidates(target, params)
    assert len(T) >= params.n_views
    # Camera -z toward the target, at the requested distance, above the table.
    forward = -T[:, :3, 2]
    to_target = target - T[:, :3, 3]
    assert np.allclose(np.linalg.norm(to_target, axis=1), params.distance)
    assert np.allclose(np.einsum("ij,ij->i", forward, to_target / params.distance), 1.0)
    assert np.all(T[:, 2, 3] > target[2])
    assert np.allclose(np.linalg.det(T[:, :3, :3]), 1.0)
    assert T[0, 2, 3] == pytest.approx(target[2] + params.distance, abs=0.02)  # top view first


def test_reconstruction_from_a_synthetic_cloud_closes_the_bottom():
    # A cylinder's side and top as a camera would see them, with outward normals from the
    # views, on a table; the bottom is never seen.
    cyl = trimesh.creation.cylinder(0.03, 0.08, sections=128)
    cyl.apply_translation([0.5, 0.0, 0.04])
    pts, _ = trimesh.sample.sample_surface_even(cyl, 12000, seed=0)
    pts = np.asarray(pts)
    seen = pts[:, 2] > 1e-4
    pts = pts[seen]
    g = np.arange(-0.15, 0.15, 0.002)
    X, Y = np.meshgrid(g, g)
    table = np.column_stack([X.ravel() + 0.5, Y.ravel(), np.zeros(X.size)])
    table = table[np.hypot(table[:, 0] - 0.5, table[:, 1]) > 0.031]
    P = np.concatenate([pts, table])
    eyes = P + np.array([0.0, 0.0, 0.3])
    side = np.hypot(P[:, 0] - 0.5, P[:, 1]) > 0.0295
    eyes[side] = (
        P[side] + 0.3 * np.column_stack([P[side, 0] - 0.5, P[side, 1], np.zeros(side.sum())]) / 0.03
    )
    mesh, cloud, _ = reconstruct_surface(
        P, eyes, table_height=0.0, target_world=np.array([0.5, 0.0, 0.04])
    )
    assert mesh.is_watertight
    assert abs(mesh.n_vertices - 3000) <= 60
    assert cloud[:, 2].min() > 0.002  # no table left
    c = chamfer_distance(mesh.vertices, mesh.faces, cyl.vertices, cyl.faces, n_samples=8000)
    assert c.mean < 0.001


@pytest.fixture(scope="module")
def box_reconstruction():
    os.environ.setdefault("MUJOCO_GL", "egl")
    from fmgrasp_env.perception.capture import capture_and_reconstruct
    from fmgrasp_env.sim.scene import box_prop, build_scene

    T = np.eye(4)
    T[:3, 3] = [0.55, 0.05, 0.0]
    size = (0.05, 0.08, 0.10)
    scene = build_scene(box_prop(size), T_world_object=T)
    result = capture_and_reconstruct(scene)
    gt = trimesh.creation.box(size)
    gt.apply_translation([0.55, 0.05, 0.05])
    return scene, result, gt


def test_simulated_capture_reconstructs_a_box_within_2mm(box_reconstruction):
    scene, result, gt = box_reconstruction
    assert len(result.views) == 15
    assert result.mesh.is_watertight
    assert abs(result.mesh.n_vertices - 3000) <= 60
    c = chamfer_distance(result.mesh.vertices, result.mesh.faces, gt.vertices, gt.faces)
    assert c.mean < 0.002
    assert c.p95 < 0.004
    # Volume close to the box's 0.4 l.
    assert trimesh.Trimesh(result.mesh.vertices, result.mesh.faces).volume == pytest.approx(
        0.05 * 0.08 * 0.10, rel=0.05
    )
    # No table in the stitched cloud, and the arm was put back.
    assert result.cloud[:, 2].min() > 0.002
    from fmgrasp_env.sim.scene import HOME_Q

    assert np.allclose(scene.q, HOME_Q)  # the arm is put back where it was
    # Every view's camera looks at the object: its centre pixel is at the expected range.
    for v in result.views:
        to_box = np.array([0.55, 0.05, 0.05]) - v.T_world_cam[:3, 3]
        assert np.dot(-v.T_world_cam[:3, 2], to_box) / np.linalg.norm(to_box) > 0.99


def test_simulated_capture_is_deterministic_without_noise(box_reconstruction):
    scene, result, _ = box_reconstruction
    from fmgrasp_env.perception.capture import capture_and_reconstruct

    again = capture_and_reconstruct(scene)
    assert np.array_equal(again.mesh.vertices, result.mesh.vertices)
    assert np.array_equal(again.cloud, result.cloud)


def test_a_capture_leaves_the_robots_ik_memory_as_it_found_it(box_reconstruction):
    # A trial whose capture comes from a cache must plan as one that captured: the grasp IK
    # after the capture may not start from the last viewpoint's solution.
    from fmgrasp_env.perception.views import capture_views
    from fmgrasp_env.sim.robot import Robot
    from fmgrasp_env.sim.scene import HOME_Q

    scene, _, _ = box_reconstruction
    robot = Robot(scene)
    views = capture_views(scene, target_world=np.array([0.55, 0.05, 0.05]), robot=robot)
    assert len(views) == 15
    assert np.array_equal(robot._last_q, HOME_Q)
    assert robot._solved == {}


def test_the_capture_renderer_gives_the_default_renderers_depth_and_restores_the_model(
    box_reconstruction,
):
    # The capture's renderer is made with a camera-sized framebuffer and no shadow map; the
    # depth it reads must be the default renderer's, and the model's buffers (the video's)
    # must be as before.
    import mujoco

    from fmgrasp_env.perception.views import _capture_renderer, _render

    scene, result, _ = box_reconstruction
    m, d = scene.model, scene.data
    vis = (m.vis.global_.offwidth, m.vis.global_.offheight, m.vis.quality.shadowsize)
    cam = scene.wrist_camera
    w, h = (int(x) for x in m.cam_resolution[cam])
    assert (w, h) != vis[:2] and vis[2] > 0  # otherwise the test compares nothing
    q_before = scene.q
    d.qpos[scene.arm_qpos] = result.views[3].q
    mujoco.mj_forward(m, d)
    small = _capture_renderer(m, w, h)
    default = mujoco.Renderer(m, height=h, width=w)
    try:
        _, a = _render(small, d, cam, rgb=False)
        _, b = _render(default, d, cam, rgb=False)
    finally:
        small.close()
        default.close()
        d.qpos[scene.arm_qpos] = q_before
        mujoco.mj_forward(m, d)
    assert (m.vis.global_.offwidth, m.vis.global_.offheight, m.vis.quality.shadowsize) == vis
    assert (a > 0).sum() > 1000
    assert np.array_equal(a, b)


def test_view_targets_follow_a_long_object():
    from fmgrasp_env.perception.views import view_targets

    # Corners of a 70 cm x 3 cm bar lying along a diagonal.
    u = np.array([np.cos(0.5), np.sin(0.5)])
    s = np.array([-0.35, 0.35])
    xy = np.concatenate([s[:, None] * u + w * np.array([-u[1], u[0]]) for w in (-0.015, 0.015)])
    pts = np.column_stack([xy + np.array([0.55, 0.0]), np.tile([0.0, 0.02], 2)])
    t = view_targets(pts, spacing=0.25)
    assert len(t) == 3
    along = (t[:, :2] - [0.55, 0.0]) @ u
    across = (t[:, :2] - [0.55, 0.0]) @ np.array([-u[1], u[0]])
    assert np.allclose(across, 0.0, atol=1e-9) and np.ptp(along) > 0.3
    assert np.allclose(t[:, 2], 0.01)
    assert len(view_targets(pts * np.array([0.2, 0.2, 1.0]))) == 1


def test_footprint_of_a_box_fills_its_bottom():
    from fmgrasp_env.perception.footprint import footprint_points

    # Walls and top of a 6 x 4 x 5 cm box, seen from outside; the bottom is never seen.
    box = trimesh.creation.box((0.06, 0.04, 0.05))
    box.apply_translation([0.5, 0.0, 0.025])
    pts, face = trimesh.sample.sample_surface_even(box, 8000, seed=0)
    normals = np.asarray(box.face_normals)[face]
    seen = np.asarray(pts)[:, 2] > 0.003
    bottom = footprint_points(np.asarray(pts)[seen], normals[seen], 0.0, 0.002, 0.004)
    assert np.allclose(bottom[:, 2], 0.0)
    inside = (np.abs(bottom[:, 0] - 0.5) <= 0.03) & (np.abs(bottom[:, 1]) <= 0.02)
    assert inside.mean() > 0.97
    # It covers most of the 24 cm^2 footprint (one 2 mm cell per point).
    assert len(bottom) * 0.002**2 == pytest.approx(0.06 * 0.04, rel=0.2)


def test_footprint_of_a_ring_leaves_the_table_inside_it_bare():
    from fmgrasp_env.perception.footprint import footprint_points

    # A 1 cm thick ring of 4 cm inner radius lying on the table (a coiled cable's last turn):
    # its outline encloses the table inside it, which every camera sees; Poisson domed a
    # membrane over it when that was counted as footprint.
    ring = trimesh.creation.annulus(r_min=0.04, r_max=0.05, height=0.01, sections=96)
    ring.apply_translation([0.5, 0.0, 0.005])
    pts, face = trimesh.sample.sample_surface_even(ring, 12000, seed=0)
    normals = np.asarray(ring.face_normals)[face]
    seen = np.asarray(pts)[:, 2] > 0.003
    bottom = footprint_points(np.asarray(pts)[seen], normals[seen], 0.0, 0.002, 0.004)
    r = np.linalg.norm(bottom[:, :2] - [0.5, 0.0], axis=1)
    assert len(bottom) > 0.6 * np.pi * (0.05**2 - 0.04**2) / 0.002**2
    assert (r > 0.036).all() and (r < 0.054).all()


def _dataset_object(family):
    try:
        from fmgrasp_env.assets import dataset

        obj = dataset.load_object(family, 0)
    except Exception as exc:  # the dataset lands separately
        pytest.skip(f"dataset object {family} unavailable: {exc}")
    if not obj.hull_paths:
        pytest.skip(f"dataset object {family} has no collision hulls yet")
    return obj


@pytest.mark.slow
@pytest.mark.parametrize("family", ["teddy", "cable", "pipe", "pliers"])
def test_dataset_object_reconstruction_within_2mm(family):
    os.environ.setdefault("MUJOCO_GL", "egl")
    from fmgrasp_env.perception.capture import capture_and_reconstruct
    from fmgrasp_env.sim.scene import build_scene

    obj = _dataset_object(family)
    T = np.eye(4)
    T[:3, 3] = [0.55, 0.0, 0.0]
    result = capture_and_reconstruct(build_scene(obj, T_world_object=T))
    V = obj.mesh.vertices + T[:3, 3]
    c = chamfer_distance(result.mesh.vertices, result.mesh.faces, V, obj.mesh.faces)
    assert result.mesh.is_watertight
    assert c.mean < 0.002
    rec_to_gt, dist = map_to_ground_truth(result.mesh.vertices, V, obj.mesh.faces)
    assert np.median(dist) < 0.002
    assert len(np.unique(rec_to_gt)) > 0.3 * obj.mesh.n_vertices


def test_noisy_capture_is_seeded_and_still_within_2mm(box_reconstruction):
    from fmgrasp_env.perception.capture import capture_and_reconstruct

    scene, clean, gt = box_reconstruction
    params = CaptureParams(
        noise=DepthNoise(sigma_constant=5e-4, sigma_quadratic=2e-3, quantum=5e-4)
    )
    a = capture_and_reconstruct(scene, capture=params, seed=3)
    b = capture_and_reconstruct(scene, capture=params, seed=3)
    assert np.array_equal(a.cloud, b.cloud)
    assert np.array_equal(a.mesh.vertices, b.mesh.vertices)
    assert not np.array_equal(a.cloud, clean.cloud)
    c = chamfer_distance(a.mesh.vertices, a.mesh.faces, gt.vertices, gt.faces)
    assert a.mesh.is_watertight and c.mean < 0.002
