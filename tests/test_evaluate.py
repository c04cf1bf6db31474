"""The evaluation loop: rows, resumability, parallel and Ray runs agree, reports are written."""

from __future__ import annotations

import csv
import subprocess
import sys

import pytest

from fmgrasp_env.evaluation.figures import write_plots
from fmgrasp_env.evaluation.records import COLUMNS, attribute_failures
from fmgrasp_env.evaluation.report import write_table
from fmgrasp_env.evaluation.runner import run_group, run_trials, trial_specs
from fmgrasp_env.evaluation.trials_file import append_trials, read_trials

FIELDS_THAT_MUST_MATCH = ("lift", "rotate", "shake", "part", "failure", "grasps_tried", "sim_time")


def _specs():
    return trial_specs(["oracle", "icp"], ["pliers"], configs=[1], trials=2)


@pytest.fixture(scope="module")
def serial(tmp_path_factory):
    out = tmp_path_factory.mktemp("serial")
    rows = run_trials(_specs(), out, jobs=1, perception="true", progress=False)
    return out, rows


def test_rows_are_complete_and_causes_attributed(serial):
    _, rows = serial
    assert len(rows) == 4
    # The fixed columns in their order, then the policies' other diagnostics sorted by name,
    # without their stage timings.
    columns = list(rows[0])
    extra = columns[len(COLUMNS) :]
    assert columns[: len(COLUMNS)] == list(COLUMNS)
    assert "grasp_index" in extra and extra == sorted(extra)
    assert not any(c.startswith("time_") for c in extra)
    for r in rows:
        assert r["object"] == "pliers" and r["config"] == "1"
        assert r["cause"] in ("none", "ik", "correspondence", "planning/physics")
        passed = [r[t] == "1" for t in ("lift", "rotate", "shake")]
        # The protocol stops at the first failure: a later test never passes after an earlier fails.
        assert passed == sorted(passed, reverse=True)
        assert (r["cause"] == "none") == all(
            r[t] == "1" for t in ("lift", "rotate", "shake", "part")
        )
    oracle = [r for r in rows if r["policy"] == "oracle"]
    assert all(r["lift"] == "1" for r in oracle), oracle


def test_resume_skips_finished_trials(serial):
    out, rows = serial
    before = (out / "trials.csv").read_text()
    again = run_trials(_specs(), out, jobs=1, perception="true", progress=False)
    assert len(again) == len(rows)
    assert (out / "trials.csv").read_text() == before


def test_resume_rewrites_a_csv_written_in_older_columns(serial, tmp_path):
    # A trials.csv from a version without a column: appending rows in today's columns would
    # shift every later field under the wrong header.
    _, rows = serial
    old_cols = [c for c in COLUMNS if c != "region_refine_shift"]
    with open(tmp_path / "trials.csv", "w", newline="", encoding="utf-8") as fh:
        w = csv.DictWriter(fh, fieldnames=old_cols, extrasaction="ignore")
        w.writeheader()
        w.writerows(rows)
    again = run_trials(_specs(), tmp_path, jobs=1, perception="true", progress=False)
    with open(tmp_path / "trials.csv", newline="", encoding="utf-8") as fh:
        assert next(csv.reader(fh)) == list(COLUMNS)
    assert [r["failure"] for r in again] == [r["failure"] for r in rows]
    assert all(r["region_refine_shift"] == "" for r in again)


def test_parallel_jobs_give_the_same_rows(serial, tmp_path):
    _, rows = serial
    par = run_trials(_specs(), tmp_path, jobs=2, perception="true", progress=False)
    key = lambda r: (r["policy"], r["seed"])  # noqa: E731
    for a, b in zip(sorted(rows, key=key), sorted(par, key=key), strict=True):
        assert {f: a[f] for f in FIELDS_THAT_MUST_MATCH} == {
            f: b[f] for f in FIELDS_THAT_MUST_MATCH
        }


def test_ray_local_instance_gives_the_same_rows(serial, tmp_path):
    pytest.importorskip("ray")
    _, rows = serial
    ray_rows = run_trials(
        _specs(), tmp_path, ray_address="local", jobs=2, perception="true", progress=False
    )
    key = lambda r: (r["policy"], r["seed"])  # noqa: E731
    for a, b in zip(sorted(rows, key=key), sorted(ray_rows, key=key), strict=True):
        assert {f: a[f] for f in FIELDS_THAT_MUST_MATCH} == {
            f: b[f] for f in FIELDS_THAT_MUST_MATCH
        }


def test_reports_table_and_plots(serial):
    out, rows = serial
    text = write_table(rows, out / "table.md")
    assert "| pliers | C1 |" in text and "| oracle |" in text
    assert "31.25 / 18.75 / 12.5 / 31.25" in text  # the paper's ICP totals beside ours
    paths = write_plots(rows, out)
    assert all(p.stat().st_size > 10_000 for p in paths)


def test_cli_rejects_unknown_policy_with_one_line(tmp_path):
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "fmgrasp_env",
            "evaluate",
            "--policies",
            "magic",
            "--out",
            str(tmp_path),
        ],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1
    assert lines[0].startswith("fmgrasp: error: unknown policy magic; valid: fm, cpd, icp, oracle")


