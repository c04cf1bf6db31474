"""The MJCF models: kinematics from the data sheet, gripper geometry, warning-free scenes."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from fmgrasp_env.paths import model_path
from fmgrasp_env.sim import scene as scn
from fmgrasp_env.sim.gripper import PG70


def _step_clean(model: mujoco.MjModel, data: mujoco.MjData, n: int) -> None:
    for _ in range(n):
        mujoco.mj_step(model, data)
    warnings = {mujoco.mjtWarning(i).name: w.number for i, w in enumerate(data.warning) if w.number}
    assert not warnings, warnings


@pytest.mark.parametrize("folder", ["iiwa14", "pg70"])
def test_model_scene_steps_without_warnings(folder):
    m = mujoco.MjModel.from_xml_path(str(model_path(folder, "scene.xml")))
    d = mujoco.MjData(m)
    if m.nkey:
        mujoco.mj_resetDataKeyframe(m, d, m.key("home").id if folder == "iiwa14" else 0)
    _step_clean(m, d, 500)


def test_iiwa_kinematics_match_data_sheet():
    m = mujoco.MjModel.from_xml_path(str(model_path("iiwa14", "iiwa14.xml")))
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    anchors = [d.xanchor[m.joint(f"joint{i}").id][2] for i in range(1, 8)]
    np.testing.assert_allclose(anchors, [0.1575, 0.36, 0.5645, 0.78, 0.9645, 1.18, 1.261])
    np.testing.assert_allclose(d.site("attachment_site").xpos, [0, 0, 1.306], atol=1e-12)
    axes = np.array([d.xaxis[m.joint(f"joint{i}").id] for i in range(1, 8)])
    np.testing.assert_allclose(axes[:, 2], [1, 0, 1, 0, 1, 0, 1], atol=1e-12)
    np.testing.assert_allclose(axes[:, 1], [0, 1, 0, -1, 0, 1, 0], atol=1e-12)
    limits = np.rad2deg(m.jnt_range[:, 1])
    np.testing.assert_allclose(limits, [170, 120, 170, 120, 170, 120, 175], atol=1e-3)


# Drake's iiwa 14 description (RobotLocomotion/drake, manipulation/models/iiwa_description/urdf/
# iiwa14_no_collision.urdf, BSD-3-Clause), quoted as figures: per link the joint origin in the
# parent link's frame (xyz in m, roll-pitch-yaw in rad; each joint turns about its link's z),
# then the link's mass (kg), centre of mass (m) and principal moments (kg m^2) in its own frame.
_HALF_PI, _PI = 0.5 * np.pi, np.pi
DRAKE_IIWA14 = (
    ((0, 0, 0.1575), (0, 0, 0), 5.76, (0, -0.03, 0.12), (0.033, 0.0333, 0.0123)),
    ((0, 0, 0.2025), (_HALF_PI, 0, _PI), 6.35, (0.0003, 0.059, 0.042), (0.0305, 0.0304, 0.011)),
    ((0, 0.2045, 0), (_HALF_PI, 0, _PI), 3.5, (0, 0.03, 0.13), (0.025, 0.0238, 0.0076)),
    ((0, 0, 0.2155), (_HALF_PI, 0, 0), 3.5, (0, 0.067, 0.034), (0.017, 0.0164, 0.006)),
    ((0, 0.1845, 0), (-_HALF_PI, _PI, 0), 3.5, (0.0001, 0.021, 0.076), (0.01, 0.0087, 0.00449)),
    ((0, 0, 0.2155), (_HALF_PI, 0, 0), 1.8, (0, 0.0006, 0.0004), (0.0049, 0.0047, 0.0036)),
    ((0, 0.081, 0), (-_HALF_PI, _PI, 0), 1.2, (0, 0, 0.02), (0.001, 0.001, 0.001)),
)


def _rpy(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """URDF convention: R = Rz(yaw) Ry(pitch) Rx(roll)."""
    cr, sr, cp, sp, cy, sy = (f(a) for a in (roll, pitch, yaw) for f in (np.cos, np.sin))
    rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
    rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
    return rz @ ry @ rx


def test_iiwa_inertias_match_drake_urdf_in_every_pose():
    """Each link's mass, world CoM and world inertia tensor equal the URDF's, at a random q.

    Our bodies' frames differ from the URDF's link frames by a rotation per link, so the check
    walks the URDF's own chain and compares in the world frame: a wrong rotation, a swapped
    moment or a joint turning the other way fails it.
    """
    m = mujoco.MjModel.from_xml_path(str(model_path("iiwa14", "iiwa14.xml")))
    d = mujoco.MjData(m)
    q = np.random.default_rng(0).uniform(-1.5, 1.5, 7)
    d.qpos[:7] = q
    mujoco.mj_forward(m, d)
    R, p = np.eye(3), np.zeros(3)
    for i, (xyz, rpy, mass, com, moments) in enumerate(DRAKE_IIWA14):
        c, s = np.cos(q[i]), np.sin(q[i])
        p = p + R @ np.asarray(xyz, dtype=float)
        R = R @ _rpy(*rpy) @ np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
        body = m.body(f"link{i + 1}")
        assert body.mass[0] == pytest.approx(mass, rel=0.01), body.name
        np.testing.assert_allclose(d.xipos[body.id], p + R @ np.asarray(com), atol=1e-9)
        R_inertia = d.ximat[body.id].reshape(3, 3)
        inertia_world = R_inertia @ np.diag(m.body_inertia[body.id]) @ R_inertia.T
        inertia_urdf = R @ np.diag(moments) @ R.T
        np.testing.assert_allclose(inertia_world, inertia_urdf, atol=0.01 * min(moments))
        np.testing.assert_allclose(
            np.sort(m.body_inertia[body.id]), np.sort(moments), rtol=0.01, err_msg=body.name
        )


def test_iiwa_total_mass_matches_data_sheet():
    """Base plus links 1..7 (no tool) within 5 % of the specification's ~29.5 kg."""
    m = mujoco.MjModel.from_xml_path(str(model_path("iiwa14", "iiwa14.xml")))
    assert m.body_mass.sum() == pytest.approx(29.5, rel=0.05)


