"""The perceived source: the model object C0 scanned once with the wrist camera.

In the paper (Sec. III) the source X of the grasp model is "the full surface of the source object,
reconstructed from C_X", not the object's exact mesh: the model object and its deformed version
go through the same 15-view capture and Poisson reconstruction, so the functional map compares
two surfaces with the same kind of sampling and the same kind of errors. :func:`scan_model_object`
does that for a source object. It is placed at one fixed seeded pose on the table
(:data:`SCAN_SEED`), as a robot scans its model object once, captured with
:func:`~fmgrasp_env.perception.capture.capture_and_reconstruct`, and the result is kept in
memory and on disk (:func:`scan_cache_dir`).

The result is a :class:`SourceSurface`: the surface the regions, the chosen region and the
grasp model are built on, in the object's own frame, with the nearest-vertex links to the true
source surface both ways. Part labels reach the scan from the true surface through those links,
and the part test and the oracle's ground truth, which stay on the true object, go back
through them. ``SourceSurface.exact`` is the same interface for the exact mesh
(``source="model"``), where both links are the identity.
"""

from __future__ import annotations

import dataclasses
import os
import tempfile
import zipfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from scipy.spatial import cKDTree

from correspondence.mesh import Mesh
from fmgrasp_env.caching import LRUCache, array_digest
from fmgrasp_env.errors import InvalidParameterError
from fmgrasp_env.frames import transform_points

__all__ = [
    "SCAN_SEED",
    "SOURCE_MODES",
    "SourceSurface",
    "scan_cache_dir",
    "scan_model_object",
    "source_surface",
]

#: ``source=`` choices: the wrist-camera scan of the model object (the paper's), or its exact mesh.
SOURCE_MODES = ("reconstruct", "model")
#: Seed of the one placement (position and yaw on the table) and depth noise of every scan.
SCAN_SEED = 20_240_501
#: Bumped whenever a change to capture or reconstruction makes stored scans stale.
SCAN_FORMAT = 5
#: Scans kept in memory per process.
MEMORY_SCANS = 16
#: Environment variable naming the folder for stored scans; ``off`` keeps them in memory only.
CACHE_ENV = "FMGRASP_CACHE_DIR"

_MEMORY = LRUCache(MEMORY_SCANS)


@dataclass(frozen=True, eq=False)
class SourceSurface:
    """The surface a grasp model is planned on, and its links to the true source surface.

    Attributes:
        mesh: the surface, object frame of the source, m.
        T_world_object: ``(4, 4)`` where the source stood when the surface was made (and its
            grasps are planned), world frame.
        to_true: ``(n,)`` for each surface vertex the nearest vertex of the true source.
        from_true: ``(n_true,)`` for each true source vertex the nearest surface vertex.
        mode: ``"reconstruct"`` or ``"model"`` (:data:`SOURCE_MODES`).
    """

    mesh: Mesh
    T_world_object: np.ndarray
    to_true: np.ndarray
    from_true: np.ndarray
    mode: str

    @classmethod
    def exact(cls, mesh: Mesh, T_world_object: np.ndarray) -> SourceSurface:
        """The true source itself (``source="model"``): both links are the identity."""
        ids = np.arange(mesh.n_vertices, dtype=np.int64)
        return cls(mesh, np.asarray(T_world_object, dtype=np.float64), ids, ids, "model")

    @classmethod
    def linked(
        cls, mesh: Mesh, true_vertices: np.ndarray, T_world_object: np.ndarray, mode: str
    ) -> SourceSurface:
        """A surface linked to the true source vertices ``(n_true, 3)`` (same frame) by nearest
        vertices both ways."""
        to_true = cKDTree(true_vertices).query(mesh.vertices)[1].astype(np.int64)
        from_true = cKDTree(mesh.vertices).query(true_vertices)[1].astype(np.int64)
        return cls(mesh, np.asarray(T_world_object, dtype=np.float64), to_true, from_true, mode)

    def carry_labels(self, true_labels: np.ndarray) -> np.ndarray:
        """``(n,)`` the true source's per-vertex labels carried to this surface."""
        return np.asarray(true_labels)[self.to_true]

    def true_region(self, region_vertex_ids: np.ndarray) -> np.ndarray:
        """Sorted true source vertex ids whose nearest surface vertex is in the region."""
        inside = np.zeros(self.mesh.n_vertices, dtype=bool)
        inside[np.asarray(region_vertex_ids, dtype=np.int64)] = True
        return np.flatnonzero(inside[self.from_true]).astype(np.int64)


