"""The deformable-object dataset: determinism, topology, ground truth, distortion, physics."""

from __future__ import annotations

import filecmp
import json

import numpy as np
import pytest

from correspondence import Mesh
from fmgrasp_env import CONFIGS, FAMILIES, PG70, load_object, model_path
from fmgrasp_env.assets import dataset
from fmgrasp_env.assets.families import FAMILY_TYPES
from fmgrasp_env.errors import UnknownObjectError

#: Stated bounds on the relative edge-length change of every configuration against C0 (see
#: README "Dataset"): the mean over all edges, and the 99th percentile (joints and creases).
DISTORTION_MEAN_MAX = 0.06
DISTORTION_P99_MAX = 0.60

ALL = [(f, k) for f in FAMILIES for k in CONFIGS]


@pytest.fixture(scope="module")
def objects():
    return {(f, k): load_object(f, k) for f, k in ALL}


def regenerates_byte_identically(tmp_path, name: str) -> None:
    """``dataset build`` of ``name`` (seed 0, no hulls) writes the shipped meshes and metadata."""
    dataset.build([name], seed=0, out_dir=tmp_path, hulls=False, progress=False)
    shipped = model_path("objects", name)
    for k in CONFIGS:
        assert filecmp.cmp(tmp_path / name / f"c{k}.obj", shipped / f"c{k}.obj", shallow=False)
    new = json.loads((tmp_path / name / "family.json").read_text())
    old = json.loads((shipped / "family.json").read_text())
    for c in old["configs"]:
        for key in ("hulls", "hull_method", "hull_excess"):
            c.pop(key, None)
    assert new == old


@pytest.mark.parametrize("name", ["cable", "pliers"])
def test_regeneration_is_byte_identical(tmp_path, name):
    regenerates_byte_identically(tmp_path, name)


@pytest.mark.slow
@pytest.mark.parametrize("name", ["teddy", "pipe"])
def test_regeneration_is_byte_identical_sdf_families(tmp_path, name):
    test_regeneration_is_byte_identical(tmp_path, name)


def test_other_seed_gives_other_valid_configurations(tmp_path):
    dataset.build(["cable"], seed=7, out_dir=tmp_path, hulls=False, progress=False)
    a = Mesh.load(tmp_path / "cable" / "c3.obj")
    b = load_object("cable", 3).mesh
    assert a.n_vertices == b.n_vertices
    assert np.abs(a.vertices - b.vertices).max() > 1e-3


@pytest.mark.parametrize(("name", "k"), ALL)
def test_mesh_is_watertight_single_component_on_table(objects, name, k):
    obj = objects[name, k]
    m = obj.mesh
    assert 2500 <= m.n_vertices <= 4000
    assert m.is_watertight
    # Euler characteristic V - E + F = 2 - 2g: even genus, and the faces are outward (V > 0).
    chi = m.n_vertices - len(m.edges) + m.n_faces
    assert chi % 2 == 0
    t = m.vertices[m.faces]
    volume = np.einsum("ij,ij->i", t[:, 0], np.cross(t[:, 1], t[:, 2])).sum() / 6
    assert volume > 0
    assert abs(m.vertices[:, 2].min()) < 1e-9
    assert len(obj.labels) == m.n_vertices


@pytest.mark.parametrize("name", FAMILIES)
def test_configurations_share_template_and_ground_truth_is_identity(objects, name):
    fam = FAMILY_TYPES[name]()
    c0 = objects[name, 0]
    template_faces = c0.mesh.faces
    for k in CONFIGS[1:]:
        obj = objects[name, k]
        np.testing.assert_array_equal(obj.mesh.faces, template_faces)
        # Re-deforming the shipped C0 with the stored parameters lands on the shipped Ck: the
        # vertex-id identity is the exact ground-truth map C0 -> Ck.
        from fmgrasp_env.assets.families.base import Template

        tmpl = dataset._TEMPLATES.get(name) or fam.build_template()
        dataset._TEMPLATES[name] = tmpl
        shift = c0.mesh.vertices - tmpl.vertices
        assert np.ptp(shift, axis=0).max() < 1e-6  # C0 is the template up to a translation
        v = dataset._config_vertices(fam, Template(**{**tmpl.__dict__}), obj.params)
        np.testing.assert_allclose(v, obj.mesh.vertices, atol=2e-7)


