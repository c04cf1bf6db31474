"""Baselines benchmark: our CPD and ICP from the centroids and from a global start, and pycpd.

The pairs are the ``dev`` set of ``benchmarks/correspondence.py`` (as its ``--sets dev`` makes
them: its case builders, evaluation and random stream are imported from it): every dataset
family's C0 → C1..C4, the target shuffled (``shuffled``) or re-triangulated and shuffled
(``retri``). A third presentation, ``turned``, is this benchmark's
own: the shuffled target turned about the vertical by a seeded yaw in [−π, π] and shifted up to
0.2 m on the table, as the environments place their targets. Rigid motions change neither
the geodesic error nor the IoU, so its figures compare with ``shuffled``'s directly.

Methods:

* ``cpd``, ``icp`` — ``correspondence.match`` as it ships (``init="centroid"``);
* ``cpd_global``, ``icp_global`` — the same with ``init="global"`` (FPFH + RANSAC +
  point-to-plane ICP);
* ``pycpd`` — pycpd 2.0.0's ``DeformableRegistration`` (the ``bench`` extra) as the EM inside our
  ``match_cpd``: the same voxel samples, the same normalisation to zero mean and unit RMS
  radius (pycpd has none of its own, and β is in those units), β = λ = 2, w = 0, 100
  iterations, and our stopping rule (relative change of σ² below 1e-5; pycpd's own is absolute);
  the displacement field is evaluated on every source vertex and matched as ours is;
* ``cpd_full`` — ours with the full kernel (``rank=0``): the same EM as pycpd, separating the
  low-rank approximation from everything else.

pycpd and ``cpd_full`` run on ``shuffled`` and ``retri`` only (their cross-check needs no turn).

Usage: ``python benchmarks/baselines.py [--quick] [--methods cpd,pycpd,...]``.
Writes ``benchmarks/results/baselines.md``.
"""

from __future__ import annotations

import argparse
import functools
import importlib.metadata
import importlib.util
import os
import platform
import sys
import time
from collections import defaultdict
from pathlib import Path
from typing import Any

# benchmarks/correspondence.py would shadow the package of the same name.
HERE = Path(__file__).resolve().parent
sys.path[:] = [p for p in sys.path if Path(p or ".").resolve() != HERE]

import numpy as np  # noqa: E402
from tqdm import tqdm  # noqa: E402

import correspondence as cr  # noqa: E402
from correspondence._blas import single_thread_blas  # noqa: E402
from correspondence.baselines import CPDOptions, CPDResult, match_cpd  # noqa: E402
from fmgrasp_env.assets import dataset  # noqa: E402


def _load_pairs_module() -> Any:
    spec = importlib.util.spec_from_file_location(
        "_correspondence_bench", HERE / "correspondence.py"
    )
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # its dataclasses look their module up while being made
    spec.loader.exec_module(module)
    return module


_pairs = _load_pairs_module()
Case: Any = _pairs.Case  # a target presentation with its ground truth
shuffled_case = _pairs.shuffled_case
retriangulated_case = _pairs.retriangulated_case
evaluate = _pairs.evaluate
fresh = _pairs.fresh

RESULTS = HERE / "results" / "baselines.md"
METHODS = ("cpd", "cpd_global", "pycpd", "cpd_full", "icp", "icp_global")
VARIANTS = ("shuffled", "retri", "turned")
CROSS_CHECK = ("pycpd", "cpd_full")  # run on shuffled and retri only
TARGET_RATIO = 0.10  # our CPD's error within 10 % of pycpd's


def turned_case(case: Any, rng: np.random.Generator) -> Any:
    """``case`` with its target turned about the vertical through its centroid and shifted."""
    yaw = rng.uniform(-np.pi, np.pi)
    c, s = np.cos(yaw), np.sin(yaw)
    R = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    V = case.target.vertices
    centre = V.mean(axis=0)
    shift = np.array([*rng.uniform(-0.2, 0.2, size=2), 0.0])
    moved = (V - centre) @ R.T + centre + shift
    target = case.target.copy_with(moved, f"{case.target.name}-turned")
    return Case(target, case.corners, case.weights, case.true_region)


@functools.cache
def _pycpd_relative_stop() -> type:
    """pycpd's DeformableRegistration, stopping when |Δσ²| ≤ tol σ² as ``cpd_nonrigid`` does."""
    from pycpd import DeformableRegistration

    class RelativeStop(DeformableRegistration):
        def update_variance(self) -> None:
            before = self.sigma2
            super().update_variance()
            self.diff /= before  # pycpd compares the absolute change with its tolerance

    return RelativeStop


