"""Quickstart: one functional-map grasp transfer on the teddy bear, scored in MuJoCo.

    python examples/quickstart.py [--fast]

``--fast`` uses the true target surface instead of the wrist-camera reconstruction.
"""

import argparse

import gymnasium as gym

import fmgrasp_env  # noqa: F401  (registers the environments)
from fmgrasp_env.transfer.policies import FunctionalMapPolicy

parser = argparse.ArgumentParser()
parser.add_argument("--fast", action="store_true")
parser.add_argument("--config", type=int, default=2)
args = parser.parse_args()

env = gym.make(
    "FMGrasp-v1",
    object="teddy",
    config=args.config,
    perception="true" if args.fast else "reconstruct",
)
obs, info = env.reset(seed=0)
task = info["task"]  # grasp model on C0 + the perceived target
print(f"observed {obs['points'].shape[0]} points; {len(task.grasp_model)} source grasps")

policy = FunctionalMapPolicy()
grasp = policy.plan(task, env.unwrapped.reachable)
_, reward, _, _, info = env.step(grasp.to_action())

print(
    f"lift {info['lift']}  rotate {info['rotation']}  shake {info['shake']}  part {info['part']}"
    f"  reward {reward:.0f}/4  {info['failure']}"
)
env.close()
