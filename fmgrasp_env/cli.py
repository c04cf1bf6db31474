"""The ``fmgrasp`` command line (also ``python -m fmgrasp_env``).

User mistakes (unknown object, bad mesh file, unwritable --out, ...) print one line on stderr
and exit with status 2, checked before any work starts; warnings print one line each.
"""

from __future__ import annotations

import argparse
import signal
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any, NoReturn

from correspondence import CorrespondenceError
from fmgrasp_env.errors import FMGraspError, InvalidParameterError, show_warnings_on_one_line

#: File name endings the picture commands write (matplotlib's common formats).
IMAGE_SUFFIXES = (".png", ".pdf", ".svg", ".jpg", ".jpeg")

__all__ = ["main"]


def _dataset_build(args: argparse.Namespace) -> int:
    from fmgrasp_env.assets import dataset
    from fmgrasp_env.evaluation.outputs import writable_dir

    if args.families:
        _check_choices("family", args.families, _all_families())
    if args.out is not None:
        writable_dir(args.out, "--out")

    metas = dataset.build(
        args.families or dataset.FAMILIES, seed=args.seed, out_dir=args.out, hulls=not args.no_hulls
    )
    for name, meta in metas.items():
        for c in meta["configs"]:
            d = c["distortion"]
            print(
                f"{name:7s} C{c['config']}  magnitude {c['magnitude']:.2f}  edge distortion "
                f"mean {100 * d['mean']:.2f}% p99 {100 * d['p99']:.1f}%  hulls {c.get('hulls', '-')}"
            )
    return 0


def _all_families() -> tuple[str, ...]:
    """The development families, then the validation families."""
    from fmgrasp_env.assets import dataset

    return dataset.FAMILIES + dataset.VALIDATION_FAMILIES


def _dataset_rows(families: Sequence[str] | None = None) -> list[list[Any]]:
    """Every shipped configuration, families as rows (the contact sheet's layout)."""
    from fmgrasp_env.assets import dataset

    names = dataset.FAMILIES if families is None else families
    return [[dataset.load_object(f, k) for k in dataset.CONFIGS] for f in names]


def _default_part_only(obj: Any) -> Any:
    """``obj`` with two labels for the picture: its default part (1) and everything else (0)."""
    from dataclasses import is_dataclass, replace
    from types import SimpleNamespace

    inside = obj.labels == obj.part_names.index(obj.default_region)
    changes = {
        "labels": inside.astype(obj.labels.dtype),
        "part_names": ("other parts", f"{obj.default_region} (default)"),
    }
    if is_dataclass(obj) and not isinstance(obj, type):
        return replace(obj, **changes)
    return SimpleNamespace(**{**vars(obj), **changes})


def _dataset_show(args: argparse.Namespace) -> int:
    from fmgrasp_env.evaluation import visuals as viz
    from fmgrasp_env.evaluation.outputs import writable_file

    if args.families:
        _check_choices("family", args.families, _all_families())
    out = writable_file(args.out, "--out", IMAGE_SUFFIXES)
    rows = _dataset_rows(args.families)
    if args.scans:
        rows = [[row[0], _scan_entry(row[0])] for row in rows]
    if args.default_part:
        rows = [[_default_part_only(obj) for obj in row] for row in rows]
    viz.render_contact_sheet(rows, out)
    print(f"contact sheet: {out}")
    return 0


def _scan_entry(obj: Any) -> Any:
    """C0's wrist-camera scan (the default source) as a contact-sheet entry, labels carried."""
    from types import SimpleNamespace

    import numpy as np

    from fmgrasp_env.perception.model_scan import scan_model_object

    scan = scan_model_object(obj)
    gap = np.linalg.norm(scan.mesh.vertices - obj.mesh.vertices[scan.to_true], axis=1)
    return SimpleNamespace(
        family=obj.family,
        mesh=scan.mesh,
        labels=scan.carry_labels(obj.labels),
        part_names=obj.part_names,
        default_region=obj.default_region,
        title=f"{obj.family} C0 scan: {scan.mesh.n_vertices} vertices\n"
        f"median gap to C0 {1000 * np.median(gap):.1f} mm",
    )


