"""The ablation: the FM transfer with each of its stages left out, on data nothing was tuned on.

Each variant is the policy name with one stage left out (``fm-replan``, ``fm-orientation``;
:func:`~fmgrasp_env.transfer.policies.make_policy`): the transfer stages of
:data:`~fmgrasp_env.transfer.params.STAGES` and the correspondence's own switches
(:attr:`~fmgrasp_env.transfer.policies.FunctionalMapPolicy.switches`: the orientation term,
the heights above the table among the descriptors, the symmetry-candidate ranking, the map's
consistency with its inverse). They
run on the ``test`` and ``validation`` splits by default, beside the full policy and the oracle
(whose trials attribute the failures), and the table gives, per split and variant, the four
success rates, the change against the full policy in trials, the flip count (region matches
more than :data:`FLIP_DISTANCE` from the truth) and the median region-match error. A stage
earns its place in the default if leaving it out costs trials over the splits
(:func:`verdict`).
"""

from __future__ import annotations

import csv
import io
import math
import os
from collections.abc import Mapping, Sequence
from pathlib import Path

from fmgrasp_env.evaluation.records import TESTS
from fmgrasp_env.evaluation.report import success_counts
from fmgrasp_env.evaluation.trials_file import atomic_write_text

__all__ = [
    "DEFAULT_SPLITS",
    "FLIP_DISTANCE",
    "ablation_rows",
    "ablation_variants",
    "verdict",
    "write_ablation",
]

#: Splits the ablation reports by default: never tuned on.
DEFAULT_SPLITS = ("test", "validation")
#: A region match further than this from the truth (mean over the region's vertices) is a
#: flip: the map put the region on another part (issue #14's measure), m.
FLIP_DISTANCE = 0.020


def ablation_variants(base: str = "fm", stages: Sequence[str] | None = None) -> list[str]:
    """``base`` and ``base-STAGE`` for each stage (default: every stage ``base`` can leave out:
    its correspondence switches, then the transfer stages).

    Raises:
        InvalidParameterError: a stage the policy cannot leave out.
    """
    from fmgrasp_env.transfer.params import STAGES
    from fmgrasp_env.transfer.policies import (
        POLICIES,
        check_policy_name,
        policy_switches,
        split_policy_name,
    )

    if stages is None:
        name, gone = split_policy_name(base)
        own = tuple(policy_switches(POLICIES[name])) if name in POLICIES else ()
        stages = tuple(s for s in (*own, *STAGES) if s not in gone)
    names = [base, *(f"{base}-{s}" for s in stages)]
    for n in names:
        check_policy_name(n)
    return names


def _errors(rows: Sequence[Mapping[str, str]], policy: str) -> list[float]:
    out = []
    for r in rows:
        if r["policy"] != policy:
            continue
        try:
            e = float(r.get("region_match_error", "") or "nan")
        except ValueError:
            e = math.nan
        if math.isfinite(e):
            out.append(e)
    return out


def _median(values: Sequence[float]) -> float:
    if not values:
        return math.nan
    s = sorted(values)
    m = len(s) // 2
    return s[m] if len(s) % 2 else 0.5 * (s[m - 1] + s[m])


def ablation_rows(
    rows_by_split: Mapping[str, Sequence[dict[str, str]]], variants: Sequence[str]
) -> list[dict[str, str]]:
    """One record per (split, variant): trials, passes and rates per test, the change in passes
    against ``variants[0]`` (the full policy), flips and the median region error (mm)."""
    out = []
    for split, rows in rows_by_split.items():
        _, full = success_counts(rows, variants[0])
        for v in variants:
            n, passed = success_counts(rows, v)
            errs = _errors(rows, v)
            rec = {"split": split, "variant": v, "trials": str(n)}
            for t, k, k0 in zip(TESTS, passed, full, strict=True):
                rec[t] = f"{100.0 * k / n:.2f}" if n else ""
                rec[f"d_{t}"] = str(k - k0)
            rec["flips"] = str(sum(e > FLIP_DISTANCE for e in errs))
            rec["measured"] = str(len(errs))
            med = _median(errs)
            rec["median_region_error_mm"] = f"{1000 * med:.1f}" if math.isfinite(med) else ""
            out.append(rec)
    return out


def verdict(records: Sequence[Mapping[str, str]], variant: str) -> str:
    """Whether the stage ``variant`` leaves out earns its place, over every split reported.

    ``helps`` when leaving it out loses trials in total over the splits and the four tests,
    ``hurts`` when it gains, ``neutral`` otherwise (then the simpler pipeline, without it, is
    the better default unless the stage prevents flips the tests do not see).
    """
    total = sum(int(r[f"d_{t}"]) for r in records if r["variant"] == variant for t in TESTS)
    flips = sum(int(r["flips"]) for r in records if r["variant"] == variant)
    base = records[0]["variant"] if records else variant
    flips0 = sum(int(r["flips"]) for r in records if r["variant"] == base)
    if total < 0 or (total == 0 and flips > flips0):
        return "helps"
    if total > 0:
        return "hurts"
    return "neutral"


def write_ablation(
    rows_by_split: Mapping[str, Sequence[dict[str, str]]],
    variants: Sequence[str],
    out_dir: str | os.PathLike[str],
) -> tuple[Path, Path]:
    """Write ``ablation.csv`` and ``ablation.md`` (one table per split, then the verdicts)."""
    out = Path(out_dir)
    records = ablation_rows(rows_by_split, variants)
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=list(records[0]) if records else ["split"])
    writer.writeheader()
    writer.writerows(records)
    csv_path = out / "ablation.csv"
    atomic_write_text(csv_path, buf.getvalue())
    lines = [
        f"# Ablation of {variants[0]}",
        "",
        f"Each row leaves one stage out of `{variants[0]}`. Rates in %; Δ is the change in trials "
        f"passed against the full policy (negative: the stage helps). A flip is a region match "
        f"more than {FLIP_DISTANCE * 1000:.0f} mm from the truth (mean over the region).",
        "",
    ]
    for split in rows_by_split:
        lines += [
            f"## {split}",
            "",
            "| variant | trials | lift | rotate | shake | part | Δ lift | Δ rotate | Δ shake "
            "| Δ part | flips | median region error (mm) |",
            "|---|---|---|---|---|---|---|---|---|---|---|---|",
        ]
        for r in (r for r in records if r["split"] == split):
            cells = [r["variant"], r["trials"], *(r[t] for t in TESTS)]
            cells += [r[f"d_{t}"] for t in TESTS]
            cells += [f"{r['flips']}/{r['measured']}", r["median_region_error_mm"]]
            lines.append("| " + " | ".join(cells) + " |")
        lines.append("")
    lines += [
        "## Verdicts (over all splits above)",
        "",
        "| stage | Δ trials (all tests, all splits) | flips without it | verdict |",
        "|---|---|---|---|",
    ]
    for v in variants[1:]:
        total = sum(int(r[f"d_{t}"]) for r in records if r["variant"] == v for t in TESTS)
        flips = sum(int(r["flips"]) for r in records if r["variant"] == v)
        stage = v.split("-", 1)[1] if "-" in v else v
        lines.append(f"| {stage} | {total:+d} | {flips} | {verdict(records, v)} |")
    flips0 = sum(int(r["flips"]) for r in records if r["variant"] == variants[0])
    lines += ["", f"Full `{variants[0]}`: {flips0} flips.", ""]
    md_path = out / "ablation.md"
    atomic_write_text(md_path, "\n".join(lines))
    return csv_path, md_path
