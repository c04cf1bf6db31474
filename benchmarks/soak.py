"""Soak test of the environment: memory, file descriptors and temp folders over many resets.

Runs ``--resets`` resets (default 500) in one process, alternating a cable environment reset with
``options={"magnitude": m}`` (a newly sampled configuration each time, with its collision hulls
written to disk) and a reset of a custom-object environment (pliers C0 -> C1 exported as OBJ
files, with the ground truth), which is closed and made anew every ``--every`` resets. Each reset
is followed by one step with a random action from the action space. ``perception="true"`` keeps
resets cheap.

Every ``--every`` resets it prints the resident set size, the open file descriptors, the temp
folders of the environments and MuJoCo's asset cache. The drift is measured between the first
reading after ``--warmup`` resets (100: the memos fill, the libraries load, and the first custom
objects' convex decompositions raise the C allocator's high-water mark) and the last; both RSS
and descriptors must stay within ``--tolerance`` (10 %). After the last ``close()`` no temp
folder may remain. ``--malloc-trim`` returns the C heap's free pages before each reading, so
that RSS shows the memory still in use rather than the allocator's high-water mark.

Usage: ``MUJOCO_GL=egl python benchmarks/soak.py [--resets 500] [--every 50] [--malloc-trim]``.
Writes ``benchmarks/results/soak.md`` (``soak_malloc_trim.md`` with ``--malloc-trim``); exits
with status 1 if a bound is broken.
"""

from __future__ import annotations

import argparse
import ctypes
import gc
import os
import platform
import shutil
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")
# benchmarks/correspondence.py would shadow the correspondence package: drop the script dir.
sys.path[:] = [p for p in sys.path if Path(p or ".").resolve() != Path(__file__).parent.resolve()]

import gymnasium as gym  # noqa: E402
import mujoco  # noqa: E402
import numpy as np  # noqa: E402

import fmgrasp_env  # noqa: E402

RESULTS = Path(__file__).parent / "results"


