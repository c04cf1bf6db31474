"""Perception benchmark: each sensor preset's capture and reconstruction against the true surface.

For every sensor of :data:`fmgrasp_env.perception.camera.SENSORS`, every fusion of the views
(``points``: the stitched cloud; ``tsdf``: a truncated signed-distance grid; each then closed on
the table, Poisson-meshed, trimmed and decimated to 3000 vertices) and every target (the dataset
families' C1-C4 at seeded placements, the environment's scene and wrist camera), the 15 wrist
views are captured and reconstructed as a trial's are (:func:`~fmgrasp_env.perception.capture.
capture_and_reconstruct`), and the benchmark reports:

* the closure rate: reconstructions that give a closed surface (a failure is the trial's
  ``perception`` cause);
* the Chamfer distance to the true surface: the mean of the two directions' mean nearest-point
  distances between 20 000 area-uniform samples of each surface, mm;
* the capture time (view planning by IK and rendering) and the reconstruction time, s, on one
  core (``OMP_NUM_THREADS=1`` recommended).

It also draws ``docs/sensors.png``: one wrist view of the same scene as each sensor returns it
(depth image; missing pixels white) above its back-projected cloud, seen from the side.

Usage: ``python benchmarks/perception.py [--quick] [--sensors ideal,kinect,d435]
[--fusions points,tsdf] [--seeds 0]``.
Writes ``benchmarks/results/perception.md`` and ``perception.csv``.
"""

from __future__ import annotations

import argparse
import csv
import os
import platform
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path[:] = [p for p in sys.path if Path(p or ".").resolve() != HERE]
os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np  # noqa: E402
from scipy.spatial import cKDTree  # noqa: E402
from tqdm import tqdm  # noqa: E402

from fmgrasp_env.assets import dataset  # noqa: E402
from fmgrasp_env.errors import PerceptionError  # noqa: E402
from fmgrasp_env.frames import transform_points  # noqa: E402
from fmgrasp_env.perception.camera import SENSORS, backproject  # noqa: E402
from fmgrasp_env.perception.capture import capture_and_reconstruct  # noqa: E402
from fmgrasp_env.perception.cloud import sample_surface  # noqa: E402
from fmgrasp_env.perception.reconstruct import ReconstructionParams  # noqa: E402
from fmgrasp_env.perception.views import CaptureParams  # noqa: E402
from fmgrasp_env.sim.robot import Robot  # noqa: E402
from fmgrasp_env.sim.scene import build_scene  # noqa: E402

RESULTS = HERE / "results"
DOCS = HERE.parent / "docs"
N_SAMPLES = 20_000


def chamfer(va: np.ndarray, fa: np.ndarray, vb: np.ndarray, fb: np.ndarray, seed: int = 0) -> float:
    """Symmetric mean nearest-point distance between two surfaces (area-uniform samples), m."""
    rng = np.random.default_rng(seed)
    pa, _ = sample_surface(va, fa, N_SAMPLES, rng)
    pb, _ = sample_surface(vb, fb, N_SAMPLES, rng)
    d_ab = cKDTree(pb).query(pa)[0]
    d_ba = cKDTree(pa).query(pb)[0]
    return 0.5 * (float(d_ab.mean()) + float(d_ba.mean()))


def measure(family: str, config: int, seed: int, sensor: str, fusion: str) -> dict[str, object]:
    """One target under one sensor and fusion: closed or not, Chamfer distance and times."""
    obj = dataset.load_object(family, config)
    scene = build_scene(obj, rng=np.random.default_rng(seed))
    true = transform_points(scene.T_world_object(), obj.mesh.vertices)
    row: dict[str, object] = {
        "family": family, "config": config, "seed": seed, "sensor": sensor, "fusion": fusion,
    }  # fmt: skip
    t0 = time.perf_counter()
    try:
        rec = capture_and_reconstruct(
            scene, robot=Robot(scene), seed=seed, capture=CaptureParams(noise=SENSORS[sensor]),
            reconstruction=ReconstructionParams(fusion=fusion),
        )  # fmt: skip
    except PerceptionError as exc:
        row.update(closed=0, chamfer_mm="", capture_s="", reconstruction_s="", reason=str(exc))
        row["total_s"] = round(time.perf_counter() - t0, 3)
        return row
    row.update(
        closed=1,
        chamfer_mm=round(
            1000 * chamfer(rec.mesh.vertices, rec.mesh.faces, true, obj.mesh.faces), 3
        ),
        capture_s=round(rec.capture_time, 3),
        reconstruction_s=round(rec.reconstruction_time, 3),
        reason="",
        total_s=round(time.perf_counter() - t0, 3),
    )
    return row