def _dataset_check(args: argparse.Namespace) -> int:
    from fmgrasp_env.assets import dataset
    from fmgrasp_env.sim.settle import settle_on_plane

    if args.families:
        _check_choices("family", args.families, _all_families())
    bad = 0
    for name in args.families or dataset.FAMILIES:
        for k in dataset.CONFIGS:
            obj = dataset.load_object(name, k)
            line = (
                f"{obj.name:10s} {obj.mesh.n_vertices} vertices  watertight {obj.mesh.is_watertight}"
                f"  hulls {len(obj.hull_paths)}"
            )
            if args.physics:
                r = settle_on_plane(obj)
                ok = r.penetration < 1e-3 and r.speed < 5e-3 and not r.warnings
                bad += not ok
                line += f"  rest: penetration {1e3 * r.penetration:.2f} mm, speed {1e3 * r.speed:.2f} mm/s"
                line += "" if ok else "  FAIL"
            print(line)
    return 1 if bad else 0


def _mesh_info(args: argparse.Namespace) -> int:
    from correspondence import Mesh

    m = Mesh.load(args.path)
    print(
        f"{args.path}: {m.n_vertices} vertices, {m.n_faces} faces, area {m.area:.6g} m^2, "
        f"watertight {m.is_watertight}"
    )
    return 0


def _regions(args: argparse.Namespace) -> int:
    from fmgrasp_env.assets import dataset
    from fmgrasp_env.evaluation.outputs import writable_file
    from fmgrasp_env.grasping.regions import regions_report

    _check_objects([args.object])
    _check_choices("config", [args.config], dataset.CONFIGS)
    if args.n_regions < 1:
        raise InvalidParameterError(f"--n-regions must be at least 1, got {args.n_regions}")
    default = Path("results") / f"regions_{args.object}_c{args.config}.png"
    out = writable_file(args.out or default, "--out", IMAGE_SUFFIXES)
    obj = dataset.load_object(args.object, args.config)
    print(regions_report(obj, n_regions=args.n_regions, seed=args.seed, out_png=out))
    print(f"preview: {out}")
    return 0


def _evaluate(args: argparse.Namespace) -> int:
    from fmgrasp_env.assets import dataset
    from fmgrasp_env.evaluation.runner import SPLITS, trial_specs

    policies = _policy_names(args)
    if args.split is not None:
        if args.objects is not None or args.seed is not None:
            raise InvalidParameterError(
                f"--split {args.split} fixes the objects and seeds; leave out --objects and --seed"
            )
        split = SPLITS[args.split]
        args.objects, args.seed = list(split.families), split.base_seed
    args.objects = args.objects or list(dataset.FAMILIES)
    args.seed = 0 if args.seed is None else args.seed
    _check_objects(args.objects)
    _check_choices("config", args.configs, dataset.CONFIGS)
    _check_run_args(args)
    specs = trial_specs(
        policies,
        args.objects,
        args.configs,
        args.trials,
        base_seed=args.seed,
        depth_noise=args.depth_noise,
    )
    return _run_and_report(args, specs, sweep=False)