def pycpd_register(
    source_points: np.ndarray, target_points: np.ndarray, options: CPDOptions
) -> CPDResult:
    """pycpd's EM with ``cpd_nonrigid``'s inputs, normalisation and outputs."""
    Y0 = np.asarray(source_points, dtype=np.float64)
    X0 = np.asarray(target_points, dtype=np.float64)
    my, mx = Y0.mean(axis=0), X0.mean(axis=0)
    sy = np.sqrt(np.mean(np.sum((Y0 - my) ** 2, axis=1)))
    sx = np.sqrt(np.mean(np.sum((X0 - mx) ** 2, axis=1)))
    reg = _pycpd_relative_stop()(
        X=(X0 - mx) / sx,
        Y=(Y0 - my) / sy,
        alpha=options.lam,
        beta=options.beta,
        w=options.w,
        max_iterations=options.max_iter,
        tolerance=options.tol,
    )
    moved, (_, W) = reg.register()
    return CPDResult(moved * sx + mx, W, float(reg.sigma2), int(reg.iteration))


def run_method(method: str, src: cr.Mesh, tgt: cr.Mesh) -> cr.Correspondence:
    """One match; ``timings["total"]`` is its wall time."""
    if method == "pycpd":
        if src.welded is not src or tgt.welded is not tgt:
            raise SystemExit(f"{src.name} / {tgt.name}: pycpd's cross-check expects welded meshes")
        t0 = time.perf_counter()
        with single_thread_blas():  # as match() runs ours
            res = match_cpd(src, tgt, CPDOptions(), register=pycpd_register)
        res.timings["total"] = time.perf_counter() - t0
        return res
    base, _, init = method.partition("_")
    opts = {"rank": 0} if init == "full" else {"init": init} if init else {}
    return cr.match(src, tgt, method=base, **opts)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="C0→C2 and C0→C4, shuffled and turned")
    parser.add_argument("--methods", default=",".join(METHODS))
    parser.add_argument("--variants", default=None, help=f"default {','.join(VARIANTS)}")
    parser.add_argument("--families", default=",".join(dataset.FAMILIES))
    parser.add_argument("--out", default=str(RESULTS))
    args = parser.parse_args()
    methods = [m for m in args.methods.split(",") if m]
    unknown = sorted(set(methods) - set(METHODS))
    if unknown:
        parser.error(f"unknown method(s) {', '.join(unknown)}; valid: {', '.join(METHODS)}")
    default_variants = "shuffled,turned" if args.quick else ",".join(VARIANTS)
    variants = [v for v in (args.variants or default_variants).split(",") if v]
    families = [f for f in args.families.split(",") if f]
    for name, given, valid in (
        ("variant", variants, VARIANTS),
        ("family", families, dataset.FAMILIES),
    ):
        bad = sorted(set(given) - set(valid))
        if bad:
            parser.error(f"unknown {name}(s) {', '.join(bad)}; valid: {', '.join(valid)}")
    configs = (2, 4) if args.quick else (1, 2, 3, 4)
    t_start = time.perf_counter()
    # correspondence.py's pairs: the same job order and one random stream, both presentations
    # built for every job whether run or not, so the stream stays in step with its.
    jobs = [
        (fam, c, var) for fam in dataset.FAMILIES for c in configs for var in ("shuffled", "retri")
    ]
    rng = np.random.default_rng(0)
    cache: dict[str, tuple] = {}
    todo = []
    for fam, c, var in jobs:
        if fam not in cache:
            obj0 = dataset.load_object(fam, 0)
            cache[fam] = (obj0, cr.GeodesicOracle(obj0.mesh), obj0.region_vertices())
        obj0, oracle, region = cache[fam]
        deformed = dataset.load_object(fam, c).mesh
        case = (shuffled_case if var == "shuffled" else retriangulated_case)(deformed, region, rng)
        if fam not in families:
            continue
        if var in variants:
            todo.append((fam, c, var, case))
        if var == "shuffled" and "turned" in variants:
            turn_rng = np.random.default_rng([1, dataset.FAMILIES.index(fam), c])
            todo.append((fam, c, "turned", turned_case(case, turn_rng)))
    runs = [
        (fam, c, var, case, m)
        for fam, c, var, case in todo
        for m in methods
        if not (m in CROSS_CHECK and var == "turned")
    ]
    rows: list[dict] = []
    bar = tqdm(runs, desc="matches", unit="match")
    for fam, c, var, case, method in bar:
        bar.set_postfix_str(f"{fam} C{c} {var} {method}")
        obj0, oracle, region = cache[fam]
        src, tgt = fresh(obj0.mesh), fresh(case.target)
        res = run_method(method, src, tgt)
        geo, iou, cov = evaluate(oracle, case, region, res.target_to_source, src.n_vertices)
        info = res.info or {}
        rows.append(
            dict(
                family=fam,
                config=c,
                variant=var,
                method=method,
                geo=geo,
                iou=iou,
                coverage=cov,
                seconds=res.timings["total"],
                n_iter=info.get("n_iter", ""),
                fitness=info.get("init_fitness", ""),
            )
        )
    command = " ".join(["python benchmarks/baselines.py", *sys.argv[1:]])
    write_report(rows, methods, variants, Path(args.out), time.perf_counter() - t_start, command)


