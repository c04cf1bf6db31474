"""The validation families: the dataset's format and guarantees, and the near-symmetries that
make them hard for intrinsic matching."""

from __future__ import annotations

import json

import numpy as np
import pytest
from scipy.spatial import cKDTree
from test_dataset import regenerates_byte_identically

from correspondence import Mesh
from fmgrasp_env import CONFIGS, PG70, model_path
from fmgrasp_env.assets import dataset
from fmgrasp_env.assets.families.base import Template, rotation_z
from fmgrasp_env.assets.families.tongs import MIN_GAP, Tongs
from fmgrasp_env.assets.families.validation import VALIDATION_TYPES
from fmgrasp_env.errors import FMGraspError, UnknownObjectError

NAMES = dataset.VALIDATION_FAMILIES
ALL = [(f, k) for f in NAMES for k in CONFIGS]
SDF_FAMILIES = ("crab", "starfish", "tongs")  # meshed from an SDF: templates take 10-60 s


@pytest.fixture(scope="module")
def objects():
    return {(f, k): dataset.load_object(f, k) for f, k in ALL}


def _surface_distance(mesh: Mesh, points: np.ndarray) -> np.ndarray:
    """Unsigned distance (m) from each point to the surface of ``mesh``."""
    import open3d as o3d

    scene = o3d.t.geometry.RaycastingScene()
    tensor = o3d.core.Tensor.from_numpy
    scene.add_triangles(
        tensor(mesh.vertices.astype(np.float32)), tensor(mesh.faces.astype(np.uint32))
    )
    return scene.compute_distance(tensor(points.astype(np.float32))).numpy()


def _params_in(meta: dict) -> list[list[float]]:
    return [c["params"] for c in meta["configs"][1:]]


def test_registry_keeps_the_development_families_and_adds_four():
    assert dataset.FAMILIES == ("cable", "teddy", "pipe", "pliers")
    assert NAMES == ("crab", "starfish", "tongs", "hose") == tuple(VALIDATION_TYPES)
    for name in NAMES:
        assert dataset.family(name).name == name
    with pytest.raises(UnknownObjectError, match="valid: cable, teddy, pipe, pliers, crab, "):
        dataset.family("banana")


def test_seeded_builds_keep_the_development_seeds(tmp_path):
    """A development family's stream is still ``[seed, FAMILIES.index]``; the validation
    families number on after them."""
    metas = dataset.build(["cable", "hose"], seed=7, out_dir=tmp_path, hulls=False, progress=False)
    for name, index in (("cable", 0), ("hose", len(dataset.FAMILIES) + 3)):
        fam = dataset.family(name)
        rng = np.random.default_rng([7, index])
        expected = [fam.config_params(k, rng) for k in CONFIGS[1:]]
        np.testing.assert_allclose(_params_in(metas[name]), expected, atol=1e-9)
        assert not np.allclose(expected, [fam.config_params(k, None) for k in CONFIGS[1:]])


def test_hose_regeneration_is_byte_identical(tmp_path):
    regenerates_byte_identically(tmp_path, "hose")


@pytest.mark.slow
@pytest.mark.parametrize("name", SDF_FAMILIES)
def test_regeneration_is_byte_identical_sdf_families(tmp_path, name):
    regenerates_byte_identically(tmp_path, name)


@pytest.mark.parametrize("name", NAMES)
def test_shipped_metadata_is_the_family_s(name):
    fam = dataset.family(name)
    meta = json.loads(model_path("objects", name, "family.json").read_text())
    assert (meta["family"], meta["description"], meta["default_region"]) == (
        name,
        fam.description,
        fam.default_region,
    )
    assert (meta["mass"], meta["friction"]) == (fam.mass, fam.friction)
    assert len(meta["labels"]) == meta["n_vertices"]


@pytest.mark.parametrize(("name", "k"), ALL)
def test_mesh_is_a_closed_sphere_on_the_table(objects, name, k):
    m = objects[name, k].mesh
    assert 2500 <= m.n_vertices <= 4000
    assert m.is_watertight
    assert m.n_vertices - len(m.edges) + m.n_faces == 2  # genus 0, one component
    t = m.vertices[m.faces]
    assert np.einsum("ij,ij->i", t[:, 0], np.cross(t[:, 1], t[:, 2])).sum() > 0  # outward
    assert abs(m.vertices[:, 2].min()) < 1e-9


def test_hose_ground_truth_is_the_identity_on_vertex_ids(objects):
    fam = dataset.family("hose")
    tmpl = fam.build_template()
    c0 = objects["hose", 0].mesh
    assert np.ptp(c0.vertices - tmpl.vertices, axis=0).max() < 1e-6
    for k in CONFIGS[1:]:
        obj = objects["hose", k]
        np.testing.assert_array_equal(obj.mesh.faces, c0.faces)
        v = dataset._config_vertices(fam, Template(**tmpl.__dict__), obj.params)
        np.testing.assert_allclose(v, obj.mesh.vertices, atol=2e-7)


