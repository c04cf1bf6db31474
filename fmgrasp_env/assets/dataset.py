"""The deformable-object dataset: procedural families × five configurations, exact ground truth.

:data:`FAMILIES` are the four families the pipeline was developed and tuned on;
:data:`VALIDATION_FAMILIES` are four more, held out from every tuning decision, each with a
near-symmetry that intrinsic matching cannot resolve. Both load, build and simulate alike.

Every configuration of a family is generated from one template surface (same vertices, same faces),
so the ground-truth correspondence between any two configurations is the identity on vertex ids.
Assets live in ``models/objects/<family>/``::

    family.json          metadata: parts, labels, mass, friction, default region, per-config
                         parameters, magnitude, edge distortion, hull count, CoACD settings
    c0.obj ... c4.obj    surfaces (metres, resting on z = 0, centred in x and y)
    c<k>_hulls/*.obj     convex decomposition (CoACD) used as MuJoCo collision geometry
"""

from __future__ import annotations

import json
import os
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from correspondence import Mesh
from fmgrasp_env.assets.families import FAMILY_TYPES, Family, Template
from fmgrasp_env.assets.families.validation import VALIDATION_TYPES
from fmgrasp_env.errors import DatasetError, UnknownObjectError
from fmgrasp_env.paths import models_dir

__all__ = [
    "COACD_SETTINGS",
    "CONFIGS",
    "FAMILIES",
    "VALIDATION_FAMILIES",
    "ObjectConfig",
    "build",
    "convex_decomposition",
    "edge_distortion",
    "family",
    "load_object",
    "read_obj_vertices",
    "sample_configuration",
    "write_obj",
]

#: The development families (trials and tuning).
FAMILIES: tuple[str, ...] = tuple(FAMILY_TYPES)
#: The held-out validation families, never used for tuning.
VALIDATION_FAMILIES: tuple[str, ...] = tuple(VALIDATION_TYPES)
_TYPES: dict[str, type[Family]] = {**FAMILY_TYPES, **VALIDATION_TYPES}
CONFIGS: tuple[int, ...] = (0, 1, 2, 3, 4)

#: CoACD settings for the families without their own decomposition (teddy, pliers). Threshold 0.05
#: (concavity relative to the bounding-box diagonal) with at most 48 hulls: on the bear and the
#: pliers the hulls add little volume outside the surface (``hull_excess`` in ``family.json``).
#: Rods (cable, pipe) use exact section hulls instead: on a bent rod CoACD fills the inside of
#: each bend even at much finer thresholds, so the hulls hold far more volume than the mesh and
#: fingers would collide with air.
COACD_SETTINGS: dict[str, float | int | bool] = {
    "threshold": 0.05,
    "max_convex_hull": 48,
    "preprocess_resolution": 40,
    "resolution": 1000,
    "mcts_iterations": 100,
    "max_ch_vertex": 64,
    "decimate": True,
    "seed": 0,
}


@dataclass(frozen=True, eq=False)
class ObjectConfig:
    """One configuration of one object family.

    Attributes:
        family: family name (one of :data:`FAMILIES` or :data:`VALIDATION_FAMILIES`).
        config: configuration index (0 = rest model C0), or -1 for a sampled configuration.
        mesh: the surface; vertex ``i`` is the same material point in every configuration.
        labels: ``(n,)`` part index of each vertex into ``part_names``.
        part_names: semantic part names.
        default_region: the family's selected part (cable: plug, teddy: right_arm, ...).
        mass: kg.
        friction: sliding friction coefficient.
        magnitude: deformation magnitude in [0, 1] (0 for C0).
        params: the family's deformation parameters.
        mesh_path: OBJ file of the surface (None for an unsaved sampled configuration).
        hull_paths: OBJ files of the convex pieces, in the mesh's frame.
        distortion: edge-length distortion statistics against C0.
    """

    family: str
    config: int
    mesh: Mesh
    labels: np.ndarray
    part_names: tuple[str, ...]
    default_region: str
    mass: float
    friction: float
    magnitude: float
    params: np.ndarray
    mesh_path: Path | None = None
    hull_paths: tuple[Path, ...] = ()
    distortion: dict[str, float] = field(default_factory=dict)

    def region_vertices(self, name: str | None = None) -> np.ndarray:
        """Vertex ids ``(k,) int64`` of part ``name`` (default: :attr:`default_region`)."""
        name = self.default_region if name is None else name
        if name not in self.part_names:
            raise UnknownObjectError(
                f"unknown part {name!r} of {self.family}; valid: {', '.join(self.part_names)}"
            )
        return np.flatnonzero(self.labels == self.part_names.index(name)).astype(np.int64)

    @property
    def name(self) -> str:
        return f"{self.family}/C{self.config}" if self.config >= 0 else f"{self.family}/sampled"