def test_gripper_model_agrees_with_planner_geometry():
    sc = scn.build_scene(None)
    m, d = sc.model, sc.data
    d.qpos[sc.arm_qpos] = 0.0
    d.qpos[sc.jaw_qpos] = 0.5 * PG70.max_opening
    mujoco.mj_forward(m, d)
    flange = d.xpos[sc.gripper_body]
    # TCP on the flange axis at tcp_from_flange, axes equal to the flange's at q = 0.
    np.testing.assert_allclose(d.site_xpos[sc.tcp_site] - flange, [0, 0, PG70.tcp_from_flange])
    # Fully open: pad faces 68 mm apart, each finger box where gripper.boxes puts it.
    _, (c_left, h_left), _ = PG70.boxes(PG70.max_opening)
    tcp = d.site_xpos[sc.tcp_site]
    pad_faces = [
        d.geom_xpos[g][1] + s * m.geom_size[g][1]
        for g, s in zip(sc.pad_geoms, (1, -1), strict=True)
    ]
    np.testing.assert_allclose(np.diff(pad_faces), [PG70.max_opening], atol=1e-9)
    left_finger = m.geom("pg70_left_finger_visual").id
    np.testing.assert_allclose(d.geom_xpos[left_finger] - tcp, c_left, atol=1e-9)
    np.testing.assert_allclose(m.geom_size[left_finger], h_left, atol=1e-9)
    palm = m.geom("pg70_palm_collision").id
    np.testing.assert_allclose(2 * m.geom_size[palm], PG70.palm_size)
    assert np.isclose(m.jnt_range[m.joint("pg70_left_jaw").id][1], PG70.stroke)


def test_wrist_camera_intrinsics_follow_options():
    cam = scn.CameraIntrinsics(width=320, height=240, fovy_deg=45.0)
    sc = scn.build_scene(None, options=scn.SceneOptions(camera=cam))
    assert np.isclose(sc.model.cam_fovy[sc.wrist_camera], 45.0)
    # Focal length: a pixel at the image top edge is half the vertical fov off the axis.
    assert np.isclose(np.arctan(0.5 * cam.height / cam.K[1, 1]), np.deg2rad(22.5))


