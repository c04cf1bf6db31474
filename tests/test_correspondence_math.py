"""Mathematical invariants of the correspondence core: operators, spectra, descriptors, energy."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

import correspondence as cr
from correspondence.descriptors import normalize_descriptors
from correspondence.fmap import (
    FMapWeights,
    _coefficients,
    _face_gradients,
    _QuadraticEnergy,
    build_problem,
    fmap_energy,
    solve_fmap,
)
from correspondence.metrics import bijectivity, coverage, geodesic_error, region_iou
from correspondence.pipeline import FMOptions
from correspondence.pointwise import (
    nearest_both_ways,
    nearest_neighbors,
    pointwise_to_fmap,
    voxel_sample,
)


def _bumpy_capsule(count: int = 24) -> cr.Mesh:
    """A capsule with asymmetric bumps: no intrinsic symmetry, simple spectrum."""
    tm = trimesh.creation.capsule(height=2.0, radius=0.3, count=[count, count])
    v = tm.vertices.copy()
    normals = tm.vertex_normals
    for c, h in [((0.3, 0, 0.6), 0.15), ((0, 0.3, -0.4), 0.1), ((-0.3, 0, 0.0), 0.12)]:
        d = np.linalg.norm(v - np.array(c), axis=1)
        v += normals * (h * np.exp(-((d / 0.25) ** 2)))[:, None]
    return cr.Mesh(v, tm.faces, "bumpy")


@pytest.fixture(scope="module")
def bumpy() -> cr.Mesh:
    return _bumpy_capsule()


@pytest.fixture(scope="module")
def sphere() -> cr.Mesh:
    tm = trimesh.creation.icosphere(subdivisions=3, radius=0.5)
    # A tiny radial jitter splits the exact icosahedral multiplicities, which single-vector
    # Lanczos may otherwise resolve incompletely.
    radial = 1.0 + 1e-3 * np.random.default_rng(0).standard_normal(len(tm.vertices))
    return cr.Mesh(tm.vertices * radial[:, None], tm.faces, "sphere")


def _random_rotation(rng: np.random.Generator) -> np.ndarray:
    q, r = np.linalg.qr(rng.standard_normal((3, 3)))
    q *= np.sign(np.diag(r))
    if np.linalg.det(q) < 0:
        q[:, 0] *= -1
    return q


def test_stiffness_annihilates_constants_and_is_symmetric_psd(bumpy: cr.Mesh) -> None:
    W = cr.cotangent_stiffness(bumpy.vertices, bumpy.faces)
    ones = np.ones(bumpy.n_vertices)
    assert np.abs(W @ ones).max() < 1e-10
    assert abs(W - W.T).max() < 1e-12
    x = np.random.default_rng(0).standard_normal(bumpy.n_vertices)
    assert x @ (W @ x) > 0
    # Dirichlet energy of a linear function equals |a|² · area on a closed surface? No: on a
    # surface it is ∫|∇_S f|² = Σ_faces A_f |P_f a|², which the cotangent formula reproduces.
    a = np.array([0.2, -0.5, 0.7])
    f = bumpy.vertices @ a
    grad, unit, area = _face_gradients(bumpy.vertices, bumpy.faces, f[:, None])
    projected = a[None, :] - (unit @ a)[:, None] * unit
    assert np.abs(grad[:, :, 0] - projected).max() < 1e-10
    assert f @ (W @ f) == pytest.approx(np.sum(area * np.sum(projected**2, axis=1)), rel=1e-10)


@pytest.mark.parametrize("kind", ["voronoi", "barycentric"])
def test_mass_sums_to_area_and_is_positive(bumpy: cr.Mesh, kind: str) -> None:
    mass = cr.lumped_mass(bumpy.vertices, bumpy.faces, kind)
    assert mass.sum() == pytest.approx(bumpy.area, rel=1e-12)
    assert (mass > 0).all()


def test_unknown_mass_kind_lists_choices(bumpy: cr.Mesh) -> None:
    with pytest.raises(cr.InvalidOptionError, match="voronoi"):
        cr.lumped_mass(bumpy.vertices, bumpy.faces, "cotan")


def test_eigenvectors_are_mass_orthonormal_and_sphere_spectrum_is_right(sphere: cr.Mesh) -> None:
    spec = cr.mesh_spectrum(sphere, 16)
    gram = spec.evecs.T @ (spec.mass[:, None] * spec.evecs)
    assert np.abs(gram - np.eye(16)).max() < 1e-8
    assert spec.mass.sum() == pytest.approx(1.0)
    assert abs(spec.evals[0]) < 1e-8
    # Unit-area sphere: λ_l = l(l+1) · 4π / area(=1), multiplicities 1, 3, 5, 7.
    expected = np.repeat([0, 2, 6, 12], [1, 3, 5, 7]) * 4 * np.pi
    assert np.allclose(spec.evals[1:], expected[1:], rtol=0.04)
    # Residual of the generalised problem W φ = λ M φ.
    resid = spec.stiffness @ spec.evecs - spec.mass[:, None] * spec.evecs * spec.evals
    assert np.abs(resid).max() < 1e-6 * spec.evals.max()


def test_spectrum_is_cached_per_mesh(bumpy: cr.Mesh) -> None:
    a = cr.mesh_spectrum(bumpy, 30)
    b = cr.mesh_spectrum(bumpy, 20)  # a prefix of the cached one, not a recomputation
    assert np.array_equal(a.evecs[:, :20], b.evecs)
    assert any(k.startswith("spectrum") for k in bumpy.cache)


def test_wks_and_hks_invariant_to_rigid_motion_and_vertex_order(bumpy: cr.Mesh) -> None:
    rng = np.random.default_rng(3)
    perm = rng.permutation(bumpy.n_vertices)
    R = _random_rotation(rng)
    moved = bumpy.copy_with(bumpy.vertices @ R.T + rng.standard_normal(3)).permuted(perm)
    s0, s1 = cr.mesh_spectrum(bumpy, 40), cr.mesh_spectrum(moved, 40)
    w0, w1 = cr.wks(s0.evals, s0.evecs, 50), cr.wks(s1.evals, s1.evecs, 50)
    assert np.abs(w1 - w0[perm]).max() < 1e-6 * np.abs(w0).max()
    h0, h1 = cr.hks(s0.evals, s0.evecs, 16), cr.hks(s1.evals, s1.evecs, 16)
    assert np.abs(h1 - h0[perm]).max() < 1e-6 * np.abs(h0).max()
    # And they discriminate: two far-apart vertices have different signatures.
    assert np.linalg.norm(w0[0] - w0[len(w0) // 2]) > 1e-3 * np.linalg.norm(w0[0])


def _small_problem(bumpy: cr.Mesh, k_s: int = 8, k_t: int = 7):
    target = bumpy.copy_with(bumpy.vertices * np.array([1.0, 1.1, 0.95]))
    ss, st = cr.mesh_spectrum(bumpy, 12), cr.mesh_spectrum(target, 12)
    ds = normalize_descriptors(cr.wks(ss.evals, ss.evecs, 10), ss.mass)
    dt = normalize_descriptors(cr.wks(st.evals, st.evecs, 10), st.mass)
    return build_problem(
        evals_s=ss.evals,
        evecs_s=ss.evecs,
        mass_s=ss.mass,
        evals_t=st.evals,
        evecs_t=st.evecs,
        mass_t=st.mass,
        descr_s=ds,
        descr_t=dt,
        k_s=k_s,
        k_t=k_t,
        op_step=3,
        geometry_s=(bumpy.vertices / np.sqrt(bumpy.area), bumpy.faces),
        geometry_t=(target.vertices / np.sqrt(target.area), target.faces),
    )


def test_assembled_energy_equals_the_term_by_term_one(bumpy: cr.Mesh) -> None:
    """The dense Hessian of the quadratic terms gives every term's energy and gradient, on a
    rectangular map and with each term alone (a wrong Kronecker layout shows in one of them)."""
    problem = _small_problem(bumpy)
    rng = np.random.default_rng(1)
    for weights in (
        FMapWeights(),
        FMapWeights(1, 0, 0, 0, 0),
        FMapWeights(0, 1, 0, 0, 0),
        FMapWeights(0, 0, 1, 0, 0),
        FMapWeights(0, 0, 0, 1, 0),
        FMapWeights(0, 0, 0, 0, 1),
    ):
        coef = _coefficients(problem, weights)
        assembled = _QuadraticEnergy(problem, coef)
        for _ in range(3):
            C = rng.standard_normal((7, 8))
            e0, g0 = fmap_energy(C, problem, coef)
            e1, g1 = assembled(C.ravel())
            assert abs(e1 - e0) <= 1e-12 * abs(e0)
            assert np.abs(g1 - g0.ravel()).max() <= 1e-12 * np.abs(g0).max()


def test_assembled_energy_on_random_operators() -> None:
    """Non-symmetric operators of every kind, rectangular, and without orientation operators:
    the shape's own operators are (anti)symmetric enough to hide a transposed Gram term."""
    from correspondence.fmap import FMapProblem

    rng = np.random.default_rng(2)
    k_t, k_s, p, q = 4, 6, 9, 3
    for r in (2, 0):
        problem = FMapProblem(
            rng.standard_normal((k_s, p)),
            rng.standard_normal((k_t, p)),
            rng.random((k_t, k_s)),
            rng.standard_normal((q, k_s, k_s)),
            rng.standard_normal((q, k_t, k_t)),
            rng.standard_normal((r, k_s, k_s)),
            rng.standard_normal((r, k_t, k_t)),
        )
        coef = np.array([0.7, 1.3, 0.4, 2.1, 0.9])
        assembled = _QuadraticEnergy(problem, coef)
        C = rng.standard_normal((k_t, k_s))
        e0, g0 = fmap_energy(C, problem, coef)
        e1, g1 = assembled(C.ravel())
        assert abs(e1 - e0) <= 1e-12 * abs(e0)
        assert np.abs(g1 - g0.ravel()).max() <= 1e-12 * np.abs(g0).max()


