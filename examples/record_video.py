"""Record a whole trial (approach, close, lift, rotation, shake) to an MP4.

    python examples/record_video.py [--fast] [--out videos/]

One environment step is a whole trial, so the wrapper records from inside the physics loop.
"""

import argparse
from pathlib import Path

import gymnasium as gym

import fmgrasp_env  # noqa: F401
from fmgrasp_env.envs.wrappers import RecordTrialVideo
from fmgrasp_env.transfer.policies import OraclePolicy

parser = argparse.ArgumentParser()
parser.add_argument("--fast", action="store_true")
parser.add_argument("--out", default="results/videos")
args = parser.parse_args()

env = RecordTrialVideo(
    gym.make("FMGrasp-Pliers-v1", config=3, perception="true" if args.fast else "reconstruct"),
    video_folder=args.out,
)
_, info = env.reset(seed=1)
grasp = OraclePolicy().plan(info["task"], env.unwrapped.reachable)
_, reward, _, _, step = env.step(grasp.to_action())
path = Path(env.last_path)
print(f"reward {reward:.0f}/4; video {path} ({path.stat().st_size // 1024} KiB)")
env.close()
