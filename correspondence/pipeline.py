"""The functional-map pipeline behind ``match(..., method="fm")``.

Stages (each timed in ``Correspondence.timings``):

1. ``spectrum_source`` / ``spectrum_target``: 100 eigenpairs of the cotangent Laplacian with
   barycentric lumped mass (tufted robust Laplacian for non-manifold meshes), cached per mesh;
2. ``source_side``: the source's descriptors and operators (below), computed once per source
   surface and options and then reused (``_source_side``), so it costs nothing on the second
   target of one source;
3. ``descriptors``: 50 WKS energies + 16 HKS times (+ landmark heat kernels if given);
4. ``operators`` / ``optimise``: the energy of :mod:`correspondence.fmap` in a 30-function
   basis beside a nearest-point start (below), else in a 20- and a 30-function basis,
   L-BFGS-B with the analytic gradient;
5. ``symmetry``: each start's ``C`` composed with the sign patterns of the first 3 source
   eigenfunctions (source self-symmetries), each briefly refined, ranked by
   :mod:`correspondence.symmetry`; with ``symmetry="extrinsic"`` (or
   ``extrinsic_start="registered"``) one more start, the functional map of the nearest-point
   map (``FMOptions.extrinsic_start``), timed as ``nearest_start`` (with its rigid fit);
6. ``refine``: bijective ZoomOut of each start to 100 functions on ~1000 voxel-sampled
   vertices per side. The default was chosen by measurement on the dataset pairs:
   one-directional ZoomOut left the cable at 0.026 mean error (cross-sections twisted along
   the cord), the bijective variant at 0.003-0.007, at similar cost;
7. ``select``: of the refined starts, the one whose ``C`` commutes best with the two
   Laplacians (:func:`laplacian_commutativity`); when the probed starts already agree
   (``FMOptions.agree_gap``) only the best-commuting one was refined;
8. ``polish``: ``n_full`` bijective iterations on every vertex of both shapes for the chosen
   start, the first cutting its map to 70 functions (``polish_from``), the last back at 100;
   its last matches are the returned maps in both directions (each iteration's two
   directions share one matrix product, :func:`~correspondence.pointwise.nearest_both_ways`).

Why two starts: no single basis size suits every pair (a small basis separates two similar
parts that a larger one swaps, and slides a small feature that the larger one pins); the
commutativity of the refined map tells which start did better (``docs/decisions.md``). When
both meshes share a frame, the nearest-point start takes the small basis's place: it begins
in the right basin where the energy's minimiser swaps two near mirror-image halves.
"""

from __future__ import annotations

from collections import OrderedDict
from dataclasses import dataclass, field

import numpy as np

from correspondence.descriptors import hks, normalize_descriptors, wks
from correspondence.eigensolvers import EIGENSOLVERS
from correspondence.errors import InvalidOptionError
from correspondence.fmap import (
    FMapWeights,
    SideOperators,
    build_problem,
    side_operators,
    solve_fmap,
    truncate_problem,
)
from correspondence.global_registration import global_alignment
from correspondence.laplacian import OPERATORS, Spectrum, mesh_spectrum
from correspondence.mesh import Mesh
from correspondence.pointwise import fmap_to_pointwise, pointwise_to_fmap, voxel_sample
from correspondence.refine import (
    REFINEMENTS,
    Refined,
    grow_bijective,
    invert_nearest,
    polish_bijective,
    spectral_icp,
    zoomout,
)
from correspondence.result import Correspondence, Timer
from correspondence.spectrum_cache import intrinsic_key
from correspondence.symmetry import (
    SYMMETRY_CRITERIA,
    choose_candidate,
    heights,
    sign_flip_candidates,
)

__all__ = [
    "EXTRINSIC_STARTS",
    "MIN_MAX_ITER",
    "FMOptions",
    "laplacian_commutativity",
    "match_fm",
]