def test_both_energy_forms_reach_the_same_minimum(bumpy: cr.Mesh, monkeypatch) -> None:
    problem = _small_problem(bumpy, k_s=8, k_t=8)
    coef = _coefficients(problem, FMapWeights())
    dense = solve_fmap(problem, max_iter=500)
    monkeypatch.setattr("correspondence.fmap.DENSE_MAX", 0)
    termwise = solve_fmap(problem, max_iter=500)
    e_dense = fmap_energy(dense, problem, coef)[0]
    e_term = fmap_energy(termwise, problem, coef)[0]
    assert abs(e_dense - e_term) <= 1e-6 * e_term
    # The minimum is flat along some directions, so the two stop a little apart.
    assert np.linalg.norm(dense - termwise) < 1e-2 * np.linalg.norm(termwise)


def test_energy_gradient_matches_finite_differences(bumpy: cr.Mesh) -> None:
    rng = np.random.default_rng(0)
    problem = _small_problem(bumpy)
    coef = _coefficients(problem, FMapWeights())
    C = rng.standard_normal((7, 8)) * 0.3
    e0, g = fmap_energy(C, problem, coef)
    num = np.zeros_like(C)
    h = 1e-6
    for i in range(7):
        for j in range(8):
            d = np.zeros_like(C)
            d[i, j] = h
            num[i, j] = (
                fmap_energy(C + d, problem, coef)[0] - fmap_energy(C - d, problem, coef)[0]
            ) / (2 * h)
    assert np.abs(num - g).max() < 1e-5 * max(1.0, np.abs(g).max())
    assert e0 > 0


