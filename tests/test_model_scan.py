"""The perceived source: the model object's scan, its links to the true surface, its cache,
and both source modes of dataset and custom objects."""

from __future__ import annotations

import json

import numpy as np
import pytest

from correspondence import Mesh
from fmgrasp_env.assets import dataset
from fmgrasp_env.envs.custom_object import read_part_labels
from fmgrasp_env.envs.grasp_env import FMGraspEnv
from fmgrasp_env.errors import InvalidParameterError, UnknownObjectError
from fmgrasp_env.perception import model_scan
from fmgrasp_env.perception.model_scan import SourceSurface, scan_model_object
from fmgrasp_env.transfer.policies import make_policy


def _box() -> Mesh:
    import trimesh

    tm = trimesh.creation.icosphere(subdivisions=3, radius=0.05)
    return Mesh(np.asarray(tm.vertices), np.asarray(tm.faces), "sphere")


def test_exact_surface_links_are_the_identity():
    mesh = _box()
    s = SourceSurface.exact(mesh, np.eye(4))
    ids = np.arange(mesh.n_vertices)
    assert np.array_equal(s.to_true, ids) and np.array_equal(s.from_true, ids)
    region = np.array([3, 5, 8])
    assert np.array_equal(s.true_region(region), region)
    labels = ids % 3
    assert np.array_equal(s.carry_labels(labels), labels)