#: Smallest accepted ``FMOptions.max_iter``. The energy is minimised from the map of constant
#: functions (``C[0, 0] = 1``, the rest 0), a saddle of the area term, so ``C`` grows slowly and
#: an early stop leaves it near that start: every target vertex then lands on one or a few
#: source vertices. Measured (c0 -> c2 of each family, and two bumpy capsules onto shuffled
#: copies): 1 iteration hit a single source vertex, 10 hit 2-21 % of them; 30 matched only
#: 18-63 % of the capsules' vertices right and left 0.1 mean geodesic error on the pipe; from 50
#: all were exact but the cable (0.33 at 50, 0.003 at 100). The optimisation is ~10 % of a
#: match's time, so a low cap saves little.
MIN_MAX_ITER = 50

#: Valid values of ``FMOptions.extrinsic_start``.
EXTRINSIC_STARTS = ("auto", "given", "registered", "off")

#: Valid values of ``FMOptions.select``.
SELECTIONS = ("probe", "refined")


@dataclass(frozen=True)
class FMOptions:
    """Options of the functional-map pipeline (keyword options of ``match(method="fm")``)."""

    n_eig: int = 100
    """Eigenpairs computed per mesh (and final ZoomOut size)."""
    k_opt: int | tuple[int, ...] | None = None
    """Basis size(s) in which the energy is optimised; with several, each start is refined
    and the one with the best Laplacian commutativity is kept. ``None``: ``(30,)`` when a
    nearest-point start joins them (``extrinsic_start``), else ``(20, 30)``. Measured on the
    dev pairs with the nearest-point start, dropping the 20-function start changed no error
    and saved 0.08 s per pair; without it, the 20-function start separates similar parts that
    the 30-function one swaps (``docs/decisions.md``)."""
    n_wks: int = 50
    """WKS energies."""
    n_hks: int = 16
    """HKS times (0 disables HKS)."""
    op_step: int = 5
    """Every ``op_step``-th descriptor gets commutativity and orientation operators."""
    weights: FMapWeights = field(default_factory=FMapWeights)
    """Relative energy weights."""
    orientation: str = "preserving"
    """``"preserving"``, ``"reversing"`` or ``"none"``: the orientation term of Ren et al."""
    refine: str = "bijective"
    """One of :data:`~correspondence.refine.REFINEMENTS`."""
    zoomout_step: int = 5
    """Basis increment per ZoomOut iteration."""
    probe_step: int = 10
    """Basis increment per ZoomOut iteration of the symmetry probes (they only rank the
    candidates: steps of 10 to ``k_probe`` ranked the dev pairs as well as steps of 5, for a
    third of the stage's time, ``docs/decisions.md``)."""
    symmetry: str = "extrinsic"
    """How candidate maps composed with source self-symmetries are ranked; one of
    :data:`~correspondence.symmetry.SYMMETRY_CRITERIA` (``"off"`` keeps the energy minimiser)."""
    n_flips: int = 3
    """Low-frequency eigenfunctions whose sign flips generate the symmetry candidates."""
    k_probe: int = 40
    """Basis size to which every candidate is refined before ranking."""
    landmarks: tuple[tuple[int, ...], tuple[int, ...]] | None = None
    """Optional ``(source_ids, target_ids)`` of corresponding vertices."""
    mass: str = "barycentric"
    """Lumped mass kind, see :func:`~correspondence.laplacian.lumped_mass` (barycentric measured
    better than Voronoi on the dataset pairs, ``docs/decisions.md``)."""
    robust: bool | None = None
    """Force / forbid the tufted Laplacian (None: only for non-manifold meshes)."""
    laplacian: str = "cotan"
    """The Laplacian of manifold meshes, one of :data:`~correspondence.laplacian.OPERATORS`:
    ``"cotan"`` on the mesh's triangles or ``"intrinsic"`` on their intrinsic Delaunay
    triangulation (no negative weights on the slivers of a noisy reconstruction; the
    orientation term stays on). Measured on the dev split's noisy scans it was no better
    overall: median region-match error 11.5 -> 8.8 mm under ``kinect`` but 10.1 -> 12.7 mm
    under ``d435`` (``docs/decisions.md``), so cotan stays the default."""
    eigensolver: str = "lanczos"
    """One of :data:`~correspondence.eigensolvers.EIGENSOLVERS` (block Lanczos measured ~1.7x
    faster than ARPACK at the same accuracy, ``docs/decisions.md``)."""
    cache_spectra: bool = True
    """Share spectra through the process's :mod:`~correspondence.spectrum_cache` (a source
    matched to many targets is solved once); False solves both every time (benchmarks)."""
    max_iter: int = 150
    """L-BFGS-B iteration cap, at least :data:`MIN_MAX_ITER`."""
    upright: float = 0.0
    """Weight of a weak extrinsic prior for objects resting on a horizontal support (world z
    up): soft bins of each vertex's height above the mesh's lowest point join the descriptors.
    Intrinsic energies cannot tell the top of a flat object (pliers, a cable lying down) from
    its bottom, an orientation-preserving self-symmetry; heights above the table can. 0 = off;
    pair it with ``symmetry="upright"`` to rank the symmetry candidates by height agreement."""
    select: str = "refined"
    """How the start is chosen: ``"probe"`` by the Laplacian commutativity of its symmetry-probed
    map (``k_probe`` functions), then only it is refined; ``"refined"`` refines every start and
    compares the refined maps (twice the refinement work)."""
    sample_to_sample: bool = True
    """Bijective ZoomOut's growth phase matches the samples of one side to the other side's
    samples only (a third of its nearest-neighbour work); measured on the dataset pairs it also
    lowered the worst shuffled error 0.044 → 0.009 (``docs/decisions.md``)."""
    n_full: int = 2
    """Bijective ZoomOut iterations on every vertex of both shapes, run on the chosen start only
    (the maps can then become exact on a re-ordered copy). The first cuts the chosen map to
    ``polish_from`` of ``n_eig`` functions, the others grow it back to ``n_eig`` in equal steps
    (70 then 100 by default); 0 keeps the subsampled map's nearest neighbours."""
    polish_from: float = 0.7
    """Fraction of ``n_eig`` to which the polish first cuts the chosen map (1 keeps every
    iteration at ``n_eig``). The subsampled growth leaves the quantisation of its ~1000 samples
    in the highest coefficients; cut away, the fits on every vertex rebuild them from the whole
    surface. Measured on the dev pairs (presentation seeds 11 and 12, ``docs/decisions.md``):
    all-pairs median error 0.0089 → 0.0080 and 0.0080 → 0.0070, polish 0.089 → 0.080 s and
    0.092 → 0.085 s per pair (the first search runs in 70 functions); cutting to 60 left the
    cable's cross-sections twisted (0.03 on every cable pair)."""
    n_subsample: int = 1000
    """Target vertices (farthest-point sample) used inside ZoomOut iterations and for ranking
    symmetry candidates; 0 uses all of them."""
    extrinsic_start: str = "auto"
    """One more start from the shapes' placement, one of :data:`EXTRINSIC_STARTS`: the
    functional map (``k_probe`` functions) of the map taking every target vertex to its nearest
    source vertex. It is refined like the others and competes by Laplacian commutativity. Where
    the energy's minimiser is a symmetric flip that no sign pattern of the first
    eigenfunctions undoes (two near mirror-image halves, a cord end for end), the nearest-point
    map still starts in the right basin.

    * ``"given"``: both meshes are given in one frame and a deformation moves points less than
      a symmetry flip (the premise of ``symmetry="extrinsic"``).
    * ``"registered"``: the meshes lie at unknown relative poses (two placements on a table);
      the source is first aligned onto the target rigidly
      (:func:`~correspondence.global_registration.global_alignment`, FPFH + RANSAC + ICP,
      seed 0).
    * ``"auto"``: ``"given"`` with ``symmetry="extrinsic"``, else ``"off"``.

    Measured (``docs/decisions.md``): ``"given"`` on the dev pairs, re-triangulated median
    geodesic error 0.0179 -> 0.0117 and max 0.0326 -> 0.0280; ``"registered"`` in the grasp
    pipeline's dev split, region matches more than 20 mm off 12 -> 5 of 48."""
    agree_gap: float = 0.15
    """With ``select="refined"``: when every start's map has the same size (the symmetry probes
    grow them all to ``k_probe``) and each lies within this relative distance
    ``‖C_i − C_best‖ / ‖C_best‖`` of the best-commuting one, the starts have reached the same
    map and only that one is refined (one growth instead of one per start). 0 always refines
    every start. Chosen on the dev pairs: every pair below 0.15 ended within 0.0007 geodesic
    error of refining both; the starts that swapped the pliers' halves differed by 1.07–1.15
    (``docs/decisions.md``)."""

    def __post_init__(self) -> None:
        if self.refine not in REFINEMENTS:
            raise InvalidOptionError(
                f"refine {self.refine!r} unknown; valid: {', '.join(REFINEMENTS)}"
            )
        if self.select not in SELECTIONS:
            raise InvalidOptionError(
                f"select {self.select!r} unknown; valid: {', '.join(SELECTIONS)}"
            )
        if self.laplacian not in OPERATORS:
            raise InvalidOptionError(
                f"laplacian {self.laplacian!r} unknown; valid: {', '.join(OPERATORS)}"
            )
        if self.eigensolver not in EIGENSOLVERS:
            raise InvalidOptionError(
                f"eigensolver {self.eigensolver!r} unknown; valid: {', '.join(EIGENSOLVERS)}"
            )
        if self.symmetry not in SYMMETRY_CRITERIA:
            raise InvalidOptionError(
                f"symmetry {self.symmetry!r} unknown; valid: {', '.join(SYMMETRY_CRITERIA)}"
            )
        starts = self.starts
        if not starts or not all(2 <= k <= self.n_eig for k in starts):
            raise InvalidOptionError(
                f"k_opt={self.k_opt} must be one or more sizes in [2, n_eig={self.n_eig}]"
            )
        if isinstance(self.max_iter, bool) or not isinstance(self.max_iter, int | np.integer):
            raise InvalidOptionError(f"max_iter must be an integer, got {self.max_iter!r}")
        if self.max_iter < MIN_MAX_ITER:
            raise InvalidOptionError(
                f"max_iter={self.max_iter} stops the optimiser before the map leaves its "
                f"constant start; valid: integers >= {MIN_MAX_ITER} (default 150)"
            )
        if self.n_wks < 1:
            raise InvalidOptionError(f"n_wks must be >= 1, got {self.n_wks}")
        if self.extrinsic_start not in EXTRINSIC_STARTS:
            raise InvalidOptionError(
                f"extrinsic_start {self.extrinsic_start!r} unknown; valid: "
                f"{', '.join(EXTRINSIC_STARTS)}"
            )
        if not (0.0 < self.polish_from <= 1.0):
            raise InvalidOptionError(f"polish_from must lie in (0, 1], got {self.polish_from}")
        if isinstance(self.n_full, bool) or not isinstance(self.n_full, int | np.integer):
            raise InvalidOptionError(f"n_full must be an integer, got {self.n_full!r}")
        if self.n_full < 0:
            raise InvalidOptionError(f"n_full must be >= 0, got {self.n_full}")
        if not np.isfinite(self.agree_gap) or self.agree_gap < 0:
            raise InvalidOptionError(f"agree_gap must be a number >= 0, got {self.agree_gap}")

    @property
    def nearest_start(self) -> str:
        """The nearest-point start in use: ``"given"``, ``"registered"`` or ``"off"``."""
        if self.extrinsic_start == "auto":
            return "given" if self.symmetry == "extrinsic" else "off"
        return self.extrinsic_start

    @property
    def starts(self) -> tuple[int, ...]:
        """The basis sizes of the optimisation starts."""
        k = self.k_opt
        if k is None:
            return (30,) if self.nearest_start != "off" else (20, 30)
        return (int(k),) if isinstance(k, int | np.integer) else tuple(int(x) for x in k)


