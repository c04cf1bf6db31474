"""The evaluation loop: the paper's Table I experiment and deformation sweeps.

A trial is (object, config or magnitude, policy, seed). Trials that share an object, a target
and a seed share one environment reset (same seed, same scene, same wrist views), so comparing
four policies costs one capture. Groups run in this process, in a process pool or as Ray
tasks (:mod:`~fmgrasp_env.evaluation.executors`); their rows go to ``trials.csv``
(:mod:`~fmgrasp_env.evaluation.trials_file`), which makes a run resumable. A run holds the
results folder's lock (:mod:`~fmgrasp_env.evaluation.lock`) and records its provenance in
``run.json`` (:mod:`~fmgrasp_env.evaluation.provenance`).
"""

from __future__ import annotations

import math
import os
import sys
import time
import warnings
from collections import defaultdict
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from fmgrasp_env import ENV_IDS
from fmgrasp_env.errors import (
    FMGraspError,
    FMGraspWarning,
    InvalidParameterError,
    PerceptionError,
    WorkerDiedError,
)
from fmgrasp_env.evaluation.executors import check_ray_address, group_results
from fmgrasp_env.evaluation.lock import run_lock
from fmgrasp_env.evaluation.outputs import writable_dir
from fmgrasp_env.evaluation.provenance import env_spec, run_record, write_run_json
from fmgrasp_env.evaluation.records import (
    attribute_failures,
    diagnostics,
    failed_row,
    format_row,
    format_value,
    row_key,
    row_order,
)
from fmgrasp_env.evaluation.trials_file import append_trials, repair_trials, write_trials

__all__ = [
    "ENV_ID",
    "SPLITS",
    "Split",
    "TrialSpec",
    "check_run",
    "run_group",
    "run_trials",
    "split_trial_specs",
    "trial_specs",
]

#: The environment every trial runs in: the default-object id (``"FMGrasp-vN"``), so a version
#: bump of :data:`fmgrasp_env.ENV_IDS` reaches the runs.
ENV_ID = ENV_IDS[0]


@dataclass(frozen=True)
class TrialSpec:
    """One trial to run. ``config`` -1 with a ``magnitude`` means a sampled configuration."""

    object: str
    config: int
    policy: str
    seed: int
    magnitude: float = float("nan")
    depth_noise: bool = False

    @property
    def key(self) -> tuple:
        """The identity of the trial.

        Equal to :func:`~fmgrasp_env.evaluation.records.row_key` of the trial's row.
        """
        m = format_value(float(self.magnitude))  # as the row stores it: NaN empty
        return (
            self.object,
            str(self.config),
            m,
            self.policy,
            str(self.seed),
            str(self.depth_noise),
        )

    @property
    def group(self) -> tuple:
        """Trials of one group share an environment reset."""
        return (self.object, self.config, self.magnitude, self.seed, self.depth_noise)


def trial_specs(
    policies: Sequence[str],
    objects: Sequence[str],
    configs: Sequence[int] = (1, 2, 3, 4),
    trials: int = 3,
    *,
    magnitudes: Sequence[float] | None = None,
    base_seed: int = 0,
    depth_noise: bool = False,
) -> list[TrialSpec]:
    """The cross product, seeds ``base_seed .. base_seed + trials - 1`` per target.

    Args:
        policies: policy names (:data:`fmgrasp_env.transfer.policies.POLICIES`).
        objects: object families.
        configs: shipped configurations per object (ignored with ``magnitudes``).
        trials: seeds per target.
        magnitudes: sampled configurations of these deformation magnitudes instead.
        base_seed: the first seed.
        depth_noise: noisy wrist depth.
    """
    specs = []
    for obj in objects:
        targets: Iterable[tuple[int, float]] = (
            [(-1, float(m)) for m in magnitudes]
            if magnitudes is not None
            else [(c, math.nan) for c in configs]
        )
        for config, mag in targets:
            for t in range(trials):
                for pol in policies:
                    specs.append(TrialSpec(obj, config, pol, base_seed + t, mag, depth_noise))
    return specs


