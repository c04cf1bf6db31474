"""The ``fmgrasp`` command line (also ``python -m fmgrasp_env``).

User mistakes (unknown object, bad mesh file, ...) print one line on stderr and exit with status 2.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path

from correspondence import CorrespondenceError
from fmgrasp_env.errors import FMGraspError

__all__ = ["main"]


def _dataset_build(args: argparse.Namespace) -> int:
    from fmgrasp_env import dataset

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


def _dataset_show(args: argparse.Namespace) -> int:
    from fmgrasp_env import dataset, viz

    rows = [[dataset.load_object(f, k) for k in dataset.CONFIGS] for f in dataset.FAMILIES]
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    viz.render_contact_sheet(rows, out)
    print(f"contact sheet: {out}")
    return 0


def _dataset_check(args: argparse.Namespace) -> int:
    from fmgrasp_env import dataset
    from fmgrasp_env.settle import settle_on_plane

    bad = 0
    for name in dataset.FAMILIES:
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
    from fmgrasp_env import dataset
    from fmgrasp_env.regions import regions_report

    obj = dataset.load_object(args.object, args.config)
    out = (
        Path(args.out)
        if args.out
        else Path("results") / f"regions_{args.object}_c{args.config}.png"
    )
    out.parent.mkdir(parents=True, exist_ok=True)
    print(regions_report(obj, n_regions=args.n_regions, seed=args.seed, out_png=out))
    print(f"preview: {out}")
    return 0


def _demo(args: argparse.Namespace) -> int:
    from fmgrasp_env import dataset

    n = 0
    for name in dataset.FAMILIES:
        for k in dataset.CONFIGS:
            obj = dataset.load_object(name, k)
            n += 1
            if not obj.hull_paths:
                raise FMGraspError(
                    f"{obj.name} has no collision hulls; run `fmgrasp dataset build`"
                )
    print(f"dataset ok: {n} configurations of {len(dataset.FAMILIES)} families")
    return _dataset_show(argparse.Namespace(out=args.out))


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="fmgrasp", description=__doc__.splitlines()[0])
    sub = p.add_subparsers(dest="command", required=True)

    ds = sub.add_parser("dataset", help="build, check or show the deformable-object dataset")
    dsub = ds.add_subparsers(dest="action", required=True)
    b = dsub.add_parser("build", help="regenerate meshes, labels and collision hulls")
    b.add_argument("--seed", type=int, default=0, help="0 reproduces the shipped assets")
    b.add_argument("--families", nargs="+", metavar="NAME", help="default: all four")
    b.add_argument("--out", type=Path, default=None, help="default: the installed models/objects")
    b.add_argument("--no-hulls", action="store_true", help="skip CoACD (keeps existing hulls)")
    b.set_defaults(func=_dataset_build)
    s = dsub.add_parser("show", help="write the contact sheet PNG")
    s.add_argument("--out", default="results/dataset.png")
    s.set_defaults(func=_dataset_show)
    c = dsub.add_parser("check", help="load every configuration; --physics drops each on a plane")
    c.add_argument("--physics", action="store_true")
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

    d = sub.add_parser("demo", help="the `make demo` job")
    d.add_argument("--out", default="results/dataset.png")
    d.set_defaults(func=_demo)
    return p


def main(argv: Sequence[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    try:
        return int(args.func(args))
    except (FMGraspError, CorrespondenceError) as exc:
        print(f"fmgrasp: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