def test_orientation_term_separates_a_reflection_from_the_identity(bumpy: cr.Mesh) -> None:
    """The mirrored copy matched by the identity map has a reversed orientation."""
    mirrored = cr.Mesh(bumpy.vertices * np.array([-1.0, 1.0, 1.0]), bumpy.faces[:, ::-1])
    ss, st = cr.mesh_spectrum(bumpy, 15), cr.mesh_spectrum(mirrored, 15)
    ds = normalize_descriptors(cr.wks(ss.evals, ss.evecs, 20), ss.mass)
    dt = normalize_descriptors(cr.wks(st.evals, st.evecs, 20), st.mass)
    C = pointwise_to_fmap(np.arange(bumpy.n_vertices), ss.evecs, st.evecs, st.mass, 15, 15)
    energies = {}
    for orientation in ("preserving", "reversing"):
        problem = build_problem(
            evals_s=ss.evals,
            evecs_s=ss.evecs,
            mass_s=ss.mass,
            evals_t=st.evals,
            evecs_t=st.evecs,
            mass_t=st.mass,
            descr_s=ds,
            descr_t=dt,
            k_s=15,
            k_t=15,
            op_step=4,
            orientation=orientation,
            geometry_s=(bumpy.vertices, bumpy.faces),
            geometry_t=(mirrored.vertices, mirrored.faces),
        )
        resid = C[None] @ problem.O_s - problem.O_t @ C[None]
        energies[orientation] = float(np.sum(resid**2) / np.sum(problem.O_s**2))
    assert energies["reversing"] < 1e-3
    assert energies["preserving"] > 1.0


