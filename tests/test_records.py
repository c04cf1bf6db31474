"""Results that cannot be lost: trials.csv is validated, written atomically, locked; run.json
and the Wilson intervals of the reports."""

from __future__ import annotations

import csv
import json
import math
import os
import signal
import subprocess
import sys
import time
import warnings
from pathlib import Path

import pytest

from fmgrasp_env.errors import FMGraspWarning, RunLockedError
from fmgrasp_env.evaluation import trials_file
from fmgrasp_env.evaluation.lock import LOCK_NAME, run_lock
from fmgrasp_env.evaluation.records import COLUMNS, TESTS, format_row, row_key
from fmgrasp_env.evaluation.report import (
    Z_95,
    success_rates,
    summary,
    wilson_interval,
    write_table,
)
from fmgrasp_env.evaluation.runner import run_trials, trial_specs
from fmgrasp_env.evaluation.trials_file import (
    append_trials,
    quarantine_path,
    read_trials,
    repair_trials,
    scan_trials,
)

HEADER = ",".join(COLUMNS)


def _row(seed: int = 0, passed=(1, 1, 1, 1), policy: str = "oracle", **where) -> dict[str, str]:
    """A finished trial's row as the runner formats it (pliers C1 unless ``where`` says else)."""
    values = {"object": "pliers", "config": 1, "magnitude": math.nan, "policy": policy}
    values.update(seed=seed, depth_noise=False, ik_feasible=True, reached=True, failure="")
    values.update({t: bool(p) for t, p in zip(TESTS, passed, strict=True)}, **where)
    return format_row(values)


def _line(row: dict[str, str]) -> str:
    return ",".join(row[c] for c in COLUMNS)


def _write(path: Path, *lines: str, end: str = "\r\n") -> None:
    path.write_text(end.join((HEADER, *lines)) + end, encoding="utf-8", newline="")


def _quarantined(csv_path: Path) -> list[dict[str, str]]:
    with open(quarantine_path(csv_path), newline="", encoding="utf-8") as fh:
        return list(csv.DictReader(fh))


# -- 1. results that cannot be lost ---------------------------------------------------------------
def test_a_cut_last_line_is_quarantined_and_its_trial_runs_again(tmp_path):
    # The reported loss: a resume appended after a cut line, the final rewrite crashed and
    # left only the header. Now the cut row is set aside and its trial simply runs again.
    path = tmp_path / "trials.csv"
    finished = _row(seed=0)
    cut = "pliers,1,,oracle,1,1,1,1,1,1,1,1,8.2"  # seed 1's row, cut mid-field, no newline
    path.write_text(f"{HEADER}\r\n{_line(finished)}\r\n{cut}", encoding="utf-8", newline="")
    specs = trial_specs(["oracle"], ["pliers"], configs=[1], trials=2)
    with pytest.warns(FMGraspWarning, match=r"trials\.csv line 3: cut off"):
        rows = run_trials(specs, tmp_path, perception="true", progress=False)
    assert [r["seed"] for r in rows] == ["0", "1"]
    kept = read_trials(path)
    assert [row_key(r) for r in kept] == [s.key for s in specs]
    assert {c: kept[0][c] for c in COLUMNS if c != "cause"} == {
        c: finished[c] for c in COLUMNS if c != "cause"
    }
    assert kept[1]["lift"] == "1" and kept[1]["sim_time"] not in ("", "8.2")
    q = _quarantined(path)
    assert [(e["line"], e["raw"]) for e in q] == [("3", cut)]


def test_a_row_cut_after_the_tests_is_no_finished_trial(tmp_path):
    path = tmp_path / "trials.csv"
    whole = _row(seed=0)
    cut = ",".join(_line(_row(seed=1)).split(",")[: 5 + len(TESTS)])  # ends after `part`
    _write(path, cut, _line(whole))
    with pytest.warns(FMGraspWarning, match=rf"line 2: {5 + len(TESTS)} fields, the header has"):
        assert [r["seed"] for r in read_trials(path)] == ["0"]
    before = path.read_bytes()
    assert path.read_bytes() == before  # reading changes nothing
    with pytest.warns(FMGraspWarning, match="line 2"):
        repair_trials(path)
    assert [r["seed"] for r in scan_trials(path).rows] == ["0"]
    assert not scan_trials(path).rejected
    assert _quarantined(path)[0]["raw"] == cut + "\r\n"