def family(name: str) -> Family:
    """The :class:`~fmgrasp_env.assets.families.Family` object of ``name``."""
    if name not in _TYPES:
        raise UnknownObjectError(f"unknown object {name!r}; valid: {', '.join(_TYPES)}")
    return _TYPES[name]()


def objects_dir() -> Path:
    return models_dir() / "objects"


def _rest_on_table(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Translate so the surface touches z = 0 from above and its area centroid is at x = y = 0."""
    t = vertices[faces]
    area = 0.5 * np.linalg.norm(np.cross(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0]), axis=1)
    centroid = (area[:, None] * t.mean(axis=1)).sum(axis=0) / area.sum()
    return vertices - np.array([centroid[0], centroid[1], vertices[:, 2].min()])


def edge_distortion(rest: np.ndarray, deformed: np.ndarray, edges: np.ndarray) -> dict[str, float]:
    """Relative edge-length change ``|l' / l - 1|``: mean, 99th percentile and max."""
    l0 = np.linalg.norm(rest[edges[:, 0]] - rest[edges[:, 1]], axis=1)
    l1 = np.linalg.norm(deformed[edges[:, 0]] - deformed[edges[:, 1]], axis=1)
    r = np.abs(l1 / l0 - 1.0)
    return {"mean": float(r.mean()), "p99": float(np.percentile(r, 99)), "max": float(r.max())}


def _config_vertices(fam: Family, template: Template, params: np.ndarray | None) -> np.ndarray:
    v = template.vertices if params is None else fam.deform(template, params)
    return _rest_on_table(v, template.faces)


def convex_decomposition(mesh: Mesh) -> list[tuple[np.ndarray, np.ndarray]]:
    """Convex pieces ``[(vertices, faces), ...]`` of a mesh with :data:`COACD_SETTINGS`."""
    import coacd
    import open3d  # noqa: F401  (open3d must load before coacd, or its import fails: bad_cast)

    coacd.set_log_level("error")
    parts = coacd.run_coacd(coacd.Mesh(mesh.vertices, mesh.faces), **COACD_SETTINGS)
    return [(np.asarray(v, dtype=np.float64), np.asarray(f, dtype=np.int64)) for v, f in parts]


def read_obj_vertices(path: str | os.PathLike[str]) -> np.ndarray:
    """``(n, 3)`` vertex positions of an OBJ file (no faces, no validation: hull pieces)."""
    with open(path, encoding="ascii") as fh:
        return np.array([line.split()[1:4] for line in fh if line.startswith("v ")], dtype=float)


def _inside(mesh: Mesh, points: np.ndarray) -> np.ndarray:
    """Whether each point is inside the closed mesh (open3d ray-parity occupancy)."""
    import open3d as o3d

    scene = o3d.t.geometry.RaycastingScene()
    tensor = o3d.core.Tensor.from_numpy
    scene.add_triangles(
        tensor(mesh.vertices.astype(np.float32)), tensor(mesh.faces.astype(np.uint32))
    )
    occ = scene.compute_occupancy(tensor(points.astype(np.float32)), nsamples=3)
    return occ.numpy().astype(bool)


def hull_excess(
    mesh: Mesh, pieces: list[tuple[np.ndarray, np.ndarray]], n_samples: int = 40_000
) -> float:
    """Volume inside the union of the hulls but outside the mesh, relative to the mesh volume.

    Monte Carlo over the bounding box with a fixed seed (about ±0.01 at 40 000 samples).
    """
    from scipy.spatial import Delaunay

    rng = np.random.default_rng(0)
    lo, hi = mesh.vertices.min(axis=0), mesh.vertices.max(axis=0)
    pts = rng.uniform(lo - 0.002, hi + 0.002, size=(n_samples, 3))
    in_hull = np.zeros(n_samples, dtype=bool)
    for hv, _ in pieces:
        in_hull |= Delaunay(hv).find_simplex(pts) >= 0
    in_mesh = _inside(mesh, pts)
    return float((in_hull & ~in_mesh).sum() / max(in_mesh.sum(), 1))


def chunk_hulls(
    vertices: np.ndarray, faces: np.ndarray, chunks: np.ndarray
) -> list[tuple[np.ndarray, np.ndarray]]:
    """Convex hulls of vertex chunks, each grown by the faces touching it so neighbours overlap."""
    from scipy.spatial import ConvexHull

    pieces = []
    face_chunks = chunks[faces]
    for c in np.unique(chunks):
        touching = (face_chunks == c).any(axis=1)
        ids = np.unique(faces[touching])
        hull = ConvexHull(vertices[ids])
        used = np.unique(hull.simplices)
        remap = np.full(len(ids), -1, dtype=np.int64)
        remap[used] = np.arange(len(used))
        pieces.append((vertices[ids][used], remap[hull.simplices]))
    return pieces


def _collision_pieces(mesh: Mesh, chunks: np.ndarray | None) -> list[tuple[np.ndarray, np.ndarray]]:
    """The family's own section hulls when it has ``chunks``, else a CoACD decomposition."""
    if chunks is None:
        return convex_decomposition(mesh)
    return chunk_hulls(mesh.vertices, mesh.faces, chunks)


def _write_hulls(
    hdir: Path, pieces: list[tuple[np.ndarray, np.ndarray]], header: str
) -> tuple[Path, ...]:
    """Write ``hull_XX.obj`` files and drop pieces left over from an older, longer list."""
    hdir.mkdir(parents=True, exist_ok=True)
    paths = []
    for j, (hv, hf) in enumerate(pieces):
        paths.append(hdir / f"hull_{j:02d}.obj")
        write_obj(paths[-1], hv, hf, f"{header} hull {j}")
    for old in hdir.glob("hull_*.obj"):
        if int(old.stem.split("_")[1]) >= len(pieces):
            old.unlink()
    return tuple(paths)


def write_obj(path: Path, vertices: np.ndarray, faces: np.ndarray, header: str) -> None:
    """Write a triangle mesh (a surface or a collision hull) as OBJ, atomically.

    Readers never see a half-written file: the text goes to ``<path>.tmp``, which then replaces
    ``path``.

    Args:
        path: destination file.
        vertices: ``(n, 3)`` vertex positions, m (written with 7 decimals).
        faces: ``(m, 3)`` zero-based vertex indices per triangle.
        header: text of the ``#`` comment on the first line.
    """
    tmp = Path(f"{path}.tmp")
    with open(tmp, "w", encoding="ascii") as fh:
        fh.write(f"# {header}\n")
        np.savetxt(fh, vertices, fmt="v %.7f %.7f %.7f")
        np.savetxt(fh, faces + 1, fmt="f %d %d %d")
    os.replace(tmp, path)


def build(
    families: Iterable[str] = FAMILIES,
    *,
    seed: int = 0,
    out_dir: str | os.PathLike[str] | None = None,
    hulls: bool = True,
    progress: bool = True,
) -> dict[str, dict]:
    """Regenerate the dataset deterministically and write it under ``out_dir``.

    Args:
        families: which families to build (from :data:`FAMILIES` and
            :data:`VALIDATION_FAMILIES`).
        seed: perturbs the named configurations slightly; 0 reproduces the shipped assets.
        out_dir: destination (default: the installed ``models/objects``).
        hulls: also compute the CoACD collision decompositions (about 15 s per mesh).
        progress: show a tqdm bar.

    Returns:
        The metadata written to each ``family.json``, by family.
    """
    from tqdm import tqdm

    root = Path(out_dir) if out_dir is not None else objects_dir()
    names = list(families)
    for n in names:
        family(n)  # validate names before any work
    metas: dict[str, dict] = {}
    bar = tqdm(total=len(names) * len(CONFIGS), disable=not progress, desc="dataset", unit="mesh")
    for name in names:
        metas[name] = _build_family(name, root / name, seed=seed, hulls=hulls, on_mesh=bar.update)
    bar.close()
    return metas


def _build_family(
    name: str, fdir: Path, *, seed: int, hulls: bool, on_mesh: Callable[[], object]
) -> dict:
    """Write every configuration of family ``name`` and its ``family.json`` into ``fdir``.

    ``on_mesh`` is called after each configuration. Returns the metadata written.
    """
    fam = family(name)
    # Validation families number on after the development ones, whose seeds stay as they were.
    rng = np.random.default_rng([seed, list(_TYPES).index(name)])
    template = fam.build_template()
    fdir.mkdir(parents=True, exist_ok=True)
    rest = _config_vertices(fam, template, None)
    edges = Mesh(rest, template.faces).edges
    chunks = fam.collision_chunks(template) if hulls else None
    configs = []
    for k in CONFIGS:
        params = np.zeros(0) if k == 0 else fam.config_params(k, None if seed == 0 else rng)
        v = rest if k == 0 else _config_vertices(fam, template, params)
        mesh = Mesh(v, template.faces, f"{name}_c{k}")
        write_obj(fdir / f"c{k}.obj", v, template.faces, f"{name} C{k}: fmgrasp dataset")
        entry = {
            "config": k,
            "params": [round(float(p), 9) for p in params],
            "magnitude": 0.0 if k == 0 else round(fam.magnitude(params), 6),
            "distortion": {
                key: round(val, 6) for key, val in edge_distortion(rest, v, edges).items()
            },
        }
        entry.update(_hull_entry(mesh, chunks, fdir / f"c{k}_hulls", f"{name} C{k}", hulls))
        configs.append(entry)
        on_mesh()
    meta = {
        "family": name,
        "description": fam.description,
        "n_vertices": len(rest),
        "n_faces": len(template.faces),
        "part_names": list(template.part_names),
        "default_region": fam.default_region,
        "mass": fam.mass,
        "friction": fam.friction,
        "seed": seed,
        "coacd": COACD_SETTINGS,
        "configs": configs,
        "labels": template.labels.astype(int).tolist(),
    }
    _write_json(fdir / "family.json", meta)
    return meta


def _hull_entry(
    mesh: Mesh, chunks: np.ndarray | None, hdir: Path, header: str, compute: bool
) -> dict[str, object]:
    """The hull fields of a configuration's ``family.json`` entry.

    With ``compute`` the collision pieces are made (section hulls from ``chunks``, else CoACD)
    and written to ``hdir``; otherwise only the count of hulls already in ``hdir`` is reported
    (nothing if there is no such folder).
    """
    if compute:
        pieces = _collision_pieces(mesh, chunks)
        _write_hulls(hdir, pieces, header)
        return {
            "hulls": len(pieces),
            "hull_method": "coacd" if chunks is None else "sections",
            "hull_excess": round(hull_excess(mesh, pieces), 4),
        }
    if hdir.is_dir():
        return {"hulls": len(list(hdir.glob("*.obj")))}
    return {}


def _write_json(path: Path, data: dict) -> None:
    """Write ``data`` as indented JSON atomically (through ``<path>.tmp``)."""
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "w", encoding="utf-8") as fh:
        json.dump(data, fh, indent=1)
        fh.write("\n")
    os.replace(tmp, path)


