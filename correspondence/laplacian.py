"""Laplace–Beltrami operator: cotangent stiffness, lumped mass and the low-frequency spectrum.

Conventions: the stiffness ``W`` is symmetric positive semi-definite (``W @ 1 == 0``), the mass
``M`` is diagonal, and the generalised problem is ``W φ = λ M φ``. Spectra used for matching are
computed on the mesh scaled to unit area, so eigenvalues are scale-free.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
import scipy.sparse as sp

from correspondence._blas import single_thread_blas
from correspondence.eigensolvers import smallest_eigenpairs
from correspondence.errors import DegenerateMeshError, InvalidOptionError
from correspondence.mesh import Mesh
from correspondence.spectrum_cache import intrinsic_key, spectrum_cache
from correspondence.validation import _edge_face_counts

__all__ = [
    "MASS_KINDS",
    "OPERATORS",
    "Spectrum",
    "compute_spectrum",
    "cotangent_stiffness",
    "lumped_mass",
    "mesh_spectrum",
    "robust_operators",
]

#: Valid ``kind`` values of :func:`lumped_mass`.
MASS_KINDS = ("voronoi", "barycentric")
#: Valid ``operator`` values of :func:`mesh_spectrum`.
OPERATORS = ("cotan", "intrinsic")


class Spectrum(NamedTuple):
    """The first ``k`` Laplace–Beltrami eigenpairs of a mesh scaled to unit area."""

    evals: np.ndarray
    """``(k,)`` ascending eigenvalues (unit-area scaling, so dimensionless); ``evals[0] ≈ 0``."""
    evecs: np.ndarray
    """``(n, k)`` eigenfunctions, orthonormal for ``mass``: ``evecs.T @ diag(mass) @ evecs = I``."""
    mass: np.ndarray
    """``(n,)`` lumped vertex areas of the unit-area mesh (sum to 1)."""
    stiffness: sp.csr_matrix
    """``(n, n)`` cotangent stiffness (scale-invariant)."""
    robust: bool
    """True when the tufted robust Laplacian was used (non-manifold input)."""


def _corner_cotangents(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """``(m, 3)`` cotangent of the angle at each face corner."""
    t = vertices[faces]
    # Edge opposite corner c runs between the other two corners.
    e0 = t[:, 2] - t[:, 1]
    e1 = t[:, 0] - t[:, 2]
    e2 = t[:, 1] - t[:, 0]
    double_area = np.linalg.norm(np.cross(e2, -e1), axis=1)
    if np.any(double_area <= 0):
        raise DegenerateMeshError("zero-area faces: the cotangent Laplacian is undefined")
    # cot at corner 0 is between edges (v1 - v0) = e2 and (v2 - v0) = -e1.
    cot0 = np.einsum("ij,ij->i", e2, -e1) / double_area
    cot1 = np.einsum("ij,ij->i", -e2, e0) / double_area
    cot2 = np.einsum("ij,ij->i", e1, -e0) / double_area
    return np.stack([cot0, cot1, cot2], axis=1)


def cotangent_stiffness(vertices: np.ndarray, faces: np.ndarray) -> sp.csr_matrix:
    """Cotangent stiffness ``W (n, n)``: ``(W f)_i = ½ Σ_j (cot α_ij + cot β_ij)(f_i - f_j)``.

    Args:
        vertices: ``(n, 3)`` positions.
        faces: ``(m, 3)`` vertex indices.

    Returns:
        Symmetric positive semi-definite CSR matrix with zero row sums.
    """
    n = len(vertices)
    cot = _corner_cotangents(vertices, faces)
    # The weight of edge (a, b) gets ½ cot of the corner opposite it.
    ii = np.concatenate([faces[:, 1], faces[:, 2], faces[:, 0]])
    jj = np.concatenate([faces[:, 2], faces[:, 0], faces[:, 1]])
    ww = 0.5 * np.concatenate([cot[:, 0], cot[:, 1], cot[:, 2]])
    off = sp.coo_matrix((ww, (ii, jj)), shape=(n, n))
    off = off + off.T
    diag = np.asarray(off.sum(axis=1)).ravel()
    return (sp.diags(diag) - off).tocsr()


def lumped_mass(vertices: np.ndarray, faces: np.ndarray, kind: str = "voronoi") -> np.ndarray:
    """Lumped vertex areas ``(n,)``, m²; they sum to the surface area.

    Args:
        vertices: ``(n, 3)`` positions.
        faces: ``(m, 3)`` vertex indices.
        kind: ``"voronoi"`` (Meyer et al. 2003 mixed Voronoi cells, obtuse triangles split
            ½ / ¼ / ¼) or ``"barycentric"`` (a third of each face area per corner).
    """
    if kind not in MASS_KINDS:
        raise InvalidOptionError(f"mass kind {kind!r} unknown; valid: {', '.join(MASS_KINDS)}")
    n = len(vertices)
    t = vertices[faces]
    area = 0.5 * np.linalg.norm(np.cross(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0]), axis=1)
    if kind == "barycentric":
        corner = np.repeat(area[:, None] / 3.0, 3, axis=1)
    else:
        cot = _corner_cotangents(vertices, faces)
        sq = np.stack(
            [
                np.sum((t[:, 2] - t[:, 1]) ** 2, axis=1),
                np.sum((t[:, 0] - t[:, 2]) ** 2, axis=1),
                np.sum((t[:, 1] - t[:, 0]) ** 2, axis=1),
            ],
            axis=1,
        )  # squared length of the edge opposite each corner
        # Voronoi part of corner c: (|e_b|² cot_b + |e_c'|² cot_c') / 8 over the two adjacent edges.
        corner = np.empty_like(cot)
        for c in range(3):
            a, b = (c + 1) % 3, (c + 2) % 3
            corner[:, c] = (sq[:, a] * cot[:, a] + sq[:, b] * cot[:, b]) / 8.0
        obtuse = cot < 0
        any_obtuse = obtuse.any(axis=1)
        corner[any_obtuse] = area[any_obtuse, None] / 4.0
        corner[obtuse] = np.repeat(area[:, None], 3, axis=1)[obtuse] / 2.0
    mass = np.zeros(n)
    for c in range(3):
        mass += np.bincount(faces[:, c], weights=corner[:, c], minlength=n)
    return mass


def robust_operators(
    vertices: np.ndarray, faces: np.ndarray | None
) -> tuple[sp.csr_matrix, np.ndarray]:
    """Tufted intrinsic-Delaunay Laplacian (Sharp & Crane 2020) for non-manifold meshes / clouds.

    Args:
        vertices: ``(n, 3)`` positions.
        faces: ``(m, 3)`` indices, or None for a point cloud.

    Returns:
        ``(W, mass)``: stiffness ``(n, n)`` and lumped mass ``(n,)``.
    """
    import robust_laplacian

    if faces is None or len(faces) == 0:
        W, M = robust_laplacian.point_cloud_laplacian(np.asarray(vertices, dtype=np.float64))
    else:
        W, M = robust_laplacian.mesh_laplacian(
            np.asarray(vertices, dtype=np.float64), np.asarray(faces, dtype=np.int64)
        )
    return sp.csr_matrix(W), np.asarray(M.diagonal()).ravel()


def compute_spectrum(
    stiffness: sp.spmatrix,
    mass: np.ndarray,
    k: int,
    *,
    robust: bool = False,
    solver: str = "lanczos",
) -> Spectrum:
    """First ``k`` eigenpairs of ``W φ = λ M φ`` by shift-invert Lanczos.

    Args:
        stiffness: ``(n, n)`` symmetric PSD stiffness.
        mass: ``(n,)`` positive lumped mass.
        k: number of eigenpairs, ``1 <= k < n``.
        robust: recorded in the result.
        solver: one of :data:`~correspondence.eigensolvers.EIGENSOLVERS`.
    """
    # Krylov solvers issue many small BLAS calls; threaded BLAS only adds contention (measured
    # 5-10x slower on 2 shared cores), so the solve runs single-threaded.
    with single_thread_blas():
        evals, evecs = smallest_eigenpairs(stiffness, mass, k, solver=solver)
    evals[0] = max(evals[0], 0.0)
    # Re-normalise against the lumped mass (eigsh already does, up to rounding) and fix signs so
    # the largest-magnitude entry of each eigenfunction is positive (a deterministic convention).
    norms = np.sqrt(np.einsum("ij,i,ij->j", evecs, mass, evecs))
    evecs = evecs / norms
    flip = evecs[np.abs(evecs).argmax(axis=0), np.arange(k)] < 0
    evecs[:, flip] *= -1
    return Spectrum(evals, evecs, mass, sp.csr_matrix(stiffness), robust)


def _is_manifold(mesh: Mesh) -> bool:
    _, counts = _edge_face_counts(mesh.faces, mesh.n_vertices)
    return bool((counts <= 2).all())


def _lift_spectrum(spec: Spectrum, mesh: Mesh) -> Spectrum:
    """The welded surface's spectrum on the file vertices of ``mesh``.

    Eigenfunctions take the value of their welded vertex; a welded vertex's mass is shared
    equally by its used copies (unused vertices get none) and the stiffness is ``Aᵀ W A`` with
    ``A`` the averaging over copies, so ``W φ = λ M φ`` and ``φᵀ M φ = I`` hold on file vertices.
    """
    f2w = mesh.file_to_welded
    used = np.zeros(mesh.n_vertices, dtype=bool)
    used[mesh.faces.ravel()] = True
    copies = np.bincount(f2w[used], minlength=len(spec.mass)).astype(np.float64)
    share = np.where(used, 1.0 / copies[f2w], 0.0)
    A = sp.csr_matrix((share, (f2w, np.arange(mesh.n_vertices))), shape=(len(spec.mass), len(f2w)))
    stiffness = (A.T @ spec.stiffness @ A).tocsr()
    return Spectrum(spec.evals, spec.evecs[f2w], spec.mass[f2w] * share, stiffness, spec.robust)


def mesh_spectrum(
    mesh: Mesh,
    k: int = 100,
    *,
    mass_kind: str = "voronoi",
    robust: bool | None = None,
    solver: str = "lanczos",
    cache: bool = True,
    operator: str = "cotan",
) -> Spectrum:
    """Spectrum of ``mesh`` scaled to unit area, cached in ``mesh.cache``.

    Args:
        mesh: the surface.
        k: number of eigenpairs.
        mass_kind: see :func:`lumped_mass`.
        robust: force (True) or forbid (False) the tufted Laplacian; None picks it for
            non-manifold meshes only.
        solver: eigensolver, see :func:`~correspondence.eigensolvers.smallest_eigenpairs`.
        cache: also look the surface up in, and store it into, the process's spectrum cache
            (:mod:`correspondence.spectrum_cache`, keyed by intrinsic geometry), so a moved or
            re-loaded copy of the same surface is not solved again.
        operator: the Laplacian of a manifold surface, one of :data:`OPERATORS`: ``"cotan"``
            (cotangent weights on the mesh's own triangles, with ``mass_kind`` mass) or
            ``"intrinsic"`` (cotangent weights of its intrinsic Delaunay triangulation,
            mollified, with barycentric mass; robust-laplacian, Sharp & Crane 2020). Unlike the
            tufted Laplacian it keeps ``robust`` False: the faces' orientation still holds.

    Returns:
        A :class:`Spectrum` whose mass sums to 1; a cached spectrum with at least ``k`` pairs is
        truncated instead of recomputed. It is the spectrum of ``mesh.welded`` (the surface, seam
        copies merged), given on ``mesh``'s vertices (see :func:`_lift_spectrum`).
    """
    if operator not in OPERATORS:
        raise InvalidOptionError(f"operator {operator!r} unknown; valid: {', '.join(OPERATORS)}")
    surface = mesh.welded
    if robust is None:
        robust = not _is_manifold(surface)
    key = f"spectrum:{mass_kind}:{'robust' if robust else operator}:{solver}"
    cached: Spectrum | None = mesh.cache.get(key)
    if cached is not None and len(cached.evals) >= k:
        return Spectrum(
            cached.evals[:k], cached.evecs[:, :k], cached.mass, cached.stiffness, cached.robust
        )
    if surface is not mesh:
        spec = _lift_spectrum(
            mesh_spectrum(
                surface,
                k,
                mass_kind=mass_kind,
                robust=robust,
                solver=solver,
                cache=cache,
                operator=operator,
            ),
            mesh,
        )
        mesh.cache[key] = spec
        return spec
    shared = spectrum_cache() if cache else None
    parts = (mass_kind, bool(robust), solver) + (() if operator == "cotan" else (operator,))
    digest = intrinsic_key(mesh, *parts) if shared is not None else ""
    found = shared.get(digest, k) if shared is not None else None
    if found is not None:
        mesh.cache[key] = found
        return Spectrum(
            found.evals[:k], found.evecs[:, :k], found.mass, found.stiffness, found.robust
        )
    area = mesh.area
    if robust or operator == "intrinsic":
        W, mass = robust_operators(mesh.vertices, mesh.faces)
        mass = mass / mass.sum()
    else:
        W = cotangent_stiffness(mesh.vertices, mesh.faces)
        mass = lumped_mass(mesh.vertices, mesh.faces, mass_kind) / area
    spec = compute_spectrum(W, mass, k, robust=bool(robust), solver=solver)
    mesh.cache[key] = spec
    if shared is not None:
        shared.put(digest, spec)
    return spec
