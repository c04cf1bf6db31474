"""Depth-sensor presets: what each error term does to a depth image, and how they are chosen."""

from __future__ import annotations

import numpy as np
import pytest

from fmgrasp_env.errors import InvalidParameterError, UnknownObjectError
from fmgrasp_env.perception.camera import (
    SENSORS,
    DepthNoise,
    intrinsics,
    noisy_depth,
    sensor_model,
)

K = intrinsics(160, 120, 58.0)


def _plane(z0: float = 0.4, tilt_deg: float = 0.0) -> np.ndarray:
    """Depth of a plane facing the camera, turned ``tilt_deg`` about the image's vertical axis."""
    h, w = 120, 160
    _, u = np.mgrid[0:h, 0:w]
    x = (u + 0.5 - K[0, 2]) / K[0, 0]  # x / z along each ray
    t = np.tan(np.deg2rad(tilt_deg))
    # plane z = z0 + t * X with X = x z  =>  z = z0 / (1 - t x)
    return (z0 / (1.0 - t * x)).astype(np.float32)


def test_presets_and_names():
    assert set(SENSORS) == {"ideal", "kinect", "d435"}
    assert SENSORS["ideal"].is_ideal and not SENSORS["kinect"].is_ideal
    assert sensor_model("d435") is SENSORS["d435"]
    with pytest.raises(UnknownObjectError, match="unknown sensor 'kinect2'; valid: ideal"):
        sensor_model("kinect2")
    # The axial model of depth_noise=True is axial only; the presets are not.
    assert DepthNoise(0.001, 0.0025, 0.001).axial_only
    assert not SENSORS["kinect"].axial_only and not SENSORS["d435"].axial_only


def test_presets_are_seeded_per_capture():
    depth = _plane()
    for name in ("kinect", "d435"):
        a = noisy_depth(depth, SENSORS[name], np.random.default_rng(7), K)
        b = noisy_depth(depth, SENSORS[name], np.random.default_rng(7), K)
        c = noisy_depth(depth, SENSORS[name], np.random.default_rng(8), K)
        assert np.array_equal(a, b, equal_nan=True)
        assert not np.array_equal(a, c, equal_nan=True)


def test_axial_noise_grows_with_depth_squared():
    noise = DepthNoise(sigma_constant=0.0, sigma_quadratic=0.005, lateral_px=0.0, dropout=1e-9)
    near = noisy_depth(_plane(0.3), noise, np.random.default_rng(0), K) - 0.3
    far = noisy_depth(_plane(0.6), noise, np.random.default_rng(0), K) - _plane(0.6)
    ratio = np.nanstd(far) / np.nanstd(near)
    assert 3.6 < ratio < 4.4  # (0.6 / 0.3)^2


def test_grazing_incidence_returns_no_depth():
    tilt = 70.0
    depth = _plane(0.4, tilt)
    h, w = depth.shape
    v, u = np.mgrid[0:h, 0:w]
    x = (u + 0.5 - K[0, 2]) / K[0, 0]
    y = (v + 0.5 - K[1, 2]) / K[1, 1]
    t = np.tan(np.deg2rad(tilt))
    true_cos = np.abs(1.0 - t * x) / (np.hypot(t, 1.0) * np.sqrt(x**2 + y**2 + 1.0))
    out = noisy_depth(depth, DepthNoise(grazing_deg=70.0), np.random.default_rng(0), K)
    inner = np.zeros_like(depth, dtype=bool)
    inner[2:-2, 2:-2] = True  # the finite-difference normal is one-sided on the border
    steep = inner & (true_cos < np.cos(np.deg2rad(72.0)))
    facing = inner & (true_cos > np.cos(np.deg2rad(68.0)))
    assert steep.sum() > 100 and facing.sum() > 100
    assert np.isnan(out[steep]).mean() > 0.95
    assert np.isnan(out[facing]).mean() < 0.05


