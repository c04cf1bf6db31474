"""Sparse generalised eigensolvers for the low end of ``W φ = λ M φ`` (``M`` diagonal).

Two solvers share one shift-invert spectral transformation, ``T = M^½ (W − σM)⁻¹ M^½`` with a
sparse factor of ``W − σM`` computed once:

* ``"lanczos"`` (default): block Lanczos with full reorthogonalisation and no restarts. Blocks
  of 8 vectors turn the reorthogonalisation into matrix-matrix products and the solves into
  multi-right-hand-side solves, so the basis is read once per block instead of four times per
  vector. Convergence is checked on the block-tridiagonal projection (banded, so a check costs
  little) with the Ritz residuals ``‖B_{j+1} u_last‖`` and the quadratic error bound
  ``min(r, r²/gap)``; it stops once every wanted eigenvalue is accurate to ``tol`` relative.
* ``"arpack"``: scipy's ``eigsh`` (implicitly restarted Lanczos, one vector at a time).

Measured on the dataset's 3000-vertex meshes, 100 pairs, one BLAS thread
(``benchmarks/correspondence.py --eigensolvers``): see ``docs/decisions.md``.
"""

from __future__ import annotations

import numpy as np
import scipy.linalg as la
import scipy.sparse as sp
import scipy.sparse.linalg as sla

from correspondence.errors import InvalidOptionError

__all__ = ["EIGENSOLVERS", "smallest_eigenpairs"]

#: Valid ``solver`` names of :func:`smallest_eigenpairs`.
EIGENSOLVERS = ("lanczos", "arpack")

#: Relative Ritz residual every eigenvector must reach (its angle error is about this over the
#: relative gap to the next eigenvalue).
_VECTOR_TOL = 1e-4

#: Below this size the dense generalised solver is faster than any Krylov method.
_DENSE_BELOW = 600


def _factor(W: sp.csc_matrix, mass: np.ndarray, sigma: float) -> sla.SuperLU:
    # Symmetric mode keeps the fill-reducing ordering's factor (measured a 2x faster solve than
    # partial pivoting). Below 0 the matrix is positive definite and needs no pivoting; an
    # interior shift makes it indefinite, but its diagonal still dominates (the stiffness
    # diagonal is ~10x σ m_i at 3000 vertices), so diagonal pivots with a 0.1 threshold stay
    # accurate (solve residual 4e-14 measured).
    return sla.splu(
        (W - sigma * sp.diags(mass)).tocsc(),
        permc_spec="MMD_AT_PLUS_A",
        diag_pivot_thresh=0.0 if sigma < 0 else 0.1,
        options={"SymmetricMode": True},
    )


def _arpack(
    W: sp.csc_matrix, mass: np.ndarray, count: int, sigma: float, tol: float
) -> tuple[np.ndarray, np.ndarray]:
    n = W.shape[0]
    lu = _factor(W, mass, sigma)
    op = sla.LinearOperator((n, n), matvec=lu.solve, dtype=np.float64)
    v0 = np.random.default_rng(0).standard_normal(n)  # fixed start: deterministic output
    return sla.eigsh(
        W, k=count, M=sp.diags(mass).tocsc(), sigma=sigma, OPinv=op, which="LM", v0=v0, tol=tol
    )


def _orthonormal_block(Y: np.ndarray, basis: np.ndarray, rng: np.random.Generator) -> tuple:
    """``(Q, B)`` with ``Y = Q B``; columns lost to breakdown are replaced by fresh directions."""
    Q, B = np.linalg.qr(Y)
    scale = max(float(np.abs(B).max()), 1e-300)
    weak = np.abs(np.diag(B)) < 1e-10 * scale
    if weak.any():
        # An invariant subspace was found: continue the Krylov space from random directions
        # orthogonal to everything so far (their coupling to the basis is zero).
        R = rng.standard_normal((len(Y), int(weak.sum())))
        for _ in range(2):
            R -= basis @ (basis.T @ R)
            R -= Q[:, ~weak] @ (Q[:, ~weak].T @ R)
        Q[:, weak] = np.linalg.qr(R)[0]
        B[weak] = 0.0
    return Q, B