def test_nearest_neighbors_gemm_matches_brute_force() -> None:
    rng = np.random.default_rng(0)
    db = rng.standard_normal((2500, 20))
    q = rng.standard_normal((1300, 20))
    brute = np.argmin(((q[:, None, :] - db[None]) ** 2).sum(-1), axis=1)
    got = nearest_neighbors(q, db)
    assert (got == brute).mean() > 0.999  # float32 may swap exact near-ties
    low = nearest_neighbors(q[:, :3], db[:, :3])
    assert np.array_equal(low, np.argmin(((q[:, None, :3] - db[None, :, :3]) ** 2).sum(-1), 1))


def test_nearest_both_ways_matches_two_brute_force_searches() -> None:
    # A non-square map between bases of 12 and 9 functions, query and database of different
    # sizes spanning several GEMM blocks: one product must give both directions' matches.
    rng = np.random.default_rng(1)
    phi_a, phi_b = rng.standard_normal((700, 12)), rng.standard_normal((530, 9))
    C = rng.standard_normal((12, 9))
    mapped = phi_a @ C
    forward, backward = nearest_both_ways(mapped, phi_b, phi_a)
    brute_f = np.argmin(((mapped[:, None] - phi_b[None]) ** 2).sum(-1), axis=1)
    carried = phi_b @ C.T
    brute_b = np.argmin(((carried[:, None] - phi_a[None]) ** 2).sum(-1), axis=1)
    assert (forward == brute_f).mean() > 0.998  # float32 may swap exact near-ties
    assert (backward == brute_b).mean() > 0.998
    assert (backward != brute_b).sum() <= 1


def test_voxel_sample_is_spread_and_deterministic(bumpy: cr.Mesh) -> None:
    a = voxel_sample(bumpy.vertices, 300)
    assert np.array_equal(a, voxel_sample(bumpy.vertices, 300))
    assert 200 < len(a) < 400 and len(np.unique(a)) == len(a)
    # Every vertex has a sample within a few voxel edges.
    d = np.linalg.norm(bumpy.vertices[:, None] - bumpy.vertices[a][None], axis=2).min(1)
    assert d.max() < 3 * np.sqrt(bumpy.area / 300)