def laplacian_commutativity(C_ts: np.ndarray, evals_s: np.ndarray, evals_t: np.ndarray) -> float:
    """``‖C Λ_s − Λ_t C‖² / ‖C‖²`` (eigenvalues as the spectra store them, area-normalised).

    An isometry's map commutes with the Laplacians, so among refined candidate maps of one pair
    the smallest value marks the most isometric one (the model-selection use in ZoomOut).
    """
    k_t, k_s = C_ts.shape
    D = C_ts * evals_s[None, :k_s] - evals_t[:k_t, None] * C_ts
    return float(np.sum(D**2) / max(np.sum(C_ts**2), 1e-300))


def _nearest_point_start(
    source: Mesh, target: Mesh, src: Spectrum, tgt: Spectrum, k: int, frame: str
) -> np.ndarray:
    """``C_ts (k, k)`` of the map taking each target vertex to the nearest source vertex, the
    source as given (``frame="given"``) or rigidly aligned onto the target (``"registered"``)."""
    from scipy.spatial import cKDTree

    points = source.vertices
    if frame == "registered":
        fit = global_alignment(
            source.vertices,
            target.vertices,
            source_normals=source.vertex_normals,
            target_normals=target.vertex_normals,
        )
        points = points @ fit.T_target_source[:3, :3].T + fit.T_target_source[:3, 3]
    nearest = cKDTree(points).query(target.vertices)[1]
    return pointwise_to_fmap(nearest, src.evecs, tgt.evecs, tgt.mass, k, k)


