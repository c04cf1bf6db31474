"""A bounded cache of Laplace–Beltrami spectra, keyed by the surface's intrinsic geometry.

The spectrum of a mesh depends only on its connectivity and edge lengths (the cotangent and the
intrinsic-Delaunay Laplacians are intrinsic, and spectra are computed at unit area), so the key
is a digest of the faces and of the edge lengths relative to the longest, quantised to 2⁻³⁰: a
copy of the mesh moved, turned or scaled finds the same entry, as every trial of one grasp
model's source does. A rounding boundary can only cost a recomputation, never a wrong spectrum.

Entries live in memory (least recently used first out, at most ``maxsize``) and, if a folder is
set, on disk as ``<key>.npz`` (written atomically, so parallel workers can share the folder).
Set the folder with :func:`configure_spectrum_cache` or the ``FMGRASP_SPECTRUM_CACHE``
environment variable.
"""

from __future__ import annotations

import hashlib
import os
import tempfile
from collections import OrderedDict
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import scipy.sparse as sp

from correspondence.errors import InvalidOptionError

if TYPE_CHECKING:
    from correspondence.laplacian import Spectrum
    from correspondence.mesh import Mesh

__all__ = ["SpectrumCache", "configure_spectrum_cache", "intrinsic_key", "spectrum_cache"]


def intrinsic_key(mesh: Mesh, *parts: object) -> str:
    """Digest of ``mesh``'s faces and relative edge lengths, plus ``parts`` (options)."""
    edges = mesh.edges
    lengths = np.linalg.norm(mesh.vertices[edges[:, 0]] - mesh.vertices[edges[:, 1]], axis=1)
    quantised = np.round(lengths * (2.0**30 / max(float(lengths.max()), 1e-300))).astype(np.int64)
    h = hashlib.blake2b(digest_size=16)
    for a in (np.ascontiguousarray(mesh.faces, dtype=np.int64), quantised):
        h.update(f"{a.shape}".encode())
        h.update(a.tobytes())
    h.update(repr(parts).encode())
    return h.hexdigest()


class SpectrumCache:
    """In-memory LRU of spectra with an optional folder behind it.

    Args:
        maxsize: spectra kept in memory (each ~2.4 MB at 3000 vertices and 100 pairs).
        directory: folder of ``.npz`` files, or None for memory only.
    """

    def __init__(self, maxsize: int = 16, directory: str | os.PathLike[str] | None = None) -> None:
        if maxsize < 1:
            raise InvalidOptionError(f"spectrum cache maxsize must be >= 1, got {maxsize}")
        self.maxsize = int(maxsize)
        self.directory = Path(directory) if directory is not None else None
        self._entries: OrderedDict[str, Spectrum] = OrderedDict()
        self.hits = 0
        self.misses = 0

    def __len__(self) -> int:
        return len(self._entries)

    def get(self, key: str, k: int) -> Spectrum | None:
        """The cached spectrum of ``key`` with at least ``k`` pairs, or None."""
        spec = self._entries.get(key)
        if spec is None and self.directory is not None:
            spec = self._read(key)
            if spec is not None:
                self._remember(key, spec)
        if spec is None or len(spec.evals) < k:
            self.misses += 1
            return None
        self.hits += 1
        self._entries.move_to_end(key)
        return spec

    def put(self, key: str, spec: Spectrum) -> None:
        """Store ``spec`` under ``key`` (in memory, and on disk if a folder is set)."""
        self._remember(key, spec)
        if self.directory is not None:
            self._write(key, spec)

    def clear(self) -> None:
        """Forget the in-memory entries (files stay)."""
        self._entries.clear()

    def _remember(self, key: str, spec: Spectrum) -> None:
        self._entries[key] = spec
        self._entries.move_to_end(key)
        while len(self._entries) > self.maxsize:
            self._entries.popitem(last=False)

    def _path(self, key: str) -> Path:
        assert self.directory is not None
        return self.directory / f"{key}.npz"

    def _read(self, key: str) -> Spectrum | None:
        from correspondence.laplacian import Spectrum

        path = self._path(key)
        if not path.is_file():
            return None
        try:
            with np.load(path) as z:
                n = int(z["n"])
                W = sp.csr_matrix((z["data"], z["indices"], z["indptr"]), shape=(n, n))
                return Spectrum(z["evals"], z["evecs"], z["mass"], W, bool(z["robust"]))
        except (OSError, ValueError, KeyError):
            return None  # a damaged file is a miss; the next put rewrites it

    def _write(self, key: str, spec: Spectrum) -> None:
        assert self.directory is not None
        self.directory.mkdir(parents=True, exist_ok=True)
        W = sp.csr_matrix(spec.stiffness)
        fd, tmp = tempfile.mkstemp(dir=self.directory, suffix=".tmp")
        try:
            with os.fdopen(fd, "wb") as fh:
                np.savez(
                    fh,
                    evals=spec.evals,
                    evecs=spec.evecs,
                    mass=spec.mass,
                    data=W.data,
                    indices=W.indices,
                    indptr=W.indptr,
                    n=W.shape[0],
                    robust=spec.robust,
                )
            os.replace(tmp, self._path(key))
        except BaseException:
            Path(tmp).unlink(missing_ok=True)
            raise


_CACHE = SpectrumCache(directory=os.environ.get("FMGRASP_SPECTRUM_CACHE") or None)


def spectrum_cache() -> SpectrumCache:
    """The process's spectrum cache (used by :func:`~correspondence.laplacian.mesh_spectrum`)."""
    return _CACHE


def configure_spectrum_cache(
    maxsize: int = 16, directory: str | os.PathLike[str] | None = None
) -> SpectrumCache:
    """Replace the process's spectrum cache; returns the new one."""
    global _CACHE
    _CACHE = SpectrumCache(maxsize, directory)
    return _CACHE