def test_depth_edges_lose_pixels_or_fly_between_the_sides():
    depth = _plane(0.4)
    depth[:, 80:] = 0.8  # a step: object in front of the table
    noise = DepthNoise(edge_jump=0.05, flying_fraction=0.5)
    out = noisy_depth(depth, noise, np.random.default_rng(1), K)
    edge = out[:, 78:82]
    assert np.isnan(out[:, 79:81]).mean() > 0.3  # the pixels on the step
    flying = edge[np.isfinite(edge) & (edge > 0.41) & (edge < 0.79)]
    assert len(flying) > 20  # between the sides
    assert np.all(np.isfinite(out[:, :70])) and np.all(np.isfinite(out[:, 90:]))


def test_lateral_noise_blurs_edges_sideways():
    depth = _plane(0.4)
    depth[:, 80:] = 0.8
    out = noisy_depth(depth, DepthNoise(lateral_px=1.0), np.random.default_rng(2), K)
    mixed = (np.abs(out[:, 78:82] - 0.8) < 1e-6) & (np.arange(78, 82) < 80)
    assert mixed.any()  # a far sample moved onto the near side
    assert np.array_equal(out[:, :70], depth[:, :70])  # and nothing far from the edge moves


def test_environment_refuses_a_sensor_with_depth_noise_and_unknown_sensors():
    from fmgrasp_env.envs.grasp_env import FMGraspEnv

    with pytest.raises(UnknownObjectError, match="cannot be combined with sensor='kinect'"):
        FMGraspEnv("teddy", 1, depth_noise=True, sensor="kinect")
    with pytest.raises(UnknownObjectError, match="unknown sensor 'lidar'"):
        FMGraspEnv("teddy", 1, sensor="lidar")
    env = FMGraspEnv("teddy", 1, sensor="d435")
    assert env._noise is SENSORS["d435"]


def test_runner_checks_the_sensor():
    from fmgrasp_env.evaluation.runner import TrialSpec, check_run

    specs = [TrialSpec("pliers", 1, "oracle", 0, depth_noise=True)]
    with pytest.raises(InvalidParameterError, match="cannot be combined with --sensor kinect"):
        check_run(specs, sensor="kinect")
    with pytest.raises(InvalidParameterError, match="unknown sensor 'x'"):
        check_run(specs, sensor="x")
    check_run(specs, sensor="ideal")


def test_tsdf_keeps_a_slender_object_thin_under_kinect_noise():
    # The 0.6 m cable's cord is 9 mm thick. The fused grid must keep millimetre cells over the
    # whole crop: with a dense cube coarsened to fit the long crop (4.7 mm cells) Poisson
    # ballooned the cord into a 50 mm ridge (reconstruction to true surface: median 9 mm, 95th
    # percentile 46 mm); with the sparse grid 2.2 / 6.6 mm.
    from scipy.spatial import cKDTree

    from fmgrasp_env.assets import dataset
    from fmgrasp_env.frames import transform_points
    from fmgrasp_env.perception.capture import capture_and_reconstruct
    from fmgrasp_env.perception.reconstruct import ReconstructionParams
    from fmgrasp_env.perception.views import CaptureParams
    from fmgrasp_env.sim.robot import Robot
    from fmgrasp_env.sim.scene import build_scene

    obj = dataset.load_object("cable", 1)
    scene = build_scene(obj, rng=np.random.default_rng(1001))
    true = transform_points(scene.T_world_object(), obj.mesh.vertices)
    rec = capture_and_reconstruct(
        scene,
        robot=Robot(scene),
        seed=1001,
        capture=CaptureParams(noise=SENSORS["kinect"]),
        reconstruction=ReconstructionParams(fusion="tsdf"),
    )
    assert rec.mesh.is_watertight
    off = cKDTree(true).query(rec.mesh.vertices)[0]
    assert np.median(off) < 0.004
    assert np.percentile(off, 95) < 0.012
    assert rec.mesh.vertices[:, 2].max() - true[:, 2].max() < 0.01  # no ridge over the cord