def test_a_row_cut_before_failure_does_not_break_later_runs(tmp_path):
    # It used to make attribute_failures raise AttributeError (None.startswith) on every run.
    path = tmp_path / "trials.csv"
    failed = _row(seed=0, passed=(0, 0, 0, 0), policy="icp", failure="lift: slipped")
    cut = ",".join(_line(_row(seed=0)).split(",")[: COLUMNS.index("failure")])
    _write(path, _line(failed), cut)
    specs = trial_specs(["icp"], ["pliers"], configs=[1], trials=1)  # done: nothing runs
    with pytest.warns(FMGraspWarning, match="line 3"):
        rows = run_trials(specs, tmp_path, perception="true", progress=False)
    # No oracle row to compare with: the cause is unknown, and nothing raised.
    assert [(r["policy"], r["failure"], r["cause"]) for r in rows] == [
        ("icp", "lift: slipped", "unknown")
    ]
    assert len(_quarantined(path)) == 1
    with warnings.catch_warnings():
        warnings.simplefilter("error", FMGraspWarning)
        assert len(read_trials(path)) == 1  # the file is clean now


def test_duplicate_rows_are_counted_once(tmp_path):
    path = tmp_path / "trials.csv"
    passed, failed, again = _row(seed=0), _row(seed=1, passed=(1, 0, 0, 0)), _row(seed=0)
    _write(path, _line(passed), _line(failed), _line(again), _line(failed))
    with pytest.warns(FMGraspWarning, match="the same trial as line"):
        rows = repair_trials(path)
    assert len(rows) == 2
    assert success_rates(rows, "oracle") == (100.0, 50.0, 50.0, 50.0)
    assert " 2 trials" in summary(rows)
    assert [(e["line"], e["reason"]) for e in _quarantined(path)] == [
        ("4", "the same trial as line 2"),
        ("5", "the same trial as line 3"),
    ]
    # Appending a row of a trial the file holds sets the new row aside, too.
    with pytest.warns(FMGraspWarning, match="a new row: the same trial as line 2"):
        assert len(append_trials(path, [_row(seed=0, passed=(0, 0, 0, 0))])) == 2
    assert read_trials(path)[0]["lift"] == "1"


def test_a_failed_write_leaves_the_file_whole(tmp_path, monkeypatch):
    path = tmp_path / "trials.csv"
    append_trials(path, [_row(seed=0)])
    before = path.read_bytes()
    calls = []
    real_fsync, real_replace = os.fsync, os.replace
    monkeypatch.setattr(os, "fsync", lambda fd: calls.append("fsync") or real_fsync(fd))

    def replace(src, dst):
        calls.append("replace")
        assert Path(src).parent == path.parent and Path(src).read_bytes().count(b"\n") == 3
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(os, "replace", replace)
    with pytest.raises(OSError, match="No space"):
        append_trials(path, [_row(seed=1)])
    assert calls == ["fsync", "replace"]  # the new content reached the disk before the rename
    assert path.read_bytes() == before
    assert [p.name for p in tmp_path.iterdir()] == ["trials.csv"]  # no temporary file left
    monkeypatch.setattr(os, "replace", real_replace)
    append_trials(path, [_row(seed=1)])
    assert [r["seed"] for r in read_trials(path)] == ["0", "1"]


_HOLD = """
import sys, time
from fmgrasp_env.evaluation.lock import run_lock
with run_lock(sys.argv[1], ["fmgrasp", "evaluate", "--holder"]):
    print("held", flush=True)
    time.sleep(120)
"""


def test_a_second_run_on_one_folder_is_refused_naming_the_first(tmp_path):
    holder = subprocess.Popen(
        [sys.executable, "-c", _HOLD, str(tmp_path)], stdout=subprocess.PIPE, text=True
    )
    try:
        assert holder.stdout.readline().strip() == "held"
        cmd = [sys.executable, "-m", "fmgrasp_env", "evaluate", "--policies", "oracle"]
        cmd += ["--objects", "pliers", "--configs", "1", "--trials", "1", "--perception", "true"]
        proc = subprocess.run(
            [*cmd, "--out", str(tmp_path)], capture_output=True, text=True, timeout=120
        )
        assert proc.returncode == 2
        lines = proc.stderr.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("fmgrasp: error: ")
        assert f"in use by another run (pid {holder.pid} on host" in lines[0]
        assert "fmgrasp evaluate --holder" in lines[0]
        assert not (tmp_path / "trials.csv").exists()
    finally:
        holder.kill()
        holder.wait()
    # Its holder is gone: the lock is free again.
    with pytest.warns(FMGraspWarning, match=rf"stale lock .* pid {holder.pid} "):
        with run_lock(tmp_path, ["next"]):
            pass


