"""Plug in your own transfer policy and evaluate it beside FM.

    python examples/custom_policy.py [--fast]

The policy below transfers the best source grasp by the rigid motion of the whole object's
centroid frame (principal axes): a naive baseline, written in under 30 lines.

The benchmark's runner scores it by its import path, ``module:class`` (from this folder, or with
it on PYTHONPATH; from the repository's root the path is ``examples.custom_policy:CentroidPolicy``):

    fmgrasp evaluate --policies custom_policy:CentroidPolicy fm oracle --objects pliers --configs 1

An installed package can give it a name instead, in its ``pyproject.toml``::

    [project.entry-points."fmgrasp.policies"]
    centroid = "mypkg.custom_policy:CentroidPolicy"
"""

import argparse

import gymnasium as gym
import numpy as np

import fmgrasp_env  # noqa: F401
from fmgrasp_env.transfer.policies import FunctionalMapPolicy, Grasp
from fmgrasp_env.transfer.rigid import kabsch


class CentroidPolicy:
    """Align source and target by centroid and principal axes; move the top grasp with them."""

    name = "centroid"

    def plan(self, task, reachable):
        src = task.source_mesh_world.vertices
        tgt = task.target_mesh.vertices

        def frame(p):
            c = p.mean(axis=0)
            axes = np.linalg.svd(p - c, full_matrices=False)[2]
            return c, axes

        (cs, As), (ct, At) = frame(src), frame(tgt)
        T = kabsch(np.vstack([cs, cs + As]), np.vstack([ct, ct + At]))
        grasps = task.grasp_model.grasps
        for T_grasp, opening in zip(grasps.T_world_tool, grasps.opening, strict=True):
            if reachable(T @ T_grasp):
                return Grasp(T @ T_grasp, float(opening))
        return Grasp(T @ grasps.T_world_tool[0], float(grasps.opening[0]))


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--fast", action="store_true")
    args = parser.parse_args()

    env = gym.make(
        "FMGrasp-v1", object="pliers", config=1, perception="true" if args.fast else "reconstruct"
    )
    for policy in (CentroidPolicy(), FunctionalMapPolicy()):
        _, info = env.reset(seed=0)
        grasp = policy.plan(info["task"], env.unwrapped.reachable)
        _, reward, _, _, step = env.step(grasp.to_action())
        print(
            f"{policy.name:9s} reward {reward:.0f}/4  lift {step['lift']}  part {step['part']}  {step['failure']}"
        )
    env.close()


if __name__ == "__main__":  # importing the module (as the runner's workers do) runs nothing
    main()
