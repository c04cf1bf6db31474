"""A slice of the reference evaluation, row for row: refactors must not change results.

``tests/data/reference_rows.csv`` holds six rows of ``fmgrasp evaluate --policies fm oracle cpd
--trials 1 --perception true --source model`` (every column but wall-clock timings; each failed row's oracle
is in the slice, so its cause is attributed as in the full run). They were recorded before the
package was split into subpackages, and re-recorded once since, when the iiwa's link inertias
were replaced by Drake's (slip moved by under 0.4 mm and 0.12°, no outcome changed), and once
when the correspondence library's refinement changed (issue #16: the fm row's diagnostics moved
in the third digit, e.g. region residual 1.929 → 1.909 mm; no outcome changed). They hold the
exact-mesh source (``source="model"``), which the perceived source's arrival left unchanged to
the digit, and were re-recorded when the planner began weighting grasps by the centre of mass's
lever (issue #14, measured on the dev split with the scanned source): the teddy's best grasp
moved, its fm trial now fails the shake instead of the rotation and its oracle the shake;
the cable oracle tries 3 grasps instead of 1 before one passes IK; and re-recorded when the
ablation removed three grasp stages and FM's table-top prior: only the cpd row moved (its jaws
no longer widen, so its pads miss the pliers' contacts: no contact error, slip 3.1 → 0.2 mm,
still the same failure); and re-recorded after the correspondence speed work of issue #16
(fewer growth iterations, coarser symmetry probes): the fm row's diagnostics moved in the third
digit (region residual 1.909 → 1.891 mm, slip 6.644 → 6.643 mm), no outcome changed; and
re-recorded when FM's table cues arrived (heights among the descriptors, candidates ranked by a
turn about the vertical): the fm row's region residual 1.891 → 2.303 mm, contact error after
the fit 5.1 → 5.6 mm, slip 6.643 → 6.873 mm, the same shake failure; and re-recorded when
scenes began at the object's rest pose instead of its sampled placement (the teddy rocks 3°
from it; the pliers 0.5°): the teddy C2 fm and oracle rows now fail the rotation instead of the
shake (turned 15° in both), the cpd pliers row's fit lost its inliers (region match error 67 →
72 mm, the same lift failure), the other rows moved in the third or fourth digit; and
re-recorded when the ablation removed the ``refine_guard`` and ``ring_vote`` stages: the guard
had undone the surface refinement of the teddy C2 arm (fm and oracle), which is now kept
(shift 8.4 mm), so both pass the rotation and fail the shake instead (turned 15°); and
re-recorded when FM's polish began by cutting the map to 70 functions (issue #16): the fm row's
region residual 1.924 → 1.848 mm and region match error 0.70 → 0.46 mm, no outcome changed, the
other five rows unchanged to the digit. Running
the same trials must give the same rows: a change that moves any of them changes behaviour and
must say so, re-recording the file with the reason in its commit.

"The same" is exact for every column but the measured lengths, angles and fractions (``MEASURED``),
which agree within ``RTOL`` relative (with a floor of 0.1 µm, 2 µm for the slip). Exact digits hold
only on one kind of CPU: OpenBLAS picks its kernels by CPU at run time (Haswell kernels on an
AVX2-only AMD EPYC; other kernels where AVX-512 exists), so the last bits of the linear algebra
differ, and the grasp's contact dynamics carry them into the fourth digit. On an AVX2-only machine
with the recorded MuJoCo 4.0.1 and NumPy 2.4.6, the cable C1 oracle's slip read 7.73698 mm against
the recorded 7.73790 mm (1.2e-4 relative) and its turn 0.0399432 rad against 0.0399285 (3.7e-4).
Every behaviour change recorded above moved some measured column by about 1e-2 relative or more
(the smallest: region residual 1.909 → 1.891 mm, 0.9 %).
"""

from __future__ import annotations

import csv
from pathlib import Path

import pytest

from fmgrasp_env.evaluation.runner import TrialSpec, run_trials

REFERENCE = Path(__file__).parent / "data" / "reference_rows.csv"

#: The measured columns (metres, radians, fractions), compared within ``ATOL + RTOL · |value|``;
#: every other column (identity, outcomes, counts, failure, cause, simulated time) is exact.
MEASURED = frozenset(
    {
        "region_residual",
        "inlier_fraction",
        "region_refine_shift",
        "region_match_error",
        "contact_error_before",
        "contact_error_after",
        "slip_translation",
        "slip_rotation",
    }
)
#: Relative tolerance of the measured columns (see the module docstring).
RTOL = 2e-3
#: Absolute floor for measured values near zero: 0.1 µm for the plan's geometry, 2 µm (µrad) for
#: the slip the physics measures (a 0.19 mm pliers slip read 0.1913 mm against 0.1907 on the
#: AVX2-only machine), far below any grasp effect.
ATOL = 1e-7
SLIP_ATOL = 2e-6


def _same(column: str, recorded: str, new: str | None) -> bool:
    if new == recorded:
        return True
    if new is None or column not in MEASURED:
        return False
    try:
        a, b = float(recorded), float(new)
    except ValueError:
        return False
    floor = SLIP_ATOL if column.startswith("slip_") else ATOL
    return abs(a - b) <= floor + RTOL * abs(a)


def _reference() -> list[dict[str, str]]:
    with open(REFERENCE, newline="", encoding="utf-8") as fh:
        return list(csv.DictReader(fh))


def _key(r):
    return (r["object"], r["config"], r["policy"], r["seed"])


@pytest.fixture(scope="module")
def rows(tmp_path_factory):
    ref = _reference()
    specs = [TrialSpec(r["object"], int(r["config"]), r["policy"], int(r["seed"])) for r in ref]
    out = tmp_path_factory.mktemp("reference")
    got = run_trials(specs, out, perception="true", source="model", progress=False)
    return ref, {_key(r): r for r in got}


def test_reference_trials_reproduce_every_column(rows):
    ref, got = rows
    assert {_key(r) for r in ref} == set(got)
    for r in ref:
        new = got[_key(r)]
        changed = {c: (r[c], new.get(c)) for c in r if not _same(c, r[c], new.get(c))}
        assert not changed, (_key(r), changed)


def test_measured_columns_are_record_columns():
    """A renamed column must not silently become exact (or vanish from the comparison)."""
    from fmgrasp_env.evaluation.records import COLUMNS

    assert MEASURED <= set(COLUMNS)
    assert MEASURED <= set(_reference()[0])


def test_reference_slice_covers_passes_and_failures(rows):
    ref, _ = rows
    outcomes = {(r["policy"], r["failure"] == "") for r in ref}
    assert ("oracle", True) in outcomes and ("fm", False) in outcomes and ("cpd", False) in outcomes
