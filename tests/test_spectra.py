"""Eigensolvers agree with ARPACK at tol=0, and the spectrum cache keys on intrinsic geometry."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp
import scipy.sparse.linalg as sla

import correspondence as cr
from correspondence.eigensolvers import EIGENSOLVERS, smallest_eigenpairs
from correspondence.laplacian import cotangent_stiffness, lumped_mass
from correspondence.spectrum_cache import SpectrumCache, intrinsic_key
from fmgrasp_env.assets import dataset


@pytest.fixture(scope="module")
def operators() -> tuple[sp.csr_matrix, np.ndarray]:
    m = dataset.load_object("cable", 3).mesh.welded
    W = cotangent_stiffness(m.vertices, m.faces)
    return W, lumped_mass(m.vertices, m.faces, "barycentric") / m.area


@pytest.fixture(scope="module")
def reference(operators) -> np.ndarray:
    W, mass = operators
    evals = sla.eigsh(W, k=100, M=sp.diags(mass).tocsc(), sigma=-1e-2, which="LM", tol=0)[0]
    return np.sort(evals)


@pytest.mark.parametrize("solver", EIGENSOLVERS)
def test_eigenvalues_match_arpack_to_1e_6(operators, reference, solver):
    W, mass = operators
    evals, evecs = smallest_eigenpairs(W, mass, 100, solver=solver)
    assert evals[0] == pytest.approx(0.0, abs=1e-8)
    np.testing.assert_allclose(evals[1:], reference[1:], rtol=1e-6)
    gram = evecs.T @ (mass[:, None] * evecs)
    np.testing.assert_allclose(gram, np.eye(100), atol=1e-8)


def test_shift_below_weyl_estimate_falls_back(operators, reference, monkeypatch):
    """A surface whose spectrum runs far below Weyl's estimate still gets its lowest pairs."""
    import correspondence.eigensolvers as es

    W, mass = operators
    too_high = float(reference[99]) * 3.0
    monkeypatch.setattr(es, "_shifts", lambda k, area: [too_high, -1e-2 * area])
    evals, _ = smallest_eigenpairs(W, mass, 100)
    np.testing.assert_allclose(evals[1:], reference[1:], rtol=1e-6)


def test_unknown_eigensolver_is_an_option_error(operators):
    W, mass = operators
    with pytest.raises(cr.InvalidOptionError, match="lanczos"):
        smallest_eigenpairs(W, mass, 10, solver="lobpcg")
    with pytest.raises(cr.InvalidOptionError, match="eigensolver"):
        cr.FMOptions(eigensolver="dense")


def _turned(mesh: cr.Mesh, scale: float) -> cr.Mesh:
    c, s = np.cos(0.7), np.sin(0.7)
    R = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    return cr.Mesh(scale * mesh.vertices @ R.T + [0.3, -0.2, 0.1], mesh.faces, validate=False)


def test_moved_copy_hits_the_cache_and_another_shape_misses():
    cr.configure_spectrum_cache(maxsize=4)
    loaded = dataset.load_object("pliers", 0).mesh
    pliers = cr.Mesh(loaded.vertices, loaded.faces, validate=False)  # nothing cached on it yet
    first = cr.mesh_spectrum(pliers, 30, mass_kind="barycentric")
    moved = cr.mesh_spectrum(_turned(pliers, 2.0), 20, mass_kind="barycentric")
    cache = cr.spectrum_cache()
    assert (cache.hits, cache.misses) == (1, 1)
    assert np.array_equal(moved.evecs, first.evecs[:, :20])  # the same entry, truncated
    bent = dataset.load_object("pliers", 2).mesh
    cr.mesh_spectrum(
        cr.Mesh(bent.vertices, bent.faces, validate=False), 20, mass_kind="barycentric"
    )
    assert cache.misses == 2
    # More pairs than cached is a miss, and options are part of the key.
    cr.mesh_spectrum(_turned(pliers, 1.0), 40, mass_kind="barycentric")
    cr.mesh_spectrum(_turned(pliers, 1.0), 20, mass_kind="voronoi")
    assert cache.misses == 4
    cr.configure_spectrum_cache()


