"""Every example runs in its fast mode, from a clean interpreter, and says what it did."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


@pytest.mark.parametrize(
    ("script", "expect"),
    [
        ("quickstart.py", "reward"),
        ("custom_policy.py", "centroid"),
        ("record_video.py", "video"),
        ("reproduce_table.py", "## Totals"),
    ],
)
def test_example_runs_fast(script, expect, tmp_path):
    args = [sys.executable, str(EXAMPLES / script), "--fast"]
    if script in ("record_video.py", "reproduce_table.py"):
        args += ["--out", str(tmp_path)]
    proc = subprocess.run(args, capture_output=True, text=True, timeout=900, cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert expect in proc.stdout
    if script == "record_video.py":
        videos = list(tmp_path.glob("*.mp4"))
        assert videos and videos[0].stat().st_size > 20_000