@pytest.mark.slow
@pytest.mark.parametrize("name", SDF_FAMILIES)
def test_ground_truth_is_the_identity_sdf_families(objects, name):
    fam = dataset.family(name)
    tmpl = fam.build_template()
    for k in CONFIGS[1:]:
        v = dataset._config_vertices(fam, tmpl, objects[name, k].params)
        np.testing.assert_allclose(v, objects[name, k].mesh.vertices, atol=2e-7)


@pytest.mark.parametrize("name", NAMES)
def test_configurations_share_faces_and_labels(objects, name):
    c0 = objects[name, 0]
    for k in CONFIGS[1:]:
        np.testing.assert_array_equal(objects[name, k].mesh.faces, c0.mesh.faces)
        np.testing.assert_array_equal(objects[name, k].labels, c0.labels)


@pytest.mark.parametrize("name", NAMES)
def test_parts_are_labelled_and_the_default_part_fits_the_gripper(objects, name):
    obj = objects[name, 0]
    assert obj.default_region == dataset.family(name).default_region
    counts = np.bincount(obj.labels, minlength=len(obj.part_names))
    assert len(counts) == len(obj.part_names) and counts.min() > 50  # every part is there
    ids = obj.region_vertices()
    p = obj.mesh.vertices[ids] - obj.mesh.vertices[ids].mean(axis=0)
    axis = np.linalg.svd(p, full_matrices=False)[2][-1]
    assert np.ptp(p @ axis) < PG70.max_opening - 0.01


@pytest.mark.parametrize("name", NAMES)
def test_mass_friction_and_density_are_realistic(objects, name):
    obj = objects[name, 0]
    m = obj.mesh
    t = m.vertices[m.faces]
    volume = np.einsum("ij,ij->i", t[:, 0], np.cross(t[:, 1], t[:, 2])).sum() / 6
    assert 0.05 <= obj.mass <= 0.4  # kg, hand-held toys and tools
    assert 0.5 <= obj.friction <= 1.2
    assert 150.0 <= obj.mass / volume <= 1500.0  # kg/m³: foam and plush to filled rubber
    assert np.ptp(m.vertices[:, :2], axis=0).max() <= 0.65  # fits the 1.3 x 1.4 m table


@pytest.mark.parametrize(("name", "k"), [(f, k) for f in NAMES for k in CONFIGS[1:]])
def test_deformations_are_nonrigid_bounded_and_self_avoiding(objects, name, k):
    obj, rest = objects[name, k], objects[name, 0]
    v0, v = rest.mesh.vertices, obj.mesh.vertices
    d = dataset.edge_distortion(v0, v, rest.mesh.edges)
    assert d == pytest.approx(obj.distortion, abs=2e-4)
    assert d["mean"] <= 0.06 and d["p99"] <= 0.60
    # Not a rigid motion: the best rigid fit of C0 onto Ck leaves more than a millimetre.
    a, b = v0 - v0.mean(axis=0), v - v.mean(axis=0)
    U, _, Vt = np.linalg.svd(a.T @ b)
    R = (U @ np.diag([1.0, 1.0, np.sign(np.linalg.det(U @ Vt))]) @ Vt).T
    assert np.sqrt(np.mean(np.sum((a @ R.T - b) ** 2, axis=1))) > 0.001
    # No two surface points that were 15 mm apart at rest come within 2 mm: no interpenetration.
    pairs = cKDTree(v).query_pairs(0.002, output_type="ndarray")
    assert not np.any(np.linalg.norm(v0[pairs[:, 0]] - v0[pairs[:, 1]], axis=1) > 0.015)


def test_magnitudes_grow_from_mild_to_strong(objects):
    for name in NAMES:
        m = [objects[name, k].magnitude for k in CONFIGS]
        assert m[0] == 0.0
        assert m[1] < m[4] and m[1] <= min(m[2:]) and max(m[:4]) <= m[4] <= 1.0


def test_hulls_hug_the_surface_and_every_folder_ships_small():
    for name in NAMES:
        folder = model_path("objects", name)
        meta = json.loads((folder / "family.json").read_text())
        for c in meta["configs"]:
            assert 1 <= c["hulls"] <= 64 and c["hull_excess"] <= 0.15, (name, c)
        size = sum(p.stat().st_size for p in folder.rglob("*") if p.is_file())
        assert size < 3e6, (name, size)


@pytest.mark.parametrize(("name", "k"), ALL)
def test_collision_hulls_rest_stably_in_the_rest_pose(objects, name, k):
    """Dropped from 2 mm, the object settles where the dataset put it: not tipped or rolled."""
    import mujoco

    from fmgrasp_env.sim.settle import object_on_plane_xml

    model = mujoco.MjModel.from_xml_string(object_on_plane_xml(objects[name, k]))
    data = mujoco.MjData(model)
    for _ in range(500):  # 1 s
        mujoco.mj_step(model, data)
    assert not any(data.warning[i].number for i in range(len(data.warning)))
    penetration = max([0.0] + [-data.contact[i].dist for i in range(data.ncon)])
    assert penetration < 1e-3
    assert np.linalg.norm(data.qvel[:3]) < 5e-3 and np.linalg.norm(data.qvel[3:]) < 0.05
    tilt = 2 * np.arccos(min(1.0, abs(data.qpos[3])))
    assert np.rad2deg(tilt) < 1.0
    assert abs(data.qpos[2]) < 1e-3  # its hulls' bottom is the surface's bottom


