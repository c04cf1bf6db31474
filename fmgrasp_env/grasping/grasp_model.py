"""The grasp model ``M = {G⁰_S, S_X, X}`` of the paper: ranked region grasps, the region and the
source surface, saved as plain files (``<stem>.npz`` for arrays, ``<stem>.json`` for metadata).

The source mesh is kept in its object frame together with ``T_world_object``, the pose it had
when the grasps were planned; the grasps themselves are in the world frame
(``docs/conventions.md``).
"""

from __future__ import annotations

import json
import os
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from scipy.spatial import cKDTree

from correspondence.mesh import Mesh
from fmgrasp_env.errors import EmptyRegionError, PlannerError
from fmgrasp_env.frames import transform_points
from fmgrasp_env.grasping.contacts import face_centres, pad_patches
from fmgrasp_env.grasping.grasp_set import (
    DEFAULT_PARAMS,
    GraspSet,
    LoCoMoParams,
    filter_grasps_in_region,
)
from fmgrasp_env.grasping.planner import plan_grasps_on_mesh
from fmgrasp_env.sim.gripper import PG70, GripperGeometry

__all__ = [
    "FORMAT_VERSION",
    "GraspModel",
    "build_grasp_model",
    "build_region_grasp_model",
    "centre_of_mass",
]

#: Default contact margin inside the region, m: contacts are chosen at least this far from the
#: rest of the surface so the pads' patches stay in the region. A wider margin keeps the pads
#: further from neighbouring parts but leaves small or slender regions with few contacts, which
#: can cost them their best grasps; 10 mm (two thirds of half the pad width) balances the two
#: (measurements in ``docs/decisions.md``).
REGION_MARGIN = 0.010

#: The pad patch of the region check: hits within this of the first touch count, m.
PATCH_DEPTH = 0.003

#: Rays per pad side in the region check (a ``PATCH_GRID × PATCH_GRID`` grid over each pad).
PATCH_GRID = 5

#: Bumped whenever the file layout changes; :meth:`GraspModel.load` refuses other versions.
FORMAT_VERSION = 1


def centre_of_mass(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """``(3,)`` centre of mass of a closed surface at uniform density (signed tetrahedra), m.

    Falls back to the area-weighted surface centroid when the enclosed volume is ~0.
    """
    t = vertices[faces]
    vol = np.einsum("ij,ij->i", t[:, 0], np.cross(t[:, 1], t[:, 2])) / 6.0
    if abs(vol.sum()) > 1e-12:
        return (vol[:, None] * t.sum(axis=1) / 4.0).sum(axis=0) / vol.sum()
    area = 0.5 * np.linalg.norm(np.cross(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0]), axis=1)
    return (area[:, None] * t.mean(axis=1)).sum(axis=0) / max(area.sum(), 1e-30)