@dataclass(frozen=True)
class Split:
    """A named set of trials: which families, at which seeds, and what it is for."""

    name: str
    families: tuple[str, ...]
    base_seed: int
    purpose: str


def _splits() -> dict[str, Split]:
    from fmgrasp_env.assets import dataset

    return {
        "dev": Split("dev", dataset.FAMILIES, 0, "the dataset families at seeds 0-2: tune here"),
        "test": Split(
            "test", dataset.FAMILIES, 1000, "the same families at seeds 1000-1002: report only"
        ),
        "validation": Split(
            "validation",
            dataset.VALIDATION_FAMILIES,
            0,
            "families never used for tuning, at seeds 0-2: report only",
        ),
    }


#: The evaluation splits by name (``fmgrasp evaluate --split``).
SPLITS: dict[str, Split] = _splits()


def _split_fields(split: str) -> dict[str, Any]:
    s = SPLITS[split]
    return {"families": list(s.families), "base_seed": s.base_seed}


def split_trial_specs(
    split: str,
    policies: Sequence[str],
    configs: Sequence[int] = (1, 2, 3, 4),
    trials: int = 3,
    *,
    depth_noise: bool = False,
) -> list[TrialSpec]:
    """:func:`trial_specs` of a named split (:data:`SPLITS`): its families and first seed.

    Raises:
        InvalidParameterError: unknown split name.
    """
    if split not in SPLITS:
        raise InvalidParameterError(f"unknown split {split!r}; valid: {', '.join(SPLITS)}")
    s = SPLITS[split]
    return trial_specs(
        policies, s.families, configs, trials, base_seed=s.base_seed, depth_noise=depth_noise
    )


# -- one trial ------------------------------------------------------------------------------------
_ENVS: dict[tuple, Any] = {}


def _env(obj: str, perception: str, depth_noise: bool, source: str, sensor: str) -> Any:
    """The environment of this process for an object (made once, reset per trial)."""
    import gymnasium as gym

    import fmgrasp_env  # noqa: F401  (registers the ids)

    k = (obj, perception, depth_noise, source, sensor)
    if k not in _ENVS:
        kwargs = _env_kwargs(obj, perception, depth_noise, source, sensor)
        _ENVS[k] = gym.make(ENV_ID, **kwargs).unwrapped
    return _ENVS[k]


def _env_kwargs(
    obj: str, perception: str, depth_noise: bool, source: str, sensor: str = "ideal"
) -> dict[str, Any]:
    kwargs = {"object": obj, "perception": perception, "depth_noise": depth_noise}
    kwargs.update(source=source, sensor=sensor)
    return kwargs


def _identity(spec: TrialSpec) -> dict[str, Any]:
    return {
        "object": spec.object,
        "config": spec.config,
        "magnitude": spec.magnitude,
        "policy": spec.policy,
        "seed": spec.seed,
        "depth_noise": spec.depth_noise,
    }


def _video_path(spec: TrialSpec, video_dir: str) -> Path:
    Path(video_dir).mkdir(parents=True, exist_ok=True)
    mag = "" if math.isnan(spec.magnitude) else f"m{spec.magnitude:g}"
    return Path(video_dir) / f"{spec.object}_c{spec.config}{mag}_{spec.policy}_s{spec.seed}.mp4"