def test_a_stale_lock_is_taken_over_and_every_lock_is_released(tmp_path):
    gone = subprocess.Popen([sys.executable, "-c", "pass"])
    gone.wait()
    record = {"pid": gone.pid, "host": os.uname().nodename, "started": "yesterday"}
    (tmp_path / LOCK_NAME).write_text(json.dumps({**record, "command": ["fmgrasp", "x"]}))
    with pytest.warns(FMGraspWarning, match=rf"stale lock .*pid {gone.pid} .*which is gone"):
        with run_lock(tmp_path, ["me"]) as lock:
            held = json.loads(lock.read_text())
            assert (held["pid"], held["command"]) == (os.getpid(), ["me"])
            with run_lock(tmp_path):  # re-entrant in one process
                pass
            assert lock.exists()
    assert not (tmp_path / LOCK_NAME).exists()
    for exc in (KeyboardInterrupt, RuntimeError):
        with pytest.raises(exc), run_lock(tmp_path, ["me"]):
            raise exc()
        assert not (tmp_path / LOCK_NAME).exists()
    # A lock file of another host cannot be checked: it stops the run until removed.
    (tmp_path / LOCK_NAME).write_text(json.dumps({**record, "host": "elsewhere"}))
    with pytest.raises(RunLockedError, match=r"host elsewhere.*remove the file"):
        with run_lock(tmp_path):
            pass


def _workers(pid: int) -> list[int]:
    """Worker processes (multiprocessing spawn) whose parent is ``pid``, from /proc."""
    found = []
    for d in Path("/proc").iterdir():
        if not d.name.isdigit():
            continue
        try:
            ppid = int((d / "stat").read_text().rsplit(")", 1)[1].split()[1])
            cmdline = (d / "cmdline").read_bytes()
        except (OSError, IndexError, ValueError):
            continue
        if ppid == pid and b"spawn_main" in cmdline:
            found.append(int(d.name))
    return found


@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="needs /proc")
def test_a_killed_worker_loses_no_trial_and_a_resume_duplicates_none(tmp_path):
    path = tmp_path / "trials.csv"
    cmd = [sys.executable, "-m", "fmgrasp_env", "evaluate", "--policies", "oracle"]
    cmd += ["--objects", "pliers", "--configs", "1", "--trials", "3", "--perception", "true"]
    cmd += ["--jobs", "2", "--out", str(tmp_path)]
    run = subprocess.Popen(cmd, stderr=subprocess.PIPE, text=True, start_new_session=True)
    try:
        deadline = time.monotonic() + 300
        while not (path.exists() and scan_trials(path).rows):
            assert run.poll() is None and time.monotonic() < deadline, "no row written"
            time.sleep(0.1)
        os.kill(_workers(run.pid)[0], signal.SIGKILL)
        _, stderr = run.communicate(timeout=120)
    finally:
        if run.poll() is None:
            os.killpg(run.pid, signal.SIGKILL)
            run.wait()
    assert run.returncode == 2, stderr
    assert "fmgrasp: error: a worker process ended abruptly" in stderr
    assert "run the same command again" in stderr and "Traceback" not in stderr
    assert not (tmp_path / LOCK_NAME).exists()
    saved = scan_trials(path)
    assert not saved.rejected and 1 <= len(saved.rows) < 3
    resumed = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert resumed.returncode == 0, resumed.stderr
    final = scan_trials(path)
    assert not final.rejected and not quarantine_path(path).exists()
    assert sorted(r["seed"] for r in final.rows) == ["0", "1", "2"]
    by_key = {row_key(r): r for r in final.rows}
    for r in saved.rows:  # the rows saved before the kill are the ones kept
        assert {c: v for c, v in r.items() if c != "cause"} == {
            c: v for c, v in by_key[row_key(r)].items() if c != "cause"
        }


# -- 3. provenance and statistics -----------------------------------------------------------------
def test_run_json_records_the_code_machine_environment_and_seeds(tmp_path):
    specs = trial_specs(["oracle"], ["pliers"], configs=[1], trials=2, base_seed=5)
    append_trials(tmp_path / "trials.csv", [_row(seed=5), _row(seed=6)])  # done: nothing runs
    run_trials(specs, tmp_path, perception="true", progress=False, command=["fmgrasp", "x y"])
    run = json.loads((tmp_path / "run.json").read_text())
    from importlib.metadata import version

    import mujoco
    import numpy as np

    assert run["fmgrasp"] == version("fmgrasp")
    assert run["mujoco"] == mujoco.__version__ and run["numpy"] == np.__version__
    assert run["open3d"] == version("open3d") and run["python"] == sys.version.split()[0]
    assert run["git_commit"] is None or len(run["git_commit"]) == 40
    assert run["machine"]["cpu_count"] == os.cpu_count()
    assert run["command"] == "fmgrasp 'x y'"
    assert run["seeds"] == [5, 6] and run["split"] is None
    assert (run["trials"], run["trials_run"], run["status"]) == (2, 0, "complete")
    [spec] = run["env_specs"]
    assert spec["id"] == "FMGrasp-v1"
    assert spec["kwargs"] == {
        "object": "pliers", "perception": "true", "depth_noise": False,
        "source": "reconstruct", "sensor": "ideal",
    }  # fmt: skip
    # A resumed folder keeps the earlier run's record.
    run_trials(specs, tmp_path, perception="true", progress=False, command=["again"])
    run = json.loads((tmp_path / "run.json").read_text())
    assert run["command"] == "again" and [e["command"] for e in run["earlier"]] == ["fmgrasp 'x y'"]