@dataclass(frozen=True, eq=False)
class GraspModel:
    """Ranked grasps of one region of a source object.

    Attributes:
        grasps: the region's grasps (G⁰_S), best first, world frame; ``contact_ids`` are vertex
            ids of ``mesh``.
        region_vertex_ids: ``(k,)`` sorted vertex ids of the region S_X in ``mesh``.
        mesh: the full source surface X, object frame, m.
        T_world_object: ``(4, 4)`` pose of ``mesh`` when the grasps were planned.
        region_name: label of the region (part name or ``"cluster <id>"``), for reports.
        table_height: z of the table plane used by the planner, world frame, m.
    """

    grasps: GraspSet
    region_vertex_ids: np.ndarray
    mesh: Mesh
    T_world_object: np.ndarray
    region_name: str = ""
    table_height: float = 0.0

    def __len__(self) -> int:
        return len(self.grasps)

    @property
    def vertices_world(self) -> np.ndarray:
        """``(n, 3)`` source vertices placed in the world frame, m."""
        return transform_points(self.T_world_object, self.mesh.vertices)

    @property
    def region_vertices_world(self) -> np.ndarray:
        """``(k, 3)`` region vertices in the world frame, m."""
        return self.vertices_world[self.region_vertex_ids]

    def first_feasible(self, is_feasible: Callable[[np.ndarray, float], bool]) -> int:
        """Rank of the best grasp ``is_feasible(T_world_tool, opening)`` accepts (e.g. an IK
        check of grasp and pre-grasp), as the paper executes the top *feasible* grasp.

        Raises:
            EmptyRegionError: no grasp is feasible.
        """
        for k in range(len(self.grasps)):
            if is_feasible(self.grasps.T_world_tool[k], float(self.grasps.opening[k])):
                return k
        raise EmptyRegionError(
            f"none of the {len(self.grasps)} grasps of {self.region_name or 'the region'} is "
            f"feasible; move the object or choose another region"
        )

    def save(self, stem: str | os.PathLike[str]) -> tuple[Path, Path]:
        """Write ``<stem>.npz`` and ``<stem>.json``; returns both paths."""
        stem = Path(stem)
        stem.parent.mkdir(parents=True, exist_ok=True)
        npz, meta = stem.with_name(stem.name + ".npz"), stem.with_name(stem.name + ".json")
        arrays: dict[str, np.ndarray] = {
            "vertices": self.mesh.vertices,
            "faces": self.mesh.faces,
            "region_vertex_ids": self.region_vertex_ids,
            "T_world_object": self.T_world_object,
        }
        arrays.update({f"grasp_{k}": v for k, v in self.grasps.arrays().items()})
        np.savez_compressed(npz, allow_pickle=False, **arrays)
        info = {
            "format_version": FORMAT_VERSION,
            "mesh_name": self.mesh.name,
            "region_name": self.region_name,
            "table_height": self.table_height,
            "n_grasps": len(self.grasps),
            "n_region_vertices": len(self.region_vertex_ids),
            "planner_params": self.grasps.params.to_dict(),
            "arrays": npz.name,
        }
        meta.write_text(json.dumps(info, indent=2) + "\n", encoding="utf-8")
        return npz, meta

    @classmethod
    def load(cls, stem: str | os.PathLike[str]) -> GraspModel:
        """Read a model written by :meth:`save` (``stem`` with or without extension).

        Raises:
            PlannerError: missing files or a different ``format_version``.
        """
        stem = Path(stem)
        if stem.suffix in (".npz", ".json"):
            stem = stem.with_suffix("")
        npz, meta = stem.with_name(stem.name + ".npz"), stem.with_name(stem.name + ".json")
        missing = [str(p) for p in (npz, meta) if not p.is_file()]
        if missing:
            raise PlannerError(f"grasp model files not found: {', '.join(missing)}")
        info = json.loads(meta.read_text(encoding="utf-8"))
        if info.get("format_version") != FORMAT_VERSION:
            raise PlannerError(
                f"{meta}: format_version {info.get('format_version')!r} is not supported; "
                f"valid: {FORMAT_VERSION}"
            )
        with np.load(npz) as data:
            arrays = {k: data[k] for k in data.files}
        grasps = GraspSet(
            **{k: arrays[f"grasp_{k}"] for k in GraspSet.ARRAYS},
            params=LoCoMoParams.from_dict(info["planner_params"]),
        )
        mesh = Mesh(arrays["vertices"], arrays["faces"], info.get("mesh_name", ""), validate=False)
        return cls(
            grasps=grasps,
            region_vertex_ids=arrays["region_vertex_ids"],
            mesh=mesh,
            T_world_object=arrays["T_world_object"],
            region_name=str(info.get("region_name", "")),
            table_height=float(info.get("table_height", 0.0)),
        )