def _ablate(args: argparse.Namespace) -> int:
    import time

    from fmgrasp_env.evaluation.ablation import ablation_variants, write_ablation
    from fmgrasp_env.evaluation.outputs import writable_dir
    from fmgrasp_env.evaluation.runner import check_run, run_trials, split_trial_specs

    if args.seed is not None:
        raise InvalidParameterError("ablate runs the splits' own seeds; leave out --seed")
    args.seed = 0
    _check_run_args(args)
    base = args.policy + "".join(f"-{s}" for s in args.disable_stage or ())
    variants = ablation_variants(base, args.stages)
    policies = [*variants, *(["oracle"] if args.policy != "oracle" else [])]
    if args.video is not None:
        writable_dir(args.video, "--video")
    specs = {
        split: split_trial_specs(split, policies, trials=args.trials, depth_noise=args.depth_noise)
        for split in args.splits
    }
    for split_specs in specs.values():  # every mistake before anything runs
        check_run(split_specs, jobs=args.jobs, **_run_settings(args))
    out = writable_dir(args.out, "--out")
    t0 = time.perf_counter()
    rows = {}
    for split, split_specs in specs.items():
        print(f"{split}: {len(split_specs)} trials ({len(variants)} variants and the oracle)")
        rows[split] = run_trials(
            split_specs,
            out / split,
            jobs=args.jobs,
            video_dir=args.video,
            video_failures=args.video_failures,
            command=args.command_line,
            split=split,
            **_run_settings(args),
        )
    csv_path, md_path = write_ablation(rows, variants, out)
    print(md_path.read_text(encoding="utf-8"))
    print(
        f"{sum(map(len, specs.values()))} trials in {time.perf_counter() - t0:.0f} s -> {csv_path}, {md_path}"
    )
    return 0


def _sweep(args: argparse.Namespace) -> int:
    from fmgrasp_env.evaluation.runner import trial_specs

    policies = _policy_names(args)
    _check_objects([args.object])
    if any(not 0.0 <= m <= 1.0 for m in args.magnitudes):
        raise FMGraspError(f"magnitudes must lie in [0, 1], got {args.magnitudes}")
    _check_run_args(args)
    specs = trial_specs(
        policies,
        [args.object],
        trials=args.trials,
        magnitudes=args.magnitudes,
        base_seed=args.seed,
    )
    return _run_and_report(args, specs, sweep=True)


def _policy_names(args: argparse.Namespace) -> list[str]:
    """The policies to run, each with ``--disable-stage`` appended (``fm`` → ``fm-replan``)."""
    from fmgrasp_env.transfer.policies import check_policy_name

    suffix = "".join(f"-{s}" for s in args.disable_stage or ())
    names = [p + suffix for p in args.policies]
    for name in names:
        check_policy_name(name)
    return names


def _check_choices(what: str, values, valid) -> None:
    bad = [str(v) for v in values if v not in valid]
    if bad:
        raise FMGraspError(f"unknown {what} {', '.join(bad)}; valid: {', '.join(map(str, valid))}")


def _check_run_args(args: argparse.Namespace) -> None:
    """The numbers of ``evaluate`` and ``sweep`` (the folders are checked with the trials)."""
    for name in ("trials", "jobs"):
        if getattr(args, name) < 1:
            raise InvalidParameterError(f"--{name} must be at least 1, got {getattr(args, name)}")
    if args.seed < 0:
        raise InvalidParameterError(f"--seed must be at least 0, got {args.seed}")
    if args.video_failures and args.video is None:
        raise InvalidParameterError("--video-failures needs --video DIR")


def _check_objects(objects) -> None:
    from fmgrasp_env.assets import dataset

    _check_choices("object", objects, (*dataset.FAMILIES, *dataset.VALIDATION_FAMILIES))


def _run_settings(args: argparse.Namespace) -> dict[str, Any]:
    """The run-level settings ``check_run`` and ``run_trials`` share (from the common options)."""
    return {
        "perception": args.perception,
        "source": args.source,
        "sensor": args.sensor,
        "ray_address": args.ray,
    }