def test_cli_rejects_an_unknown_stage_before_any_trial(tmp_path):
    cmd = [sys.executable, "-m", "fmgrasp_env", "evaluate", "--policies", "fm", "oracle"]
    proc = subprocess.run(
        [*cmd, "--disable-stage", "surface_refine", "nope", "--out", str(tmp_path)],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("fmgrasp: error: unknown transfer stage 'nope'")
    assert "valid: slender_roll, symmetry_turn" in lines[0]
    assert not (tmp_path / "trials.csv").exists()


def test_csv_is_readable_by_a_person(serial):
    out, _ = serial
    with open(out / "trials.csv", newline="") as fh:
        header = next(csv.reader(fh))
    assert header[:9] == [
        "object",
        "config",
        "magnitude",
        "policy",
        "seed",
        "lift",
        "rotate",
        "shake",
        "part",
    ]


def test_video_failures_keeps_only_failed_trials(tmp_path):
    specs = [s for s in _specs() if s.seed == 0]
    videos = tmp_path / "videos"
    got = run_trials(
        specs,
        tmp_path,
        jobs=1,
        perception="true",
        source="model",  # a trial ICP fails on the exact source (its outcome is not the point)
        video_dir=str(videos),
        video_failures=True,
        progress=False,
    )
    failed = {
        f"pliers_c1_{r['policy']}_s0.mp4"
        for r in got
        if not all(r[t] == "1" for t in ("lift", "rotate", "shake", "part"))
    }
    assert failed, "expected the ICP trial to fail a test"
    assert {p.name for p in videos.glob("*.mp4")} == failed


def test_a_failed_reconstruction_is_a_failed_trial_not_a_failed_run(monkeypatch):
    from fmgrasp_env.envs.grasp_env import FMGraspEnv
    from fmgrasp_env.errors import PerceptionError

    def reset(self, *, seed=None, options=None):
        raise PerceptionError("the reconstructed surface is not closed; add views or lower trims")

    monkeypatch.setattr(FMGraspEnv, "reset", reset)
    specs = trial_specs(["fm", "oracle"], ["pliers"], configs=[1], trials=1)
    rows = run_group(specs, perception="true")
    attribute_failures(rows)
    assert len(rows) == 2
    for r in rows:
        assert r["failure"].startswith("perception: the reconstructed surface is not closed")
        assert r["cause"] == "perception"
        assert all(r[t] == "0" for t in ("lift", "rotate", "shake", "part"))


def test_a_new_diagnostic_of_a_policy_becomes_a_column(serial, tmp_path, monkeypatch):
    # A policy reports a diagnostic nobody wired up; an existing trials.csv (today's columns
    # without it) must be rewritten with the union, not get a value under another name.
    from fmgrasp_env.transfer.policies import POLICIES, Grasp, OraclePolicy

    class DiagnosedOracle(OraclePolicy):
        name = "diagnosed"

        def plan(self, task, reachable):
            g = super().plan(task, reachable)
            info = {**g.info, "zz_stage_shift": 0.25, "time_zz_stage": 1.0}
            return Grasp(g.T_world_tool, g.opening, info)

    monkeypatch.setitem(POLICIES, "diagnosed", DiagnosedOracle)
    _, rows = serial
    with open(tmp_path / "trials.csv", "w", newline="", encoding="utf-8") as fh:
        w = csv.DictWriter(fh, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    specs = trial_specs(["diagnosed"], ["pliers"], configs=[1], trials=1)
    new = run_trials(specs, tmp_path, jobs=1, perception="true", progress=False)
    with open(tmp_path / "trials.csv", newline="", encoding="utf-8") as fh:
        # Stage timings other than correspondence and transfer stay out of the file.
        extra = {*list(rows[0])[len(COLUMNS) :], "zz_stage_shift"}
        assert next(csv.reader(fh)) == [*COLUMNS, *sorted(extra)]
    # run_trials returns the rows of its specs only; the file keeps the others.
    assert [r["policy"] for r in new] == ["diagnosed"]
    old = [r for r in read_trials(tmp_path / "trials.csv") if r["policy"] != "diagnosed"]
    assert [r["zz_stage_shift"] for r in new] == ["0.25"]
    assert all(r["zz_stage_shift"] == "" for r in old) and len(old) == len(rows)
    # Same map as the oracle, same seed: the same grasp and the same outcome.
    oracle = next(r for r in rows if r["policy"] == "oracle" and r["seed"] == "0")
    assert {f: new[0][f] for f in (*FIELDS_THAT_MUST_MATCH, "grasp_index")} == {
        f: oracle[f] for f in (*FIELDS_THAT_MUST_MATCH, "grasp_index")
    }


def test_appending_rows_with_new_diagnostics_rewrites_the_header(tmp_path):
    from fmgrasp_env.evaluation.records import format_row

    base = {"object": "pliers", "config": 1, "magnitude": float("nan"), "seed": 0}
    base.update(rotate=False, shake=False, part=False)
    a = format_row({**base, "policy": "a", "lift": True, "b_extra": 1.5})
    b = format_row({**base, "policy": "b", "lift": False, "a_extra": 7})
    path = tmp_path / "trials.csv"
    append_trials(path, [a])
    append_trials(path, [b])
    got = read_trials(path)
    assert list(got[0]) == [*COLUMNS, "a_extra", "b_extra"]
    assert [(r["policy"], r["lift"], r["a_extra"], r["b_extra"]) for r in got] == [
        ("a", "1", "", "1.5"),
        ("b", "0", "7", ""),
    ]
    assert got[0]["magnitude"] == "" and got[0]["region_residual"] == ""