def build_grasp_model(
    mesh: Mesh,
    region_vertex_ids: np.ndarray,
    *,
    T_world_object: np.ndarray | None = None,
    table_height: float = 0.0,
    params: LoCoMoParams = DEFAULT_PARAMS,
    gripper: GripperGeometry = PG70,
    region_name: str = "",
    weight_by_com: bool = False,
    region_margin: float | None = None,
    patch_check: bool = True,
) -> GraspModel:
    """Plan LoCoMo grasps on the whole source mesh and keep those inside the region.

    Contacts are restricted to the region while planning (every vertex still counts for
    collisions), so the list is not truncated by better grasps elsewhere; the region filter
    G⁰ → G⁰_S is then applied explicitly.

    Args:
        mesh: source surface X in its object frame.
        region_vertex_ids: ``(k,)`` vertex ids of the selected region S_X.
        T_world_object: ``(4, 4)`` pose of the mesh on the table; identity if ``None``.
        table_height: z of the table plane in the world frame, m.
        params: planner parameters.
        gripper: jaw geometry.
        region_name: label stored with the model.
        weight_by_com: weight the LoCoMo score by the lever of gravity about the closing axis,
            with the mesh's uniform-density centre of mass (see ``LoCoMoParams.com_scale``).
            Off by default here: on the exact C0 meshes the weighting prefers pinching the
            cable's plug end to end, which turns in the pads. The environment turns it on
            (:data:`fmgrasp_env.envs.source_model.WEIGHT_BY_COM`): on the scanned source the
            unweighted ranking takes the far side of a hand-wheel's rim, which turns in the
            shake (``docs/decisions.md``).
        region_margin: contacts are chosen at least this far (m) from the rest of the surface,
            so that the pads' contact patches stay in the region after re-planning (default
            :data:`REGION_MARGIN`); the whole region is used when the margin leaves no grasp.
            Without a margin the best-ranked grasps of a region can sit on its edge, where the
            pads also press on the neighbouring part and settle there.
        patch_check: drop grasps whose pad patches (ray-cast, hits within
            :data:`PATCH_DEPTH` of the first touch) reach past the region, unless all do.

    Raises:
        EmptyRegionError: the region is empty or no collision-free grasp fits in it.
    """
    label = region_name or "the selected region"
    ids = _checked_region_ids(region_vertex_ids, mesh.n_vertices, label)
    T = np.eye(4) if T_world_object is None else np.asarray(T_world_object, dtype=np.float64)
    V = transform_points(T, mesh.vertices)
    margin = REGION_MARGIN if region_margin is None else float(region_margin)
    com_world = centre_of_mass(V, mesh.faces) if weight_by_com else None
    grasps = _plan_in_region(V, mesh.faces, ids, margin, com_world, table_height, params, gripper)
    if patch_check:
        grasps = _keep_patches_in_region(V, mesh.faces, grasps, ids, gripper)
    if len(grasps) == 0:
        raise EmptyRegionError(
            f"no collision-free grasp of the gripper (max opening {gripper.max_opening:.3f} m) "
            f"fits with both contacts in {label} ({len(ids)} vertices); choose another region"
        )
    return GraspModel(
        grasps=grasps,
        region_vertex_ids=ids,
        mesh=mesh,
        T_world_object=T,
        region_name=region_name,
        table_height=float(table_height),
    )


def _checked_region_ids(region_vertex_ids: np.ndarray, n_vertices: int, label: str) -> np.ndarray:
    """``(k,)`` sorted unique region vertex ids.

    Raises:
        EmptyRegionError: no id, or an id outside ``[0, n_vertices)``.
    """
    ids = np.unique(np.asarray(region_vertex_ids, dtype=np.int64))
    if len(ids) == 0:
        raise EmptyRegionError(f"{label} holds no vertices")
    if ids[0] < 0 or ids[-1] >= n_vertices:
        raise EmptyRegionError(
            f"{label}: vertex ids must lie in [0, {n_vertices - 1}], got {ids[0]}..{ids[-1]}"
        )
    return ids


def _plan_in_region(
    vertices: np.ndarray,
    faces: np.ndarray,
    region_ids: np.ndarray,
    margin: float,
    com_world: np.ndarray | None,
    table_height: float,
    params: LoCoMoParams,
    gripper: GripperGeometry,
) -> GraspSet:
    """The region's grasps (G⁰_S) with contacts on its interior, else anywhere in it.

    Contacts are restricted to the vertices at least ``margin`` inside the region
    (:func:`_interior`); when that leaves no grasp, or no vertex, or the whole region, the
    region itself is planned.
    """
    inner = _interior(vertices, region_ids, margin)
    for contact_ids in [inner, region_ids] if 0 < len(inner) < len(region_ids) else [region_ids]:
        grasps = plan_grasps_on_mesh(
            vertices,
            faces,
            com_world=com_world,
            table_height=table_height,
            params=params,
            gripper=gripper,
            contact_vertex_ids=contact_ids,
        )
        grasps = filter_grasps_in_region(grasps, region_ids)
        if len(grasps):
            break
    return grasps


