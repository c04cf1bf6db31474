"""Test-session set-up: the wrist-camera scans of model objects go to a fresh folder.

The package stores scans under the user's cache folder (:func:`fmgrasp_env.perception.
model_scan.scan_cache_dir`); the suite uses its own, so every run scans from nothing and a
scan left by an older version of the code can never hide a failure. Subprocesses (the CLI
tests) inherit the folder.
"""

from __future__ import annotations

import os
import shutil
import tempfile

_SCANS = tempfile.mkdtemp(prefix="fmgrasp_test_cache_")
os.environ["FMGRASP_CACHE_DIR"] = _SCANS


def pytest_unconfigure(config: object) -> None:
    shutil.rmtree(_SCANS, ignore_errors=True)