def rss_mb() -> float:
    """Resident set size of this process, MB."""
    with open("/proc/self/statm", encoding="ascii") as fh:
        return int(fh.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 2**20


def _malloc_trim() -> None:
    """Hand the C heap's free pages back to the system (glibc), so RSS shows what is live."""
    try:
        ctypes.CDLL("libc.so.6").malloc_trim(0)
    except (OSError, AttributeError):
        pass


def open_fds() -> int:
    return len(os.listdir("/proc/self/fd"))


def write_custom_meshes(folder: Path) -> tuple[Path, Path, Path]:
    """Pliers C0 (source) and C1 (target) as OBJ, and the ground truth (same vertex ids)."""
    c0, c1 = (fmgrasp_env.load_object("pliers", k).mesh for k in (0, 1))
    c0.save(folder / "pliers_c0.obj")
    c1.save(folder / "pliers_c1.obj")
    np.savetxt(folder / "pliers_c1_to_c0.txt", np.arange(c1.n_vertices), fmt="%d")
    return folder / "pliers_c0.obj", folder / "pliers_c1.obj", folder / "pliers_c1_to_c0.txt"


class Soak:
    """The two environments, the reset counter and the readings."""

    def __init__(self, meshes: tuple[Path, Path, Path], temp: Path, trim: bool) -> None:
        self.meshes = meshes
        self.trim = trim
        self.temp = temp
        self.cable = gym.make("FMGrasp-Cable-v1", perception="true")
        self.cable.action_space.seed(0)
        self.custom: gym.Env | None = None
        self._custom_block = -1
        self.n = 0
        self.custom_envs = 0
        self.failures: dict[str, int] = {}

    def _new_custom(self) -> gym.Env:
        if self.custom is not None:
            self.custom.close()
            self.custom = None  # gone before the next one is made, as a user's loop would do
        source, target, gt = self.meshes
        env = gym.make(
            "FMGrasp-v1",
            object=None,
            source_mesh=source,
            target_mesh=target,
            target_to_source=gt,
            perception="true",
        )
        env.action_space.seed(self.custom_envs)
        self.custom_envs += 1
        return env

    def reset_and_step(self, every: int) -> None:
        """One reset (cable with a sampled magnitude, or the custom object) and one step."""
        if self.n % 2 == 0:
            env = self.cable
            m = 0.1 + 0.8 * ((self.n // 2) % 9) / 8
            env.reset(seed=self.n, options={"magnitude": m})
        else:
            if self.n // every != self._custom_block:  # a new custom env every ``every`` resets
                self.custom = self._new_custom()
                self._custom_block = self.n // every
            env = self.custom
            env.reset(seed=self.n)
        _, _, _, _, info = env.step(env.action_space.sample())
        kind = info["failure"].split(":")[0] or "passed"
        self.failures[kind] = self.failures.get(kind, 0) + 1
        self.n += 1

    def reading(self, t0: float) -> dict[str, float]:
        gc.collect()
        if self.trim:
            _malloc_trim()
        return {
            "resets": self.n,
            "rss": rss_mb(),
            "fds": open_fds(),
            "temp": sum(1 for p in self.temp.iterdir() if p.name.startswith("fmgrasp_")),
            "cache": mujoco.mj_getCacheSize(mujoco.mj_getCache()) / 2**20,
            "time": time.perf_counter() - t0,
        }

    def close(self) -> None:
        self.cable.close()
        if self.custom is not None:
            self.custom.close()


def _drift(a: float, b: float) -> float:
    return 100.0 * (b - a) / a


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--resets", type=int, default=500)
    ap.add_argument("--every", type=int, default=50, help="readings and custom-env lifetime")
    ap.add_argument("--warmup", type=int, default=100, help="resets before the drift baseline")
    ap.add_argument("--tolerance", type=float, default=10.0, help="allowed drift, %%")
    ap.add_argument(
        "--malloc-trim",
        action="store_true",
        help="return the C heap's free pages to the system before each reading (diagnosis: "
        "then RSS shows live memory, not the allocator's high-water mark)",
    )
    args = ap.parse_args()
    if args.resets < args.warmup + args.every:
        ap.error("--resets must cover the warm-up and one more reading")

    work = Path(tempfile.mkdtemp(prefix="soak_"))
    temp = work / "tmp"
    temp.mkdir()
    meshes = write_custom_meshes(work)
    tempfile.tempdir = str(temp)  # the environments' folders go here, to be counted
    soak = Soak(meshes, temp, args.malloc_trim)
    t0 = time.perf_counter()
    readings = [soak.reading(t0)]
    print(
        "| resets | RSS (MB) | open fds | env temp folders | MuJoCo asset cache (MB) | time (s) |"
    )
    print("|---|---|---|---|---|---|")
    rows = []
    while soak.n < args.resets:
        soak.reset_and_step(args.every)
        if soak.n % args.every == 0:
            readings.append(soak.reading(t0))
            r = readings[-1]
            rows.append(
                f"| {r['resets']} | {r['rss']:.1f} | {r['fds']} | {r['temp']} | "
                f"{r['cache']:.1f} | {r['time']:.0f} |"
            )
            print(rows[-1], flush=True)
    soak.close()
    left = sorted(p.name for p in temp.iterdir())
    fds_closed = open_fds()
    shutil.rmtree(work, ignore_errors=True)

    first = next(r for r in readings if r["resets"] >= args.warmup)
    last = readings[-1]
    rss_drift = _drift(first["rss"], last["rss"])
    fd_drift = _drift(first["fds"], last["fds"])
    ok = abs(rss_drift) <= args.tolerance and abs(fd_drift) <= args.tolerance and not left
    verdict = "PASS" if ok else "FAIL"
    out = [
        "# Soak benchmark",
        "",
        f"`benchmarks/soak.py --resets {args.resets} --every {args.every} --warmup "
        f"{args.warmup}{' --malloc-trim' if args.malloc_trim else ''}` on "
        f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores (shared with "
        f"other jobs while measured), MuJoCo {mujoco.__version__}, gymnasium {gym.__version__}.",
        "",
        f"{args.resets} resets in one process, each followed by one step with a random action: "
        'even resets sample a new cable configuration (`options={"magnitude": m}`, m cycling '
        "0.1-0.9, hulls written to disk), odd resets reset a custom-object environment (pliers "
        f"C0 -> C1 as OBJ files, with ground truth) that is closed and made anew every "
        f'{args.every} resets ({soak.custom_envs} in all). `perception="true"`.',
        "",
        "| resets | RSS (MB) | open fds | env temp folders | MuJoCo asset cache (MB) | time (s) |",
        "|---|---|---|---|---|---|",
        f"| 0 | {readings[0]['rss']:.1f} | {readings[0]['fds']} | {readings[0]['temp']} | "
        f"{readings[0]['cache']:.1f} | 0 |",
        *rows,
        "",
        "RSS after returning the C heap's free pages to the system (`malloc_trim`) before "
        "each reading: the memory in use."
        if args.malloc_trim
        else "RSS as the system sees it (in use plus what the C allocator keeps).",
        "",
        f"Drift from {first['resets']} resets (the first reading after warm-up) to "
        f"{last['resets']}: RSS {rss_drift:+.1f} %, open file descriptors {fd_drift:+.1f} % "
        f"(bound ±{args.tolerance:g} %). After `close()`: {len(left)} temp folders left, "
        f"{fds_closed} open fds. **{verdict}**.",
        "",
        "Step outcomes (failure stage of the random actions): "
        + ", ".join(f"{k} {v}" for k, v in sorted(soak.failures.items()))
        + ".",
        "",
        "What is bounded, and where: the sampled configurations (an LRU of "
        "`SAMPLED_CACHE_SIZE`, whose evicted entries delete their hull folders), the custom "
        "object's grasp models (an LRU per object) and hull files (removed by `close()`), the "
        "perception memo (an LRU), and MuJoCo's process-wide asset cache, which keeps every "
        "compiled file (about 4.4 MB per sampled cable configuration, up to 500 MB) and is "
        "cleared when the environment deletes files. Before these bounds, every magnitude reset "
        "kept about 5 MB more (that cache) and every sampled configuration and custom object "
        "left its temp folder behind after `close()`.",
        "",
    ]
    RESULTS.mkdir(parents=True, exist_ok=True)
    path = RESULTS / ("soak_malloc_trim.md" if args.malloc_trim else "soak.md")
    path.write_text("\n".join(out) + "\n")
    print("\n".join(out[-9:]))
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
