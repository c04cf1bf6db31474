"""Users' own policies: by import path or entry point, in this process, in workers and on Ray.

The third-party module is ``tests/data/plugins/thirdparty_policy.py``; its "installed
distribution" is a ``.dist-info`` folder written to ``tmp_path``, which ``importlib.metadata``
finds on ``sys.path`` like any other.
"""

from __future__ import annotations

import csv
import os
import shutil
import subprocess
import sys
import warnings
from pathlib import Path

import pytest

from fmgrasp_env.errors import (
    FMGraspWarning,
    InvalidParameterError,
    PolicyConstructionError,
    PolicyImportError,
    PolicyNotFoundError,
)
from fmgrasp_env.transfer import plugins
from fmgrasp_env.transfer.policies import (
    FunctionalMapPolicy,
    TransferPolicy,
    check_policy_name,
    make_policy,
)

ROOT = Path(__file__).resolve().parents[1]
PLUGINS = ROOT / "tests" / "data" / "plugins"
ENTRY_POINTS = """\
[fmgrasp.policies]
mine = thirdparty_policy:MyPolicy
fm = thirdparty_policy:MyPolicy
my-dashed = thirdparty_policy:MyPolicy
"""
#: A trial's outcome: equal for two policies that execute the same grasp on the same seed.
OUTCOME = ("lift", "rotate", "shake", "part", "failure", "grasp_index", "sim_time")


@pytest.fixture
def site(tmp_path):
    """A folder on which ``thirdparty-plugin 0.1`` is "installed" (its metadata only)."""
    info = tmp_path / "site" / "thirdparty_plugin-0.1.dist-info"
    info.mkdir(parents=True)
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: thirdparty-plugin\nVersion: 0.1\n")
    (info / "entry_points.txt").write_text(ENTRY_POINTS)
    return info.parent


@pytest.fixture
def installed(site, monkeypatch):
    """The plugin module and its distribution importable in this process."""
    monkeypatch.syspath_prepend(str(PLUGINS))
    monkeypatch.syspath_prepend(str(site))
    monkeypatch.setattr(plugins, "_WARNED", set())
    plugins.entry_points.cache_clear()
    yield
    plugins.entry_points.cache_clear()
    for name in ("thirdparty_policy", "custom_policy"):
        sys.modules.pop(name, None)


def _cli(*args, cwd, pythonpath=(), exe=(sys.executable, "-m", "fmgrasp_env"), timeout=600):
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    env["MUJOCO_GL"] = "egl"
    if pythonpath:
        env["PYTHONPATH"] = os.pathsep.join(map(str, pythonpath))
    return subprocess.run(
        [*exe, *map(str, args)], capture_output=True, text=True, timeout=timeout, cwd=cwd, env=env
    )


def _evaluate(*policy_args, out, extra=()):
    return (
        "evaluate",
        "--policies",
        *policy_args,
        "--objects",
        "pliers",
        "--configs",
        "1",
        "--trials",
        "1",
        "--perception",
        "true",
        "--out",
        out,
        *extra,
    )


def _rows(path):
    with open(path, newline="", encoding="utf-8") as fh:
        return {r["policy"]: r for r in csv.DictReader(fh)}


# -- in this process -----------------------------------------------------------------------------
def test_an_import_path_makes_the_class_with_the_seed_it_accepts(installed):
    p = make_policy("thirdparty_policy:MyPolicy", seed=5)
    assert type(p).__name__ == "MyPolicy" and p.seed == 5 and isinstance(p, TransferPolicy)
    assert p.name == "mine"  # a user's policy keeps its own name; rows carry the spec string
    # A factory without a seed parameter is called without one.
    assert make_policy("thirdparty_policy:make_unseeded", seed=5).seed == 7
    # Neither is a constructor without one (else this would be a TypeError about seed).
    with pytest.raises(
        PolicyConstructionError, match=r"Broken\(\) raised RuntimeError: no licence for"
    ):
        make_policy("thirdparty_policy:Broken", seed=5)


def test_stage_suffixes_reach_a_correspondence_policy_subclass_only(installed):
    p = make_policy("thirdparty_policy:MyCorrespondence-surface_refine-replan", seed=2)
    assert type(p).__name__ == "MyCorrespondence" and p.seed == 2
    assert p.transfer.disable == ("surface_refine", "replan") and p.replan is None
    assert make_policy("thirdparty_policy:MyCorrespondence").transfer.disable == ()
    with pytest.raises(InvalidParameterError, match="only of the provided policies and of"):
        check_policy_name("thirdparty_policy:MyPolicy-surface_refine")
    with pytest.raises(PolicyConstructionError, match="does not pass transfer= on"):
        check_policy_name("thirdparty_policy:DropsTransfer-surface_refine")


def test_an_entry_point_names_a_policy_and_provided_names_win(installed):
    p = make_policy("mine", seed=4)
    assert type(p).__name__ == "MyPolicy" and p.seed == 4
    with pytest.warns(FMGraspWarning, match="provided policy fm shadows the entry point fm"):
        check_policy_name("fm-surface_refine")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_policy_name("fm")  # once is enough
    assert type(make_policy("fm")) is FunctionalMapPolicy
    with pytest.raises(
        PolicyNotFoundError,
        match=r"valid: fm, cpd, icp, oracle, cpd_global, icp_global, mine, or an import path",
    ):
        check_policy_name("theirs")
    with pytest.raises(PolicyNotFoundError, match="use its import path thirdparty_policy:MyPolicy"):
        check_policy_name("my-dashed")


def test_the_example_policy_is_importable_by_its_path(installed, monkeypatch):
    monkeypatch.syspath_prepend(str(ROOT / "examples"))
    assert make_policy("custom_policy:CentroidPolicy", seed=1).name == "centroid"