def _run_and_report(args: argparse.Namespace, specs, *, sweep: bool) -> int:
    import time

    from fmgrasp_env.evaluation.figures import write_plots, write_sweep_plot
    from fmgrasp_env.evaluation.lock import run_lock
    from fmgrasp_env.evaluation.outputs import writable_dir
    from fmgrasp_env.evaluation.report import summary, write_table
    from fmgrasp_env.evaluation.runner import check_run, run_trials

    # Every mistake before anything is written or run.
    check_run(specs, jobs=args.jobs, **_run_settings(args))
    out = writable_dir(args.out, "--out")
    if args.video is not None:
        writable_dir(args.video, "--video")
    t0 = time.perf_counter()
    with run_lock(out, args.command_line):  # the reports too: no other run between
        # Only the rows of these specs: the file may hold other runs' trials.
        rows = run_trials(
            specs,
            out,
            jobs=args.jobs,
            video_dir=args.video,
            video_failures=args.video_failures,
            command=args.command_line,
            split=getattr(args, "split", None),
            **_run_settings(args),
        )
        write_table(rows, out / "table.md")
        plots = write_plots(rows, out)
        if sweep:
            plots.append(write_sweep_plot(rows, out / "sweep.png"))
    print(summary(rows))
    print(
        f"{len(specs)} trials in {time.perf_counter() - t0:.0f} s -> {out / 'trials.csv'}, {out / 'table.md'}"
    )
    for p in plots:
        print(f"plot: {p}")
    return 0


def _demo(args: argparse.Namespace) -> int:
    """One FM trial on the teddy bear, end to end, with a video and a colour-transfer picture."""
    import time

    import gymnasium as gym

    import fmgrasp_env
    from fmgrasp_env.assets import dataset
    from fmgrasp_env.evaluation import visuals as viz
    from fmgrasp_env.evaluation.outputs import writable_dir
    from fmgrasp_env.transfer.policies import FunctionalMapPolicy

    _check_choices("config", [args.config], dataset.CONFIGS)
    out = writable_dir(args.out, "--out")
    rows = _dataset_rows()
    n = sum(1 for row in rows for obj in row if obj.hull_paths)
    print(f"dataset ok: {n} configurations of {len(dataset.FAMILIES)} families")
    viz.render_contact_sheet(rows, out / "dataset.png")
    t0 = time.perf_counter()
    env = gym.make(fmgrasp_env.ENV_IDS[0], object="teddy", config=args.config)
    base: Any = env.unwrapped
    _, info = env.reset(seed=args.seed)
    task = info["task"]
    print(
        f"teddy C{args.config}: {len(task.target_cloud)} cloud points from 15 wrist views, "
        f"reconstructed {task.target_mesh.n_vertices} vertices in {base.timings['perception']:.1f} s; "
        f"{len(task.grasp_model)} grasps on {task.grasp_model.region_name}"
    )
    policy = FunctionalMapPolicy(seed=args.seed)
    grasp = policy.plan(task, base.reachable)
    corr = policy.last_correspondence
    print(
        f"functional map: {corr.timings.get('total', sum(corr.timings.values())):.2f} s; region residual "
        f"{1e3 * grasp.info['region_residual']:.1f} mm; contact error "
        f"{1e3 * grasp.info['contact_error_before']:.1f} -> {1e3 * grasp.info['contact_error_after']:.1f} mm "
        f"after re-planning; grasp #{grasp.info['grasp_index']} of the ranked list"
    )
    base.video_path = out / "trial.mp4"
    _, reward, _, _, si = env.step(grasp.to_action())
    src = task.source_mesh_world
    gt_t2s = None
    if task.ground_truth_source_to_target is not None:
        from scipy.spatial import cKDTree

        # The true map target -> source: nearest true target point of each reconstructed vertex.
        true_pts = task.target_mesh.vertices[task.ground_truth_source_to_target]
        gt_t2s = cKDTree(true_pts).query(task.target_mesh.vertices)[1]
    viz.render_correspondence(
        (src.vertices, src.faces),
        (task.target_mesh.vertices, task.target_mesh.faces),
        corr.target_to_source,
        out / "correspondence.png",
        ground_truth=gt_t2s,
        title=f"teddy C0 -> reconstructed C{args.config}: functional-map colour transfer",
    )
    verdict = " / ".join(
        f"{t} {'pass' if si[k] else 'FAIL'}"
        for t, k in (("lift", "lift"), ("rotate", "rotation"), ("shake", "shake"), ("part", "part"))
    )
    print(
        f"trial: {verdict}  (reward {reward:.0f}/4){'  ' + si['failure'] if si['failure'] else ''}"
    )
    n_frames = viz.video_strip(out / "trial.mp4", out / "trial_frames.png")
    print(
        f"wrote {out / 'trial.mp4'} ({n_frames} frames), {out / 'trial_frames.png'}, "
        f"{out / 'correspondence.png'}, {out / 'dataset.png'} in {time.perf_counter() - t0:.0f} s"
    )
    env.close()
    return 0