def scan_cache_dir() -> Path | None:
    """Folder of stored scans: ``$FMGRASP_CACHE_DIR/scans``, else ``~/.cache/fmgrasp/scans``
    (``$XDG_CACHE_HOME`` honoured); None when ``FMGRASP_CACHE_DIR=off``."""
    value = os.environ.get(CACHE_ENV)
    if value is not None and value.strip().lower() in ("off", "none", "0", ""):
        return None
    if value:
        return Path(value).expanduser() / "scans"
    root = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(root) / "fmgrasp" / "scans"


def _key(obj: Any, seed: int, noise: Any) -> str:
    from fmgrasp_env.perception.reconstruct import ReconstructionParams
    from fmgrasp_env.perception.views import CaptureParams

    return array_digest(
        SCAN_FORMAT,
        obj.mesh.vertices,
        obj.mesh.faces,
        float(obj.mass),
        int(seed),
        repr(noise),
        repr(dataclasses.replace(CaptureParams(), noise=noise)),
        repr(ReconstructionParams()),
    )


def _read(path: Path, true_vertices: np.ndarray, name: str) -> SourceSurface | None:
    if not path.is_file():
        return None
    try:
        with np.load(path) as z:
            mesh = Mesh(z["vertices"], z["faces"], name, validate=False)
            T = np.asarray(z["T_world_object"], dtype=np.float64)
    except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile):
        return None  # a damaged file is a miss; the next scan rewrites it
    return SourceSurface.linked(mesh, true_vertices, T, "reconstruct")


def _write(path: Path, surface: SourceSurface) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as fh:
            np.savez(
                fh,
                vertices=surface.mesh.vertices,
                faces=surface.mesh.faces,
                T_world_object=surface.T_world_object,
            )
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def scan_model_object(obj: Any, *, seed: int = SCAN_SEED, noise: Any = None) -> SourceSurface:
    """The wrist-camera reconstruction of a source object (memoised in memory and on disk).

    The object is placed at the seeded random pose of
    :func:`~fmgrasp_env.sim.scene.build_scene` (``seed``), captured from the 15 views and
    reconstructed exactly as a target is; the surface is returned in the object's own frame.

    Args:
        obj: a dataset object (``mesh``, ``mesh_path``, ``hull_paths``, ``mass``, ``friction``).
        seed: placement and depth-noise seed.
        noise: :class:`~fmgrasp_env.perception.camera.DepthNoise` of the wrist camera (default
            none), the same sensor as the targets'.

    Raises:
        PerceptionError: the capture or the reconstruction failed.
    """
    from fmgrasp_env.perception.camera import DepthNoise
    from fmgrasp_env.perception.capture import capture_and_reconstruct
    from fmgrasp_env.perception.views import CaptureParams
    from fmgrasp_env.sim.robot import Robot
    from fmgrasp_env.sim.scene import build_scene

    noise = DepthNoise() if noise is None else noise
    key = _key(obj, seed, noise)
    name = f"{obj.mesh.name or 'source'}_scan"

    def compute() -> SourceSurface:
        folder = scan_cache_dir()
        path = None if folder is None else folder / f"{key}.npz"
        if path is not None:
            stored = _read(path, obj.mesh.vertices, name)
            if stored is not None:
                return stored
        scene = build_scene(obj, rng=np.random.default_rng(seed))
        T = scene.T_world_object()
        rec = capture_and_reconstruct(
            scene, robot=Robot(scene), seed=seed, capture=CaptureParams(noise=noise)
        )
        local = transform_points(np.linalg.inv(T), rec.mesh.vertices)
        surface = SourceSurface.linked(
            rec.mesh.copy_with(local, name=name), obj.mesh.vertices, T, "reconstruct"
        )
        if path is not None:
            try:
                _write(path, surface)
            except OSError:
                pass  # a read-only cache folder costs a rescan next time, not the scan
        return surface

    return _MEMORY.get("scan", key, compute)


def source_surface(
    obj: Any, mode: str, *, T_world_model: np.ndarray, noise: Any = None
) -> SourceSurface:
    """The surface of ``mode`` (:data:`SOURCE_MODES`) for a source object.

    Args:
        obj: the source object (see :func:`scan_model_object`).
        mode: ``"reconstruct"`` (its scan) or ``"model"`` (its exact mesh).
        T_world_model: ``(4, 4)`` where the exact mesh stands while its grasps are planned.
        noise: the wrist camera's depth noise, for ``"reconstruct"``.

    Raises:
        InvalidParameterError: an unknown mode.
        PerceptionError: the scan failed.
    """
    if mode == "model":
        return SourceSurface.exact(obj.mesh, T_world_model)
    if mode == "reconstruct":
        return scan_model_object(obj, noise=noise)
    raise InvalidParameterError(f"unknown source {mode!r}; valid: {', '.join(SOURCE_MODES)}")