def test_a_module_that_fails_to_import_is_told_apart_from_a_missing_one(installed):
    with pytest.raises(PolicyImportError, match="no module named no_such_module_xyz"):
        make_policy("no_such_module_xyz:P")
    with pytest.raises(
        PolicyImportError, match="importing broken_on_import failed: ModuleNotFoundError"
    ):
        make_policy("broken_on_import:P")


# -- through the command line --------------------------------------------------------------------
def test_the_cli_evaluates_third_party_policies_in_worker_processes(site, tmp_path):
    out = tmp_path / "out"
    args = _evaluate("oracle", "thirdparty_policy:MyPolicy", "mine", out=out, extra=("--seed", "3"))
    proc = _cli(*args, "--jobs", "2", cwd=tmp_path, pythonpath=(PLUGINS, site))
    assert proc.returncode == 0, proc.stderr[-2000:]
    rows = _rows(out / "trials.csv")
    assert set(rows) == {"oracle", "thirdparty_policy:MyPolicy", "mine"}
    # The workers made both with the trial's seed, and they executed the oracle's grasp.
    seeds = {p: r["thirdparty_seed"] for p, r in rows.items()}
    assert seeds == {"oracle": "", "thirdparty_policy:MyPolicy": "3", "mine": "3"}
    for p in ("thirdparty_policy:MyPolicy", "mine"):
        assert {f: rows[p][f] for f in OUTCOME} == {f: rows["oracle"][f] for f in OUTCOME}
    # A resume finds every row by its policy string and runs nothing.
    before = (out / "trials.csv").read_text()
    proc = _cli(*args, cwd=tmp_path, pythonpath=(PLUGINS, site))
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert (out / "trials.csv").read_text() == before


@pytest.mark.parametrize(
    ("policy", "message"),
    [
        (
            "theirs",
            "unknown policy theirs; valid: fm, cpd, icp, oracle, cpd_global, icp_global, mine, "
            "or an import path",
        ),
        ("no_such_module_xyz:MyPolicy", "no module named no_such_module_xyz"),
        ("broken_on_import:X", "No module named 'a_dependency_that_is_not_installed'"),
        ("thirdparty_policy:Missing", "has no attribute Missing; policy classes it defines: B"),
        ("thirdparty_policy:NotAPolicy", "class NotAPolicy has no plan(task, reachable)"),
        ("thirdparty_policy:makes_no_policy", "returned an instance of object, which has no plan"),
        ("thirdparty_policy:Broken", "Broken() raised RuntimeError: no licence for this solver"),
        ("thirdparty_policy:MyPolicy-surface_refine", "can be left out only of the provided"),
        ("thirdparty_policy:MyCorrespondence-ringvote", "unknown transfer stage 'ringvote'"),
    ],
)
def test_a_bad_policy_is_one_line_and_exit_2_before_any_trial(site, tmp_path, policy, message):
    out = tmp_path / "out"
    proc = _cli(*_evaluate("oracle", policy, out=out), cwd=tmp_path, pythonpath=(PLUGINS, site))
    assert proc.returncode == 2
    assert proc.stderr.splitlines() == [proc.stderr.strip()]
    assert proc.stderr.startswith("fmgrasp: error: ") and message in proc.stderr
    assert not out.exists()


def test_the_fmgrasp_script_finds_a_module_in_the_current_directory(tmp_path):
    script = Path(sys.executable).with_name("fmgrasp")
    if not script.is_file():
        pytest.skip("the fmgrasp script is not installed beside this interpreter")
    shutil.copy(PLUGINS / "thirdparty_policy.py", tmp_path)
    proc = _cli(
        *_evaluate("thirdparty_policy:Broken", out=tmp_path / "out"), cwd=tmp_path, exe=(script,)
    )
    # Found and imported: it is its constructor that fails.
    assert proc.returncode == 2 and "Broken() raised RuntimeError" in proc.stderr, proc.stderr


@pytest.mark.slow
@pytest.mark.parametrize("where", ["pythonpath", "cwd"])
def test_ray_workers_import_a_third_party_policy(tmp_path, where):
    pytest.importorskip("ray")
    out = tmp_path / "out"
    args = _evaluate("oracle", "thirdparty_policy:MyPolicy", out=out, extra=("--ray", "local"))
    if where == "cwd":  # the module beside the driver only: Ray adds the driver's cwd
        shutil.copy(PLUGINS / "thirdparty_policy.py", tmp_path)
        proc = _cli(*args, cwd=tmp_path)
    else:  # on PYTHONPATH only: a local Ray instance inherits the driver's environment
        proc = _cli(*args, cwd=tmp_path, pythonpath=(PLUGINS,))
    assert proc.returncode == 0, proc.stderr[-2000:]
    rows = _rows(out / "trials.csv")
    assert rows["thirdparty_policy:MyPolicy"]["thirdparty_seed"] == "0"
    assert {f: rows["thirdparty_policy:MyPolicy"][f] for f in OUTCOME} == {
        f: rows["oracle"][f] for f in OUTCOME
    }


def test_the_cli_warns_on_one_line_when_a_provided_name_shadows_an_entry_point(site, tmp_path):
    proc = _cli(*_evaluate("fm", "theirs", out=tmp_path / "out"), cwd=tmp_path, pythonpath=(site,))
    assert proc.returncode == 2
    assert proc.stderr.splitlines() == [
        "fmgrasp: warning: the provided policy fm shadows the entry point fm = "
        "thirdparty_policy:MyPolicy (thirdparty-plugin 0.1); name that one by its import path "
        "thirdparty_policy:MyPolicy",
        "fmgrasp: error: unknown policy theirs; valid: fm, cpd, icp, oracle, cpd_global, "
        "icp_global, mine, or an import path module:attr",
    ]
