"""Correspondence benchmark: our functional maps against pyFM, geomfum, CPD and rigid ICP.

Two sets of pairs, each target presented twice:

* ``heldout`` (the goals are measured here): C0 → C1..C4 of the four validation families
  (``dataset.VALIDATION_FAMILIES``, never used to tune anything) and a 6890-vertex humanoid in
  two poses (:mod:`benchmarks.shapes`);
* ``dev``: C0 → C1..C4 of the dataset families, the pairs the library was tuned on.

Presentations: ``shuffled`` (the deformed mesh with its vertices randomly permuted) and
``retri`` (re-triangulated: midpoint subdivision, vertices slid within their faces, quadric
decimation back to the original face count, then shuffled), so neither indices nor positions
coincide with the source's.

Ground truth for ``retri``: each new vertex is projected onto the deformed mesh (which shares
the source's vertex order); its barycentric corners are source vertices. The geodesic error of
a match is the barycentric blend of heat-method distances to those corners, divided by
√(source area). The default region's IoU compares the transferred region with the target
vertices whose nearest corner lies in the source region (the humanoid has no region).

Timing is fair: every method runs on one BLAS thread (``threadpoolctl``), starts from fresh
meshes (both spectra inside the wall time; our spectrum cache is off), in the same process,
pair by pair. ``fm`` is also timed with its source spectrum cached, as the grasp pipeline runs
it. The report adds our per-stage profile, the eigensolver comparison and the peak RSS of one
3000-vertex match in a fresh process. Peers (``bench`` extra) are set up in
:mod:`benchmarks._peers`.

Usage: ``python benchmarks/correspondence.py [--quick] [--sets heldout,dev]
[--methods fm,pyfm,geomfum,cpd,icp]``. Writes ``benchmarks/results/correspondence.md``.
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
import time
from collections import defaultdict
from dataclasses import dataclass
from pathlib import Path
from typing import Any

# This file is itself named correspondence.py: drop its folder from the path so the import
# below finds the package, not the script.
sys.path[:] = [p for p in sys.path if Path(p or ".").resolve() != Path(__file__).resolve().parent]

import numpy as np  # noqa: E402
from tqdm import tqdm  # noqa: E402

import correspondence as cr  # noqa: E402
from fmgrasp_env.assets import dataset  # noqa: E402

RESULTS = Path(__file__).resolve().parent / "results" / "correspondence.md"
METHODS = ("fm", "pyfm", "geomfum", "cpd", "icp")
SETS = ("heldout", "dev")


@dataclass
class Case:
    """One target presentation with its ground truth."""

    target: cr.Mesh
    corners: np.ndarray  # (n_t, 3) source vertices of the true point's triangle
    weights: np.ndarray  # (n_t, 3) barycentric weights of the true point
    true_region: np.ndarray  # target vertex ids of the default region


def shuffled_case(deformed: cr.Mesh, region: np.ndarray, rng: np.random.Generator) -> Case:
    n = deformed.n_vertices
    perm = rng.permutation(n)
    inverse = np.empty_like(perm)
    inverse[perm] = np.arange(n)
    corners = np.repeat(perm[:, None], 3, axis=1)
    weights = np.tile([1.0, 0.0, 0.0], (n, 1))
    return Case(deformed.permuted(perm), corners, weights, inverse[region])


def retriangulated_case(deformed: cr.Mesh, region: np.ndarray, rng: np.random.Generator) -> Case:
    import open3d as o3d
    import trimesh

    v, f = trimesh.remesh.subdivide(deformed.vertices, deformed.faces)
    # Slide every vertex part-way toward the centroid of one incident face: the points stay on
    # the surface, and decimation can no longer fall back onto the original vertices.
    incident = np.empty(len(v), dtype=np.int64)
    incident[f.ravel()] = np.repeat(np.arange(len(f)), 3)
    step = rng.uniform(0.1, 0.3, size=len(v))[:, None]
    v = v + step * (v[f[incident]].mean(axis=1) - v)
    o3 = o3d.geometry.TriangleMesh(o3d.utility.Vector3dVector(v), o3d.utility.Vector3iVector(f))
    o3 = o3.simplify_quadric_decimation(target_number_of_triangles=deformed.n_faces)
    o3.remove_degenerate_triangles()
    o3.remove_duplicated_triangles()
    o3.remove_duplicated_vertices()
    o3.remove_unreferenced_vertices()
    nv = np.asarray(o3.vertices)
    nf = np.asarray(o3.triangles)
    perm = rng.permutation(len(nv))
    inverse = np.empty_like(perm)
    inverse[perm] = np.arange(len(perm))
    try:
        target = cr.Mesh(nv[perm], inverse[nf], f"{deformed.name}-retri")
    except cr.MeshValidationError:
        # Decimation can leave a few non-manifold edges: the pipeline then uses the tufted
        # Laplacian, which is what a user with such a mesh would get.
        target = cr.Mesh(nv[perm], inverse[nf], f"{deformed.name}-retri", require_manifold=False)
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(
        o3d.core.Tensor(deformed.vertices.astype(np.float32)),
        o3d.core.Tensor(deformed.faces.astype(np.uint32)),
    )
    ans = scene.compute_closest_points(o3d.core.Tensor(target.vertices.astype(np.float32)))
    tri = ans["primitive_ids"].numpy().astype(np.int64)
    uv = ans["primitive_uvs"].numpy().astype(np.float64)
    weights = np.stack([1.0 - uv[:, 0] - uv[:, 1], uv[:, 0], uv[:, 1]], axis=1)
    corners = deformed.faces[tri]
    nearest = corners[np.arange(len(corners)), weights.argmax(axis=1)]
    in_region = np.zeros(deformed.n_vertices, dtype=bool)
    in_region[region] = True
    return Case(target, corners, weights, np.flatnonzero(in_region[nearest]))


def evaluate(
    oracle: cr.GeodesicOracle, case: Case, region: np.ndarray, t2s: np.ndarray, n_source: int
) -> tuple[float, float, float]:
    d = sum(case.weights[:, i] * oracle.pairwise(t2s, case.corners[:, i]) for i in range(3))
    geo = float(np.mean(d) / np.sqrt(oracle.mesh.area))
    iou = cr.region_iou(t2s, region, case.true_region) if len(region) else float("nan")
    return geo, iou, cr.coverage(t2s, n_source)


def fresh(mesh: cr.Mesh) -> cr.Mesh:
    """A copy without cached spectra, so every timing includes both eigen-solves."""
    return cr.Mesh(mesh.vertices, mesh.faces, mesh.name, validate=False)


def _sibling(name: str) -> Any:
    """Import ``benchmarks/<name>.py`` (this folder is off ``sys.path``, see above)."""
    import importlib.util

    spec = importlib.util.spec_from_file_location(name, Path(__file__).with_name(f"{name}.py"))
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    spec.loader.exec_module(module)
    return module


@dataclass
class Source:
    """A pair's source with what every presentation of its targets reuses."""

    family: str
    mesh: cr.Mesh
    oracle: cr.GeodesicOracle
    region: np.ndarray