def picture(out: Path, sensors: list[str]) -> None:
    """One wrist view of teddy C2 per sensor: depth image above its cloud seen from the side."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    obj = dataset.load_object("teddy", 2)
    fig, axes = plt.subplots(2, len(sensors), figsize=(4.2 * len(sensors), 7.4))
    axes = np.atleast_2d(axes).reshape(2, len(sensors))
    for j, sensor in enumerate(sensors):
        scene = build_scene(obj, rng=np.random.default_rng(0))
        from fmgrasp_env.perception.capture import _aim
        from fmgrasp_env.perception.reconstruct import ReconstructionParams
        from fmgrasp_env.perception.views import capture_views
        from fmgrasp_env.sim.scene import TABLE_TOP_Z

        params = CaptureParams(noise=SENSORS[sensor], n_views=3)
        targets, bounds = _aim(scene, None, TABLE_TOP_Z, params, ReconstructionParams())
        views = capture_views(
            scene, target_world=targets, params=params, robot=Robot(scene),
            rng=np.random.default_rng(0),
        )  # fmt: skip
        view = views[2]
        depth = np.where(view.depth < params.max_depth, view.depth, np.nan)
        ax = axes[0, j]
        ax.imshow(depth, cmap="viridis", vmin=np.nanmin(depth), vmax=np.nanpercentile(depth, 99))
        ax.set_title(
            f"{sensor}: depth of one view ({np.isnan(view.depth).mean() * 100:.1f} % missing)",
            fontsize=9,
        )
        ax.axis("off")
        pts = backproject(view.depth, view.K, view.T_world_cam, min_depth=params.min_depth,
                          max_depth=params.max_depth, stride=2)  # fmt: skip
        assert bounds is not None
        keep = np.all((pts >= bounds[0]) & (pts <= bounds[1]), axis=1) & (
            pts[:, 2] > TABLE_TOP_Z + 0.003
        )
        pts = pts[keep]
        ax = axes[1, j]
        # Side view: along the horizontal axis perpendicular to the camera's viewing direction.
        fwd = -view.T_world_cam[:3, 2]
        side = np.cross([0.0, 0.0, 1.0], fwd)
        side /= np.linalg.norm(side)
        depth_axis = np.cross(side, [0.0, 0.0, 1.0])
        ax.scatter(pts @ depth_axis, pts[:, 2], s=0.3, c=pts @ side, cmap="coolwarm")
        ax.set_aspect("equal")
        ax.set_title(f"{sensor}: its cloud from the side ({len(pts)} points)", fontsize=9)
        ax.set_xlabel("along the view, m")
        ax.set_ylabel("height, m")
    fig.tight_layout()
    fig.savefig(out, dpi=110)
    plt.close(fig)


def _median(xs: list[float]) -> float:
    return float(np.median(xs)) if xs else float("nan")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="C2 and C4 of each family only")
    ap.add_argument("--sensors", default=",".join(SENSORS))
    ap.add_argument("--fusions", default="points,tsdf")
    ap.add_argument("--seeds", default="0", help="comma-separated placement seeds")
    ap.add_argument("--out", default=str(RESULTS))
    ap.add_argument("--no-picture", action="store_true")
    ap.add_argument("--picture-only", action="store_true")
    args = ap.parse_args()
    sensors = args.sensors.split(",")
    unknown = [s for s in sensors if s not in SENSORS]
    if unknown:
        print(f"perception.py: unknown sensor {', '.join(unknown)}; valid: {', '.join(SENSORS)}")
        return 2
    if args.picture_only:
        picture(DOCS / "sensors.png", sensors)
        print(f"picture: {DOCS / 'sensors.png'}")
        return 0
    configs = (2, 4) if args.quick else (1, 2, 3, 4)
    seeds = [int(s) for s in args.seeds.split(",")]
    cases = [(f, c, s) for f in dataset.FAMILIES for c in configs for s in seeds]
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    fusions = args.fusions.split(",")
    rows = []
    for sensor in sensors:
        for fusion in fusions:
            for f, c, s in tqdm(cases, desc=f"{sensor} {fusion}", unit="target"):
                rows.append(measure(f, c, s, sensor, fusion))
    with open(out / "perception.csv", "w", newline="", encoding="utf-8") as fh:
        w = csv.DictWriter(fh, fieldnames=list(rows[0]), lineterminator="\n")
        w.writeheader()
        w.writerows(rows)
    lines = [
        "# Perception benchmark: capture and reconstruction per sensor preset",
        "",
        f"{len(cases)} targets per sensor (dataset families C{', C'.join(map(str, configs))}, "
        f"seeds {', '.join(map(str, seeds))}); {platform.processor() or platform.machine()}, "
        f"OMP_NUM_THREADS={os.environ.get('OMP_NUM_THREADS', 'unset')}. Chamfer: symmetric mean "
        "nearest-point distance to the true surface, 20 000 samples each. Times: median s.",
        "",
        "| sensor | fusion | closed | Chamfer median (mm) | Chamfer max (mm) | capture (s) | "
        "reconstruction (s) | capture + reconstruction (s) |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for sensor, fusion in ((s, f) for s in sensors for f in fusions):
        rs = [r for r in rows if r["sensor"] == sensor and r["fusion"] == fusion]
        ok = [r for r in rs if r["closed"] == 1]
        ch = [float(r["chamfer_mm"]) for r in ok]
        cap = [float(r["capture_s"]) for r in ok]
        rec = [float(r["reconstruction_s"]) for r in ok]
        tot = [a + b for a, b in zip(cap, rec, strict=True)]
        lines.append(
            f"| {sensor} | {fusion} | {len(ok)}/{len(rs)} | {_median(ch):.2f} | "
            f"{max(ch) if ch else float('nan'):.2f} | {_median(cap):.2f} | {_median(rec):.2f} | "
            f"{_median(tot):.2f} |"
        )
    failed = [r for r in rows if r["closed"] == 0]
    if failed:
        lines += ["", "Not closed:", ""]
        lines += [
            f"- {r['sensor']} {r['fusion']} {r['family']} C{r['config']} seed {r['seed']}: "
            f"{r['reason']}"
            for r in failed
        ]
    (out / "perception.md").write_text("\n".join(lines) + "\n", encoding="utf-8")
    print("\n".join(lines))
    if not args.no_picture:
        DOCS.mkdir(exist_ok=True)
        picture(DOCS / "sensors.png", sensors)
        print(f"picture: {DOCS / 'sensors.png'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
