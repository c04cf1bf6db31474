"""Peer functional-map runners for the correspondence benchmark: pyFM and geomfum.

Both peers run the same pipeline, pyFM's documented one as the issue configures it ("pyFM here is
pyfmaps 1.3.1: WKS 50, k 100, orientation term, ZoomOut to 100"):

* both meshes centred and scaled to unit area (pyFM's ``area_normalize=True, center=True``);
* cotangent Laplacian with lumped (one third of the incident areas) mass, 100 eigenpairs per mesh
  (ARPACK shift-invert, sigma -0.01, in both libraries);
* 50 WKS descriptors from the 100 eigenpairs (energies and sigma set automatically the same way in
  both), each L2-normalised with the mass matrix;
* a K = 30 functional map from descriptor preservation (w 1), resolvent Laplacian commutativity
  (w 0.1), descriptor commutativity (w 1) and orientation preservation (w 1), with pyFM 1.3.1's
  term normalisation, by L-BFGS-B (factr 1e7, pgtol 1e-5) from pyFM's initial map;
* ZoomOut 30 → 100 in 14 steps of 5, then the point-to-point map target → source by nearest
  neighbours of the spectral embeddings.

Each runner takes raw vertex and face arrays (no cached spectra), limits every thread pool (BLAS
and OpenMP) to one thread, as our own library runs, and times from mesh construction to the
point-to-point map, so both eigen-solves are inside the time.

``python benchmarks/_peers.py`` runs both on one shuffled teddy pair as a smoke test.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np
from threadpoolctl import threadpool_limits

N_EIG = 100  # eigenpairs per mesh ("k 100")
N_WKS = 50  # WKS energies ("WKS 50")
K_FIT = 30  # size of the optimised map (the benchmark's K)
ZO_STEP = 5  # ZoomOut step (the benchmark's)
ZO_NIT = (N_EIG - K_FIT) // ZO_STEP  # 14 steps: 30 → 100 ("ZoomOut to 100")
W_DESCR, W_LAP, W_DCOMM, W_ORIENT = 1.0, 1e-1, 1.0, 1.0  # the benchmark's weights
RESOLVENT_GAMMA = 0.5  # pyFM fit()'s default
LBFGS_FACTR, LBFGS_PGTOL = 1e7, 1e-5  # pyFM fit()'s defaults


def run_pyfm(
    src_vertices: np.ndarray,
    src_faces: np.ndarray,
    tgt_vertices: np.ndarray,
    tgt_faces: np.ndarray,
) -> tuple[np.ndarray, float]:
    """pyFM (pyfmaps 1.3.1) documented pipeline; returns ``(target_to_source, seconds)``.

    Settings (as ``run_pyfm`` in benchmarks/correspondence.py, with the issue's WKS 50, k 100,
    ZoomOut to 100):

    * ``TriMesh(..., area_normalize=True, center=True)``: unit area, centred (benchmark's).
    * ``preprocess(n_descr=50, descr_type="WKS", subsample_step=1, k_process=100, k_descr=100)``:
      100 eigenpairs per mesh (pyFM 1.3.1 names this ``k_process``; ``k_descr`` must be lowered
      from its default 128 too, else ``preprocess`` raises ``k_process`` to 128) and 50 WKS
      energies over those 100 eigenpairs, every column kept, L2-normalised (pyFM's only option
      in ``preprocess``). The benchmark had the default 100 energies with ``subsample_step=2``,
      also 50 columns, but with sigma set for 100 energies; "WKS 50" is read as 50 energies.
    * ``fit(K=30, w_descr=1, w_lap=0.1, w_dcomm=1, w_orient=1)``: benchmark's K and weights,
      the orientation term orientation-preserving; everything else at pyFM's defaults: resolvent
      Laplacian mask (gamma 0.5), ``normalize_weights=True`` (the weights divided by their sum,
      each term divided by its scale at a reference map, see :func:`_pyfm_taus`), zero initial
      map with the constant coefficient fixed, L-BFGS-B with factr 1e7, pgtol 1e-5.
    * ``zoomout_refine(nit=14, step=5)``: benchmark's step 5, 14 steps so that 30 + 14 * 5 = 100
      (the benchmark's nit 16 would need 110 eigenpairs); no subsampling.
    * ``get_p2p(fm_zo)``: nearest neighbours of the spectral embeddings (not the adjoint),
      target → source.

    The clock starts before the ``TriMesh`` construction and stops after ``get_p2p``; all of it
    runs under ``threadpool_limits(1)``.
    """
    from pyFM.functional import FunctionalMapping
    from pyFM.mesh import TriMesh

    with threadpool_limits(1):
        t0 = time.perf_counter()
        mesh1 = TriMesh(
            np.array(src_vertices, dtype=np.float64),
            np.array(src_faces),
            area_normalize=True,
            center=True,
        )
        mesh2 = TriMesh(
            np.array(tgt_vertices, dtype=np.float64),
            np.array(tgt_faces),
            area_normalize=True,
            center=True,
        )
        model = FunctionalMapping(mesh1, mesh2)
        model.preprocess(
            n_descr=N_WKS,
            descr_type="WKS",
            subsample_step=1,
            k_process=N_EIG,
            k_descr=N_EIG,
            verbose=False,
        )
        model.fit(
            K=K_FIT,
            w_descr=W_DESCR,
            w_lap=W_LAP,
            w_dcomm=W_DCOMM,
            w_orient=W_ORIENT,
            verbose=False,
        )
        fm_zo = model.zoomout_refine(nit=ZO_NIT, step=ZO_STEP, verbose=False)
        p2p_21 = model.get_p2p(fm_zo)
        seconds = time.perf_counter() - t0
    return np.asarray(p2p_21, dtype=np.int64), seconds


def _unit_area_centred(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """pyFM's ``area_normalize=True, center=True``: scale to unit area, then centre the
    vertex-area-weighted centroid at the origin."""
    v = np.array(vertices, dtype=np.float64)
    f = np.asarray(faces)
    face_areas = 0.5 * np.linalg.norm(
        np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]]), axis=1
    )
    v /= np.sqrt(face_areas.sum())
    vertex_areas = np.bincount(f.ravel(), np.repeat(face_areas, 3), minlength=len(v))
    return v - np.average(v, axis=0, weights=vertex_areas)


def _effective_p(*sdescrs: np.ndarray) -> float:
    """pyFM's ``effective_p``: ``(tr G)^2 / ||G||_F^2``, ``G`` the Gram matrix of the projected
    descriptors without the constant mode, averaged over the two shapes."""
    values = []
    for s in sdescrs:  # (p, k)
        f = s[:, 1:].T
        gram = f.T @ f
        denom = float(np.sum(np.square(gram)))
        values.append(float(np.trace(gram)) ** 2 / denom if denom > 0 else 1.0)
    return float(np.mean(values))


def _oplist_tau(opers_a: np.ndarray, opers_b: np.ndarray, skew: bool, scale: float) -> float:
    """pyFM's ``_oplist_trace`` turned into a normaliser (1 for a degenerate term)."""
    k1, k2 = opers_a.shape[-1], opers_b.shape[-1]
    positive = k2 * float(np.sum(np.square(opers_a))) + k1 * float(np.sum(np.square(opers_b)))
    total = positive
    if not skew:
        tr_a = np.trace(opers_a, axis1=-2, axis2=-1)
        tr_b = np.trace(opers_b, axis1=-2, axis2=-1)
        total -= 2 * float(np.sum(tr_a * tr_b))
    total = max(total, 0.0)
    if total <= 1e-12 * positive:
        return 1.0
    return total * scale


def _pyfm_taus(
    sdescr_a: np.ndarray,
    sdescr_b: np.ndarray,
    lap_mask: np.ndarray,
    mult_a: np.ndarray,
    mult_b: np.ndarray,
    orient_a: np.ndarray,
    orient_b: np.ndarray,
) -> tuple[float, float, float, float]:
    """pyFM 1.3.1's term normalisers (``pyFM.optimize.weights.canonical_taus``), on geomfum's
    arrays: projected descriptors ``(p, k)``, mask ``(k2, k1)``, operators ``(p, k, k)``.

    Each is the term's typical size, so that a weight of 1 makes terms comparable:
    ``descr = m ||A[1:]||^2 / k1 / p_eff``, ``lap = m sum(mask) / (k1 k2)``,
    ``dcomm = m / (k1 k2) * sum_i(k2 ||M1_i||^2 + k1 ||M2_i||^2 - 2 tr M1_i tr M2_i) / p_eff``,
    ``orient = m / (k1 k2) * sum_i(k2 ||W1_i||^2 + k1 ||W2_i||^2) / p_eff``, ``m = min(k1, k2)``.
    """
    k1, k2 = sdescr_a.shape[-1], sdescr_b.shape[-1]
    m = min(k1, k2)
    p_eff = max(_effective_p(sdescr_a, sdescr_b), 1e-12)
    tau_descr = m * float(np.sum(np.square(sdescr_a[:, 1:]))) / k1 / p_eff
    tau_lap = m * float(np.sum(lap_mask)) / (k1 * k2)
    op_scale = m / (k1 * k2) / p_eff
    tau_dcomm = _oplist_tau(mult_a, mult_b, skew=False, scale=op_scale)
    tau_orient = _oplist_tau(orient_a, orient_b, skew=True, scale=op_scale)
    return tuple(t if t > 0 else 1.0 for t in (tau_descr, tau_lap, tau_dcomm, tau_orient))


def run_geomfum(
    src_vertices: np.ndarray,
    src_faces: np.ndarray,
    tgt_vertices: np.ndarray,
    tgt_faces: np.ndarray,
) -> tuple[np.ndarray, float]:
    """geomfum 1.0.0 with pyFM's pipeline and term weights; returns ``(target_to_source, s)``.

    Settings, each chosen to match :func:`run_pyfm` term for term:

    * Meshes: ``geomfum.shape.TriangleMesh`` on vertices scaled to unit area and centred, as
      pyFM's ``area_normalize=True, center=True`` (geomfum has no such option).
    * Laplacian: geomfum's internal ``LaplacianFinder`` (cotangent weights, lumped diagonal mass
      of one third of the incident face areas, pyFM's discretisation). geomfum's default is the
      ``robust`` (tufted, mollified) Laplacian whenever robust_laplacian is installed, so it is
      passed explicitly. 100 eigenpairs per mesh from ``LaplacianSpectrumFinder`` (``ScipyEigsh``,
      sigma -0.01, as pyFM).
    * Descriptors: ``DescriptorPipeline([WaveKernelSignature.from_registry(n_domain=50),
      L2InnerNormalizer()])``: geomfum's default WKS (the ``pyfm`` implementation, with geomfum's
      ``WksDefaultDomain``: sigma 7 (e_max - e_min) / 50, energies 2 sigma inside the log
      spectrum, as pyFM's ``auto_WKS``), over all 100 eigenpairs, scaled, then L2-normalised with
      the mass matrix, as pyFM's ``preprocess``.
    * Energy at K = 30 (``basis.use_k = 30``): ``SpectralDescriptorPreservation``,
      ``LBCommutativityEnforcing``, ``OperatorCommutativityEnforcing.from_multiplication``
      (descriptor commutativity) and ``.from_orientation`` (orientation-preserving, gradients not
      normalised), summed in a ``FactorSum``. The Laplacian term takes the resolvent mask of
      Ren et al. 2019 (gamma 0.5) that pyFM 1.3.1's ``fit`` uses by default, computed with
      geomfum's own ``ForwardFunctionalMap._compute_mask`` on the absolute eigenvalues (pyFM
      takes them absolute too; the first is ~1e-14 and may be negative), not ``from_bases``'
      squared eigenvalue differences.
    * Weights: pyFM's, normalised as pyFM does (``normalize_weights=True``): each of 1, 0.1, 1, 1
      divided by their sum (3.1) and by the term's normaliser from :func:`_pyfm_taus` (pyFM's
      values to 1e-9 relative on teddy). geomfum's factors take raw weights, and raw the
      orientation term dominates (its normaliser is ~2.5e5 against ~1 for the descriptor term
      on teddy at unit area): the K = 30 map then matches 11 % of the shuffled teddy C0 → C2
      target exactly against 62 % with the scaling (ZoomOut recovers both on that easy pair).
    * Optimiser: SciPy L-BFGS-B (``fmin_l_bfgs_b``, factr 1e7, pgtol 1e-5, pyFM's defaults) on
      the ``FactorSum``'s value and gradient, called directly because geomfum's ``ScipyMinimize``
      imports geomstats, which is not installed. The start is pyFM's: zero map with
      ``C[0, 0] = sign(phi_a[0, 0] phi_b[0, 0]) sqrt(area_b / area_a)`` and the first column's
      gradient zeroed, so the constant function stays mapped to the constant function.
    * Refinement: ``ZoomOut(nit=14, step=5)`` 30 → 100 with ``FmFromP2pConverter(
      pseudo_inverse=True)`` (``Phi_b^T M_b Phi_a[p2p]``, pyFM ZoomOut's conversion; geomfum's
      default is a least-squares solve) and the default ``P2pFromFmConverter`` (not adjoint).
    * Point-to-point: default ``P2pFromFmConverter`` on the 100 x 100 map, target → source.
      geomfum's default ``NeighborFinder`` (scikit-learn k-d tree, ``n_jobs=1``) is kept.

    The clock starts before the mesh construction and stops after the point-to-point map; all
    of it runs under ``threadpool_limits(1)``.
    """
    import geomfum.wrap.pyfm  # noqa: F401  (registry backend, imported lazily otherwise)
    from geomfum.convert import FmFromP2pConverter, P2pFromFmConverter
    from geomfum.descriptor.pipeline import DescriptorPipeline, L2InnerNormalizer
    from geomfum.descriptor.spectral import WaveKernelSignature
    from geomfum.forward_functional_map import ForwardFunctionalMap
    from geomfum.functional_map import (
        FactorSum,
        LBCommutativityEnforcing,
        OperatorCommutativityEnforcing,
        SpectralDescriptorPreservation,
    )
    from geomfum.laplacian import LaplacianFinder, LaplacianSpectrumFinder
    from geomfum.refine import ZoomOut
    from geomfum.shape import TriangleMesh
    from scipy.optimize import fmin_l_bfgs_b

    with threadpool_limits(1):
        t0 = time.perf_counter()
        meshes = []
        for v, f in ((src_vertices, src_faces), (tgt_vertices, tgt_faces)):
            mesh = TriangleMesh(_unit_area_centred(v, f), np.asarray(f, dtype=np.int64))
            mesh.laplacian.find_spectrum(
                laplacian_spectrum_finder=LaplacianSpectrumFinder(
                    spectrum_size=N_EIG, laplacian_finder=LaplacianFinder()
                ),
                set_as_basis=True,
            )
            meshes.append(mesh)
        mesh_a, mesh_b = meshes

        pipeline = DescriptorPipeline(
            [WaveKernelSignature.from_registry(n_domain=N_WKS), L2InnerNormalizer()]
        )
        descr_a, descr_b = pipeline.apply(mesh_a), pipeline.apply(mesh_b)  # (p, n)

        mesh_a.basis.use_k = K_FIT
        mesh_b.basis.use_k = K_FIT
        sdescr_a = mesh_a.basis.project(descr_a)  # (p, k1)
        sdescr_b = mesh_b.basis.project(descr_b)  # (p, k2)
        lap_mask = ForwardFunctionalMap()._compute_mask(
            np.abs(mesh_a.basis.vals), np.abs(mesh_b.basis.vals), RESOLVENT_GAMMA
        )  # (k2, k1)
        descr_term = SpectralDescriptorPreservation(sdescr_a, sdescr_b)
        lap_term = LBCommutativityEnforcing(lap_mask)
        dcomm_term = OperatorCommutativityEnforcing.from_multiplication(
            mesh_a.basis, descr_a, mesh_b.basis, descr_b
        )
        orient_term = OperatorCommutativityEnforcing.from_orientation(
            mesh_a, descr_a, mesh_b, descr_b
        )

        def _opers(term):
            return (
                np.stack([t.oper_a for t in term.factors]),
                np.stack([t.oper_b for t in term.factors]),
            )

        taus = _pyfm_taus(sdescr_a, sdescr_b, lap_mask, *_opers(dcomm_term), *_opers(orient_term))
        weights = (W_DESCR, W_LAP, W_DCOMM, W_ORIENT)
        w_total = sum(weights)
        terms = (descr_term, lap_term, dcomm_term, orient_term)
        for term, w, tau in zip(terms, weights, taus, strict=True):
            term.weight = w / w_total / tau
        objective = FactorSum(list(terms))

        k1, k2 = mesh_a.basis.spectrum_size, mesh_b.basis.spectrum_size
        x0 = np.zeros((k2, k1))
        x0[0, 0] = np.sign(mesh_a.basis.vecs[0, 0] * mesh_b.basis.vecs[0, 0])  # unit areas

        def energy_and_grad(x: np.ndarray) -> tuple[float, np.ndarray]:
            fmap = x.reshape(k2, k1)
            grad = np.array(objective.gradient(fmap))
            grad[:, 0] = 0.0
            return float(objective(fmap)), grad.ravel()

        x, _, _ = fmin_l_bfgs_b(energy_and_grad, x0.ravel(), factr=LBFGS_FACTR, pgtol=LBFGS_PGTOL)
        fmap = x.reshape(k2, k1)

        mesh_a.basis.use_k = None
        mesh_b.basis.use_k = None
        zoomout = ZoomOut(
            nit=ZO_NIT,
            step=ZO_STEP,
            p2p_from_fm_converter=P2pFromFmConverter(),
            fm_from_p2p_converter=FmFromP2pConverter(pseudo_inverse=True),
        )
        fmap_zo = zoomout(fmap, mesh_a.basis, mesh_b.basis)
        p2p_21 = P2pFromFmConverter()(fmap_zo, mesh_a.basis, mesh_b.basis)
        seconds = time.perf_counter() - t0
    return np.asarray(p2p_21, dtype=np.int64), seconds


def _smoke() -> None:
    """Both peers on teddy C0 → C2 with the target's vertices shuffled."""
    from fmgrasp_env.assets import dataset

    a = dataset.load_object("teddy", 0).mesh
    b = dataset.load_object("teddy", 2).mesh
    perm = np.random.default_rng(0).permutation(b.n_vertices)
    inverse = np.empty_like(perm)
    inverse[perm] = np.arange(len(perm))
    tgt_vertices, tgt_faces = np.asarray(b.vertices)[perm], inverse[np.asarray(b.faces)]
    truth = perm  # b shares a's vertex order: target vertex i is source vertex perm[i]
    src_vertices = np.asarray(a.vertices)
    print(f"teddy C0 → C2 shuffled: {a.n_vertices} → {b.n_vertices} vertices")
    maps = {}
    for name, run in (("pyfm", run_pyfm), ("geomfum", run_geomfum)):
        t2s, seconds = run(src_vertices, np.asarray(a.faces), tgt_vertices, tgt_faces)
        maps[name] = t2s
        exact = float(np.mean(t2s == truth))
        err = float(np.mean(np.linalg.norm(src_vertices[t2s] - src_vertices[truth], axis=1)))
        print(f"{name:8s} {seconds:6.2f} s  exact {exact:.3f}  mean error {err * 1e3:.2f} mm")
    print(f"pyfm and geomfum agree on {np.mean(maps['pyfm'] == maps['geomfum']):.3f} of vertices")


if __name__ == "__main__":
    # This folder holds a script named correspondence.py: drop it from the path so that the
    # dataset's ``import correspondence`` finds the package (as benchmarks/correspondence.py does).
    sys.path[:] = [
        p for p in sys.path if Path(p or ".").resolve() != Path(__file__).resolve().parent
    ]
    _smoke()