def _block_lanczos(
    W: sp.csc_matrix, mass: np.ndarray, count: int, sigma: float, tol: float, block: int = 8
) -> tuple[np.ndarray, np.ndarray]:
    """The ``count`` eigenpairs nearest ``σ`` (largest ``|θ|``, ``θ = 1 / (λ − σ)``)."""
    n = W.shape[0]
    b = block
    root = np.sqrt(mass)[:, None]
    lu = _factor(W, mass, sigma)
    k = count
    guard = max(3, k // 20)  # Ritz values past the wanted ones: the gap of the error bound
    want = k + guard
    max_blocks = max(2, (min(n, 8 * want) - b) // b)
    first_check = -(-int(2.2 * want) // b)  # shift-invert Lanczos needs ~2k vectors
    every = max(1, round(0.15 * want / b))
    rng = np.random.default_rng(0)  # fixed start: deterministic output
    Q = np.empty((n, (max_blocks + 1) * b), order="F")  # contiguous blocks
    band = np.zeros((b + 1, max_blocks * b))  # upper band of the projection Qᵀ T Q
    Q[:, :b] = np.linalg.qr(rng.standard_normal((n, b)))[0]
    r_up, c_up = np.triu_indices(b)
    r_lo, c_lo = np.tril_indices(b)
    B_prev = None
    theta = U = None
    for j in range(max_blocks):
        lo, hi = j * b, (j + 1) * b
        Y = root * lu.solve(root * Q[:, lo:hi])
        P = Q[:, :hi]
        # The three-term recurrence (this block and the previous one) removes the large
        # components; one full pass against every earlier vector then restores orthogonality
        # to ~1e-12 (measured), a second full pass changed eigenvalues by < 1e-11.
        near = Q[:, max(lo - b, 0) : hi]
        h = near.T @ Y
        Y -= near @ h
        h2 = P.T @ Y
        Y -= P @ h2
        D = h[-b:] + h2[lo:hi]
        D = 0.5 * (D + D.T)
        Qn, B = _orthonormal_block(Y, P, rng)
        Q[:, hi : hi + b] = Qn
        band[b + r_up - c_up, lo + c_up] = D[r_up, c_up]
        if B_prev is not None:
            band[r_lo - c_lo, lo + c_lo] = B_prev[c_lo, r_lo]
        B_prev = B
        dim = hi
        last = j == max_blocks - 1 or dim + b > n
        if last or (j + 1 >= first_check and (j + 1 - first_check) % every == 0):
            top = min(want, dim)
            # The dense solve of the small projection beats LAPACK's banded one here (10 ms
            # against 18 ms at 300 × 300 with 110 vectors).
            H = np.zeros((dim, dim))
            for d in range(b + 1):
                idx = np.arange(d, dim)
                H[idx - d, idx] = band[b - d, d:dim]
            theta, U = np.linalg.eigh(H, UPLO="U")
            order = np.argsort(-np.abs(theta))[:top]  # nearest σ first
            theta, U = theta[order], U[:, order]
            if top >= want:
                res = np.linalg.norm(B @ U[lo:hi, :k], axis=0)
                size = np.abs(theta)
                gap = np.maximum(size[:k] - size[want - 1], 1e-300)
                err = np.minimum(res, res**2 / gap)
                # Eigenvalues to ``tol`` (quadratic bound) and eigenvectors to ~1e-4 (residual).
                if np.all(err <= tol * size[:k]) and np.all(res <= _VECTOR_TOL * size[:k]):
                    break
            if last:
                raise InvalidOptionError(
                    f"block Lanczos did not converge to {tol:g} in {dim} vectors; "
                    "use eigensolver='arpack'"
                )
    assert theta is not None and U is not None
    evecs = (Q[:, :dim] @ U[:, :k]) / root
    return sigma + 1.0 / theta[:k], evecs


def smallest_eigenpairs(
    stiffness: sp.spmatrix,
    mass: np.ndarray,
    k: int,
    *,
    solver: str = "lanczos",
    tol: float | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """The ``k`` smallest eigenpairs of ``W φ = λ M φ``, ascending, ``M``-orthonormal.

    Args:
        stiffness: ``(n, n)`` symmetric positive semi-definite ``W``.
        mass: ``(n,)`` positive diagonal of ``M``.
        k: number of eigenpairs, ``1 <= k < n``.
        solver: one of :data:`EIGENSOLVERS`.
        tol: relative accuracy of every eigenvalue of the shift-inverted problem (``"lanczos"``:
            by the residual bound, default 1e-7; ``"arpack"``: its own ``tol``, default 1e-9).
            Both defaults leave the eigenvalues within 1e-9 relative of a ``tol=0`` ARPACK
            solve on the dataset meshes.

    Returns:
        ``(evals (k,), evecs (n, k))``, unsorted signs.
    """
    if solver not in EIGENSOLVERS:
        raise InvalidOptionError(
            f"eigensolver {solver!r} unknown; valid: {', '.join(EIGENSOLVERS)}"
        )
    n = stiffness.shape[0]
    if not 1 <= k < n:
        raise InvalidOptionError(f"number of eigenpairs k={k} must lie in [1, {n - 1}]")
    W = sp.csc_matrix(stiffness)
    if n < _DENSE_BELOW:
        evals, evecs = la.eigh(W.toarray(), np.diag(mass), subset_by_index=(0, k - 1))
        return evals, evecs
    run = _arpack if solver == "arpack" else _block_lanczos
    tol = (1e-9 if solver == "arpack" else 1e-7) if tol is None else tol
    count = min(k + max(5, k // 10), n - 1)
    for sigma in _shifts(k, float(mass.sum())):
        evals, evecs = run(W, mass, count, sigma, tol)
        order = np.argsort(evals)
        evals, evecs = evals[order], evecs[:, order]
        # The eigenpairs nearest σ are the lowest ones iff they reach down to the constant
        # function's λ = 0 (every closed or Neumann surface has it).
        if sigma < 0 or evals[0] <= 1e-8 * max(float(evals[-1]), 1.0):
            return evals[:k], evecs[:, :k]
    raise AssertionError("unreachable: the last shift is negative")  # pragma: no cover


def _shifts(k: int, area: float) -> list[float]:
    """Shifts to try, interior first. Weyl's law puts ``λ_j ≈ 4πj / area``; a shift at 0.8 of
    the estimate of ``λ_{k/2}`` sits inside the wanted interval, where the shift-inverted
    spectrum separates the wanted eigenvalues twice as well as a shift below 0 (measured: 30-45 %
    fewer Krylov vectors for 100 pairs). If the surface's spectrum runs lower than Weyl's
    estimate the eigenpairs found miss ``λ = 0`` and the next, smaller shift is tried; the last
    one, below 0, always finds the lowest ones."""
    if k < 20:
        return [-1e-2 * area]
    weyl = 0.8 * 4.0 * np.pi * (k / 2) / area
    return [weyl, weyl / 4.0, -1e-2 * area]