def test_wilson_interval_matches_its_closed_forms():
    z2 = Z_95**2
    for n in (1, 3, 16, 64, 1000):
        # No success: [0, z²/(n+z²)]; all: [n/(n+z²), 1]; k and n-k mirror each other.
        assert wilson_interval(0, n) == pytest.approx((0.0, 100 * z2 / (n + z2)))
        assert wilson_interval(n, n) == pytest.approx((100 * n / (n + z2), 100.0))
        for k in range(n + 1):
            lo, hi = wilson_interval(k, n)
            mlo, mhi = wilson_interval(n - k, n)
            assert lo == pytest.approx(100 - mhi) and hi == pytest.approx(100 - mlo)
            assert 0 <= lo <= 100 * k / n <= hi <= 100
            # The ends solve |p - p̂| = z·sqrt(p(1-p)/n) (score test at the 95 % level).
            for end in (lo / 100, hi / 100):
                if 0 < end < 1:
                    assert abs(end - k / n) == pytest.approx(
                        Z_95 * math.sqrt(end * (1 - end) / n), rel=1e-9
                    )
    # Newcombe (1998), Stat. Med. 17:857, Table I, method 3 (the score interval).
    for (k, n), ends in {
        (81, 263): (25.53, 36.62),
        (15, 148): (6.24, 16.05),
        (0, 20): (0.0, 16.11),
        (1, 29): (0.61, 17.18),
    }.items():
        assert wilson_interval(k, n) == pytest.approx(ends, abs=0.006)
    assert all(math.isnan(v) for v in wilson_interval(0, 0))


def test_table_gives_every_cell_and_total_its_interval(tmp_path):
    rows = [_row(seed=s, passed=(1, 1, s % 4 != 0, 1)) for s in range(16)]
    rows += [_row(seed=s, policy="fm", passed=(1, s < 15, s < 13, 1)) for s in range(16)]
    text = write_table(rows, tmp_path / "table.md")
    # fm (listed first) passes 16 / 15 / 13 / 16 of 16, the oracle 16 / 16 / 12 / 16.
    assert "| pliers | C1 | 16 | 100 / 94 / 81 / 100 | 100 / 100 / 75 / 100 |" in text
    assert (
        "| pliers | C1 | 81–100 / 72–99 / 57–93 / 81–100 | 81–100 / 81–100 / 51–90 / 81–100 |"
        in text
    )
    assert "| fm | 16 | 100.00 [80.6, 100.0] | 93.75 [71.7, 98.9] | 81.25 [57.0, 93.4] |" in text
    assert "| 100 / 93.75 / 81.25 / 93.75 |" in text  # the paper's totals beside ours


def test_reports_count_only_the_trials_of_the_current_specs(tmp_path, monkeypatch, capsys):
    from fmgrasp_env import cli
    from fmgrasp_env.evaluation import figures

    # The folder holds another run's trials (another object and policy), and ours, done.
    other = [_row(seed=0, policy="fm", object="teddy", passed=(0, 0, 0, 0))]
    append_trials(tmp_path / "trials.csv", [*other, _row(seed=0), _row(seed=1)])
    plotted = []
    monkeypatch.setattr(figures, "write_plots", lambda rows, out: plotted.append(rows) or [])
    argv = ["evaluate", "--policies", "oracle", "--objects", "pliers", "--configs", "1"]
    assert cli.main([*argv, "--trials", "2", "--perception", "true", "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert out.splitlines()[0].startswith("oracle     2 trials  lift 100.00 [ 34.2, 100.0]")
    assert "fm " not in out and "teddy" not in (tmp_path / "table.md").read_text()
    assert [{r["policy"] for r in rows} for rows in plotted] == [{"oracle"}]
    assert len(read_trials(tmp_path / "trials.csv")) == 3  # the file keeps every trial
    assert trials_file.scan_trials(tmp_path / "trials.csv").rejected == []
