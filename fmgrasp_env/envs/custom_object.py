"""A user's own source / target mesh pair as an environment object.

``FMGraspEnv(object=None, source_mesh=..., target_mesh=...)`` builds a :class:`CustomObject`:
the target is rested on the table like the dataset meshes (vertex order kept), decomposed into
convex collision hulls, and given a mass and a friction; grasps are planned on the source
rested the same way. An optional ground-truth file gives, for each target vertex, the source
vertex at the same material point; without it the part test and the oracle are unavailable.

Input is checked when it is loaded: meshes are in metres, and one whose bounding-box diagonal is
outside :data:`SIZE_RANGE` (a mesh in millimetres, a unit cube scaled by mistake) is refused
rather than simulated; the ground-truth file is read by :func:`correspondence.read_map`
(exactly one source index per target vertex, per line), the optional part-label file of the
source by :func:`read_part_labels`. The grasp model is built on the source's wrist-camera scan
(``source="reconstruct"``, the source rested and decomposed into hulls like the target, then
captured as in :mod:`~fmgrasp_env.perception.model_scan`) or on its exact mesh
(``source="model"``). The hull files live in a
:class:`~fmgrasp_env.envs.scratch.ScratchDir` that :meth:`CustomObject.close` removes (they
are rewritten from memory if the object is used again).
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np
from scipy.spatial import cKDTree

from correspondence import Mesh, read_map
from fmgrasp_env.assets import dataset
from fmgrasp_env.caching import LRUCache, array_digest
from fmgrasp_env.envs.scratch import ScratchDir
from fmgrasp_env.envs.source_model import region_point, surface_grasp_model
from fmgrasp_env.errors import InvalidParameterError
from fmgrasp_env.grasping.grasp_model import GraspModel
from fmgrasp_env.perception.model_scan import SourceSurface, source_surface

__all__ = ["SIZE_RANGE", "CustomObject", "PartLabels", "check_object_size", "read_part_labels"]

#: Bounding-box diagonal a custom mesh may have, m: from a 1 cm bead to a 2 m pole. Outside it
#: the gripper (68 mm stroke) and the arm (about 0.8 m reach) have nothing meaningful to do, and
#: a mesh in the wrong units makes the IK and the contact solver fail instead of the grasp.
SIZE_RANGE = (0.01, 2.0)
#: Grasp models memoised per object (one per region and cluster count asked for).
GRASP_MODEL_CACHE_SIZE = 4


def _rest_on_table(vertices: np.ndarray) -> np.ndarray:
    """``(n, 3)`` vertices moved to stand on z = 0, centred in x and y (a copy), m."""
    v = vertices.copy()
    v[:, :2] -= v[:, :2].mean(axis=0)
    v[:, 2] -= v[:, 2].min()
    return v


def _written(obj: dataset.ObjectConfig) -> bool:
    """Whether an object's surface and hull files are still on disk (``close()`` removes them)."""
    paths = [obj.mesh_path, *obj.hull_paths]
    return all(p is not None and Path(p).is_file() for p in paths)


def check_object_size(mesh: Mesh, what: str) -> None:
    """Refuse a mesh whose bounding-box diagonal is outside :data:`SIZE_RANGE`.

    Args:
        mesh: the loaded mesh (vertices in m).
        what: how the message names it (``"target mesh x.obj"``).

    Raises:
        InvalidParameterError: naming the size and the valid range.
    """
    diagonal = float(np.linalg.norm(np.ptp(mesh.vertices, axis=0)))
    lo, hi = SIZE_RANGE
    if not lo <= diagonal <= hi:
        raise InvalidParameterError(
            f"{what}: bounding-box diagonal {diagonal:.3g} m is outside the valid range "
            f"{lo:g}-{hi:g} m (meshes are in metres)"
        )


class PartLabels(SimpleNamespace):
    """Part labels of a source mesh: ``labels`` ``(n,)`` int64 indices into ``names``, and the
    ``default`` part (a name)."""

    labels: np.ndarray
    names: tuple[str, ...]
    default: str


