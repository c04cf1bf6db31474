"""Functional-map energy and its L-BFGS-B solver.

The map ``C_ts (k_t, k_s)`` minimises a weighted sum of

* descriptor preservation ``‖C A - B‖²`` (``A = Φ_sᵀ M_s F_s``, ``B = Φ_tᵀ M_t F_t``);
* Laplacian commutativity ``Σ_ij mask_ij C_ij²`` (resolvent mask, Ren et al. 2019);
* descriptor commutativity ``Σ_f ‖C D_s^f - D_t^f C‖²`` with ``D^f = Φᵀ M diag(f) Φ``;
* orientation ``Σ_f ‖C O_s^f - O_t^f C‖²`` (Ren et al. 2018) with ``O^f`` the projected operator
  ``g ↦ ⟨n × ∇f, ∇g⟩``; orientation-reversing maps flip the sign of ``O_t``;
* area preservation ``‖CᵀC − I‖²``. Without it the minimiser shrinks ``C`` toward zero along
  every direction the descriptors do not pin down (measured on near-symmetric tubes), which
  the commutativity terms happily accept.

Each term is divided by its expected value under a random orthogonal map so the weights are
relative (see :func:`_coefficients`).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from scipy.linalg.blas import dsymv
from scipy.optimize import fmin_l_bfgs_b

from correspondence.errors import InvalidOptionError

__all__ = [
    "DENSE_MAX",
    "FMapProblem",
    "FMapWeights",
    "SideOperators",
    "build_problem",
    "fmap_energy",
    "orientation_operators",
    "resolvent_mask",
    "side_operators",
    "solve_fmap",
    "truncate_problem",
]


@dataclass(frozen=True)
class FMapWeights:
    """Relative weights of the energy terms (each term is normalised first).

    The defaults were chosen by measurement on the dataset pairs (``docs/decisions.md``); the
    ``ortho`` term keeps long tubes from mapping end to end.
    """

    descr: float = 1.0
    lap: float = 0.1
    dcomm: float = 1.0
    orient: float = 1.0
    ortho: float = 1.0
    """Area preservation ``‖CᵀC − I‖²``: keeps ``C`` from shrinking where descriptors are weak."""


class FMapProblem(NamedTuple):
    """Everything the energy needs, in reduced bases of sizes ``k_s`` and ``k_t``."""

    A: np.ndarray
    """``(k_s, p)`` source descriptor coefficients."""
    B: np.ndarray
    """``(k_t, p)`` target descriptor coefficients."""
    lap_mask: np.ndarray
    """``(k_t, k_s)`` Laplacian commutativity weights."""
    D_s: np.ndarray
    """``(q, k_s, k_s)`` source multiplication operators."""
    D_t: np.ndarray
    """``(q, k_t, k_t)`` target multiplication operators."""
    O_s: np.ndarray
    """``(r, k_s, k_s)`` source orientation operators (``r = 0`` disables the term)."""
    O_t: np.ndarray
    """``(r, k_t, k_t)`` target orientation operators (sign already applied)."""


def resolvent_mask(evals_s: np.ndarray, evals_t: np.ndarray, gamma: float = 0.5) -> np.ndarray:
    """``(k_t, k_s)`` resolvent commutativity mask of Ren et al. (2019).

    Eigenvalues are scaled by the largest of both so the mask is scale-free.
    """
    scale = max(float(evals_s.max()), float(evals_t.max()), 1e-12)
    ls = np.maximum(evals_s, 0) / scale
    lt = np.maximum(evals_t, 0) / scale

    def parts(lam: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        p = lam**gamma
        return p / (p**2 + 1), 1 / (p**2 + 1)

    re_s, im_s = parts(ls)
    re_t, im_t = parts(lt)
    return (re_t[:, None] - re_s[None, :]) ** 2 + (im_t[:, None] - im_s[None, :]) ** 2


def _face_gradients(
    vertices: np.ndarray, faces: np.ndarray, functions: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per-face gradients ``(m, 3, p)`` of vertex functions ``(n, p)``, unit normals, areas."""
    t = vertices[faces]
    normal = np.cross(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0])
    double_area = np.linalg.norm(normal, axis=1)
    unit = normal / np.maximum(double_area, 1e-30)[:, None]
    # Column c of rot[f] is n × (edge opposite corner c, counter-clockwise) / (2 area): the
    # gradient of the hat function of corner c; a batched (3 × 3)(3 × p) product per face.
    edges = np.stack([t[:, (c + 2) % 3] - t[:, (c + 1) % 3] for c in range(3)], axis=2)
    rot = np.cross(unit[:, :, None], edges, axis=1) / np.maximum(double_area, 1e-30)[:, None, None]
    grad = np.matmul(rot, functions[faces])
    return grad, unit, 0.5 * double_area