def test_cache_is_bounded_and_survives_on_disk(tmp_path):
    cache = SpectrumCache(maxsize=1, directory=tmp_path)
    meshes = [dataset.load_object("pliers", c).mesh for c in (0, 1)]
    specs = [cr.mesh_spectrum(m, 12, cache=False) for m in meshes]
    keys = [intrinsic_key(m, "x") for m in meshes]
    for key, spec in zip(keys, specs, strict=True):
        cache.put(key, spec)
    assert len(cache) == 1 and len(list(tmp_path.glob("*.npz"))) == 2
    fresh = SpectrumCache(maxsize=2, directory=tmp_path)
    back = fresh.get(keys[0], 12)
    assert back is not None and np.array_equal(back.evecs, specs[0].evecs)
    assert (back.stiffness != specs[0].stiffness).nnz == 0
    (tmp_path / f"{keys[1]}.npz").write_bytes(b"not a zip file")
    assert fresh.get(keys[1], 12) is None  # damaged file: a miss, not an error
    with pytest.raises(cr.InvalidOptionError):
        SpectrumCache(maxsize=0)


def test_benchmark_timing_can_bypass_the_cache():
    cr.configure_spectrum_cache()
    loaded = dataset.load_object("pliers", 0).mesh
    cr.mesh_spectrum(cr.Mesh(loaded.vertices, loaded.faces, validate=False), 10, cache=False)
    assert len(cr.spectrum_cache()) == 0


def test_source_side_of_the_problem_is_reused_and_changes_nothing():
    # A grasp model's source meets every trial's target: its descriptors and operators are
    # computed once per surface and options. A reused side must give the cold run's map.
    from correspondence import pipeline

    cr.configure_spectrum_cache()
    pipeline._SOURCE_SIDES.clear()
    src0, tgt0 = (dataset.load_object("pliers", c).mesh for c in (0, 2))
    source = cr.Mesh(src0.vertices, src0.faces, validate=False)
    target = cr.Mesh(tgt0.vertices, tgt0.faces, validate=False)
    cold = cr.match(source, target, n_eig=40, k_opt=(20,), n_subsample=0)
    assert len(pipeline._SOURCE_SIDES) == 1
    side = next(iter(pipeline._SOURCE_SIDES.values()))
    again = cr.Mesh(src0.vertices, src0.faces, validate=False)  # a new object, nothing on it
    warm = cr.match(again, cr.Mesh(tgt0.vertices, tgt0.faces, validate=False), n_eig=40,
                    k_opt=(20,), n_subsample=0)  # fmt: skip
    assert np.array_equal(warm.target_to_source, cold.target_to_source)
    assert np.array_equal(warm.fmap, cold.fmap)
    # A moved and scaled copy is found by its intrinsic geometry.
    moved = _turned(source, 2.0)
    cr.match(moved, target, n_eig=40, k_opt=(20,), n_subsample=0)
    assert len(pipeline._SOURCE_SIDES) == 1
    assert next(moved.cache[k] for k in moved.cache if "fm_source_side" in k) is side
    # Other descriptor options are another entry.
    cr.match(moved, target, n_eig=40, k_opt=(20,), n_subsample=0, n_wks=30)
    assert len(pipeline._SOURCE_SIDES) == 2
    cr.configure_spectrum_cache()


def test_intrinsic_laplacian_has_no_negative_weights_and_keeps_the_orientation_term():
    # A sphere whose vertices slid along it: obtuse triangles give the cotangent Laplacian
    # negative edge weights; the intrinsic Delaunay one has none, and both keep the spectrum
    # of the unit-area sphere (λ1 = λ2 = λ3 = 8π). The faces stay oriented, so unlike the
    # tufted Laplacian of a non-manifold mesh it does not switch off the orientation term.
    import trimesh

    from correspondence.laplacian import robust_operators

    sphere = trimesh.creation.icosphere(3)
    rng = np.random.default_rng(0)
    V = sphere.vertices + 0.04 * rng.standard_normal(sphere.vertices.shape)
    V /= np.linalg.norm(V, axis=1, keepdims=True)
    mesh = cr.Mesh(V, sphere.faces, validate=False)

    def largest_off_diagonal(W: sp.spmatrix) -> float:
        W = sp.lil_matrix(W)
        W.setdiag(0)
        return float(W.tocsr().max())  # the stiffness is -w on edges: > 0 is a negative weight

    assert largest_off_diagonal(cotangent_stiffness(mesh.vertices, mesh.faces)) > 0
    assert largest_off_diagonal(robust_operators(mesh.vertices, mesh.faces)[0]) <= 1e-12
    for operator in ("cotan", "intrinsic"):
        spec = cr.mesh_spectrum(mesh, 4, operator=operator, cache=False)
        assert not spec.robust
        np.testing.assert_allclose(spec.evals[1:4], 8 * np.pi, rtol=0.03)
    with pytest.raises(cr.InvalidOptionError, match="laplacian"):
        cr.match(mesh, mesh, laplacian="tufted")