def pair_sets(names: list[str], configs: tuple[int, ...]) -> list[tuple[str, Source, int, cr.Mesh]]:
    """``(set, source, config, deformed target)`` for every pair of the chosen sets."""
    out = []
    for name in names:
        families = dataset.VALIDATION_FAMILIES if name == "heldout" else dataset.FAMILIES
        for fam in families:
            obj0 = dataset.load_object(fam, 0)
            src = Source(fam, obj0.mesh, cr.GeodesicOracle(obj0.mesh), obj0.region_vertices())
            out += [(name, src, c, dataset.load_object(fam, c).mesh) for c in configs]
        if name == "heldout":
            rest, posed = _sibling("shapes").humanoid_pair(6890, seed=0)
            src = Source("humanoid", rest, cr.GeodesicOracle(rest), np.zeros(0, dtype=np.int64))
            out.append((name, src, 1, posed))
    return out


def run_method(method: str, src: cr.Mesh, tgt: cr.Mesh) -> tuple[np.ndarray, float, dict]:
    """``(target_to_source, seconds, info)`` of one method on fresh meshes, one BLAS thread."""
    from threadpoolctl import threadpool_limits

    if method in ("pyfm", "geomfum"):
        peers = sys.modules.get("_peers") or _sibling("_peers")
        run = peers.run_pyfm if method == "pyfm" else peers.run_geomfum
        t2s, seconds = run(src.vertices, src.faces, tgt.vertices, tgt.faces)
        return np.asarray(t2s, dtype=np.int64), seconds, {}
    opts = {"cache_spectra": False} if method == "fm" else {}
    with threadpool_limits(1):
        res = cr.match(src, tgt, method=method, **opts)
    info = {**(res.info or {}), "timings": dict(res.timings)}
    return res.target_to_source, res.timings["total"], info


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="C0→C2 and C0→C4 only")
    parser.add_argument("--methods", default=",".join(METHODS))
    parser.add_argument("--sets", default=",".join(SETS))
    parser.add_argument("--variants", default="shuffled,retri")
    parser.add_argument("--out", default=str(RESULTS))
    args = parser.parse_args()
    methods = [m for m in args.methods.split(",") if m]
    variants = [v for v in args.variants.split(",") if v]
    sets = [x for x in args.sets.split(",") if x]
    configs = (2, 4) if args.quick else (1, 2, 3, 4)
    rng = np.random.default_rng(0)
    rows: list[dict] = []
    jobs = [(*p, var) for p in pair_sets(sets, configs) for var in variants]
    for set_name, source, c, deformed, var in tqdm(jobs, desc="pairs"):
        make = shuffled_case if var == "shuffled" else retriangulated_case
        case = make(deformed, source.region, rng)
        for method in methods:
            src, tgt = fresh(source.mesh), fresh(case.target)
            t2s, seconds, info = run_method(method, src, tgt)
            geo, iou, cov = evaluate(source.oracle, case, source.region, t2s, src.n_vertices)
            row = dict(
                set=set_name,
                family=source.family,
                config=c,
                variant=var,
                method=method,
                geo=geo,
                iou=iou,
                coverage=cov,
                seconds=seconds,
                n_target=tgt.n_vertices,
                sym=info.get("symmetry_choice", ""),
                stages=info.get("timings", {}),
            )
            if method == "fm":
                # The grasp pipeline's case: the source's spectrum (and its side of the
                # problem) is already known. Same single BLAS thread as every timed run.
                from threadpoolctl import threadpool_limits

                with threadpool_limits(1):
                    again = cr.match(src, fresh(case.target), method="fm", cache_spectra=False)
                row["cached_seconds"] = again.timings["total"]
            rows.append(row)
    extra = {"eigensolvers": eigensolver_table(sets, configs), "rss": peak_rss()}
    write_report(rows, methods, variants, sets, extra, Path(args.out))


