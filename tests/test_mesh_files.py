"""Real mesh files: UV seams, split vertices and unused vertices keep the file's vertex order.

The fixtures are written here as exporters write them: Blender's OBJ (one ``v`` per vertex, the
seam only in ``vt``), OBJ / PLY with the seam vertices duplicated, and a GLB with one vertex per
face corner. The surface behind each is the clean dataset or trimesh mesh it was cut from.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import scipy.sparse as sp
import trimesh
from scipy.sparse.csgraph import connected_components

import correspondence as cr
from correspondence.io import read_obj
from fmgrasp_env.assets import dataset


@pytest.fixture(scope="module")
def pliers() -> cr.Mesh:
    return dataset.load_object("pliers", 0).mesh


def _capsule() -> cr.Mesh:
    """A capsule with three asymmetric bumps: no intrinsic symmetry."""
    tm = trimesh.creation.capsule(height=1.0, radius=0.25, count=[16, 16])
    v = tm.vertices.copy()
    for c, h in [((0.25, 0, 0.3), 0.08), ((0, 0.25, -0.2), 0.06), ((-0.25, 0, 0.0), 0.07)]:
        d = np.linalg.norm(v - np.array(c), axis=1)
        v += tm.vertex_normals * (h * np.exp(-((d / 0.15) ** 2)))[:, None]
    return cr.Mesh(v, tm.faces, "capsule")


def _components(faces: np.ndarray, n: int) -> int:
    edges = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]]])
    graph = sp.coo_matrix((np.ones(len(edges)), (edges[:, 0], edges[:, 1])), shape=(n, n))
    return connected_components(graph, directed=False)[0]


def _sides(mesh: cr.Mesh) -> np.ndarray:
    """``(m,) bool``: faces beyond the median centroid x (the two sides of a closed seam)."""
    x = mesh.vertices[mesh.faces].mean(axis=1)[:, 0]
    return x > np.median(x)


def _split_seam(mesh: cr.Mesh) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Seam vertices duplicated (copies appended) and used by the faces of one side.

    Returns:
        ``vertices (n + s, 3)``, ``faces (m, 3)`` and ``original (n + s,)``: the vertex of
        ``mesh`` each file vertex is a copy of.
    """
    side = _sides(mesh)
    seam = np.intersect1d(mesh.faces[side], mesh.faces[~side])
    n = mesh.n_vertices
    remap = np.arange(n)
    remap[seam] = n + np.arange(len(seam))
    faces = mesh.faces.copy()
    faces[side] = remap[faces[side]]
    original = np.concatenate([np.arange(n), seam])
    return mesh.vertices[original], faces, original


def _write_obj_with_uvs(path: Path, vertices, faces, uv_faces, uvs, normals=None) -> Path:
    lines = ["# exported like Blender: positions once, the seam in the vt indices", "o part"]
    lines += [f"v {x:.7f} {y:.7f} {z:.7f}" for x, y, z in vertices]
    lines += [f"vt {s:.6f} {t:.6f}" for s, t in uvs]
    if normals is not None:
        lines += [f"vn {x:.4f} {y:.4f} {z:.4f}" for x, y, z in normals]
        lines += ["s off", "usemtl skin"]
        lines += [
            "f " + " ".join(f"{a + 1}/{b + 1}/{a + 1}" for a, b in zip(f, t, strict=True))
            for f, t in zip(faces, uv_faces, strict=True)
        ]
    else:
        lines += [
            "f " + " ".join(f"{a + 1}/{b + 1}" for a, b in zip(f, t, strict=True))
            for f, t in zip(faces, uv_faces, strict=True)
        ]
    path.write_text("\n".join(lines) + "\n")
    return path


def _uv_seam(mesh: cr.Mesh) -> tuple[np.ndarray, np.ndarray]:
    """Per-corner UV indices with a seam: the two sides use different UVs for shared vertices."""
    side = _sides(mesh)
    uv_faces = mesh.faces + np.where(side, mesh.n_vertices, 0)[:, None]
    uvs = np.random.default_rng(0).random((2 * mesh.n_vertices, 2))
    return uv_faces, uvs