def orientation_operators(
    vertices: np.ndarray,
    faces: np.ndarray,
    evecs: np.ndarray,
    descriptors: np.ndarray,
) -> np.ndarray:
    """Projected orientation operators ``O^f_ij = ∫ φ_i ⟨n × ∇f, ∇φ_j⟩`` ``(p, k, k)``.

    The integrand is constant per face; ``∫ φ_i h`` is evaluated with the barycentric rule
    (a third of the face area at each corner).

    Args:
        vertices: ``(n, 3)`` positions (unit-area scaling recommended).
        faces: ``(m, 3)``.
        evecs: ``(n, k)`` eigenfunctions.
        descriptors: ``(n, p)`` functions ``f``.
    """
    g_phi, unit, area = _face_gradients(vertices, faces, evecs)  # (m, 3, k)
    g_f, _, _ = _face_gradients(vertices, faces, descriptors)  # (m, 3, p)
    rot_f = np.cross(unit[:, :, None], g_f, axis=1)  # n × ∇f, (m, 3, p)
    corner_sum = evecs[faces].sum(axis=1) * (area / 3.0)[:, None]  # (m, k)
    m, _, k = g_phi.shape
    p = g_f.shape[2]
    # pair[f, p, j] = ⟨(n × ∇f_p), ∇φ_j⟩ on face f: one batched (p × 3)(3 × k) product per face
    # (4x faster than accumulating the three coordinates' outer products).
    pair = np.matmul(rot_f.transpose(0, 2, 1), g_phi)
    ops = corner_sum.T @ pair.reshape(m, p * k)  # (k, p*k)
    return ops.reshape(k, p, k).transpose(1, 0, 2)


def _multiplication_operators(
    evecs: np.ndarray, mass: np.ndarray, functions: np.ndarray
) -> np.ndarray:
    """``D^f = Φᵀ M diag(f) Φ`` for every column ``f`` of ``functions (n, p)``, ``(p, k, k)``."""
    n, k = evecs.shape
    p = functions.shape[1]
    weighted = (mass[:, None] * functions)[:, :, None] * evecs[:, None, :]  # (n, p, k)
    ops = weighted.reshape(n, p * k).T @ evecs  # (p*k, k)
    return ops.reshape(p, k, k)


class SideOperators(NamedTuple):
    """One shape's share of an :class:`FMapProblem`: it depends on that shape alone, so a source
    matched to many targets computes it once."""

    coefficients: np.ndarray
    """``(k, p)`` descriptor coefficients ``Φᵀ M F``."""
    multiplication: np.ndarray
    """``(q, k, k)`` multiplication operators of every ``op_step``-th descriptor."""
    orientation: np.ndarray
    """``(q, k, k)`` orientation operators of the same descriptors, or ``(0, k, k)``."""


def side_operators(
    evecs: np.ndarray,
    mass: np.ndarray,
    descriptors: np.ndarray,
    k: int,
    *,
    op_step: int = 5,
    geometry: tuple[np.ndarray, np.ndarray] | None = None,
) -> SideOperators:
    """One shape's reduced operators in its first ``k`` eigenfunctions.

    Args:
        evecs, mass: the shape's spectrum, ``(n, >= k)`` and ``(n,)``.
        descriptors: ``(n, p)`` L²-normalised descriptors.
        k: basis size.
        op_step: every ``op_step``-th descriptor gets commutativity / orientation operators.
        geometry: ``(vertices, faces)`` for the orientation operators (None: no orientation).
    """
    Phi = evecs[:, :k]
    sub = np.arange(0, descriptors.shape[1], max(op_step, 1))
    if geometry is None:
        orient = np.zeros((0, k, k))
    else:
        orient = orientation_operators(geometry[0], geometry[1], Phi, descriptors[:, sub])
    return SideOperators(
        Phi.T @ (mass[:, None] * descriptors),
        _multiplication_operators(Phi, mass, descriptors[:, sub]),
        orient,
    )