def _start_gap(starts: list[tuple[float, np.ndarray]]) -> float:
    """Largest ``‖C_i − C_best‖ / ‖C_best‖`` over the starts, ``C_best`` the best-commuting
    start's map; inf when the maps differ in size (not comparable)."""
    best = min(starts, key=lambda s: s[0])[1]
    if any(C.shape != best.shape for _, C in starts):
        return float("inf")
    norm = max(float(np.linalg.norm(best)), 1e-300)
    return max(float(np.linalg.norm(C - best)) / norm for _, C in starts)


def _descriptors(spec: Spectrum, opts: FMOptions, landmarks: np.ndarray | None) -> np.ndarray:
    parts = [wks(spec.evals, spec.evecs, opts.n_wks)]
    if opts.n_hks > 0:
        parts.append(hks(spec.evals, spec.evecs, opts.n_hks))
    if landmarks is not None and len(landmarks):
        # Heat kernels centred at the landmarks, at three diffusion times.
        lam = spec.evals
        for t in (0.5 / lam[1], 2.0 / lam[1], 8.0 / lam[1]):
            weights = np.exp(-lam * t)
            parts.append(spec.evecs @ (weights[:, None] * spec.evecs[landmarks].T))
    return normalize_descriptors(np.concatenate(parts, axis=1), spec.mass)