def test_blender_obj_with_a_uv_seam_keeps_one_vertex_per_v_line(tmp_path, pliers):
    uv_faces, uvs = _uv_seam(pliers)
    path = _write_obj_with_uvs(tmp_path / "uv.obj", pliers.vertices, pliers.faces, uv_faces, uvs)
    assert len(trimesh.load(path, process=False, force="mesh").vertices) > pliers.n_vertices
    m = cr.Mesh.load(path)
    assert np.array_equal(m.vertices, pliers.vertices)
    assert np.array_equal(m.faces, pliers.faces)
    assert m.welded is m and m.is_watertight


@pytest.mark.parametrize("with_normals", [False, True])
def test_obj_with_duplicated_seam_vertices_welds_to_the_surface(tmp_path, pliers, with_normals):
    v, f, original = _split_seam(pliers)
    uv_faces, uvs = _uv_seam(cr.Mesh(v, f, validate=False))
    normals = pliers.vertex_normals[original] if with_normals else None
    path = _write_obj_with_uvs(tmp_path / "seam.obj", v, f, uv_faces, uvs, normals)
    assert _components(f, len(v)) == 3  # unwelded, the seam cuts the pliers into 3 pieces
    m = cr.Mesh.load(path)
    assert m.n_vertices == len(v) and np.array_equal(m.vertices, v) and np.array_equal(m.faces, f)
    # Copies were appended, so the welded surface is the dataset mesh itself, in its order.
    assert np.array_equal(m.welded.vertices, pliers.vertices)
    assert np.array_equal(m.welded.faces, pliers.faces)
    assert np.array_equal(m.file_to_welded, original)
    assert np.array_equal(m.welded_to_file, np.arange(pliers.n_vertices))
    assert m.is_watertight and not cr.Mesh(v, f, validate=False).is_watertight
    np.testing.assert_allclose(m.vertex_normals, pliers.vertex_normals[original], atol=1e-12)


def test_ply_with_duplicated_seam_vertices_keeps_file_order(tmp_path, pliers):
    v, f, original = _split_seam(pliers)
    st = np.random.default_rng(1).random((len(v), 2))
    header = [
        "ply",
        "format ascii 1.0",
        "comment as Blender writes UVs: one vertex per (position, uv)",
        f"element vertex {len(v)}",
        *(f"property float {p}" for p in ("x", "y", "z", "s", "t")),
        f"element face {len(f)}",
        "property list uchar uint vertex_indices",
        "end_header",
    ]
    body = [
        f"{a:.7f} {b:.7f} {c:.7f} {s:.5f} {t:.5f}" for (a, b, c), (s, t) in zip(v, st, strict=True)
    ]
    body += [f"3 {a} {b} {c}" for a, b, c in f]
    path = tmp_path / "seam.ply"
    path.write_text("\n".join(header + body) + "\n")
    m = cr.Mesh.load(path)
    assert m.n_vertices == len(v) and np.array_equal(m.faces, f)
    np.testing.assert_allclose(m.vertices, v, atol=1e-7)  # float32 in the file
    assert np.array_equal(m.file_to_welded, original)
    assert m.welded.n_vertices == pliers.n_vertices and m.is_watertight


def test_glb_with_one_vertex_per_corner_has_the_clean_spectrum(tmp_path):
    clean = _capsule()
    corners = clean.faces.reshape(-1)
    soup = trimesh.Trimesh(
        clean.vertices[corners],
        np.arange(len(corners)).reshape(-1, 3),
        visual=trimesh.visual.TextureVisuals(uv=np.random.default_rng(2).random((len(corners), 2))),
        process=False,
    )
    soup.export(tmp_path / "soup.glb")
    m = cr.Mesh.load(tmp_path / "soup.glb")
    assert m.n_vertices == len(corners)
    np.testing.assert_allclose(m.vertices, clean.vertices[corners], atol=1e-6)  # float32
    assert m.welded.n_vertices == clean.n_vertices and m.is_watertight
    assert _components(m.faces, m.n_vertices) == m.n_faces
    # The Laplacian sees the surface, not 2 * n_faces loose triangles.
    lifted = cr.mesh_spectrum(m, 20)
    reference = cr.mesh_spectrum(clean, 20)
    np.testing.assert_allclose(lifted.evals[1:], reference.evals[1:], rtol=1e-4)


