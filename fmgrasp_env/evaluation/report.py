"""Reports of ``trials.csv`` rows: success rates, ``table.md`` (Table I) and a terminal summary.

The table lays results out as the paper's Table I (per object and configuration, lift /
rotation / shake / part per method), gives every rate its 95 % Wilson score interval, puts the
paper's totals beside ours and counts failures by cause.
"""

from __future__ import annotations

import math
import os
from collections import defaultdict
from collections.abc import Sequence

from fmgrasp_env.evaluation.records import TESTS
from fmgrasp_env.evaluation.trials_file import atomic_write_text

__all__ = [
    "PAPER_TOTALS",
    "PROVIDED_POLICIES",
    "Z_95",
    "policy_order",
    "success_counts",
    "success_intervals",
    "success_rates",
    "summary",
    "wilson_interval",
    "write_table",
]

#: The paper's Table I totals (%), lift / rotate / shake / part.
PAPER_TOTALS = {
    "fm": (100.0, 93.75, 81.25, 93.75),
    "cpd": (68.75, 43.75, 43.75, 56.25),
    "icp": (31.25, 18.75, 12.5, 31.25),
}

#: The provided policies in the order every report and plot lists them (the globally started
#: baselines last, so the paper's four keep their colours).
PROVIDED_POLICIES = ("fm", "cpd", "icp", "oracle", "cpd_global", "icp_global")

#: The standard normal quantile of a two-sided 95 % interval.
Z_95 = 1.959963984540054


def wilson_interval(successes: int, n: int, z: float = Z_95) -> tuple[float, float]:
    """The Wilson score interval of a success rate (95 % by default), in %.

    Unlike the normal approximation it stays inside [0, 100] and is not empty at 0 or n
    successes, which a handful of trials per cell often gives.

    Args:
        successes: trials that passed, ``0 <= successes <= n``.
        n: trials.
        z: the normal quantile of the confidence level.

    Returns:
        ``(low, high)`` in %, NaN for ``n == 0``.
    """
    if n == 0:
        return math.nan, math.nan
    p = successes / n
    denom = 1.0 + z * z / n
    centre = (p + z * z / (2 * n)) / denom
    half = z * math.sqrt(p * (1.0 - p) / n + z * z / (4 * n * n)) / denom
    # At 0 or n successes one end is exact; rounding must not move it off 0 or 100.
    low = 0.0 if successes == 0 else max(0.0, centre - half)
    high = 1.0 if successes == n else min(1.0, centre + half)
    return 100.0 * low, 100.0 * high


def success_counts(
    rows: Sequence[dict[str, str]], policy: str, **where: str
) -> tuple[int, tuple[int, ...]]:
    """Trials of a method and how many passed each test.

    Args:
        rows: rows of ``trials.csv``.
        policy: the method.
        **where: column values the rows must have (``object="pliers"``).

    Returns:
        ``(n, (lift, rotate, shake, part))``.
    """
    sel = [r for r in rows if r["policy"] == policy and all(r[k] == v for k, v in where.items())]
    return len(sel), tuple(sum(r[t] == "1" for r in sel) for t in TESTS)


def success_rates(rows: Sequence[dict[str, str]], policy: str, **where: str) -> tuple[float, ...]:
    """Percent of trials passing each test.

    Args:
        rows: rows of ``trials.csv``.
        policy: the method.
        **where: column values the rows must have (``object="pliers"``).

    Returns:
        ``(lift, rotate, shake, part)`` in %, NaN if no row matches.
    """
    n, passed = success_counts(rows, policy, **where)
    if not n:
        return (math.nan,) * 4
    return tuple(100.0 * (k / n) for k in passed)  # as np.mean of the 0/1 column gives it


def success_intervals(
    rows: Sequence[dict[str, str]], policy: str, **where: str
) -> tuple[tuple[float, float], ...]:
    """:func:`wilson_interval` of each test's success rate (as :func:`success_rates`), in %."""
    n, passed = success_counts(rows, policy, **where)
    return tuple(wilson_interval(k, n) for k in passed)


def policy_order(rows: Sequence[dict[str, str]]) -> list[str]:
    """The provided policies in their usual order, then any others alphabetically."""
    names = {r["policy"] for r in rows}
    return [p for p in PROVIDED_POLICIES if p in names] + sorted(names - set(PROVIDED_POLICIES))


def _cell(vals: tuple[float, ...]) -> str:
    return " / ".join("–" if math.isnan(v) else f"{v:.0f}" for v in vals)


def _interval_cell(intervals: tuple[tuple[float, float], ...]) -> str:
    return " / ".join("–" if math.isnan(lo) else f"{lo:.0f}–{hi:.0f}" for lo, hi in intervals)