def _common_run_args(
    p: argparse.ArgumentParser, *, trials: int, out: str = "results", seed: int | None = 0
) -> None:
    p.add_argument("--trials", type=int, default=trials, help="seeds per target")
    p.add_argument("--seed", type=int, default=seed, help="first seed (default 0)")
    p.add_argument("--jobs", type=int, default=1, help="worker processes")
    p.add_argument(
        "--ray", default=None, metavar="ADDRESS", help="run on Ray: auto, local or an address"
    )
    p.add_argument("--out", default=out)
    p.add_argument("--video", default=None, metavar="DIR", help="save an MP4 per trial")
    p.add_argument(
        "--video-failures", action="store_true", help="with --video: keep failed trials' only"
    )
    from fmgrasp_env.perception.camera import SENSORS
    from fmgrasp_env.perception.model_scan import SOURCE_MODES

    p.add_argument("--perception", default="reconstruct", choices=["reconstruct", "true"])
    p.add_argument(
        "--source",
        default="reconstruct",
        choices=list(SOURCE_MODES),
        help="grasp model on the model object's wrist-camera scan (the paper's) or its exact mesh",
    )
    p.add_argument(
        "--sensor",
        default="ideal",
        choices=list(SENSORS),
        help="wrist depth camera preset (errors of a Kinect- or RealSense-class sensor)",
    )
    p.add_argument(
        "--disable-stage",
        nargs="+",
        metavar="STAGE",
        help="leave these transfer stages out of every policy (policy names get -STAGE; "
        "a policy may also be named so directly, e.g. fm-replan)",
    )


class _Parser(argparse.ArgumentParser):
    """Usage mistakes as one line like every other user error (exit status 2)."""

    def error(self, message: str) -> NoReturn:
        command = self.prog.removeprefix("fmgrasp").strip()
        where = f"{command}: " if command else ""
        self.exit(2, f"fmgrasp: error: {where}{message} (see {self.prog} --help)\n")