@pytest.mark.parametrize(
    "prop", [scn.box_prop(), scn.cylinder_prop(), scn.bar_prop()], ids=lambda p: p.name
)
def test_prop_scene_rests_without_warnings(prop):
    sc = scn.build_scene(prop, seed=3)
    _step_clean(sc.model, sc.data, 500)
    # The prop settles where it was put: no drift, no sinking.
    moved = sc.T_world_object()[:3, 3] - sc.T_world_object0[:3, 3]
    assert np.linalg.norm(moved) < 2e-3
    assert sc.model.body_mass[sc.object_body] == pytest.approx(prop.mass)


def test_random_pose_is_seeded_and_on_the_table():
    a = scn.build_scene(scn.box_prop(), seed=7).T_world_object0
    b = scn.build_scene(scn.box_prop(), seed=7).T_world_object0
    c = scn.build_scene(scn.box_prop(), seed=8).T_world_object0
    np.testing.assert_array_equal(a, b)
    assert not np.allclose(a, c)
    p = scn.Placement()
    assert p.x_range[0] <= a[0, 3] <= p.x_range[1] and p.y_range[0] <= a[1, 3] <= p.y_range[1]
    # Placed on the table, then come to rest: sunk into the soft contact by under 0.1 mm.
    assert scn.TABLE_TOP_Z - 1e-4 < a[2, 3] <= scn.TABLE_TOP_Z
    placed = scn.build_scene(
        scn.box_prop(), seed=7, options=scn.SceneOptions(settle_time=0.0)
    ).T_world_object0
    assert placed[2, 3] == scn.TABLE_TOP_Z


def _dataset_objects():
    try:
        from fmgrasp_env.assets import dataset
    except ImportError:  # the dataset module lands separately
        return []
    out = []
    for fam in dataset.FAMILIES:
        for cfg in dataset.CONFIGS:
            out.append((fam, cfg))
    return out


@pytest.mark.parametrize("family,config", _dataset_objects())
def test_dataset_scene_steps_without_warnings(family, config):
    from fmgrasp_env.assets import dataset

    try:
        obj = dataset.load_object(family, config)
    except Exception as exc:  # pragma: no cover - assets not built on this machine
        pytest.skip(f"dataset object unavailable: {exc}")
    if not obj.hull_paths:
        pytest.skip(f"{family} c{config} has no convex hulls yet (dataset being rebuilt)")
    sc = scn.build_scene(obj, seed=0)
    _step_clean(sc.model, sc.data, 300)
    assert sc.model.body_mass[sc.object_body] == pytest.approx(obj.mass)
    # Resting on its hulls: it neither falls through the table nor jumps.
    assert abs(sc.T_world_object()[2, 3] - sc.T_world_object0[2, 3]) < 5e-3


def test_every_exported_name_resolves():
    import importlib

    for name in (
        "sim.scene",
        "sim.robot",
        "envs.protocol",
        "envs.grasp_env",
        "envs.reachability",
        "envs.custom_object",
        "envs.wrappers",
        "sim.render",
    ):
        mod = importlib.import_module(f"fmgrasp_env.{name}")
        missing = [n for n in mod.__all__ if not hasattr(mod, n)]
        assert not missing, (name, missing)


def test_hull_files_are_read_again_when_they_change(tmp_path):
    """The scene keeps what it read of a hull file while the file is unchanged; an edited file
    (a custom object re-exported in place) is read again."""
    import os

    import trimesh

    path = tmp_path / "hull.obj"
    trimesh.creation.box(extents=(0.1, 0.1, 0.1)).export(path)
    first = scn._hull(path)
    assert first.volume == pytest.approx(1e-3) and first.lowest == pytest.approx(-0.05)
    assert scn._hull(path) is first  # cached
    trimesh.creation.box(extents=(0.2, 0.1, 0.1)).export(path)
    st = os.stat(path)
    os.utime(path, ns=(st.st_atime_ns, st.st_mtime_ns + 1_000_000))  # a coarse clock
    again = scn._hull(path)
    assert again.volume == pytest.approx(2e-3)
    with pytest.raises(ValueError):
        first.com[0] = 1.0  # shared by every caller: read-only