def _median(rows: list[dict], key: str) -> float:
    return float(np.median([r[key] for r in rows])) if rows else float("nan")


def _key(r: dict) -> tuple:
    return (r["family"], r["config"], r["variant"])


def _paired(rows: list[dict], num: str, den: str) -> list[tuple[dict, float]]:
    """``(row of num, geo(num) / geo(den))`` for every pair both methods ran."""
    den_rows = {_key(r): r for r in rows if r["method"] == den}
    out = []
    for r in rows:
        if r["method"] == num and _key(r) in den_rows:
            d = den_rows[_key(r)]["geo"]
            out.append((r, r["geo"] / d if d > 0 else 1.0 if r["geo"] == 0 else float("inf")))
    return out


def _cross_check_lines(rows: list[dict]) -> list[str]:
    ours = _paired(rows, "cpd", "pycpd")
    full = _paired(rows, "cpd_full", "pycpd")
    if not ours:
        return []
    pairs = {_key(r) for r, _ in ours}
    sel = {
        m: [r for r in rows if r["method"] == m and _key(r) in pairs]
        for m in ("cpd", "cpd_full", "pycpd")
    }

    def cell(m: str, key: str, fmt: str) -> str:
        return format(_median(sel[m], key), fmt) if sel[m] else "–"

    q_ours = np.array([q for _, q in ours])
    q_full = np.array([q for _, q in full])
    dev_ours = float(np.abs(q_ours - 1.0).max())
    dev_full = float(np.abs(q_full - 1.0).max()) if full else float("nan")
    lines = [
        "",
        "## Our CPD against pycpd",
        "",
        f"On the {len(ours)} pairs both ran, with the same samples, β = λ = 2, w = 0 and at "
        "most 100 iterations; pycpd, which has neither, is given our normalisation (zero mean, "
        "unit RMS radius) and our stopping rule (relative change of σ² below 1e-5):",
        "",
        "| | our CPD (rank 60) | our CPD (full kernel) | pycpd |",
        "|---|---|---|---|",
        f"| median geodesic error | {cell('cpd', 'geo', '.4f')} | "
        f"{cell('cpd_full', 'geo', '.4f')} | {cell('pycpd', 'geo', '.4f')} |",
        f"| median per-pair error ratio to pycpd | {np.median(q_ours):.3f} | "
        + (f"{np.median(q_full):.3f}" if full else "–")
        + " | 1 |",
        f"| largest deviation of that ratio from 1 | {dev_ours:.2%} | "
        + (f"{dev_full:.2%}" if full else "–")
        + " | – |",
        f"| median EM iterations | {cell('cpd', 'n_iter', '.0f')} | "
        f"{cell('cpd_full', 'n_iter', '.0f')} | {cell('pycpd', 'n_iter', '.0f')} |",
        f"| median time (s) | {cell('cpd', 'seconds', '.2f')} | "
        f"{cell('cpd_full', 'seconds', '.2f')} | {cell('pycpd', 'seconds', '.2f')} |",
        "",
    ]
    within = int(np.sum(np.abs(q_ours - 1.0) <= TARGET_RATIO))
    ratio_of_medians = _median(sel["cpd"], "geo") / _median(sel["pycpd"], "geo")
    lines.append(
        f"Target, our error within {TARGET_RATIO:.0%} of pycpd's: "
        f"{'met' if within == len(ours) else 'missed'} ({within} of {len(ours)} pairs; "
        f"ratio of the medians {ratio_of_medians:.3f})."
    )
    if full and dev_full <= 0.01:
        lines.append(
            f"With the full kernel our EM gives pycpd's error to within {dev_full:.2%} on every "
            "pair: both solve (diag(P1) G + λσ² I) W = P X − diag(P1) Y exactly and differ only "
            "in floating-point order. What separates the rank-60 column from pycpd is therefore "
            "the low-rank kernel alone (the 60 largest eigenpairs of the 1000 × 1000 G; β = 2 "
            "in units of the point spread makes G smooth, so its spectrum falls fast)."
        )
    elif full:
        lines.append(
            f"Even with the full kernel our error departs from pycpd's by up to {dev_full:.1%}: "
            "the EM paths diverge after floating-point differences on some pairs (listed below)."
        )
    misses = [(r, q) for r, q in ours if abs(q - 1.0) > TARGET_RATIO]
    misses += [(r, q) for r, q in full if abs(q - 1.0) > 0.01]
    if misses:
        lines += [
            "",
            "Pairs off pycpd (rank 60 by more than 10 %, full kernel by more than 1 %):",
            "",
        ]
        lines += [
            f"- {r['method']}, {r['family']} C0→C{r['config']} {r['variant']}: error "
            f"{r['geo']:.4f}, ratio {q:.3f}"
            for r, q in misses
        ]
    return lines