def _parser() -> argparse.ArgumentParser:
    p = _Parser(prog="fmgrasp", description=__doc__.splitlines()[0])
    sub = p.add_subparsers(dest="command", required=True)

    ds = sub.add_parser("dataset", help="build, check or show the deformable-object dataset")
    dsub = ds.add_subparsers(dest="action", required=True)
    b = dsub.add_parser("build", help="regenerate meshes, labels and collision hulls")
    b.add_argument("--seed", type=int, default=0, help="0 reproduces the shipped assets")
    b.add_argument(
        "--families",
        nargs="+",
        metavar="NAME",
        help="default: the four development families; validation: crab, starfish, tongs, hose",
    )
    b.add_argument("--out", type=Path, default=None, help="default: the installed models/objects")
    b.add_argument("--no-hulls", action="store_true", help="skip CoACD (keeps existing hulls)")
    b.set_defaults(func=_dataset_build)
    s = dsub.add_parser("show", help="write the contact sheet PNG")
    s.add_argument("--out", default="results/dataset.png")
    s.add_argument(
        "--families", nargs="+", metavar="NAME", help="default: the four development families"
    )
    s.add_argument(
        "--default-part", action="store_true", help="colour only each family's default part"
    )
    s.add_argument(
        "--scans",
        action="store_true",
        help="each family's C0 beside its wrist-camera scan (the default source), labels carried",
    )
    s.set_defaults(func=_dataset_show)
    c = dsub.add_parser("check", help="load every configuration; --physics drops each on a plane")
    c.add_argument("--physics", action="store_true")
    c.add_argument(
        "--families", nargs="+", metavar="NAME", help="default: the four development families"
    )
    c.set_defaults(func=_dataset_check)

    m = sub.add_parser("mesh", help="load and validate a mesh file (OBJ/PLY/OFF/STL)")
    m.add_argument("path")
    m.set_defaults(func=_mesh_info)

    r = sub.add_parser("regions", help="k-means regions of an object: PNG preview and table")
    r.add_argument("--object", default="teddy", help="cable, teddy, pipe or pliers")
    r.add_argument("--config", type=int, default=0)
    r.add_argument("--n-regions", type=int, default=7, help="k-means clusters (paper: 7)")
    r.add_argument("--seed", type=int, default=0)
    r.add_argument(
        "--out", default=None, help="PNG path (default results/regions_<object>_c<k>.png)"
    )
    r.set_defaults(func=_regions)

    e = sub.add_parser(
        "evaluate", help="the paper's experiment: policies x objects x configs x trials"
    )
    e.add_argument("--policies", nargs="+", default=["fm", "cpd", "icp", "oracle"])
    e.add_argument(
        "--split",
        choices=["dev", "test", "validation"],
        default=None,
        help="dev: the dataset families at seeds 0-2 (tune here); test: the same at seeds "
        "1000-1002; validation: the held-out families (crab, starfish, tongs, hose) at 0-2",
    )
    e.add_argument("--objects", nargs="+", default=None, help="default: cable teddy pipe pliers")
    e.add_argument("--configs", nargs="+", type=int, default=[1, 2, 3, 4])
    _common_run_args(e, trials=3, seed=None)
    e.add_argument(
        "--depth-noise", action="store_true", help="noisy wrist depth (reported separately)"
    )
    e.set_defaults(func=_evaluate)

    a = sub.add_parser(
        "ablate", help="the FM transfer with each stage left out, on the test and validation splits"
    )
    a.add_argument("--policy", default="fm", help="the full policy (default fm)")
    a.add_argument(
        "--stages",
        nargs="+",
        default=None,
        metavar="STAGE",
        help="stages to leave out one at a time (default: every stage the policy has)",
    )
    a.add_argument(
        "--splits", nargs="+", choices=["dev", "test", "validation"], default=["test", "validation"]
    )
    _common_run_args(a, trials=3, out="results/ablation", seed=None)
    a.add_argument("--depth-noise", action="store_true", help="noisy wrist depth")
    a.set_defaults(func=_ablate)

    w = sub.add_parser(
        "sweep", help="success against deformation magnitude (sampled configurations)"
    )
    w.add_argument("--object", default="cable")
    w.add_argument("--magnitudes", nargs="+", type=float, default=[0.0, 0.25, 0.5, 0.75, 1.0])
    w.add_argument("--policies", nargs="+", default=["fm", "cpd", "icp", "oracle"])
    _common_run_args(w, trials=5, out="results/sweep")
    w.set_defaults(func=_sweep)

    d = sub.add_parser(
        "demo", help="the `make demo` job: one FM trial on the teddy bear, end to end"
    )
    d.add_argument("--out", default="results/demo")
    d.add_argument("--config", type=int, default=2)
    d.add_argument("--seed", type=int, default=0)
    d.set_defaults(func=_demo)
    return p


def _terminated(signum: int, frame: Any) -> NoReturn:
    raise SystemExit(128 + signum)  # unwinds like Ctrl-C: locks released, files whole


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    args = _parser().parse_args(argv)
    args.command_line = ["fmgrasp", *argv]
    show_warnings_on_one_line()
    try:
        previous: Any = signal.signal(signal.SIGTERM, _terminated)
        restore = True
    except ValueError:  # not the main thread: leave signals alone
        restore = False
    try:
        return int(args.func(args))
    except (FMGraspError, CorrespondenceError) as exc:
        message = " ".join(line.strip() for line in str(exc).splitlines() if line.strip())
        print(f"fmgrasp: error: {message}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(
            "fmgrasp: interrupted (finished trials are kept: run again to resume)", file=sys.stderr
        )
        return 130
    finally:
        if restore:
            signal.signal(signal.SIGTERM, previous)


if __name__ == "__main__":
    sys.exit(main())