#: Source descriptors and operators of recent sources, by intrinsic geometry and options (a
#: grasp model's source is matched to every trial's target; its side of the problem is the
#: same each time). Bounded like the spectrum cache.
_SOURCE_SIDES: OrderedDict[str, tuple[np.ndarray, SideOperators]] = OrderedDict()
_SOURCE_SIDES_MAX = 8


def _source_side(
    source: Mesh, src: Spectrum, opts: FMOptions, k: int, oriented: bool
) -> tuple[np.ndarray, SideOperators]:
    """The source's descriptors and :func:`~correspondence.fmap.side_operators`, computed once
    per surface and options (in ``source.cache``, and process-wide by intrinsic geometry when
    spectra are shared). Everything in them is intrinsic: the orientation operators use the
    faces' orientation and the metric only."""
    parts = (
        "fm_source_side", opts.n_eig, opts.mass, opts.robust, opts.eigensolver,
        opts.n_wks, opts.n_hks, opts.op_step, k, oriented,
    ) + (() if opts.laplacian == "cotan" else (opts.laplacian,))  # fmt: skip
    local = repr(parts)
    hit = source.cache.get(local)
    if hit is not None:
        return hit
    digest = intrinsic_key(source, *parts) if opts.cache_spectra else ""
    if digest:
        hit = _SOURCE_SIDES.get(digest)
    if hit is None:
        d_s = _descriptors(src, opts, None)
        geometry = _unit_geometry(source) if oriented else None
        hit = (
            d_s,
            side_operators(src.evecs, src.mass, d_s, k, op_step=opts.op_step, geometry=geometry),
        )
    source.cache[local] = hit
    if digest:
        _SOURCE_SIDES[digest] = hit
        _SOURCE_SIDES.move_to_end(digest)
        while len(_SOURCE_SIDES) > _SOURCE_SIDES_MAX:
            _SOURCE_SIDES.popitem(last=False)
    return hit