def _load_meta(name: str, root: Path) -> dict:
    path = root / name / "family.json"
    if not path.is_file():
        raise DatasetError(
            f"dataset files for {name!r} are missing ({path}); run `fmgrasp dataset build`"
        )
    with open(path, encoding="utf-8") as fh:
        return json.load(fh)


def load_object(
    name: str, config: int = 0, *, root: str | os.PathLike[str] | None = None
) -> ObjectConfig:
    """Load configuration C``config`` of family ``name`` from the shipped assets.

    Raises:
        UnknownObjectError: unknown family or configuration (the message lists the valid ones).
        DatasetError: the files are missing or inconsistent.
    """
    family(name)
    if config not in CONFIGS:
        raise UnknownObjectError(
            f"unknown configuration {config} of {name}; valid: {', '.join(map(str, CONFIGS))}"
        )
    base = Path(root) if root is not None else objects_dir()
    meta = _load_meta(name, base)
    entry = meta["configs"][config]
    mesh_path = base / name / f"c{config}.obj"
    mesh = Mesh.load(mesh_path, name=f"{name}_c{config}")
    labels = np.asarray(meta["labels"], dtype=np.int64)
    if len(labels) != mesh.n_vertices:
        raise DatasetError(f"{mesh_path}: {mesh.n_vertices} vertices but {len(labels)} labels")
    hull_paths = tuple(sorted((base / name / f"c{config}_hulls").glob("hull_*.obj")))
    return ObjectConfig(
        family=name,
        config=config,
        mesh=mesh,
        labels=labels,
        part_names=tuple(meta["part_names"]),
        default_region=meta["default_region"],
        mass=float(meta["mass"]),
        friction=float(meta["friction"]),
        magnitude=float(entry["magnitude"]),
        params=np.asarray(entry["params"], dtype=float),
        mesh_path=mesh_path,
        hull_paths=hull_paths,
        distortion=dict(entry["distortion"]),
    )