def test_metrics_on_exact_and_wrong_maps(bumpy: cr.Mesh) -> None:
    n = bumpy.n_vertices
    ident = np.arange(n)
    assert geodesic_error(bumpy, ident, ident) == 0.0
    shifted = np.roll(ident, 1)
    err = geodesic_error(bumpy, shifted, ident)
    assert 0 < err < 0.2
    region = np.flatnonzero(bumpy.vertices[:, 2] > 0.5)
    assert region_iou(ident, region, region) == 1.0
    flipped = nearest_neighbors(bumpy.vertices * [1, 1, -1], bumpy.vertices)
    assert region_iou(flipped, region, region) < 0.1
    assert coverage(ident, n) == 1.0 and coverage(np.zeros(n, int), n) == 1 / n
    assert bijectivity(ident, ident) == 1.0


def test_laplacian_commutativity_is_zero_for_an_isometry_and_grows_with_mixing(
    bumpy: cr.Mesh,
) -> None:
    from correspondence.laplacian import mesh_spectrum
    from correspondence.pipeline import laplacian_commutativity

    spec = mesh_spectrum(bumpy, 30)
    k = 20
    assert laplacian_commutativity(np.eye(k), spec.evals, spec.evals) == pytest.approx(0, abs=1e-12)
    rng = np.random.default_rng(0)
    Q, _ = np.linalg.qr(rng.normal(size=(k, k)))
    # Mixing far-apart frequencies costs more than mixing neighbours.
    near = np.eye(k)
    near[[5, 6]] = near[[6, 5]]
    far = np.eye(k)
    far[[1, 19]] = far[[19, 1]]
    scores = [laplacian_commutativity(C, spec.evals, spec.evals) for C in (near, far, Q)]
    assert 0 < scores[0] < scores[1]
    assert scores[2] > scores[0]


def test_several_optimisation_starts_report_their_choice(bumpy: cr.Mesh) -> None:
    perm = np.random.default_rng(3).permutation(bumpy.n_vertices)
    res = cr.match(bumpy, bumpy.permuted(perm), k_opt=(10, 20), n_eig=40, extrinsic_start="off")
    assert res.info is not None and res.info["start_choice"] in (10, 20)
    assert len(res.info["start_scores"]) == 2
    assert np.mean(res.target_to_source == perm) > 0.9
    one = cr.match(bumpy, bumpy.permuted(perm), k_opt=20, n_eig=40, extrinsic_start="off")
    assert one.info is not None and one.info["start_choice"] == 20
    with pytest.raises(cr.InvalidOptionError, match="k_opt"):
        cr.match(bumpy, bumpy, k_opt=(1, 20))
    with pytest.raises(cr.InvalidOptionError, match="k_opt"):
        cr.match(bumpy, bumpy, k_opt=())


def test_nearest_point_start_joins_the_starts_when_both_meshes_share_a_frame(
    bumpy: cr.Mesh,
) -> None:
    assert FMOptions().starts == (30,) and FMOptions().nearest_start == "given"
    assert FMOptions(symmetry="off").starts == (20, 30)
    assert FMOptions(symmetry="off", extrinsic_start="registered").starts == (30,)
    with pytest.raises(cr.InvalidOptionError, match="extrinsic_start"):
        FMOptions(extrinsic_start=True)
    assert FMOptions(extrinsic_start="off").starts == (20, 30)
    assert FMOptions(k_opt=(10, 20)).starts == (10, 20)
    perm = np.random.default_rng(7).permutation(bumpy.n_vertices)
    target = bumpy.permuted(perm)
    res = cr.match(bumpy, target, n_eig=40, agree_gap=0.0)
    assert res.info["start_choice"] in (30, "nearest")
    assert len(res.info["start_scores"]) == res.info["starts_refined"] == 2
    assert np.array_equal(res.target_to_source, perm)
    off = cr.match(bumpy, target, n_eig=40, symmetry="off")
    assert off.info["start_choice"] in (20, 30) and len(off.info["start_scores"]) == 2