def _execute(
    env: Any, grasp: Any, spec: TrialSpec, video_dir: str | None, video_failures: bool
) -> dict[str, Any]:
    """Run the grasp and the four tests; the outcome columns of the trial's row."""
    if video_dir is not None:
        env.video_path = _video_path(spec, video_dir)
    video = env.video_path
    try:
        _, _, _, _, si = env.step(grasp.to_action())
    finally:
        env.video_path = None
    passed = all(bool(si[k]) for k in ("lift", "rotation", "shake", "part"))
    if video is not None and video_failures and passed:
        Path(video).unlink(missing_ok=True)
    return {
        "lift": si["lift"],
        "rotate": si["rotation"],
        "shake": si["shake"],
        "part": si["part"],
        "ik_feasible": si["ik_feasible"],
        "reached": si["reached"],
        "slip_translation": si["slip_translation"],
        "slip_rotation": si["slip_rotation"],
        "failure": si["failure"],
        "sim_time": si["sim_time"],
        "time_trial": env.timings.get("trial", math.nan),
    }


def _run_trial(
    spec: TrialSpec,
    perception: str,
    video_dir: str | None,
    video_failures: bool,
    source: str = "reconstruct",
    sensor: str = "ideal",
) -> dict[str, str]:
    """Reset, plan with the policy, execute: the trial's CSV row."""
    from fmgrasp_env.transfer.policies import make_policy

    env = _env(spec.object, perception, spec.depth_noise, source, sensor)
    options: dict[str, Any] = (
        {"config": spec.config} if spec.config >= 0 else {"magnitude": spec.magnitude}
    )
    values = _identity(spec)
    try:
        _, info = env.reset(seed=spec.seed, options=options)
    except PerceptionError as exc:
        # A capture the reconstruction cannot close (noisy depth) fails this trial, not
        # the whole run.
        return failed_row(values, f"perception: {exc}")
    timings = dict(env.timings)
    policy = make_policy(spec.policy, seed=spec.seed)
    values["time_perception"] = timings.get("perception", math.nan)
    values["time_planning"] = timings.get("planning", math.nan)
    t0 = time.perf_counter()
    try:
        grasp = policy.plan(info["task"], env.reachable)
    except FMGraspError as exc:
        values["time_correspondence"] = time.perf_counter() - t0
        return failed_row(values, f"transfer: {exc}")
    # Every diagnostic of the policy becomes a column; the trial's identity and the
    # environment's outcomes stay the runner's.
    values = {**diagnostics(grasp.info), **values}
    try:
        values.update(_execute(env, grasp, spec, video_dir, video_failures))
    except Exception as exc:
        if video_dir is None:
            raise
        # A video that cannot be written (disk full, ffmpeg gone) must not cost the trial: the
        # same trial again (same seed, same scene, same plan) without the recorder. A failure
        # that is not the recorder's fails again there.
        warnings.warn(
            f"the video of trial {spec.object} C{spec.config} {spec.policy} seed {spec.seed} "
            f"could not be written ({type(exc).__name__}: {exc}); ran it again without video",
            FMGraspWarning,
            stacklevel=2,
        )
        return _run_trial(spec, perception, None, False, source, sensor)
    return format_row(values)


def run_group(
    specs: Sequence[TrialSpec],
    perception: str = "reconstruct",
    video_dir: str | None = None,
    video_failures: bool = False,
    source: str = "reconstruct",
    sensor: str = "ideal",
) -> list[dict[str, str]]:
    """Run trials that share a target and a seed (one reset each, same placement and views).

    Args:
        specs: the trials, usually of one :attr:`TrialSpec.group`.
        perception: ``reconstruct`` (the paper's) or ``true``.
        video_dir: record every trial there.
        video_failures: keep only the videos of trials that did not pass all four tests.
        source: the grasp model's surface, ``reconstruct`` (the paper's) or ``model``.
        sensor: the wrist camera's preset (:data:`~fmgrasp_env.perception.camera.SENSORS`).

    Returns:
        One CSV row per trial (:func:`~fmgrasp_env.evaluation.records.format_row`), with every
        diagnostic the policy put in ``grasp.info``; ``cause`` is still empty.
    """
    return [_run_trial(s, perception, video_dir, video_failures, source, sensor) for s in specs]