_TEMPLATES: dict[str, Template] = {}


def sample_configuration(
    name: str,
    magnitude: float,
    seed: int | None = None,
    *,
    hull_dir: str | os.PathLike[str] | None = None,
) -> ObjectConfig:
    """A new random configuration of ``name`` with deformation ``magnitude`` in [0, 1].

    The template is taken from the shipped C0 (so vertex ids match every dataset configuration).
    With ``hull_dir`` the collision decomposition is computed and written there (needed to simulate).
    """
    fam = family(name)
    if not 0.0 <= magnitude <= 1.0 or not np.isfinite(magnitude):
        raise UnknownObjectError(f"magnitude must lie in [0, 1], got {magnitude}")
    rest = load_object(name, 0)
    if name not in _TEMPLATES:
        _TEMPLATES[name] = fam.build_template()
    template = _TEMPLATES[name]
    rng = np.random.default_rng(seed)
    params = fam.sample_params(magnitude, rng)
    v = _config_vertices(fam, template, params)
    mesh = Mesh(v, template.faces, f"{name}_m{magnitude:.2f}")
    hull_paths: tuple[Path, ...] = ()
    if hull_dir is not None:
        pieces = _collision_pieces(mesh, fam.collision_chunks(template))
        hull_paths = _write_hulls(Path(hull_dir), pieces, f"{name} sampled")
    return ObjectConfig(
        family=name,
        config=-1,
        mesh=mesh,
        labels=rest.labels,
        part_names=rest.part_names,
        default_region=rest.default_region,
        mass=rest.mass,
        friction=rest.friction,
        magnitude=float(fam.magnitude(params)),
        params=params,
        hull_paths=hull_paths,
        distortion=edge_distortion(rest.mesh.vertices, v, rest.mesh.edges),
    )