def test_lifted_spectrum_solves_the_eigenproblem_on_file_vertices(pliers):
    v, f, original = _split_seam(pliers)
    m = cr.Mesh(v, f)
    spec = cr.mesh_spectrum(m, 30, mass_kind="barycentric")
    ref = cr.mesh_spectrum(pliers, 30, mass_kind="barycentric")
    assert np.array_equal(spec.evals, ref.evals)
    assert np.array_equal(spec.evecs, ref.evecs[original])  # copies carry their vertex's value
    assert spec.mass.sum() == pytest.approx(1.0)
    W, M = spec.stiffness, spec.mass
    assert np.abs(W @ np.ones(m.n_vertices)).max() < 1e-10
    np.testing.assert_allclose(spec.evecs.T @ (M[:, None] * spec.evecs), np.eye(30), atol=1e-8)
    residual = W @ spec.evecs - (M[:, None] * spec.evecs) * spec.evals[None]
    # The block Lanczos solver stops at Ritz residuals of 1e-4 relative in the shift-inverted
    # problem, which the stiffness amplifies to ~1e-5 here; a wrong lift leaves O(1) residuals.
    assert np.abs(residual).max() < 1e-4 * np.abs(W @ spec.evecs).max()


def _with_unused_vertex(mesh: cr.Mesh, at: int, position) -> tuple[np.ndarray, np.ndarray]:
    v = np.insert(mesh.vertices, at, position, axis=0)
    f = np.where(mesh.faces >= at, mesh.faces + 1, mesh.faces)
    return v, f


def test_unused_vertex_mid_file_is_kept_and_answers_like_its_nearest(tmp_path):
    clean = _capsule()
    at = clean.n_vertices // 2
    stray = clean.vertices[10] + [0.001, 0.0, 0.0]  # an unused vertex next to vertex 10
    v, f = _with_unused_vertex(clean, at, stray)
    path = tmp_path / "stray.obj"
    cr.Mesh(v, f, validate=False).save(path)
    m = cr.Mesh.load(path)
    assert m.n_vertices == clean.n_vertices + 1 and np.array_equal(m.faces, f)
    assert np.array_equal(m.welded.vertices, np.delete(m.vertices, at, axis=0))
    assert m.file_to_welded[at] == 10 and m.welded_to_file[10] == 10
    res = cr.match(m, m.permuted(np.arange(m.n_vertices)[::-1]), n_eig=40, k_opt=20)
    assert res.target_to_source.shape == (m.n_vertices,)
    assert res.source_to_target.shape == (m.n_vertices,)
    # A target copy of the stray gets the answer of its nearest used vertex, never the stray.
    t2s = res.target_to_source[::-1]
    assert at not in res.target_to_source
    assert t2s[at] == t2s[10] == 10
    expected = np.delete(np.arange(m.n_vertices), at)
    assert np.array_equal(np.delete(t2s, at), expected)


def test_a_known_permutation_is_recovered_on_a_seamed_copy(tmp_path, pliers):
    v, f, original = _split_seam(pliers)
    perm = np.random.default_rng(5).permutation(len(v))
    inverse = np.empty_like(perm)
    inverse[perm] = np.arange(len(perm))
    uv_faces, uvs = _uv_seam(cr.Mesh(v[perm], inverse[f], validate=False))
    path = _write_obj_with_uvs(tmp_path / "t.obj", v[perm], inverse[f], uv_faces, uvs)
    target = cr.Mesh.load(path)
    # Clean source, seamed shuffled target: one exact answer per target file vertex.
    res = cr.match(pliers, target)
    assert np.array_equal(res.target_to_source, original[perm])
    # Seamed source: the answers are the representatives, the dataset mesh's own vertices.
    source = cr.Mesh(v, f)
    back = cr.match(source, pliers.permuted(perm[perm < pliers.n_vertices]))
    assert np.array_equal(back.target_to_source, perm[perm < pliers.n_vertices])
    assert back.source_to_target.shape == (source.n_vertices,)
    s2t_of_copy = back.source_to_target[pliers.n_vertices :]
    s2t_of_original = back.source_to_target[original[pliers.n_vertices :]]
    assert np.array_equal(s2t_of_copy, s2t_of_original)