def test_linked_surface_carries_labels_and_regions_by_nearest_vertex():
    mesh = _box()
    rng = np.random.default_rng(0)
    # A re-sampled copy: a shuffled, slightly moved subset of the vertices.
    keep = rng.permutation(mesh.n_vertices)[: mesh.n_vertices // 2]
    moved = mesh.vertices[keep] + rng.normal(0, 1e-4, (len(keep), 3))
    other = Mesh(moved, np.array([[0, 1, 2]]), "scan", validate=False)
    s = SourceSurface.linked(other, mesh.vertices, np.eye(4), "reconstruct")
    assert np.array_equal(s.to_true, keep)
    labels = (mesh.vertices[:, 0] > 0).astype(int)
    assert np.array_equal(s.carry_labels(labels), labels[keep])
    # The region of the scan's +x half is the true +x half, up to the seam.
    region = np.flatnonzero(s.carry_labels(labels) == 1)
    true = s.true_region(region)
    inside = np.zeros(mesh.n_vertices, bool)
    inside[true] = True
    assert (inside == (labels == 1)).mean() > 0.95


@pytest.fixture(scope="module")
def pliers_scan():
    return scan_model_object(dataset.load_object("pliers", 0))


def test_scan_is_a_reconstruction_in_the_object_frame(pliers_scan):
    obj = dataset.load_object("pliers", 0)
    s = pliers_scan
    assert s.mode == "reconstruct"
    assert 2500 <= s.mesh.n_vertices <= 3500
    assert s.mesh.n_vertices != obj.mesh.n_vertices or not np.allclose(
        s.mesh.vertices, obj.mesh.vertices
    )
    # Object frame: every scan vertex lies within a few mm of the true surface.
    gap = np.linalg.norm(s.mesh.vertices - obj.mesh.vertices[s.to_true], axis=1)
    assert np.median(gap) < 0.003 and gap.max() < 0.02
    # The placement is a seeded random pose on the table, not the identity.
    assert s.T_world_object.shape == (4, 4) and not np.allclose(s.T_world_object[:3, 3], 0)


def test_scan_is_memoised_and_stored(pliers_scan, tmp_path, monkeypatch):
    obj = dataset.load_object("pliers", 0)
    assert scan_model_object(obj) is pliers_scan  # memory
    folder = model_scan.scan_cache_dir()
    assert folder is not None and any(folder.glob("*.npz"))
    # A fresh process (empty memory) reads the stored file: same surface.
    model_scan._MEMORY.clear()
    again = scan_model_object(obj)
    assert again is not pliers_scan
    assert np.array_equal(again.mesh.vertices, pliers_scan.mesh.vertices)
    assert np.array_equal(again.T_world_object, pliers_scan.T_world_object)


def test_damaged_stored_scan_is_a_miss(tmp_path, monkeypatch):
    monkeypatch.setenv(model_scan.CACHE_ENV, str(tmp_path))
    obj = dataset.load_object("pliers", 0)
    key = model_scan._key(obj, model_scan.SCAN_SEED, model_scan_noise())
    path = tmp_path / "scans" / f"{key}.npz"
    path.parent.mkdir(parents=True)
    path.write_bytes(b"not an npz")
    assert model_scan._read(path, obj.mesh.vertices, "x") is None
    path.write_bytes(b"PK\x03\x04\x14\x00\x00\x00")  # a zip cut short
    assert model_scan._read(path, obj.mesh.vertices, "x") is None
    monkeypatch.setenv(model_scan.CACHE_ENV, "off")
    assert model_scan.scan_cache_dir() is None


def model_scan_noise():
    from fmgrasp_env.perception.camera import DepthNoise

    return DepthNoise()


def test_dataset_env_in_both_source_modes(pliers_scan):
    for source in ("reconstruct", "model"):
        env = FMGraspEnv("pliers", 1, perception="true", source=source)
        _, info = env.reset(seed=0)
        task = info["task"]
        gm = task.grasp_model
        if source == "reconstruct":
            assert np.array_equal(gm.mesh.vertices, pliers_scan.mesh.vertices)
        else:
            assert gm.mesh.n_vertices == dataset.load_object("pliers", 0).mesh.n_vertices
        # The part test's region is on the true object and covers the named part mostly.
        target = dataset.load_object("pliers", 1)
        part = target.part_names.index(target.default_region)
        share = (target.labels[env._target_region] == part).mean()
        assert share > 0.8, (source, share)
        # The oracle's map is exact: region matches within the reconstruction's resolution.
        grasp = make_policy("oracle", seed=0).plan(task, env.reachable)
        assert grasp.info["region_match_error"] == 0.0
        env.close()


def test_unknown_source_and_labels_on_a_dataset_object_are_refused():
    with pytest.raises(UnknownObjectError, match="unknown source 'scan'"):
        FMGraspEnv("teddy", 1, source="scan")
    with pytest.raises(UnknownObjectError, match="source_labels is for custom objects"):
        FMGraspEnv("teddy", 1, source_labels="labels.json")


# -- custom objects ---------------------------------------------------------------------------
@pytest.fixture(scope="module")
def labelled_pliers(tmp_path_factory):
    folder = tmp_path_factory.mktemp("custom")
    c0, c1 = dataset.load_object("pliers", 0), dataset.load_object("pliers", 1)
    # In a frame of the user's own: shifted off the table.
    shift = np.array([0.3, -0.2, 0.5])
    c0.mesh.copy_with(c0.mesh.vertices + shift).save(folder / "c0.obj")
    c1.mesh.save(folder / "c1.obj")
    np.savetxt(folder / "gt.txt", np.arange(c1.mesh.n_vertices), fmt="%d")
    labels = folder / "labels.json"
    labels.write_text(
        json.dumps(
            {
                "names": list(c0.part_names),
                "labels": [c0.part_names[i] for i in c0.labels],
                "default": c0.default_region,
            }
        )
    )
    return folder, c0, shift


@pytest.mark.parametrize("source", ["reconstruct", "model"])
def test_custom_object_regions_by_part_name_and_point(labelled_pliers, source):
    folder, c0, shift = labelled_pliers
    kw = dict(
        object=None, perception="true", source=source, source_mesh=folder / "c0.obj",
        target_mesh=folder / "c1.obj", target_to_source=folder / "gt.txt",
        source_labels=folder / "labels.json",
    )  # fmt: skip
    part = c0.part_names.index(c0.default_region)
    by_name = FMGraspEnv(**kw)
    by_name.reset(seed=0)
    named = by_name._target_region
    assert len(named) and (c0.labels[named] == part).mean() > 0.8
    # A point deep inside the named region (farthest from the rest of the surface), in the
    # file's own frame, selects the same cluster.
    from scipy.spatial import cKDTree

    rest = np.setdiff1d(np.arange(c0.mesh.n_vertices), named)
    depth = cKDTree(c0.mesh.vertices[rest]).query(c0.mesh.vertices[named])[0]
    point = c0.mesh.vertices[named[np.argmax(depth)]] + shift
    by_point = FMGraspEnv(**{**kw, "region": point})
    _, info = by_point.reset(seed=0)
    assert np.array_equal(by_point._target_region, named)
    grasp = make_policy("oracle", seed=0).plan(info["task"], by_point.reachable)
    assert grasp.info["region_match_error"] == 0.0
    by_name.close()
    by_point.close()


@pytest.mark.parametrize("region", [[0.1, 0.2], "x", ["a", "b", "c"]])
def test_bad_region_points_are_refused_in_one_line(labelled_pliers, region):
    from fmgrasp_env.errors import RegionError

    folder, _, _ = labelled_pliers
    env = FMGraspEnv(
        None, perception="true", source="model", source_mesh=folder / "c0.obj",
        target_mesh=folder / "c1.obj", region=region,
    )  # fmt: skip
    with pytest.raises((RegionError, InvalidParameterError)):
        env.reset(seed=0)


def test_part_names_need_a_label_file(labelled_pliers):
    folder, _, _ = labelled_pliers
    env = FMGraspEnv(
        None, perception="true", source="model", source_mesh=folder / "c0.obj",
        target_mesh=folder / "c1.obj", region="jaw_a",
    )  # fmt: skip
    with pytest.raises(InvalidParameterError, match="no part-label file"):
        env.reset(seed=0)


@pytest.mark.parametrize(
    ("content", "match"),
    [
        ("{", "not valid JSON"),
        ('{"names": ["a"]}', "expected an object with 'names' and 'labels'"),
        ('{"names": ["a", "a"], "labels": [0, 0, 0]}', "distinct"),
        ('{"names": ["a"], "labels": [0, 0]}', r"one label per source vertex \(3\), got 2"),
        ('{"names": ["a"], "labels": [0, 1, 0]}', "label 1 of vertex 1 is not a part"),
        ('{"names": ["a"], "labels": ["a", "b", "a"]}', "label 'b' of vertex 1"),
        ('{"names": ["a"], "labels": [0, 0, 0], "default": "z"}', "default 'z'"),
    ],
)
def test_bad_part_label_files_are_refused(tmp_path, content, match):
    p = tmp_path / "labels.json"
    p.write_text(content)
    with pytest.raises(InvalidParameterError, match=match):
        read_part_labels(p, 3)
    with pytest.raises(InvalidParameterError, match="not found"):
        read_part_labels(tmp_path / "missing.json", 3)


def test_part_label_file_by_index_and_name(tmp_path):
    p = tmp_path / "labels.json"
    p.write_text('{"names": ["a", "b"], "labels": [0, "b", 1]}')
    parts = read_part_labels(p, 3)
    assert parts.labels.tolist() == [0, 1, 1] and parts.names == ("a", "b")
    assert parts.default == "a"
