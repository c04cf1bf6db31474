"""Spectral point descriptors: wave kernel signature (WKS) and heat kernel signature (HKS).

Both are functions of the unit-area spectrum only, hence invariant to rigid motion, uniform
scale and vertex order, and approximately invariant to isometric deformation.
"""

from __future__ import annotations

import numpy as np

from correspondence.errors import InvalidOptionError

__all__ = ["hks", "normalize_descriptors", "project", "wks"]


def wks(
    evals: np.ndarray,
    evecs: np.ndarray,
    n_energies: int = 50,
    *,
    variance: float = 6.0,
    k: int | None = None,
) -> np.ndarray:
    """Wave kernel signature (Aubry et al. 2011).

    ``WKS(x, e) = Σ_i φ_i(x)² exp(-(e - log λ_i)² / 2σ²) / Σ_i exp(...)`` on log-spaced energies
    spanning ``[log λ_1, log λ_k]``; ``σ = variance × energy step``.

    Args:
        evals: ``(k,)`` eigenvalues, ascending; the first (constant) pair is skipped.
        evecs: ``(n, k)`` eigenfunctions.
        n_energies: number of energies (columns).
        variance: Gaussian width in units of the energy spacing.
        k: use only the first ``k`` eigenpairs (default all).

    Returns:
        ``(n, n_energies)`` descriptors.
    """
    if n_energies < 1:
        raise InvalidOptionError(f"n_energies must be >= 1, got {n_energies}")
    k = len(evals) if k is None else min(k, len(evals))
    lam = np.maximum(np.asarray(evals[1:k], dtype=np.float64), 1e-12)
    phi = np.asarray(evecs[:, 1:k], dtype=np.float64)
    log_l = np.log(lam)
    e_min, e_max = log_l[0], log_l[-1]
    step = (e_max - e_min) / max(n_energies, 2)
    sigma = variance * step
    # Energies kept away from the ends, as in the original paper (margin of 2σ).
    energies = np.linspace(e_min + 2 * sigma, e_max - 2 * sigma, n_energies)
    if not np.all(np.isfinite(energies)) or energies[0] >= energies[-1]:
        energies = np.linspace(e_min, e_max, n_energies)
    coefs = np.exp(-((energies[:, None] - log_l[None, :]) ** 2) / (2 * sigma**2))  # (E, k-1)
    weights = coefs.sum(axis=1)
    return (phi**2) @ coefs.T / weights[None, :]


def hks(
    evals: np.ndarray,
    evecs: np.ndarray,
    n_times: int = 16,
    *,
    k: int | None = None,
) -> np.ndarray:
    """Heat kernel signature (Sun et al. 2009), ``HKS(x, t) = Σ_i exp(-λ_i t) φ_i(x)²``.

    Times are log-spaced in ``[4 ln 10 / λ_k, 4 ln 10 / λ_1]`` and each column is divided by its
    heat trace ``Σ_i exp(-λ_i t)`` so all scales weigh alike.

    Args:
        evals: ``(k,)`` eigenvalues, ascending.
        evecs: ``(n, k)`` eigenfunctions.
        n_times: number of diffusion times (columns).
        k: use only the first ``k`` eigenpairs.

    Returns:
        ``(n, n_times)`` descriptors.
    """
    if n_times < 1:
        raise InvalidOptionError(f"n_times must be >= 1, got {n_times}")
    k = len(evals) if k is None else min(k, len(evals))
    lam = np.maximum(np.asarray(evals[:k], dtype=np.float64), 0.0)
    phi = np.asarray(evecs[:, :k], dtype=np.float64)
    lam1 = lam[1] if k > 1 and lam[1] > 0 else 1.0
    times = np.geomspace(4 * np.log(10) / lam[-1], 4 * np.log(10) / lam1, n_times)
    coefs = np.exp(-np.outer(times, lam))  # (T, k)
    return (phi**2) @ coefs.T / coefs.sum(axis=1)[None, :]


def normalize_descriptors(descr: np.ndarray, mass: np.ndarray) -> np.ndarray:
    """Scale each column to unit ``L²(M)`` norm, ``Σ_x m_x d(x)² = 1``."""
    norms = np.sqrt(np.einsum("ij,i,ij->j", descr, mass, descr))
    return descr / np.maximum(norms, 1e-30)[None, :]


def project(functions: np.ndarray, evecs: np.ndarray, mass: np.ndarray) -> np.ndarray:
    """Spectral coefficients ``Φᵀ M f`` ``(k, p)`` of ``functions (n, p)`` in basis ``(n, k)``."""
    return evecs.T @ (mass[:, None] * functions)