def _with_heights(
    d_s: np.ndarray,
    d_t: np.ndarray,
    source: Mesh,
    target: Mesh,
    src: Spectrum,
    tgt: Spectrum,
    weight: float,
    n_bins: int = 6,
) -> tuple[np.ndarray, np.ndarray]:
    """Append Gaussian bins of height above the support, on levels shared by both shapes."""
    h_s, h_t = heights(source), heights(target)
    top = max(float(h_s.max()), float(h_t.max()))
    levels = np.linspace(0.0, top, n_bins)
    width = top / (n_bins - 1)
    bins_s = np.exp(-(((h_s[:, None] - levels[None]) / width) ** 2))
    bins_t = np.exp(-(((h_t[:, None] - levels[None]) / width) ** 2))
    bins_s = weight * normalize_descriptors(bins_s, src.mass)
    bins_t = weight * normalize_descriptors(bins_t, tgt.mass)
    return np.concatenate([d_s, bins_s], axis=1), np.concatenate([d_t, bins_t], axis=1)


def _unit_geometry(mesh: Mesh) -> tuple[np.ndarray, np.ndarray]:
    return mesh.vertices / np.sqrt(mesh.area), mesh.faces


def _target_sample(target: Mesh, n: int, landmarks: np.ndarray | None) -> np.ndarray:
    key = f"fps:{n}"
    sample = target.cache.get(key)
    if sample is None:
        # Spread samples (voxel grid): a uniform random sample of the same size measured worse on
        # the thin cable (mean error 0.015 -> 0.047 on one pair).
        sample = voxel_sample(target.vertices, n)
        target.cache[key] = sample
    if landmarks is not None and len(landmarks):
        sample = np.unique(np.concatenate([landmarks, sample]))
    return sample


def _refine(
    C: np.ndarray,
    src: Spectrum,
    tgt: Spectrum,
    opts: FMOptions,
    k_final: int,
    sub: np.ndarray | None,
    src_sub: np.ndarray | None,
) -> Refined | np.ndarray:
    """One start's refined map; the bijective refinement returns only its ``C`` (the maps on
    every vertex are made for the chosen start alone, by :func:`_finish`)."""
    if opts.refine == "zoomout":
        return zoomout(C, src, tgt, k_final=k_final, step=opts.zoomout_step, target_subset=sub)
    if opts.refine == "bijective":
        return grow_bijective(
            C,
            src,
            tgt,
            k_final=k_final,
            step=opts.zoomout_step,
            target_subset=sub,
            source_subset=src_sub,
            sample_to_sample=opts.sample_to_sample,
        )
    if opts.refine == "icp":
        return spectral_icp(C, src, tgt)
    return Refined(C, fmap_to_pointwise(C, src.evecs, tgt.evecs), None)