def eigensolver_table(sets: list[str], configs: tuple[int, ...]) -> list[dict]:
    """Time of each eigensolver per source/target mesh of the first set, and its accuracy."""
    import scipy.sparse as sp
    import scipy.sparse.linalg as sla
    from threadpoolctl import threadpool_limits

    from correspondence.eigensolvers import EIGENSOLVERS, smallest_eigenpairs
    from correspondence.laplacian import cotangent_stiffness, lumped_mass

    seen: dict[str, cr.Mesh] = {}
    for _, source, c, deformed in pair_sets(sets[:1], configs):
        seen.setdefault(f"{source.family} C0", source.mesh)
        seen[f"{source.family} C{c}"] = deformed
    out = []
    for name, mesh in tqdm(seen.items(), desc="eigensolvers"):
        surface = mesh.welded
        W = cotangent_stiffness(surface.vertices, surface.faces)
        mass = lumped_mass(surface.vertices, surface.faces, "barycentric") / surface.area
        with threadpool_limits(1):
            ref = sla.eigsh(W, k=100, M=sp.diags(mass).tocsc(), sigma=-1e-2, which="LM", tol=0)
            ref_evals = np.sort(ref[0])[1:]
            row: dict[str, Any] = {"mesh": name, "n": surface.n_vertices}
            for solver in EIGENSOLVERS:
                t0 = time.perf_counter()
                evals, _ = smallest_eigenpairs(W, mass, 100, solver=solver)
                row[f"{solver}_s"] = time.perf_counter() - t0
                row[f"{solver}_err"] = float(np.max(np.abs(evals[1:] - ref_evals) / ref_evals))
        out.append(row)
    return out