def build_problem(
    *,
    evals_s: np.ndarray,
    evecs_s: np.ndarray,
    mass_s: np.ndarray,
    evals_t: np.ndarray,
    evecs_t: np.ndarray,
    mass_t: np.ndarray,
    descr_s: np.ndarray,
    descr_t: np.ndarray,
    k_s: int,
    k_t: int,
    op_step: int = 5,
    orientation: str = "preserving",
    geometry_s: tuple[np.ndarray, np.ndarray] | None = None,
    geometry_t: tuple[np.ndarray, np.ndarray] | None = None,
    source_side: SideOperators | None = None,
) -> FMapProblem:
    """Assemble the reduced operators of the energy.

    Args:
        evals_s, evecs_s, mass_s: source spectrum ``(k,)``, ``(n_s, k)``, ``(n_s,)``.
        evals_t, evecs_t, mass_t: target spectrum.
        descr_s: ``(n_s, p)`` source descriptors (L²-normalised).
        descr_t: ``(n_t, p)`` matching target descriptors.
        k_s: source basis size used for ``C``.
        k_t: target basis size.
        op_step: every ``op_step``-th descriptor gets commutativity / orientation operators.
        orientation: ``"preserving"``, ``"reversing"`` or ``"none"``.
        geometry_s: ``(vertices, faces)`` of the source, needed for the orientation term.
        geometry_t: ``(vertices, faces)`` of the target.
        source_side: the source's :func:`side_operators` for these arguments if already known
            (with orientation operators unless ``orientation`` is ``"none"``).
    """
    valid = ("preserving", "reversing", "none")
    if orientation not in valid:
        raise InvalidOptionError(f"orientation {orientation!r} unknown; valid: {', '.join(valid)}")
    oriented = orientation != "none" and geometry_s is not None and geometry_t is not None
    if source_side is None:
        source_side = side_operators(
            evecs_s,
            mass_s,
            descr_s,
            k_s,
            op_step=op_step,
            geometry=geometry_s if oriented else None,
        )
    target_side = side_operators(
        evecs_t, mass_t, descr_t, k_t, op_step=op_step, geometry=geometry_t if oriented else None
    )
    O_s = source_side.orientation if oriented else np.zeros((0, k_s, k_s))
    O_t = target_side.orientation
    if orientation == "reversing":
        O_t = -O_t
    mask = resolvent_mask(evals_s[:k_s], evals_t[:k_t])
    return FMapProblem(
        source_side.coefficients,
        target_side.coefficients,
        mask,
        source_side.multiplication,
        target_side.multiplication,
        O_s,
        O_t,
    )


def truncate_problem(
    problem: FMapProblem, k: int, evals_s: np.ndarray, evals_t: np.ndarray
) -> FMapProblem:
    """The problem in the first ``k`` basis functions of both shapes.

    The operators are leading blocks of the larger problem's; the Laplacian mask is rebuilt from
    the eigenvalues ``(>= k,)`` because it is scaled by the largest one in the basis.
    """
    return FMapProblem(
        problem.A[:k],
        problem.B[:k],
        resolvent_mask(evals_s[:k], evals_t[:k]),
        problem.D_s[:, :k, :k],
        problem.D_t[:, :k, :k],
        problem.O_s[:, :k, :k],
        problem.O_t[:, :k, :k],
    )


def _terms(C: np.ndarray, P: FMapProblem) -> tuple[list[float], list[np.ndarray]]:
    """Raw energies and gradients of the four terms at ``C``."""
    R = C @ P.A - P.B
    e = [float(np.sum(R**2))]
    g = [2.0 * R @ P.A.T]
    e.append(float(np.sum(P.lap_mask * C**2)))
    g.append(2.0 * P.lap_mask * C)
    for Xs, Xt in ((P.D_s, P.D_t), (P.O_s, P.O_t)):
        if len(Xs) == 0:
            e.append(0.0)
            g.append(np.zeros_like(C))
            continue
        Rc = C[None] @ Xs - Xt @ C[None]  # (q, k_t, k_s)
        e.append(float(np.sum(Rc**2)))
        g.append(2.0 * (Rc @ Xs.transpose(0, 2, 1) - Xt.transpose(0, 2, 1) @ Rc).sum(axis=0))
    G = C.T @ C - np.eye(C.shape[1])
    e.append(float(np.sum(G**2)))
    g.append(4.0 * C @ G)
    return e, g