def _keep_patches_in_region(
    vertices: np.ndarray,
    faces: np.ndarray,
    grasps: GraspSet,
    region_ids: np.ndarray,
    gripper: GripperGeometry,
) -> GraspSet:
    """The grasps whose pad patches stay in the region; all of them if none or every one does.

    The pads lean on everything within a few millimetres of their first touch, so a contact
    inside the region can still have a neighbouring part's surface within :data:`PATCH_DEPTH`
    of it, and the pads settle there under load.
    """
    inside = _patches_in_region(vertices, faces, grasps, region_ids, gripper)
    if inside.any() and not inside.all():
        return grasps.take(np.flatnonzero(inside))
    return grasps


def _patches_in_region(
    vertices: np.ndarray,
    faces: np.ndarray,
    grasps: GraspSet,
    region_ids: np.ndarray,
    gripper: GripperGeometry,
) -> np.ndarray:
    """``(g,)`` True where both pads' contact patches (:data:`PATCH_GRID` × :data:`PATCH_GRID`
    rays, hits within :data:`PATCH_DEPTH` of the first touch) lie on region vertices."""
    tree = cKDTree(vertices)
    in_region = np.zeros(len(vertices), dtype=bool)
    in_region[region_ids] = True
    ok = np.zeros(len(grasps), dtype=bool)
    centres = face_centres(vertices, faces)
    for i in range(len(grasps)):
        patches, _ = pad_patches(
            vertices, faces, grasps.T_world_tool[i], float(grasps.opening[i]),
            gripper=gripper, grid=PATCH_GRID, within=PATCH_DEPTH, face_centres=centres,
        )  # fmt: skip
        ok[i] = all(len(q) and in_region[tree.query(q)[1]].all() for q in patches)
    return ok


def _interior(vertices: np.ndarray, region_ids: np.ndarray, margin: float) -> np.ndarray:
    """The region's vertices at least ``margin`` from every vertex outside it."""
    outside = np.setdiff1d(np.arange(len(vertices)), region_ids)
    if margin <= 0 or len(outside) == 0:
        return region_ids
    d, _ = cKDTree(vertices[outside]).query(vertices[region_ids])
    return region_ids[d >= margin]


def build_region_grasp_model(
    obj: Any,
    selector: int | str | np.ndarray | None = None,
    *,
    n_regions: int = 7,
    seed: int = 0,
    T_world_object: np.ndarray | None = None,
    table_height: float = 0.0,
    params: LoCoMoParams = DEFAULT_PARAMS,
    gripper: GripperGeometry = PG70,
    weight_by_com: bool = False,
) -> GraspModel:
    """The paper's pipeline on a dataset object: k-means regions, a user pick, region grasps.

    Args:
        obj: a dataset object (``mesh``, ``labels``, ``part_names``, ``default_region``).
        selector: cluster id, part name or 3D point (object frame); ``None`` = the object's
            default part, mapped to the cluster that overlaps it most.
        n_regions: k-means clusters (the paper's N_C = 7).
        seed: k-means seed.
        T_world_object: pose of the object on the table; identity if ``None``.
        table_height: table z, m.
        params: planner parameters.
        gripper: jaw geometry.
        weight_by_com: weight the ranking by the centre of mass's lever
            (:func:`build_grasp_model`).

    Raises:
        RegionError: unknown cluster id or part, or a point off the object.
        EmptyRegionError: no grasp fits in the selected cluster.
    """
    from fmgrasp_env.grasping.regions import segment_kmeans, select_region

    mesh = obj.mesh
    seg = segment_kmeans(mesh.vertices, faces=mesh.faces, n_regions=n_regions, seed=seed)
    sel = select_region(
        seg,
        obj.default_region if selector is None else selector,
        vertices=mesh.vertices,
        part_labels=getattr(obj, "labels", None),
        part_names=getattr(obj, "part_names", None),
    )
    return build_grasp_model(
        mesh, sel.vertex_ids, T_world_object=T_world_object, table_height=table_height,
        params=params, gripper=gripper, region_name=sel.label, weight_by_com=weight_by_com,
    )  # fmt: skip