def peak_rss() -> dict[str, float]:
    """Peak RSS (MB, ``VmHWM``) of a fresh process: after imports and loading two 3000-vertex
    meshes, and after matching them. ``ru_maxrss`` would not do: a child inherits the parent's
    high-water mark through ``fork``."""
    import json
    import subprocess

    objects = Path(__file__).resolve().parents[1] / "models" / "objects" / "teddy"
    code = (
        "import json, sys\n"
        f"sys.path[:] = [p for p in sys.path if p not in ('', {str(Path(__file__).parent)!r})]\n"
        "import correspondence as cr\n"
        "def hwm():\n"
        "    for line in open('/proc/self/status'):\n"
        "        if line.startswith('VmHWM:'):\n"
        "            return int(line.split()[1]) / 1024\n"
        f"a = cr.Mesh.load({str(objects / 'c0.obj')!r}); b = cr.Mesh.load({str(objects / 'c2.obj')!r})\n"
        "before = hwm()\n"
        "cr.match(a, b, method='fm')\n"
        "print(json.dumps({'imports_mb': before, 'match_mb': hwm()}))\n"
    )
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    return json.loads(res.stdout.strip().splitlines()[-1])


def _median(rows: list[dict], key: str) -> float:
    values = [r[key] for r in rows if key in r and np.isfinite(r[key])]
    return float(np.median(values)) if values else float("nan")


def _ratio_line(by: dict, set_name: str, peer: str) -> str:
    ours, theirs = by.get((set_name, "fm", "all"), []), by.get((set_name, peer, "all"), [])
    if not ours or not theirs:
        return ""
    keyed = {(r["family"], r["config"], r["variant"]): r["seconds"] for r in theirs}
    ratios = [
        keyed[k] / r["seconds"]
        for r in ours
        if (k := (r["family"], r["config"], r["variant"])) in keyed
    ]
    return (
        f"- fm against {peer} ({set_name}): median {_median(ours, 'seconds'):.2f} s against "
        f"{_median(theirs, 'seconds'):.2f} s, ratio of medians "
        f"{_median(theirs, 'seconds') / _median(ours, 'seconds'):.2f}x, median per-pair ratio "
        f"{np.median(ratios):.2f}x (both on one BLAS thread, both spectra computed)."
    )