def _finish(
    refined: Refined | np.ndarray, src: Spectrum, tgt: Spectrum, opts: FMOptions, k_final: int
) -> Refined:
    if isinstance(refined, Refined):
        return refined
    # The refined map has k_final functions (every start grows to it); polish_from <= 1.
    k_from = max(2, round(opts.polish_from * k_final))
    return polish_bijective(refined, src, tgt, n_iter=opts.n_full, k_from=k_from, k_final=k_final)


def _map_of(refined: Refined | np.ndarray) -> np.ndarray:
    return refined.C_ts if isinstance(refined, Refined) else refined


def _check_landmarks(
    opts: FMOptions, source: Mesh, target: Mesh
) -> tuple[np.ndarray | None, np.ndarray | None]:
    if opts.landmarks is None:
        return None, None
    ls = np.asarray(opts.landmarks[0], dtype=np.int64)
    lt = np.asarray(opts.landmarks[1], dtype=np.int64)
    if ls.shape != lt.shape or ls.ndim != 1:
        raise InvalidOptionError("landmarks must be two equally long sequences of vertex ids")
    if ls.size and (ls.min() < 0 or ls.max() >= source.n_vertices):
        raise InvalidOptionError(f"source landmark ids must lie in [0, {source.n_vertices - 1}]")
    if lt.size and (lt.min() < 0 or lt.max() >= target.n_vertices):
        raise InvalidOptionError(f"target landmark ids must lie in [0, {target.n_vertices - 1}]")
    return ls, lt


def _disambiguate(
    C: np.ndarray,
    src: Spectrum,
    tgt: Spectrum,
    source: Mesh,
    target: Mesh,
    opts: FMOptions,
    k_final: int,
    sub: np.ndarray | None,
    src_sub: np.ndarray | None,
    landmarks: tuple[np.ndarray | None, np.ndarray | None],
    descriptors: tuple[np.ndarray, np.ndarray],
    info: dict,
) -> np.ndarray:
    """The symmetry candidate of ``C`` that ``opts.symmetry`` ranks best (briefly refined).

    The probes match target samples to source samples only: ranking needs the candidates'
    rough placement, not their last millimetre, and it is a third of the work.
    """
    candidates = sign_flip_candidates(C, src.evals, opts.n_flips)
    probe_sub = sub if sub is not None else np.arange(target.n_vertices)
    probes = [
        zoomout(
            c,
            src,
            tgt,
            k_final=min(opts.k_probe, k_final),
            step=opts.probe_step,
            target_subset=probe_sub,
            source_subset=src_sub,
            full_result=False,
        )
        for c in candidates
    ]
    ls, lt = landmarks
    best, scores = choose_candidate(
        [p.target_to_source for p in probes],
        source,
        target,
        criterion=opts.symmetry,
        target_ids=probe_sub,
        landmarks=(ls, lt) if ls is not None and lt is not None else None,
        descriptors=descriptors,
    )
    info.setdefault("symmetry_scores", []).append(scores)
    info.setdefault("symmetry_choice", []).append(best)
    return probes[best].C_ts