def test_registered_nearest_point_start_sees_through_a_rigid_move(bumpy: cr.Mesh) -> None:
    from correspondence.laplacian import mesh_spectrum
    from correspondence.pipeline import _nearest_point_start

    perm = np.random.default_rng(8).permutation(bumpy.n_vertices)
    turn = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    shuffled = bumpy.permuted(perm)
    moved = shuffled.copy_with(shuffled.vertices @ turn.T + [0.3, 0, 0])
    spec_s, spec_t = mesh_spectrum(bumpy, 30), mesh_spectrum(moved, 30)
    exact = pointwise_to_fmap(perm, spec_s.evecs, spec_t.evecs, spec_t.mass, 20, 20)

    def gap(frame: str) -> float:
        C = _nearest_point_start(bumpy, moved, spec_s, spec_t, 20, frame)
        return float(np.linalg.norm(C - exact) / np.linalg.norm(exact))

    assert gap("registered") < 0.05 < 0.5 < gap("given")
    res = cr.match(bumpy, moved, n_eig=40, symmetry="off", extrinsic_start="registered")
    assert len(res.info["start_scores"]) == 2
    assert np.mean(res.target_to_source == perm) > 0.99


def test_starts_that_agree_after_the_probes_are_refined_once(bumpy: cr.Mesh) -> None:
    # A shuffled copy: both starts' probed maps are the identity up to rounding, so the
    # default refines one of them; with agree_gap=0 both are refined, to the same result.
    perm = np.random.default_rng(5).permutation(bumpy.n_vertices)
    target = bumpy.permuted(perm)
    kw = dict(k_opt=(10, 20), n_eig=40, symmetry="extrinsic", extrinsic_start="off")
    once = cr.match(bumpy, target, **kw)
    both = cr.match(bumpy, target, **kw, agree_gap=0.0)
    assert once.info["start_gap"] == both.info["start_gap"] < 0.15
    assert (once.info["starts_refined"], both.info["starts_refined"]) == (1, 2)
    assert np.array_equal(once.target_to_source, perm)
    assert np.array_equal(both.target_to_source, perm)
    # Without probes the starts keep their own sizes and are not compared.
    off = cr.match(bumpy, target, k_opt=(10, 20), n_eig=40, symmetry="off")
    assert off.info["start_gap"] == float("inf")
    with pytest.raises(cr.InvalidOptionError, match="agree_gap"):
        cr.match(bumpy, target, agree_gap=-1.0)


def test_polish_cuts_the_grown_map_and_grows_it_back_on_every_vertex(bumpy: cr.Mesh) -> None:
    from correspondence.laplacian import mesh_spectrum
    from correspondence.refine import polish_bijective, polish_sizes

    assert polish_sizes(70, 100, 3) == [70, 85, 100]
    assert polish_sizes(70, 100, 1) == [100] and polish_sizes(70, 100, 0) == []
    assert polish_sizes(100, 100, 2) == [100, 100]
    perm = np.random.default_rng(9).permutation(bumpy.n_vertices)
    target = bumpy.permuted(perm)
    spec_s, spec_t = mesh_spectrum(bumpy, 40), mesh_spectrum(target, 40)
    # A 34-function map of the true correspondence, blurred: the polish cuts it to 28
    # functions and grows it to 40 on every vertex, ending exact and at full size.
    exact = pointwise_to_fmap(perm, spec_s.evecs, spec_t.evecs, spec_t.mass, 34, 34)
    noisy = exact + 0.02 * np.random.default_rng(1).standard_normal(exact.shape)
    out = polish_bijective(noisy, spec_s, spec_t, n_iter=3, k_from=28, k_final=40)
    assert out.C_ts.shape == (40, 40)
    assert np.array_equal(out.target_to_source, perm)
    assert np.array_equal(perm[out.source_to_target], np.arange(bumpy.n_vertices))
    res = cr.match(bumpy, target, n_eig=40)
    assert res.fmap.shape == (40, 40) and np.array_equal(res.target_to_source, perm)
    assert cr.match(bumpy, target, n_eig=40, n_full=0).fmap.shape == (40, 40)
    for bad in (0.0, 1.2, float("nan")):
        with pytest.raises(cr.InvalidOptionError, match="polish_from"):
            FMOptions(polish_from=bad)
    with pytest.raises(cr.InvalidOptionError, match="n_full"):
        FMOptions(n_full=-1)