def write_report(
    rows: list[dict],
    methods: list[str],
    variants: list[str],
    sets: list[str],
    extra: dict,
    out: Path,
) -> None:
    by: dict[tuple, list[dict]] = defaultdict(list)
    for r in rows:
        for v in (r["variant"], "all"):
            by[(r["set"], r["method"], v)].append(r)
    lines = [
        "# Correspondence benchmark",
        "",
        f"`python benchmarks/correspondence.py` on {platform.node()} "
        f"({os.cpu_count()} cores, {platform.processor() or platform.machine()}), "
        f"{time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}. Sets: "
        + ", ".join(sets)
        + ". Geodesic error: mean heat-method distance to the true point / √area. IoU: the "
        "default region's. Time: wall time of one match, both spectra computed, one BLAS "
        "thread for every method, same process (see the script's docstring).",
        "",
    ]
    for set_name in sets:
        lines += [
            f"## {set_name}: medians",
            "",
            "| method | variant | pairs | geodesic error | max geodesic error | region IoU | min IoU | time (s) |",
            "|---|---|---|---|---|---|---|---|",
        ]
        for m in methods:
            for v in [*variants, "all"]:
                rs = by.get((set_name, m, v), [])
                if rs:
                    ious = [r["iou"] for r in rs if np.isfinite(r["iou"])]
                    lines.append(
                        f"| {m} | {v} | {len(rs)} | {_median(rs, 'geo'):.4f} | "
                        f"{max(r['geo'] for r in rs):.4f} | {_median(rs, 'iou'):.3f} | "
                        f"{min(ious) if ious else float('nan'):.3f} | {_median(rs, 'seconds'):.2f} |"
                    )
        lines.append("")
        lines += [x for x in (_ratio_line(by, set_name, p) for p in ("pyfm", "geomfum")) if x]
        fm_rows = by.get((set_name, "fm", "all"), [])
        if fm_rows:
            lines.append(
                f"- fm with the source spectrum cached: median "
                f"{_median(fm_rows, 'cached_seconds'):.2f} s per pair."
            )
            big = [r for r in fm_rows if r["n_target"] > 5000]
            if big:
                lines.append(
                    "- fm on the 6890-vertex humanoid: "
                    + ", ".join(f"{r['variant']} {r['seconds']:.2f} s" for r in big)
                    + "."
                )
            stages = sorted({k for r in fm_rows for k in r["stages"] if k != "total"})
            lines += [
                "",
                f"### {set_name}: fm per-stage profile (median s; spectra are one mesh each)",
                "",
                "| " + " | ".join(stages) + " | total |",
                "|" + "---|" * (len(stages) + 1),
                "| "
                + " | ".join(
                    f"{np.median([r['stages'].get(k, 0.0) for r in fm_rows]):.3f}" for k in stages
                )
                + f" | {_median(fm_rows, 'seconds'):.3f} |",
            ]
        lines.append("")
    eig = extra.get("eigensolvers", [])
    if eig:
        lines += [
            "## Eigensolvers (100 pairs, one BLAS thread; error: max relative eigenvalue deviation "
            "from a tol=0 ARPACK solve)",
            "",
            "| mesh | vertices | lanczos (s) | lanczos error | arpack (s) | arpack error |",
            "|---|---|---|---|---|---|",
        ]
        lines += [
            f"| {e['mesh']} | {e['n']} | {e['lanczos_s']:.3f} | {e['lanczos_err']:.1e} | "
            f"{e['arpack_s']:.3f} | {e['arpack_err']:.1e} |"
            for e in eig
        ]
        lines += [
            "",
            f"Median: lanczos {np.median([e['lanczos_s'] for e in eig]):.3f} s, arpack "
            f"{np.median([e['arpack_s'] for e in eig]):.3f} s; worst error lanczos "
            f"{max(e['lanczos_err'] for e in eig):.1e}, arpack {max(e['arpack_err'] for e in eig):.1e}.",
            "",
        ]
    rss = extra.get("rss")
    if rss:
        lines += [
            f"Peak RSS of a fresh process matching one 3000-vertex pair: {rss['match_mb']:.0f} MB "
            f"({rss['imports_mb']:.0f} MB after imports and loading the meshes).",
            "",
        ]
    lines += [
        "## Every pair",
        "",
        "| set | family | pair | variant | method | geodesic error | IoU | coverage | time (s) | symmetry candidate |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in sorted(
        rows, key=lambda r: (r["set"], r["family"], r["config"], r["variant"], r["method"])
    ):
        lines.append(
            f"| {r['set']} | {r['family']} | C0→C{r['config']} | {r['variant']} | {r['method']} | "
            f"{r['geo']:.4f} | {r['iou']:.3f} | {r['coverage']:.3f} | {r['seconds']:.2f} | "
            f"{r['sym']} |"
        )
    publish(lines, out)


def publish(lines: list[str], out: Path) -> None:
    """Write a report's Markdown lines to ``out`` and print them."""
    text = "\n".join(lines) + "\n"
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(text, encoding="utf-8")
    print(text)


if __name__ == "__main__":
    main()