# -- many trials ----------------------------------------------------------------------------------
def _group_specs(specs: Sequence[TrialSpec]) -> list[list[TrialSpec]]:
    groups: dict[tuple, list[TrialSpec]] = defaultdict(list)
    for s in specs:
        groups[s.group].append(s)
    return list(groups.values())


def _run_group_star(args: tuple) -> list[dict[str, str]]:
    return run_group(*args)


def check_run(
    specs: Sequence[TrialSpec],
    *,
    jobs: int = 1,
    perception: str = "reconstruct",
    ray_address: str | None = None,
    source: str = "reconstruct",
    sensor: str = "ideal",
) -> None:
    """Reject a run :func:`run_trials` could not do, before anything is written or run.

    Raises:
        InvalidParameterError: ``jobs`` below 1, an unknown perception, source or sensor, a
            sensor preset with ``depth_noise`` trials, a trial twice.
        FMGraspError: a Ray address that is malformed or where nothing listens.
    """
    if jobs < 1:
        raise InvalidParameterError(f"jobs must be at least 1, got {jobs}")
    if perception not in ("reconstruct", "true"):
        raise InvalidParameterError(f"unknown perception {perception!r}; valid: reconstruct, true")
    if source not in ("reconstruct", "model"):
        raise InvalidParameterError(f"unknown source {source!r}; valid: reconstruct, model")
    from fmgrasp_env.perception.camera import SENSORS

    if sensor not in SENSORS:
        raise InvalidParameterError(f"unknown sensor {sensor!r}; valid: {', '.join(SENSORS)}")
    if sensor != "ideal" and any(s.depth_noise for s in specs):
        raise InvalidParameterError(
            f"--depth-noise is the axial noise model; it cannot be combined with --sensor {sensor}"
        )
    seen: set[tuple] = set()
    for s in specs:
        if s.key in seen:
            raise InvalidParameterError(
                f"trial {s.object} C{s.config} {s.policy} seed {s.seed} is asked for twice "
                "(a policy, object, config or magnitude given twice?)"
            )
        seen.add(s.key)
    if ray_address is not None:
        check_ray_address(ray_address)


#: What an earlier run's ``run.json`` implies for a setting it does not record (it predates it).
_LEGACY_SETTINGS = {"perception": "reconstruct", "source": "model", "sensor": "ideal"}


def _check_same_settings(out: Path, **settings: str) -> None:
    """Refuse to add trials to a folder whose trials were run with other run-level settings:
    the rows do not record them, so a resume would count the old trials as the new mode's.

    Raises:
        InvalidParameterError: naming the setting, both values and the folder.
    """
    import json

    path = out / "run.json"
    try:
        earlier = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return  # no readable record: nothing to compare with
    if not isinstance(earlier, dict):
        return
    # run_record puts the settings at the top level of the latest record.
    for name, value in settings.items():
        before = earlier.get(name, _LEGACY_SETTINGS[name])
        if before != value:
            raise InvalidParameterError(
                f"{out} holds trials run with {name} {before!r}; this run asks for {value!r} "
                f"(rows do not record it): use another --out"
            )