def read_part_labels(path: str | os.PathLike[str], n_vertices: int) -> PartLabels:
    """Read a source part-label file: JSON ``{"names": [...], "labels": [...], "default": ...}``.

    ``labels`` holds one entry per source vertex, in the mesh file's vertex order: an index into
    ``names`` or a name from it. ``default`` (optional, a name) is the part selected when no
    ``region`` is given; without it the first name.

    Raises:
        InvalidParameterError: a missing or unreadable file, a label count other than
            ``n_vertices``, an unknown label or default, or duplicate names.
    """
    where = os.fspath(path)
    try:
        data = json.loads(Path(path).read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise InvalidParameterError(f"part-label file {where} not found") from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise InvalidParameterError(f"part-label file {where} is not valid JSON: {exc}") from None
    if not isinstance(data, dict) or not {"names", "labels"} <= data.keys():
        raise InvalidParameterError(
            f"part-label file {where}: expected an object with 'names' and 'labels'"
        )
    names = data["names"]
    if (
        not isinstance(names, list)
        or not names
        or not all(isinstance(n, str) and n for n in names)
        or len(set(names)) != len(names)
    ):
        raise InvalidParameterError(
            f"part-label file {where}: 'names' must be a list of distinct non-empty names"
        )
    raw = data["labels"]
    if not isinstance(raw, list) or len(raw) != n_vertices:
        got = len(raw) if isinstance(raw, list) else type(raw).__name__
        raise InvalidParameterError(
            f"part-label file {where}: 'labels' must hold one label per source vertex "
            f"({n_vertices}), got {got}"
        )
    index = {n: i for i, n in enumerate(names)}
    labels = np.empty(n_vertices, dtype=np.int64)
    for v, lab in enumerate(raw):
        if isinstance(lab, str) and lab in index:
            labels[v] = index[lab]
        elif isinstance(lab, int) and not isinstance(lab, bool) and 0 <= lab < len(names):
            labels[v] = lab
        else:
            raise InvalidParameterError(
                f"part-label file {where}: label {lab!r} of vertex {v} is not a part; "
                f"valid: 0-{len(names) - 1} or {', '.join(names)}"
            )
    default = data.get("default", names[0])
    if not isinstance(default, str) or default not in index:
        raise InvalidParameterError(
            f"part-label file {where}: default {default!r} is not a part; valid: {', '.join(names)}"
        )
    return PartLabels(labels=labels, names=tuple(names), default=str(default))


def _check_positive(name: str, value: float, unit: str) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        v = float("nan")
    if not np.isfinite(v) or v <= 0.0:
        raise InvalidParameterError(f"{name} must be a positive number ({unit}), got {value!r}")
    return v


class CustomObject:
    """A user's source / target mesh pair (plus optional ground truth) as an environment object.

    Args:
        source: mesh file of the source X, on which the grasps are planned (m).
        target: mesh file of the target Y, the object that is simulated (m).
        target_to_source: optional ground-truth file, one source vertex index per target
            vertex, one per line (:func:`correspondence.read_map`).
        mass: of the simulated target, kg (> 0).
        friction: its sliding friction coefficient (> 0).
        source_labels: optional part-label file of the source (:func:`read_part_labels`).

    Raises:
        InvalidParameterError: a mesh outside :data:`SIZE_RANGE`, a non-positive mass or
            friction, or a bad part-label file.
        correspondence.CorrespondenceError: a mesh file that cannot be read or is not a valid
            surface; ``correspondence.MapFileError``: a ground-truth file that is not one index
            per target vertex (the message names the line).
    """

    def __init__(
        self,
        source: str | os.PathLike[str],
        target: str | os.PathLike[str],
        target_to_source: str | os.PathLike[str] | None,
        mass: float,
        friction: float,
        source_labels: str | os.PathLike[str] | None = None,
    ) -> None:
        self.mass = _check_positive("mass", mass, "kg")
        self.friction = _check_positive("friction", friction, "coefficient")
        self.source = Mesh.load(source)
        check_object_size(self.source, f"source mesh {os.fspath(source)}")
        tmesh = Mesh.load(target)
        check_object_size(tmesh, f"target mesh {os.fspath(target)}")
        #: ``(n_target,)`` source vertex id per target vertex, or None without ground truth.
        self.t2s: np.ndarray | None = None
        if target_to_source is not None:
            self.t2s = read_map(target_to_source, tmesh.n_vertices, self.source.n_vertices)
        #: Part labels of the source, or None.
        self.parts: PartLabels | None = None
        if source_labels is not None:
            self.parts = read_part_labels(source_labels, self.source.n_vertices)
        #: The rested source surface (m, object frame) and the shift from the file's frame.
        self.rested_source = self.source.copy_with(_rest_on_table(self.source.vertices))
        self._source_shift = self.rested_source.vertices[0] - self.source.vertices[0]
        self._source_object: dataset.ObjectConfig | None = None
        #: The rested target surface (m, object frame).
        self.mesh = tmesh.copy_with(_rest_on_table(tmesh.vertices))
        # Hulls are kept in memory: the files are only what MuJoCo reads when a scene compiles.
        self._hulls = dataset.convex_decomposition(self.mesh)
        self._files = ScratchDir("fmgrasp_custom_")
        self._target: dataset.ObjectConfig | None = None
        self._grasp_models = LRUCache(GRASP_MODEL_CACHE_SIZE)

    @property
    def target(self) -> dataset.ObjectConfig:
        """The target as a one-part dataset object (rested on the table, hull files on disk)."""
        if self._target is None or not _written(self._target):
            self._target = self._write(
                self._files.path, "target", self.mesh, self._hulls, config=-1, parts=None
            )
        return self._target

    def close(self) -> None:
        """Remove the hull files (they are written again if :attr:`target` is used later)."""
        self._files.close()

    def source_object(self) -> dataset.ObjectConfig:
        """The rested source as a dataset object with hull files (what a scan places on the
        table), labelled when a part-label file was given; its hulls are computed once."""
        if self._source_object is None:
            self._source_hulls = dataset.convex_decomposition(self.rested_source)
        if self._source_object is None or not _written(self._source_object):
            self._source_object = self._write(
                self._files.subdir("source"), "source", self.rested_source,
                self._source_hulls, config=0, parts=self.parts,
            )  # fmt: skip
        return self._source_object

    def _write(
        self,
        folder: Path,
        what: str,
        mesh: Mesh,
        hulls: list[tuple[np.ndarray, np.ndarray]],
        *,
        config: int,
        parts: PartLabels | None,
    ) -> dataset.ObjectConfig:
        """Write ``mesh`` and its hulls to ``folder``: the object MuJoCo loads from them."""
        hull_paths = []
        for j, (hv, hf) in enumerate(hulls):
            path = folder / f"hull_{j:02d}.obj"
            dataset.write_obj(path, hv, hf, f"custom {what} hull {j}")
            hull_paths.append(path)
        mesh_path = folder / f"{what}.obj"
        mesh.save(mesh_path)
        return dataset.ObjectConfig(
            family="custom",
            config=config,
            mesh=mesh,
            labels=np.zeros(mesh.n_vertices, dtype=np.int64) if parts is None else parts.labels,
            part_names=("object",) if parts is None else parts.names,
            default_region="object" if parts is None else parts.default,
            mass=self.mass,
            friction=self.friction,
            magnitude=float("nan") if config < 0 else 0.0,
            params=np.zeros(0),
            mesh_path=mesh_path,
            hull_paths=tuple(hull_paths),
        )

    def grasp_model(
        self,
        region: str | int | np.ndarray | None,
        n_regions: int,
        *,
        T_world_source: np.ndarray,
        source: str = "reconstruct",
        noise: Any = None,
    ) -> tuple[GraspModel, SourceSurface]:
        """The source surface, segmented, ``region`` selected and its grasps planned (memoised).

        Args:
            region: a part name (needs the part-label file), a k-means cluster id, or a 3D
                point in the source mesh file's own frame (the cluster nearest to it);
                ``None`` selects the labelled default part, else cluster 0. A cluster id keeps
                its meaning only within one ``source`` mode.
            n_regions: number of k-means clusters.
            T_world_source: ``(4, 4)`` where the rested exact source stands while planning
                (``source="model"``), world, m; a scan stands where it was captured.
            source: ``"reconstruct"`` (the source's scan) or ``"model"`` (its exact mesh).
            noise: the wrist camera's depth noise, for the scan.

        Returns:
            The grasp model and the surface it was planned on.

        Raises:
            InvalidParameterError: a part name without a part-label file.
        """
        if region is None:
            region = 0 if self.parts is None else self.parts.default
        if isinstance(region, str) and self.parts is None:
            raise InvalidParameterError(
                f"region {region!r} names a part, but the custom source has no part-label file "
                "(source_labels=); give a cluster id or a 3D point"
            )
        if not isinstance(region, str | int | np.integer):
            # A point in the file's frame, moved with the source when it was rested.
            point = region_point(region)
            region = point + self._source_shift if point.shape == (3,) else point
        key = array_digest(
            np.asarray(region), n_regions, np.asarray(T_world_source, dtype=float), source,
            repr(noise),
        )  # fmt: skip

        def plan() -> tuple[GraspModel, SourceSurface]:
            obj: Any = (
                self.source_object()
                if source == "reconstruct"
                else SimpleNamespace(mesh=self.rested_source)
            )
            surface = source_surface(obj, source, T_world_model=T_world_source, noise=noise)
            parts = self.parts
            gm = surface_grasp_model(
                surface, region, n_regions=n_regions, seed=0, name="custom",
                labels=None if parts is None else parts.labels,
                part_names=() if parts is None else parts.names,
                default_region="" if parts is None else parts.default,
            )  # fmt: skip
            return gm, surface

        return self._grasp_models.get("grasp_model", key, plan)

    def source_to_true_target(self) -> np.ndarray | None:
        """``(n_source,)`` for each source vertex a target vertex at its material point, or None.

        The nearest target vertex whose ground-truth source vertex coincides with it.
        """
        if self.t2s is None:
            return None
        tree = cKDTree(self.source.vertices[self.t2s])
        return tree.query(self.source.vertices)[1]

    def target_region(self, true_region: np.ndarray) -> np.ndarray:
        """Target vertex ids whose ground-truth source vertex is in ``true_region`` (source
        vertex ids of the true mesh; empty without ground truth), for the part test."""
        if self.t2s is None:
            return np.zeros(0, dtype=np.int64)
        return np.flatnonzero(np.isin(self.t2s, true_region)).astype(np.int64)
