"""Every user error of the command line is one line and exit status 2, before any trial runs."""

from __future__ import annotations

import math
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import pytest

from fmgrasp_env.errors import FMGraspWarning
from fmgrasp_env.evaluation.runner import TrialSpec, run_trials

RUN = ["evaluate", "--policies", "oracle", "--objects", "pliers", "--configs", "1"]
RUN += ["--trials", "1", "--perception", "true"]
SWEEP = ["sweep", "--object", "pliers", "--policies", "oracle", "--perception", "true"]


def _cases(tmp: Path) -> dict[str, tuple[list[str], str, Path | None]]:
    """name -> (arguments, what the message must say, a path the run must not create)."""
    file = tmp / "somefile"
    file.write_text("not a folder\n")
    under_file = file / "sub"  # unwritable even for root: its parent is a regular file
    foreign = tmp / "foreign"
    foreign.mkdir()
    (foreign / "trials.csv").write_text("name,score\nalice,3\n")
    binary = tmp / "binary"
    binary.mkdir()
    (binary / "trials.csv").write_bytes(b"\x89PNG\r\n\x1a\n\x00\x00\x00\rIHDR")

    def fresh(name: str) -> Path:
        return tmp / "out" / name

    cases = {
        "evaluate --out is a file": (
            [*RUN, "--out", str(file)],
            f"--out {file} is a file, not a folder",
            None,
        ),
        "evaluate --out unwritable": (
            [*RUN, "--out", str(under_file)],
            f"--out {under_file}: cannot create the folder (not a directory)",
            None,
        ),
        "regions --out unwritable": (
            ["regions", "--object", "pliers", "--out", str(under_file / "r.png")],
            f"--out {under_file}: cannot create the folder",
            None,
        ),
        "regions --out is a folder": (
            ["regions", "--object", "pliers", "--out", str(tmp)],
            f"--out {tmp} is a folder; give a file name ending .png",
            None,
        ),
        "regions --config 7": (
            ["regions", "--object", "pliers", "--config", "7", "--out", str(fresh("r") / "r.png")],
            "unknown config 7; valid: 0, 1, 2, 3, 4",
            fresh("r"),
        ),
        "dataset show --out unwritable": (
            ["dataset", "show", "--out", str(under_file / "d.png")],
            f"--out {under_file}: cannot create the folder",
            None,
        ),
        "dataset show --out is a folder": (
            ["dataset", "show", "--out", str(tmp)],
            f"--out {tmp} is a folder",
            None,
        ),
        "--trials 0": ([*RUN, "--trials", "0", "--out", str(fresh("t0"))], "--trials", fresh("t0")),
        "--trials -3": (
            [*RUN, "--trials", "-3", "--out", str(fresh("t3"))],
            "--trials must be at least 1, got -3",
            fresh("t3"),
        ),
        "sweep --trials 0": (
            [*SWEEP, "--trials", "0", "--out", str(fresh("s0"))],
            "--trials must be at least 1, got 0",
            fresh("s0"),
        ),
        "--jobs 0": (
            [*RUN, "--jobs", "0", "--out", str(fresh("j0"))],
            "--jobs must be at least 1, got 0",
            fresh("j0"),
        ),
        "--video unwritable": (
            [*RUN, "--video", str(under_file), "--out", str(fresh("v"))],
            f"--video {under_file}: cannot create the folder",
            None,
        ),
        "--ray nobody listens": (
            [*RUN, "--ray", "127.0.0.1:1", "--out", str(fresh("r1"))],
            "no Ray cluster at 127.0.0.1:1 (connection refused)",
            fresh("r1"),
        ),
        "--ray malformed": (
            [*RUN, "--ray", "my-cluster", "--out", str(fresh("r2"))],
            "--ray 'my-cluster' is no address; valid: auto, local, HOST:PORT",
            fresh("r2"),
        ),
        "--split with --objects": (
            [*RUN, "--split", "test", "--out", str(fresh("s1"))],
            "--split test fixes the objects and seeds; leave out --objects and --seed",
            fresh("s1"),
        ),
        "trials.csv with a foreign header": (
            [*RUN, "--out", str(foreign)],
            f"{foreign / 'trials.csv'} is no trials.csv: its header (line 1) lacks object, config",
            None,
        ),
        "trials.csv with binary content": (
            [*RUN, "--out", str(binary)],
            f"{binary / 'trials.csv'} is no trials.csv: binary content in line 1 (byte 1 is 0x89)",
            None,
        ),
        "--configs 1 9": (
            [*RUN, "--configs", "1", "9", "--out", str(fresh("c9"))],
            "unknown config 9; valid: 0, 1, 2, 3, 4",
            fresh("c9"),
        ),
        "--magnitudes 2": (
            [*SWEEP, "--magnitudes", "0.5", "2", "--out", str(fresh("m2"))],
            "magnitudes must lie in [0, 1]",
            fresh("m2"),
        ),
        "the same trial twice": (
            [*RUN, "--policies", "oracle", "oracle", "--out", str(fresh("d"))],
            "trial pliers C1 oracle seed 0 is asked for twice",
            fresh("d"),
        ),
        "ablate unknown stage": (
            ["ablate", "--stages", "ringvote", "--out", str(fresh("a1"))],
            "unknown transfer stage 'ringvote'; valid: slender_roll",
            fresh("a1"),
        ),
        "ablate --seed": (
            ["ablate", "--seed", "3", "--out", str(fresh("a3"))],
            "ablate runs the splits' own seeds; leave out --seed",
            fresh("a3"),
        ),
        "ablate unknown source": (
            ["ablate", "--source", "scan", "--out", str(fresh("a2"))],
            "argument --source: invalid choice: 'scan'",
            fresh("a2"),
        ),
        "--sensor unknown": (
            [*RUN, "--sensor", "lidar", "--out", str(fresh("se1"))],
            "argument --sensor: invalid choice: 'lidar'",
            fresh("se1"),
        ),
        "--sensor with --depth-noise": (
            [*RUN, "--sensor", "kinect", "--depth-noise", "--out", str(fresh("se2"))],
            "--depth-noise is the axial noise model; it cannot be combined with --sensor kinect",
            fresh("se2"),
        ),
        "--trials not a number": (
            [*RUN, "--trials", "three", "--out", str(fresh("tx"))],
            "evaluate: argument --trials: invalid int value: 'three'",
            fresh("tx"),
        ),
    }
    return cases


