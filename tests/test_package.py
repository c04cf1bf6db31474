"""Public API surface: every exported name imports; models resolve; correspondence stays MuJoCo-free."""

from __future__ import annotations

import subprocess
import sys

import pytest

import correspondence
import fmgrasp_env


@pytest.mark.parametrize("module", [fmgrasp_env, correspondence])
def test_every_exported_name_imports(module):
    assert module.__all__
    for name in module.__all__:
        assert hasattr(module, name), f"{module.__name__}.{name}"


def test_model_path_resolves_through_the_public_api():
    p = fmgrasp_env.model_path("objects", "teddy", "c0.obj")
    assert p.is_file() and p.stat().st_size > 10_000
    with pytest.raises(fmgrasp_env.ModelNotFoundError, match=r"available: .*teddy"):
        fmgrasp_env.model_path("objects", "giraffe")


def test_correspondence_imports_without_mujoco():
    code = (
        "import sys, builtins\n"
        "real = builtins.__import__\n"
        "def guard(name, *a, **k):\n"
        "    if name.split('.')[0] in ('mujoco', 'fmgrasp_env', 'mink', 'gymnasium'):\n"
        "        raise ImportError('blocked ' + name)\n"
        "    return real(name, *a, **k)\n"
        "builtins.__import__ = guard\n"
        "import correspondence\n"
        "print('ok')\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "ok"


def test_importing_fmgrasp_env_loads_no_simulator():
    code = "import sys, fmgrasp_env; print(any(m in sys.modules for m in ('mujoco', 'open3d', 'mink')))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.stdout.strip() == "False", out.stderr