# -- the near-symmetries ------------------------------------------------------------------------


def _mirror_y(v: np.ndarray) -> np.ndarray:
    return v * np.array([1.0, -1.0, 1.0])


def test_crab_is_mirror_symmetric_and_the_mirror_swaps_the_claws(objects):
    mesh = objects["crab", 0].mesh
    obj = objects["crab", 0]
    d = _surface_distance(mesh, _mirror_y(mesh.vertices))
    assert np.percentile(d, 99) < 1e-3 and d.max() < 2e-3
    right, left = obj.region_vertices("right_claw"), obj.region_vertices("left_claw")
    nearest = cKDTree(mesh.vertices).query(_mirror_y(mesh.vertices[right]))[1]
    assert np.mean(np.isin(nearest, left)) > 0.95


def test_starfish_turns_onto_itself_but_for_the_knob(objects):
    obj = objects["starfish", 0]
    v = obj.mesh.vertices
    centre = v[obj.region_vertices("disc")].mean(axis=0) * np.array([1.0, 1.0, 0.0])
    arm = obj.region_vertices("arm_1")
    knob = v[arm[np.argmax(v[arm, 2])]]  # the highest point of arm_1 is the knob's top
    for j in range(1, 5):
        turned = (v - centre) @ rotation_z(2 * np.pi * j / 5).T + centre
        d = _surface_distance(obj.mesh, turned)
        assert np.percentile(d, 99) < 1.5e-3  # a symmetry of all but the knob
        # What misses is the knob turned away, or another arm turned onto it.
        off = d > 2e-3
        assert off.any()
        near = np.minimum(np.linalg.norm(v - knob, axis=1), np.linalg.norm(turned - knob, axis=1))
        assert near[off].max() < 0.015


def test_tongs_halves_are_mirror_images_but_for_the_lock(objects):
    obj = objects["tongs", 0]
    v = obj.mesh.vertices
    mirrored = v.copy()
    mirrored[:, 1] = 2 * v[obj.region_vertices("hinge"), 1].mean() - v[:, 1]  # the hinge's plane
    d = _surface_distance(obj.mesh, mirrored)
    assert np.percentile(d, 95) < 1e-3
    off = d > 2e-3  # the lock slider, and its mirror image on the left handle
    names = {obj.part_names[i] for i in np.unique(obj.labels[off])}
    assert names <= {"left_handle", "right_handle"} and 0 < off.sum() < 0.05 * len(v)


def test_hose_ends_differ_only_in_detail(objects):
    obj = objects["hose", 0]
    v = obj.mesh.vertices
    flipped = v * np.array([-1.0, 1.0, 1.0])  # straight along x, centred: ends swap
    d = _surface_distance(obj.mesh, flipped)
    ends = np.isin(obj.labels, [obj.part_names.index(n) for n in ("female_end", "male_end")])
    assert np.percentile(d[~ends], 99) < 1e-3  # the tube itself is end-to-end symmetric
    assert 1e-3 < d[ends].max() < 6e-3  # the fittings differ by millimetres


# -- sampling, command line and environment -----------------------------------------------------


@pytest.mark.parametrize("name", NAMES)
def test_sampled_parameters_meet_the_magnitude(name):
    fam = dataset.family(name)
    rng = np.random.default_rng(5)
    for m in (0.3, 0.7, 1.0):
        p = fam.sample_params(m, rng)
        assert fam.magnitude(p) == pytest.approx(m, abs=0.03)
        if name == "tongs":
            assert Tongs().clearance(p) >= MIN_GAP
        if name == "hose":
            assert fam.clear(p)


def test_sampled_hose_configuration_is_deterministic():
    a = dataset.sample_configuration("hose", 0.6, seed=3)
    b = dataset.sample_configuration("hose", 0.6, seed=3)
    np.testing.assert_array_equal(a.mesh.vertices, b.mesh.vertices)
    assert a.magnitude == pytest.approx(0.6, abs=0.03) and a.distortion["mean"] <= 0.06


def test_cli_builds_validation_families_and_lists_both_sets(tmp_path, capsys):
    from fmgrasp_env.cli import _check_choices, _parser

    args = _parser().parse_args(
        ["dataset", "build", "--families", "hose", "--no-hulls", "--out", str(tmp_path)]
    )
    assert args.func(args) == 0
    assert (tmp_path / "hose" / "c4.obj").is_file()
    assert "hose    C4" in capsys.readouterr().out
    with pytest.raises(FMGraspError, match="valid: cable, teddy, pipe, pliers, crab, starfish"):
        _check_choices("family", ["banana"], dataset.FAMILIES + NAMES)


def test_environment_accepts_a_validation_family():
    import gymnasium as gym

    import fmgrasp_env  # noqa: F401

    env = gym.make("FMGrasp-v1", object="tongs", config=3, perception="true")
    assert (env.unwrapped.family, env.unwrapped.config) == ("tongs", 3)
    env.close()