def _targets(rows: Sequence[dict[str, str]]) -> list[tuple[str, str, str, str]]:
    """(object, config, magnitude, label) of every table line, in order."""
    out = []
    for obj in sorted({r["object"] for r in rows}):
        targets = sorted(
            {(r["config"], r["magnitude"]) for r in rows if r["object"] == obj},
            key=lambda x: (int(x[0]), x[1]),
        )
        out += [(obj, c, m, f"C{c}" if c != "-1" else f"m={m}") for c, m in targets]
    return out


def _target_lines(
    rows: Sequence[dict[str, str]], policies: Sequence[str]
) -> tuple[list[str], list[str]]:
    """The lines of the rates table and of the intervals table, one per object and target."""
    rates, intervals = [], []
    for obj, config, mag, label in _targets(rows):
        where = {"object": obj, "config": config, "magnitude": mag}
        counts = [success_counts(rows, p, **where)[0] for p in policies]
        # One n when every method has as many trials (the usual case), else each method's.
        n = str(counts[0]) if len(set(counts)) == 1 else " / ".join(map(str, counts))
        cells = [_cell(success_rates(rows, p, **where)) for p in policies]
        rates.append(f"| {obj} | {label} | {n} | " + " | ".join(cells) + " |")
        cells = [_interval_cell(success_intervals(rows, p, **where)) for p in policies]
        intervals.append(f"| {obj} | {label} | " + " | ".join(cells) + " |")
    return rates, intervals


def _total_lines(rows: Sequence[dict[str, str]], policies: Sequence[str]) -> list[str]:
    lines = [
        "",
        "## Totals",
        "",
        "Success in %, with its 95 % Wilson score interval in brackets.",
        "",
        "| method | trials | lift | rotate | shake | part | paper (lift / rotate / shake / part) |",
        "|---|---|---|---|---|---|---|",
    ]
    for p in policies:
        n = success_counts(rows, p)[0]
        tot = [
            f"{v:.2f} [{lo:.1f}, {hi:.1f}]"
            for v, (lo, hi) in zip(success_rates(rows, p), success_intervals(rows, p), strict=True)
        ]
        paper = PAPER_TOTALS.get(p)
        ref = " / ".join(f"{v:g}" for v in paper) if paper else "–"
        lines.append(f"| {p} | {n} | " + " | ".join(tot) + f" | {ref} |")
    return lines


def _cause_lines(rows: Sequence[dict[str, str]]) -> list[str]:
    causes: dict[tuple[str, str], int] = defaultdict(int)
    for r in rows:
        if r.get("cause") not in ("", "none", None):
            causes[(r["policy"], r["cause"])] += 1
    if not causes:
        return []
    lines = [
        "",
        "## Failures by cause (oracle on the same trial as reference)",
        "",
        "| method | cause | trials |",
        "|---|---|---|",
    ]
    lines += [f"| {p} | {c} | {n} |" for (p, c), n in sorted(causes.items())]
    return lines


def write_table(rows: Sequence[dict[str, str]], path: str | os.PathLike[str]) -> str:
    """Table I layout: per object and configuration, Lift / Rot. / Shake / Part per method.

    Then each cell's 95 % Wilson score interval in a second table of the same layout, the
    totals with theirs beside the paper's, and the failures by cause.

    Args:
        rows: rows of ``trials.csv``.
        path: the Markdown file to write.

    Returns:
        The Markdown text written.
    """
    policies = policy_order(rows)
    methods = " | ".join(f"{p} L / R / S / P" for p in policies)
    rates, intervals = _target_lines(rows, policies)
    lines = [
        "# Grasp transfer results",
        "",
        f"{len(rows)} trials; each cell is the percentage of the n trials passing lift / "
        "rotation / shake / part (the paper's Table I layout).",
        "",
        f"| object | config | n | {methods} |",
        "|" + "---|" * (3 + len(policies)),
        *rates,
        "",
        "## 95 % Wilson score intervals of the cells (%)",
        "",
        f"| object | config | {methods} |",
        "|" + "---|" * (2 + len(policies)),
        *intervals,
    ]
    lines += _total_lines(rows, policies)
    lines += _cause_lines(rows)
    text = "\n".join(lines) + "\n"
    atomic_write_text(path, text)
    return text


def summary(rows: Sequence[dict[str, str]]) -> str:
    """Totals per method, one line each, for the terminal: success in % [95 % interval]."""
    lines = []
    order = policy_order(rows)
    width = max([7, *(len(p) for p in order)])  # cpd_global, fm-surface_refine: one column still
    for p in order:
        n = success_counts(rows, p)[0]
        tests = "  ".join(
            f"{t} {v:6.2f} [{lo:5.1f}, {hi:5.1f}]"
            for t, v, (lo, hi) in zip(
                TESTS, success_rates(rows, p), success_intervals(rows, p), strict=True
            )
        )
        lines.append(f"{p:{width}s} {n:4d} trials  {tests}")
    return "\n".join(lines)
