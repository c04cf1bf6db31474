"""The environment leaks nothing: temporary files go with ``close()``, memos stay bounded."""

from __future__ import annotations

import gc
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import trimesh

import fmgrasp_env  # noqa: F401  (registers the ids)
from correspondence import Mesh
from fmgrasp_env.caching import LRUCache
from fmgrasp_env.envs.grasp_env import SAMPLED_CACHE_SIZE
from fmgrasp_env.envs.scratch import ScratchDir


def _open_fds() -> int:
    return len(os.listdir("/proc/self/fd"))


@pytest.fixture
def private_tmp(tmp_path, monkeypatch):
    """The system temporary directory, replaced by an empty folder of this test's own."""
    d = tmp_path / "tmp"
    d.mkdir()
    monkeypatch.setattr(tempfile, "tempdir", str(d))
    return d


def _egg_files(folder: Path) -> tuple[Path, Path, Path]:
    """A small ellipsoid (10 x 4 x 4 cm), a squashed copy and the map between them (identity)."""
    s = trimesh.creation.icosphere(subdivisions=2, radius=1.0)
    v, f = np.asarray(s.vertices), np.asarray(s.faces)
    Mesh(v * [0.05, 0.02, 0.02], f, "egg").save(folder / "source.obj")
    Mesh(v * [0.06, 0.018, 0.02], f, "egg").save(folder / "target.obj")
    np.savetxt(folder / "gt.txt", np.arange(len(v)), fmt="%d")
    return folder / "source.obj", folder / "target.obj", folder / "gt.txt"


def test_lru_cache_hands_evicted_entries_to_on_evict():
    dropped = []
    cache = LRUCache(2, on_evict=lambda k, v: dropped.append((k[1], v)))
    for key in "abc":
        cache.put("x", key, key.upper())
    assert dropped == [("a", "A")] and len(cache) == 2
    cache.peek("x", "b")  # b is now the most recent: c goes first on clear
    cache.clear()
    assert dropped == [("a", "A"), ("c", "C"), ("b", "B")] and len(cache) == 0


def test_scratch_dir_is_made_on_use_and_removed_on_close(private_tmp):
    scratch = ScratchDir("fmgrasp_test_")
    assert not scratch.exists and not any(private_tmp.iterdir())
    (scratch.subdir("a") / "f.txt").write_text("x")
    assert scratch.exists and scratch.path.parent == private_tmp
    scratch.close()
    assert not any(private_tmp.iterdir())
    scratch.subdir("b")  # usable again after close
    del scratch  # the finalizer removes it when the owner is collected
    assert not any(private_tmp.iterdir())


def test_thirty_resets_leave_no_files_and_no_descriptors(private_tmp, tmp_path):
    source, target, gt = _egg_files(tmp_path)
    cable = gym.make("FMGrasp-Cable-v1", perception="true")
    custom = gym.make(
        "FMGrasp-v1",
        object=None,
        source_mesh=source,
        target_mesh=target,
        target_to_source=gt,
        perception="true",
    )
    # Warm-up: libraries open their files (and descriptors) once per process.
    cable.reset(seed=0, options={"magnitude": 0.4})
    custom.reset(seed=0)
    fds0 = _open_fds()
    for i in range(1, 31):
        if i % 3:
            cable.reset(seed=i, options={"magnitude": 0.2 + 0.02 * i})
        else:
            custom.reset(seed=i)
    sampled = [p for p in private_tmp.rglob("sampled_*") if p.is_dir()]
    assert len(cable.unwrapped._sampled) <= SAMPLED_CACHE_SIZE
    assert len(sampled) <= SAMPLED_CACHE_SIZE  # evicted configurations took their hulls along
    assert any(private_tmp.iterdir())
    cable.close()
    custom.close()
    assert not list(private_tmp.iterdir())
    assert _open_fds() <= fds0
    # A closed environment can be reset again (its files are written anew) and closed again.
    custom.reset(seed=0)
    assert any(private_tmp.iterdir())
    custom.close()
    assert not list(private_tmp.iterdir())


def test_an_unclosed_environment_removes_its_files_when_collected(private_tmp):
    env = gym.make("FMGrasp-Cable-v1", perception="true")
    env.reset(seed=0, options={"magnitude": 0.3})
    assert any(private_tmp.iterdir())
    del env
    gc.collect()
    assert not list(private_tmp.iterdir())


def test_files_are_removed_at_interpreter_exit_without_close(tmp_path):
    code = (
        "import gymnasium as gym, fmgrasp_env\n"
        "env = gym.make('FMGrasp-Cable-v1', perception='true')\n"
        "env.reset(seed=0, options={'magnitude': 0.3})\n"
        "import os; print(len(os.listdir(os.environ['TMPDIR'])))\n"
    )
    env = {**os.environ, "TMPDIR": str(tmp_path), "MUJOCO_GL": "egl"}
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=300, env=env
    )
    assert out.returncode == 0, out.stderr[-2000:]
    assert out.stdout.strip() == "1"  # the environment's folder existed while it ran
    assert not list(tmp_path.iterdir())
    assert "Exception ignored" not in out.stderr