def run_trials(
    specs: Sequence[TrialSpec],
    out_dir: str | os.PathLike[str],
    *,
    jobs: int = 1,
    ray_address: str | None = None,
    perception: str = "reconstruct",
    video_dir: str | None = None,
    video_failures: bool = False,
    progress: bool = True,
    command: Sequence[str] | None = None,
    split: str | None = None,
    source: str = "reconstruct",
    sensor: str = "ideal",
) -> list[dict[str, str]]:
    """Run the trials not yet in ``out_dir/trials.csv``, add them, return the rows of ``specs``.

    The folder's lock is held throughout (a second run on it fails). ``trials.csv`` is first
    checked: rows that are not counted (cut off, malformed, duplicated) go to the quarantine
    file and their trials run again. Each group's rows are added as it finishes (every write
    atomic); at the end every row's ``cause`` is attributed and the file rewritten sorted.
    ``run.json`` records the run's provenance.

    Args:
        specs: the trials.
        out_dir: results folder (created).
        jobs: worker processes (each keeps its own environments).
        ray_address: run each group of trials as a Ray task on this cluster (``"auto"``,
            ``"local"`` for a fresh local instance, or an address) instead of local processes.
        perception: ``reconstruct`` (the paper's) or ``true``.
        video_dir: save one MP4 per trial there.
        video_failures: keep only the videos of trials that failed a test.
        progress: tqdm bar over trials.
        command: the command line for the lock and ``run.json`` (default ``sys.argv``).
        split: the :data:`SPLITS` name the specs come from, recorded in ``run.json``.
        source: the grasp model's surface: ``reconstruct`` (the model object's scan, the
            paper's) or ``model`` (its exact mesh). Recorded in ``run.json``; a folder holds
            one source mode's trials.
        sensor: the wrist camera's depth preset (``ideal``, ``kinect``, ``d435``), recorded in
            ``run.json``; a folder holds one sensor's trials.

    Returns:
        The rows of ``specs`` (others the file holds are left out), in file order.

    Raises:
        FMGraspError: a bad argument, an unusable folder or ``trials.csv``, a locked folder or
            an unreachable Ray cluster (all before any trial runs); a worker that died.
    """
    from tqdm import tqdm

    check_run(
        specs, jobs=jobs, perception=perception, ray_address=ray_address, source=source,
        sensor=sensor,
    )  # fmt: skip
    out = writable_dir(out_dir, "--out")
    if video_dir is not None:
        writable_dir(video_dir, "--video")
    command = list(sys.argv if command is None else command)
    csv_path = out / "trials.csv"
    with run_lock(out, command):
        done = {row_key(r) for r in repair_trials(csv_path)}
        if done:
            _check_same_settings(out, perception=perception, source=source, sensor=sensor)
        todo = [s for s in specs if s.key not in done]
        args = [
            (g, perception, video_dir, video_failures, source, sensor) for g in _group_specs(todo)
        ]
        results: Iterator[list[dict[str, str]]] = (  # nothing to run starts no pool, no Ray
            group_results(_run_group_star, args, jobs=jobs, ray_address=ray_address)
            if args
            else iter(())
        )
        record = run_record(
            command=command,
            env_specs=[
                env_spec(ENV_ID, _env_kwargs(o, perception, d, source, sensor))
                for o, d in sorted({(s.object, s.depth_noise) for s in specs})
            ],
            seeds=[s.seed for s in specs],
            trials=len(specs),
            settings={
                "trials_to_run": len(todo),
                "perception": perception,
                "source": source,
                "sensor": sensor,
                "jobs": jobs,
                "ray": ray_address,
            },
            split=None
            if split is None
            else {"name": split, "purpose": SPLITS[split].purpose, **_split_fields(split)},
        )
        write_run_json(out, record)
        finished = 0
        status = "failed"
        try:
            with tqdm(total=len(todo), disable=not progress, desc="trials", unit="trial") as bar:
                for rows in results:
                    append_trials(csv_path, rows)
                    finished += len(rows)
                    bar.update(len(rows))
            status = "complete"
        except WorkerDiedError as exc:
            raise WorkerDiedError(
                f"{exc}; {finished} of {len(todo)} trials finished and are in {csv_path}: "
                "run the same command again to run the rest"
            ) from None
        except (KeyboardInterrupt, SystemExit):
            status = "interrupted"
            raise
        finally:
            record.update(
                finished=time.strftime("%Y-%m-%dT%H:%M:%S%z"),
                status=status,
                trials_run=finished,
            )
            write_run_json(out, record)
        rows = sorted(repair_trials(csv_path), key=row_order)
        attribute_failures(rows)
        write_trials(csv_path, rows)
    keys = {s.key for s in specs}
    return [r for r in rows if row_key(r) in keys]