def _global_lines(rows: list[dict], variants: list[str]) -> list[str]:
    lines = [
        "",
        "## Centroid against global start",
        "",
        "| baseline | variant | centroid: error | global: error | centroid: IoU | global: IoU | "
        "global better / worse (pairs) | global's extra time (s) |",
        "|---|---|---|---|---|---|---|---|",
    ]
    by = defaultdict(list)
    for r in rows:
        by[(r["method"], r["variant"])].append(r)
    for base in ("cpd", "icp"):
        for v in variants:
            a, b = by.get((base, v), []), by.get((f"{base}_global", v), [])
            if not a or not b:
                continue
            ga = {_key(r): r for r in a}
            pairs = [(ga[_key(r)], r) for r in b if _key(r) in ga]
            better = sum(g["geo"] < c["geo"] * 0.9 for c, g in pairs)
            worse = sum(g["geo"] > c["geo"] * 1.1 for c, g in pairs)
            extra = np.median([g["seconds"] - c["seconds"] for c, g in pairs])
            lines.append(
                f"| {base} | {v} | {_median(a, 'geo'):.4f} | {_median(b, 'geo'):.4f} | "
                f"{_median(a, 'iou'):.3f} | {_median(b, 'iou'):.3f} | {better} / {worse} | "
                f"{extra:+.2f} |"
            )
    lines += [
        "",
        "Better / worse: the global start's error more than 10 % below / above the centroid "
        "start's on the same pair.",
    ]
    return lines


def write_report(
    rows: list[dict],
    methods: list[str],
    variants: list[str],
    out: Path,
    seconds: float,
    command: str,
) -> None:
    by = defaultdict(list)
    for r in rows:
        by[(r["method"], r["variant"])].append(r)
    versions = ", ".join(
        f"{p} {importlib.metadata.version(p)}" for p in ("pycpd", "open3d", "numpy")
    )
    lines = [
        "# Baselines benchmark",
        "",
        f"`{command}` on {platform.node()} ({os.cpu_count()} cores, "
        f"{platform.processor() or platform.machine()}), "
        f"{time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}, {versions}; "
        f"{len(rows)} matches in {seconds / 60:.1f} min. The dev pairs of "
        "`benchmarks/correspondence.py --sets dev` (C0→Ck of every family, targets shuffled or "
        "re-triangulated and shuffled) and, `turned`, the shuffled target at a random yaw "
        "and shift on the table. Geodesic error is the mean heat-method distance to the true "
        "point / √area; IoU is the default region's; time is one match's wall time. pycpd "
        "and cpd_full, the cross-check, run on shuffled and retri only.",
        "",
        "## Medians",
        "",
        "| method | variant | pairs | geodesic error | max geodesic error | region IoU | "
        "min IoU | time (s) |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for m in methods:
        for v in variants:
            rs = by.get((m, v), [])
            if rs:
                lines.append(
                    f"| {m} | {v} | {len(rs)} | {_median(rs, 'geo'):.4f} | "
                    f"{max(r['geo'] for r in rs):.4f} | {_median(rs, 'iou'):.3f} | "
                    f"{min(r['iou'] for r in rs):.3f} | {_median(rs, 'seconds'):.2f} |"
                )
    lines += _cross_check_lines(rows)
    lines += _global_lines(rows, variants)
    lines += [
        "",
        "## Every pair",
        "",
        "| family | pair | variant | method | geodesic error | IoU | coverage | time (s) | "
        "EM iterations | global start's fitness |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    order = {m: i for i, m in enumerate(METHODS)}
    variant_order = {v: i for i, v in enumerate(VARIANTS)}
    for r in sorted(
        rows,
        key=lambda r: (r["family"], r["config"], variant_order[r["variant"]], order[r["method"]]),
    ):
        fit = f"{r['fitness']:.3f}" if r["fitness"] != "" else ""
        lines.append(
            f"| {r['family']} | C0→C{r['config']} | {r['variant']} | {r['method']} | "
            f"{r['geo']:.4f} | {r['iou']:.3f} | {r['coverage']:.3f} | {r['seconds']:.2f} | "
            f"{r['n_iter']} | {fit} |"
        )
    _pairs.publish(lines, out)


if __name__ == "__main__":
    main()