def _run(args: list[str]) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "fmgrasp_env", *args], capture_output=True, text=True, timeout=120
    )


def test_every_user_error_is_one_line_with_exit_status_2(tmp_path):
    cases = _cases(tmp_path)
    before = {p: p.read_bytes() for p in tmp_path.glob("*/trials.csv")}
    with ThreadPoolExecutor(4) as pool:
        procs = dict(zip(cases, pool.map(_run, [c[0] for c in cases.values()]), strict=True))
    wrong = {}
    for name, (_, message, not_created) in cases.items():
        proc = procs[name]
        lines = proc.stderr.splitlines()
        ok = (
            proc.returncode == 2
            and len(lines) == 1
            and lines[0].startswith("fmgrasp: error: ")
            and message in lines[0]
            and "Traceback" not in proc.stderr
            and (not_created is None or not not_created.exists())
        )
        if not ok:
            wrong[name] = (proc.returncode, proc.stderr[-600:])
    assert not wrong, wrong
    # The files that are no trials.csv are left as they were.
    assert {p: p.read_bytes() for p in tmp_path.glob("*/trials.csv")} == before


def test_a_failing_video_write_keeps_the_trials_row(tmp_path, monkeypatch):
    # A trial recorded to a video that fails mid-trial (a full disk): its row is still
    # written, the same as the trial's without a video, to the digit.
    from fmgrasp_env.sim.render import VideoRecorder

    spec = TrialSpec("pliers", 1, "oracle", 0, math.nan)
    [plain] = run_trials([spec], tmp_path / "plain", perception="true", progress=False)

    def full_disk(self, scene, t):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(VideoRecorder, "__call__", full_disk)
    with pytest.warns(FMGraspWarning, match="could not be written .*No space left on device"):
        [row] = run_trials(
            [spec],
            tmp_path / "video",
            perception="true",
            video_dir=str(tmp_path / "video" / "mp4"),
            progress=False,
        )
    assert row["lift"] == "1"
    changed = {
        c: (v, row[c]) for c, v in plain.items() if row[c] != v and not c.startswith("time_")
    }
    assert not changed