def test_save_and_load_keep_vertex_order_and_count(tmp_path, pliers):
    v, f, _ = _split_seam(pliers)
    v, f = _with_unused_vertex(cr.Mesh(v, f, validate=False), 7, [0.0, 0.0, 0.0])
    first = cr.Mesh(v, f, "seamed")
    first.save(tmp_path / "a.obj")
    again = cr.Mesh.load(tmp_path / "a.obj", name="seamed")
    assert np.array_equal(again.vertices, first.vertices)
    assert np.array_equal(again.faces, first.faces)
    assert np.array_equal(again.file_to_welded, first.file_to_welded)
    assert np.array_equal(again.welded_to_file, first.welded_to_file)
    again.save(tmp_path / "b.obj")
    assert (tmp_path / "a.obj").read_bytes() == (tmp_path / "b.obj").read_bytes()


def test_permuted_and_moved_meshes_keep_their_weld(pliers):
    v, f, original = _split_seam(pliers)
    m = cr.Mesh(v, f)
    order = np.random.default_rng(3).permutation(m.n_vertices)
    p = m.permuted(order)
    # Same surface vertex before and after: copies stay together, representatives are used.
    assert np.array_equal(original[order][p.welded_to_file][p.file_to_welded], original[order])
    assert p.welded.n_vertices == pliers.n_vertices
    assert p.welded.area == pytest.approx(pliers.area)
    moved = m.copy_with(m.vertices + 1.0)
    assert np.array_equal(moved.file_to_welded, m.file_to_welded)
    # A clean mesh stays its own surface under permutation (no behaviour change for it).
    q = pliers.permuted(np.random.default_rng(4).permutation(pliers.n_vertices))
    assert q.welded is q


def test_geodesics_cross_the_seam(pliers):
    v, f, original = _split_seam(pliers)
    m = cr.Mesh(v, f)
    seam_copy = pliers.n_vertices  # first appended copy
    oracle = cr.GeodesicOracle(m)
    clean = cr.GeodesicOracle(pliers)
    d = oracle.field(seam_copy)
    assert d[original[seam_copy]] == 0.0
    np.testing.assert_array_equal(d, clean.field(int(original[seam_copy]))[original])


def test_obj_reader_handles_polygons_negative_indices_and_bad_lines(tmp_path):
    path = tmp_path / "quad.obj"
    path.write_text(
        "v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0 1.0\nvt 0 0\nf 1/1 2/1 3/1 4/1\nf -4 -2 -1\n"
    )
    v, f = read_obj(path)
    assert v.shape == (4, 3)
    assert np.array_equal(f, [[0, 1, 2], [0, 2, 3], [0, 2, 3]])
    for body, line in [("v 0 0\n", 1), ("v 0 0 0\nf 1 2\n", 2), ("v 0 0 0\nf 1 1 9\n", 2)]:
        path.write_text(body)
        with pytest.raises(cr.MeshLoadError, match=f"line {line}"):
            cr.Mesh.load(path)


def test_welding_is_checked_like_the_file(pliers):
    v, f, _ = _split_seam(pliers)
    cr.validate_mesh(v, f, require_watertight=True)  # the surface is closed
    with pytest.raises(cr.InvalidOptionError, match="weld_tol"):
        cr.Mesh(v, f, weld_tol=-1.0)
    # Two neighbours made coincident: their shared faces collapse when welded.
    a, b = pliers.edges[0]
    squeezed = pliers.vertices.copy()
    squeezed[a] = squeezed[b]
    with pytest.raises(
        cr.DegenerateMeshError, match=r"2 of \d+ faces are degenerate after welding"
    ):
        cr.Mesh(squeezed, pliers.faces)


def test_the_fmgrasp_cli_accepts_a_seamed_file(tmp_path, pliers):
    v, f, _ = _split_seam(pliers)
    uv_faces, uvs = _uv_seam(cr.Mesh(v, f, validate=False))
    path = _write_obj_with_uvs(tmp_path / "seam.obj", v, f, uv_faces, uvs)
    proc = subprocess.run(
        [sys.executable, "-m", "fmgrasp_env", "mesh", str(path)],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 0, proc.stderr
    assert f"{len(v)} vertices" in proc.stdout and "watertight True" in proc.stdout