@pytest.mark.parametrize(("name", "k"), [(f, k) for f in FAMILIES for k in CONFIGS[1:]])
def test_distortion_within_stated_bound(objects, name, k):
    obj, rest = objects[name, k], objects[name, 0]
    d = dataset.edge_distortion(rest.mesh.vertices, obj.mesh.vertices, rest.mesh.edges)
    assert d == pytest.approx(obj.distortion, abs=2e-4)  # files hold 7 decimals
    assert d["mean"] <= DISTORTION_MEAN_MAX
    assert d["p99"] <= DISTORTION_P99_MAX
    assert 0.0 < obj.magnitude <= 1.0


def test_magnitudes_grow_from_mild_to_strong(objects):
    for name in FAMILIES:
        m = [objects[name, k].magnitude for k in CONFIGS]
        assert m[0] == 0.0
        assert m[1] < m[4] and m[1] <= min(m[2:]) and max(m[:4]) <= m[4]


@pytest.mark.parametrize("name", FAMILIES)
def test_default_region_fits_the_gripper(objects, name):
    obj = objects[name, 0]
    ids = obj.region_vertices()
    assert obj.default_region in obj.part_names and len(ids) > 50
    # Thinnest extent of the region (along its smallest principal axis) fits between the jaws.
    p = obj.mesh.vertices[ids] - obj.mesh.vertices[ids].mean(axis=0)
    axis = np.linalg.svd(p, full_matrices=False)[2][-1]
    width = np.ptp(p @ axis)
    assert width < PG70.max_opening - 0.01


@pytest.mark.parametrize(("name", "k"), ALL)
def test_collision_hulls_compile_and_rest_stably(objects, name, k):
    from fmgrasp_env.sim.settle import settle_on_plane

    obj = objects[name, k]
    assert 1 <= len(obj.hull_paths) <= 64
    r = settle_on_plane(obj, seconds=1.0)
    assert not r.warnings
    assert r.penetration < 1e-3
    assert r.speed < 5e-3 and r.angular_speed < 0.05


@pytest.mark.parametrize("name", FAMILIES)
def test_collision_hulls_hug_the_surface(name):
    """Recorded excess volume (inside the hulls, outside the surface) stays small, and is real."""
    meta = json.loads(model_path("objects", name, "family.json").read_text())
    for c in meta["configs"]:
        assert c["hull_excess"] <= 0.15, (name, c["config"], c["hull_excess"])
    obj = load_object(name, 2)
    pieces = [(dataset.read_obj_vertices(p), None) for p in obj.hull_paths]
    assert dataset.hull_excess(obj.mesh, pieces) == pytest.approx(
        meta["configs"][2]["hull_excess"], abs=2e-3
    )


def test_sample_configuration_magnitude_and_determinism():
    a = dataset.sample_configuration("pliers", 0.5, seed=3)
    b = dataset.sample_configuration("pliers", 0.5, seed=3)
    np.testing.assert_array_equal(a.mesh.vertices, b.mesh.vertices)
    assert a.magnitude == pytest.approx(0.5, abs=1e-6)
    rest = dataset.sample_configuration("pliers", 0.0, seed=1)
    np.testing.assert_allclose(
        rest.mesh.vertices, load_object("pliers", 0).mesh.vertices, atol=1e-7
    )
    for name in ("cable", "pipe"):
        for m in (0.3, 1.0):
            s = dataset.sample_configuration(name, m, seed=11)
            assert s.magnitude == pytest.approx(m, abs=0.03)
            assert s.distortion["mean"] <= DISTORTION_MEAN_MAX


def test_unknown_names_list_valid_choices():
    with pytest.raises(UnknownObjectError, match="valid: cable, teddy, pipe, pliers"):
        load_object("banana")
    with pytest.raises(UnknownObjectError, match="valid: 0, 1, 2, 3, 4"):
        load_object("teddy", 7)
    with pytest.raises(UnknownObjectError, match="right_arm"):
        load_object("teddy").region_vertices("tail")
    with pytest.raises(UnknownObjectError, match="magnitude"):
        dataset.sample_configuration("cable", 1.5)