def fmap_energy(
    C: np.ndarray, problem: FMapProblem, coefficients: np.ndarray
) -> tuple[float, np.ndarray]:
    """Energy and its analytic gradient ``(k_t, k_s)``.

    Args:
        C: ``(k_t, k_s)`` functional map.
        problem: the reduced operators.
        coefficients: ``(5,)`` effective weights (descr, lap, dcomm, orient, ortho), divided by
            the normalisation of each term.
    """
    e, g = _terms(C, problem)
    energy = float(np.dot(coefficients, e))
    grad = sum(c * gi for c, gi in zip(coefficients, g, strict=True))
    return energy, np.asarray(grad)


def _coefficients(problem: FMapProblem, weights: FMapWeights) -> np.ndarray:
    """Weights divided by each term's expected value under a random orthogonal ``C``.

    For Haar-random orthogonal ``C`` (square), ``E‖CA − B‖² = ‖A‖² + ‖B‖²`` (ignoring the constant
    row), ``E Σ mask C² = Σ mask / k`` and ``E‖C X_s − X_t C‖² = ‖X_s‖² + ‖X_t‖² −
    2 tr X_s tr X_t / k``; dividing by these makes the weights relative and scale-free.
    """
    k_t, k_s = problem.lap_mask.shape
    k = max(min(k_t, k_s), 1)
    taus = [
        float(np.sum(problem.A[1:] ** 2) + np.sum(problem.B[1:] ** 2)),
        float(np.sum(problem.lap_mask)) / k,
    ]
    for Xs, Xt in ((problem.D_s, problem.D_t), (problem.O_s, problem.O_t)):
        tr = np.trace(Xs, axis1=1, axis2=2) * np.trace(Xt, axis1=1, axis2=2)
        taus.append(float(np.sum(Xs**2) + np.sum(Xt**2) - 2.0 * np.sum(tr) / k))
    taus.append(float(k))  # ‖CᵀC − I‖² at C = 0
    w = np.array(
        [weights.descr, weights.lap, weights.dcomm, weights.orient, weights.ortho],
        dtype=np.float64,
    )
    scale = np.array([t if t > 1e-30 else 1.0 for t in taus])
    return w / scale


#: Largest ``k_t * k_s`` for which :func:`solve_fmap` assembles the quadratic part of the energy
#: as one dense symmetric matrix (1600, up to ``k = 40``: 20 MB, about 80 MB while it is being
#: assembled); larger maps (``k > 40``) evaluate the operators term by term (:func:`fmap_energy`).
DENSE_MAX = 1600


