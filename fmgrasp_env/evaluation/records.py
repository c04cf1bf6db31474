"""The rows of ``trials.csv``: their columns, values, identity, validity and failure causes.

A row is a ``dict[str, str]``: the values as they stand in the file. The header is
:data:`COLUMNS` in that order, then any further diagnostics a policy reported (``grasp.info``)
sorted by name, so a new diagnostic becomes a column without a change here. Reading and
writing the file is :mod:`fmgrasp_env.evaluation.trials_file`.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from typing import Any

import numpy as np

from fmgrasp_env.transfer.policies import split_policy_name

__all__ = [
    "COLUMNS",
    "IDENTITY",
    "REQUIRED_COLUMNS",
    "TESTS",
    "attribute_failures",
    "diagnostics",
    "failed_row",
    "fieldnames",
    "format_row",
    "format_value",
    "row_key",
    "row_order",
    "row_problem",
]

#: The four tests of a trial, in the protocol's order (also the CSV's column names).
TESTS = ("lift", "rotate", "shake", "part")

#: The fixed columns of ``trials.csv``, in file order; extra diagnostics follow them.
COLUMNS = (
    "object",
    "config",
    "magnitude",
    "policy",
    "seed",
    "lift",
    "rotate",
    "shake",
    "part",
    "ik_feasible",
    "reached",
    "grasps_tried",
    "region_residual",
    "inlier_fraction",
    "region_symmetry",
    "region_refine_shift",
    "region_match_error",
    "contact_error_before",
    "contact_error_after",
    "slip_translation",
    "slip_rotation",
    "failure",
    "cause",
    "time_perception",
    "time_planning",
    "time_correspondence",
    "time_transfer",
    "time_trial",
    "sim_time",
    "depth_noise",
)

#: The columns that say which trial a row is (:func:`row_key`).
IDENTITY = ("object", "config", "magnitude", "policy", "seed", "depth_noise")

#: Columns without which a file is no ``trials.csv`` (``depth_noise`` came later: empty is off).
REQUIRED_COLUMNS = ("object", "config", "magnitude", "policy", "seed", *TESTS)

#: Stage timings a policy reports that are columns; its other ``time_*`` keys are not recorded.
_RECORDED_TIMES = ("time_correspondence", "time_transfer")


def format_value(v: Any) -> str:
    """A value as written to the CSV: booleans ``0``/``1``, floats to 6 digits, NaN empty."""
    if isinstance(v, bool | np.bool_):
        return str(int(bool(v)))
    if isinstance(v, float | np.floating):
        return "" if not np.isfinite(v) else f"{float(v):.6g}"
    return str(v)


def diagnostics(info: Mapping[str, Any]) -> dict[str, Any]:
    """The entries of a grasp's ``info`` that go into its row.

    Everything except stage timings (keys starting with ``time_``), of which only
    ``time_correspondence`` and ``time_transfer`` are kept.
    """
    return {k: v for k, v in info.items() if not k.startswith("time_") or k in _RECORDED_TIMES}


def format_row(values: Mapping[str, Any]) -> dict[str, str]:
    """The CSV row of a trial: every column of :data:`COLUMNS` (missing ones empty), then extras.

    Args:
        values: column name to raw value (booleans, floats, strings, ...).

    Returns:
        Formatted values, :data:`COLUMNS` first, then the other keys of ``values`` in their order.
    """
    row = {c: format_value(values.get(c, "")) for c in COLUMNS}
    row.update({k: format_value(v) for k, v in values.items() if k not in row})
    return row


def failed_row(values: dict[str, Any], failure: str) -> dict[str, str]:
    """The CSV row of a trial that ended before the grasp ran: every test failed.

    Args:
        values: what is known of the trial (its identity, timings); updated in place.
        failure: why, ``"<stage>: <message>"``.
    """
    values.update({t: False for t in TESTS})
    values.update(failure=failure, ik_feasible=False, reached=False)
    return format_row(values)


def row_key(row: Mapping[str, str]) -> tuple[str, ...]:
    """The identity of a row, equal to the ``key`` of the trial spec that produced it."""
    return (
        row["object"],
        row["config"],
        row["magnitude"],
        row["policy"],
        row["seed"],
        str(row.get("depth_noise") == "1"),
    )


def row_problem(row: Mapping[str, str]) -> str:
    """What makes ``row`` no record of a finished trial, or ``""`` if nothing does.

    A row needs its identity (object, policy, integer config and seed, a magnitude for a
    sampled configuration ``-1``) and every test 0 or 1; ``depth_noise`` is 0, 1 or empty.
    """
    for c in ("object", "policy"):
        if not row.get(c):
            return f"no {c}"
    for c in ("config", "seed"):
        try:
            int(row.get(c) or "")
        except ValueError:
            return f"{c} {row.get(c)!r} is not an integer"
    if row["config"] == "-1":
        try:
            float(row.get("magnitude") or "")
        except ValueError:
            return f"magnitude {row.get('magnitude')!r} of a sampled configuration is no number"
    if row.get("depth_noise", "") not in ("", "0", "1"):
        return f"depth_noise {row['depth_noise']!r} is not 0 or 1"
    bad = [t for t in TESTS if row.get(t) not in ("0", "1")]
    if bad:
        return f"{bad[0]} {row.get(bad[0])!r} is not 0 or 1"
    return ""


def row_order(row: Mapping[str, Any]) -> tuple:
    """Sort key of rows in the file: object, config, magnitude, policy, seed."""
    return (row["object"], int(row["config"]), row["magnitude"], row["policy"], int(row["seed"]))


def fieldnames(rows: Iterable[Iterable[str]], header: Sequence[str] = ()) -> tuple[str, ...]:
    """The header for ``rows`` (and the columns of an existing ``header``).

    :data:`COLUMNS`, then every other key, sorted by name.
    """
    # Keys that are not strings (csv's None for cells beyond a short header) are no columns.
    extra = {k for r in rows for k in r if isinstance(k, str)} | set(header)
    return COLUMNS + tuple(sorted(extra - set(COLUMNS)))


def attribute_failures(rows: list[dict[str, str]]) -> None:
    """Fill ``cause`` for every failed trial, comparing with the oracle on the same trial.

    ``perception`` (the target could not be reconstructed), ``ik`` (no reachable transferred
    grasp), ``correspondence`` (the oracle passed the test this policy failed),
    ``planning/physics`` (the oracle failed too), or ``none``.

    Args:
        rows: rows of ``trials.csv``; their ``cause`` is set in place.
    """
    oracle = {
        (r["object"], r["config"], r["magnitude"], r["seed"], r["depth_noise"], _variant(r)): r
        for r in rows
        if _base(r) == "oracle"
    }
    for r in rows:
        passed = [r[t] == "1" for t in TESTS]
        if all(passed):
            r["cause"] = "none"
            continue
        if r["failure"].startswith("perception"):
            r["cause"] = "perception"
            continue
        if r["failure"].startswith("transfer") or r["ik_feasible"] != "1":
            r["cause"] = "ik"
            continue
        target = (r["object"], r["config"], r["magnitude"], r["seed"], r["depth_noise"])
        # The oracle that left out the same transfer stages, else the full one.
        o = oracle.get((*target, _variant(r))) or oracle.get((*target, ""))
        if o is None or _base(r) == "oracle":
            r["cause"] = "planning/physics" if _base(r) == "oracle" else "unknown"
            continue
        first = passed.index(False)
        r["cause"] = "correspondence" if o[TESTS[first]] == "1" else "planning/physics"


def _base(row: Mapping[str, str]) -> str:
    """The policy of a row without the transfer stages its name leaves out (``fm-replan`` → ``fm``)."""
    return split_policy_name(row["policy"])[0]


def _variant(row: Mapping[str, str]) -> str:
    """The ``-STAGE`` suffixes of a row's policy name (empty for the full policy)."""
    return "".join(f"-{s}" for s in split_policy_name(row["policy"])[1])