def match_fm(source: Mesh, target: Mesh, opts: FMOptions) -> Correspondence:
    """Functional-map correspondence; see :class:`FMOptions` for the knobs."""
    timer = Timer()
    ls, lt = _check_landmarks(opts, source, target)

    def spectrum(mesh: Mesh) -> Spectrum:
        return mesh_spectrum(
            mesh,
            opts.n_eig,
            mass_kind=opts.mass,
            robust=opts.robust,
            solver=opts.eigensolver,
            cache=opts.cache_spectra,
            operator=opts.laplacian,
        )

    src = spectrum(source)
    timer.lap("spectrum_source")
    tgt = spectrum(target)
    timer.lap("spectrum_target")
    use_orient = opts.orientation != "none" and not (src.robust or tgt.robust)
    k_start = max(opts.starts)
    side: SideOperators | None = None
    if ls is None and opts.upright <= 0:
        # Without landmarks or heights the source's side of the problem is its own.
        d_s, side = _source_side(source, src, opts, k_start, use_orient)
        timer.lap("source_side")
    else:
        d_s = _descriptors(src, opts, ls)
    d_t = _descriptors(tgt, opts, lt)
    if opts.upright > 0:
        d_s, d_t = _with_heights(d_s, d_t, source, target, src, tgt, opts.upright)
    timer.lap("descriptors")
    k_final = min(opts.n_eig, src.evecs.shape[1], tgt.evecs.shape[1])
    sub = None
    if 0 < opts.n_subsample < target.n_vertices:
        sub = _target_sample(target, opts.n_subsample, lt)
    src_sub = None
    if 0 < opts.n_subsample < source.n_vertices:
        src_sub = _target_sample(source, opts.n_subsample, ls)
    info: dict = {}
    geometry_s, geometry_t = _unit_geometry(source), _unit_geometry(target)
    # The operators of a smaller basis are leading blocks of the largest one's: build once.
    full = build_problem(
        evals_s=src.evals,
        evecs_s=src.evecs,
        mass_s=src.mass,
        evals_t=tgt.evals,
        evecs_t=tgt.evecs,
        mass_t=tgt.mass,
        descr_s=d_s,
        descr_t=d_t,
        k_s=k_start,
        k_t=k_start,
        op_step=opts.op_step,
        orientation=opts.orientation if use_orient else "none",
        geometry_s=geometry_s,
        geometry_t=geometry_t,
        source_side=side,
    )
    timer.lap("operators")
    starts: list[tuple[float, np.ndarray]] = []
    labels: list[int | str] = list(opts.starts)
    for k in opts.starts:
        C = solve_fmap(
            truncate_problem(full, k, src.evals, tgt.evals), opts.weights, max_iter=opts.max_iter
        )
        timer.lap("optimise")
        if opts.symmetry != "off" and opts.n_flips > 0:
            C = _disambiguate(
                C, src, tgt, source, target, opts, k_final, sub, src_sub, (ls, lt), (d_s, d_t), info
            )
            timer.lap("symmetry")
        starts.append((laplacian_commutativity(C, src.evals, tgt.evals), C))
    if opts.nearest_start != "off":
        C = _nearest_point_start(
            source, target, src, tgt, min(opts.k_probe, k_final), opts.nearest_start
        )
        starts.append((laplacian_commutativity(C, src.evals, tgt.evals), C))
        labels.append("nearest")
        timer.lap("nearest_start")
    if len(starts) > 1:
        info["start_gap"] = _start_gap(starts)
    agree = len(starts) > 1 and info["start_gap"] < opts.agree_gap
    if opts.select == "probe" or agree:
        # Pick the start on its probed map and refine only that one (half the refinement).
        info["start_scores"] = [score for score, _ in starts]
        choice = int(np.argmin(info["start_scores"]))
        chosen = _refine(starts[choice][1], src, tgt, opts, k_final, sub, src_sub)
        info["starts_refined"] = 1
        timer.lap("refine")
    else:
        results = []
        for _, C in starts:
            results.append(_refine(C, src, tgt, opts, k_final, sub, src_sub))
            timer.lap("refine")
        info["start_scores"] = [
            laplacian_commutativity(_map_of(r), src.evals, tgt.evals) for r in results
        ]
        info["starts_refined"] = len(results)
        choice = int(np.argmin(info["start_scores"]))
        chosen = results[choice]
    info["start_choice"] = labels[choice]
    timer.lap("select")
    refined = _finish(chosen, src, tgt, opts, k_final)
    timer.lap("polish")
    s2t = refined.source_to_target
    if s2t is None:
        s2t = invert_nearest(refined.target_to_source, src, tgt, refined.C_ts)
    timer.lap("pointwise")
    return Correspondence(
        np.asarray(refined.target_to_source, dtype=np.int64),
        np.asarray(s2t, dtype=np.int64),
        refined.C_ts,
        timer.timings,
        info,
    )