class _QuadraticEnergy:
    """The energy as ``cᵀQc − 2 w_d ⟨BAᵀ, C⟩ + w_d ‖B‖²`` (every term but area preservation,
    weighted) plus ``w_o ‖CᵀC − I‖²``, with ``Q`` assembled once per problem.

    Every term but area preservation is quadratic in ``C``, so half their Hessian,
    ``Q (k_t k_s)²``, is fixed; with ``c`` the row-major ``vec(C)`` and each term's weight:

    * ``‖CA − B‖²`` contributes ``I ⊗ AAᵀ``;
    * ``Σ mask C²`` its diagonal;
    * ``‖C X_s − X_t C‖²`` contributes ``I ⊗ X_s X_sᵀ + X_tᵀX_t ⊗ I − (K + Kᵀ)`` with
      ``K[(i, j), (i', p)] = Σ_f X_t^f[i, i'] X_s^f[j, p]``, a rearranged product of the stacked
      operators (one GEMM over all of them).

    An evaluation is then one symmetric matrix-vector product (BLAS ``dsymv``) where the
    term-by-term form needs eight batched products of every operator: at ``k = 30`` on one
    core, 0.18 ms against 0.78 ms, the same energy and gradient to 2e-15 relative.
    """

    def __init__(self, problem: FMapProblem, coefficients: np.ndarray) -> None:
        P, coef = problem, coefficients
        k_t, k_s = P.lap_mask.shape
        n = k_t * k_s
        right = coef[0] * (P.A @ P.A.T)  # acts on C from the right: I ⊗ (·)
        left = np.zeros((k_t, k_t))  # acts from the left: (·) ⊗ I
        cross = np.zeros((k_t * k_t, k_s * k_s))
        for w, Xs, Xt in ((coef[2], P.D_s, P.D_t), (coef[3], P.O_s, P.O_t)):
            if len(Xs) == 0 or w == 0:
                continue
            q = len(Xs)
            right += w * np.einsum("fij,fkj->ik", Xs, Xs, optimize=True)
            left += w * np.einsum("fji,fjk->ik", Xt, Xt, optimize=True)
            cross += w * (Xt.reshape(q, k_t * k_t).T @ Xs.reshape(q, k_s * k_s))
        K = cross.reshape(k_t, k_t, k_s, k_s).transpose(0, 2, 1, 3).reshape(n, n)
        Q = -(K + K.T)
        blocks = Q.reshape(k_t, k_s, k_t, k_s)
        rows, cols = np.arange(k_t), np.arange(k_s)
        blocks[rows, :, rows, :] += right
        blocks[:, cols, :, cols] += left
        Q[np.diag_indices(n)] += coef[1] * P.lap_mask.ravel()
        self.hessian = Q  # symmetric: Q.T is its Fortran-ordered self, what dsymv reads
        self.linear = (coef[0] * (P.B @ P.A.T)).ravel()
        self.constant = coef[0] * float(np.sum(P.B**2))
        self.ortho = float(coef[4])
        self.shape = (k_t, k_s)

    def __call__(self, x: np.ndarray) -> tuple[float, np.ndarray]:
        k_t, k_s = self.shape
        Qx = dsymv(1.0, self.hessian.T, x)
        C = x.reshape(k_t, k_s)
        G = C.T @ C
        G[np.diag_indices(k_s)] -= 1.0
        energy = float(x @ Qx) - 2.0 * float(self.linear @ x) + self.constant
        energy += self.ortho * float(np.vdot(G, G))
        grad = 2.0 * (Qx - self.linear) + (4.0 * self.ortho) * (C @ G).ravel()
        return energy, grad


def solve_fmap(
    problem: FMapProblem,
    weights: FMapWeights = FMapWeights(),
    *,
    C0: np.ndarray | None = None,
    max_iter: int = 300,
) -> np.ndarray:
    """Minimise the energy with L-BFGS-B and the analytic gradient.

    Up to :data:`DENSE_MAX` unknowns the quadratic part is evaluated through its assembled
    Hessian (:class:`_QuadraticEnergy`), beyond that term by term (:func:`fmap_energy`); both
    give the same energy and gradient to rounding.

    Args:
        problem: reduced operators from :func:`build_problem`.
        weights: relative weights.
        C0: ``(k_t, k_s)`` initial map (default zeros except ``C[0, 0] = ±1`` matching the
            constant functions).
        max_iter: L-BFGS-B iteration cap.

    Returns:
        ``C_ts (k_t, k_s)``.
    """
    k_t, k_s = problem.lap_mask.shape
    coef = _coefficients(problem, weights)
    if C0 is None:
        C0 = np.zeros((k_t, k_s))
        C0[0, 0] = 1.0

    fun: Callable[[np.ndarray], tuple[float, np.ndarray]]
    if k_t * k_s <= DENSE_MAX:
        fun = _QuadraticEnergy(problem, coef)
    else:

        def fun(x: np.ndarray) -> tuple[float, np.ndarray]:
            energy, grad = fmap_energy(x.reshape(k_t, k_s), problem, coef)
            return energy, grad.ravel()

    x, _, _ = fmin_l_bfgs_b(
        fun, np.asarray(C0, dtype=np.float64).ravel(), maxiter=max_iter, factr=1e6, pgtol=1e-8
    )
    return x.reshape(k_t, k_s)
