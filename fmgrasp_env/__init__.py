"""fmgrasp_env: grasp transfer onto deformed objects, a MuJoCo / Gymnasium benchmark suite.

Importing the package is cheap: MuJoCo, open3d and the simulator load only when a feature that
needs them is used.
"""

from fmgrasp_env.assets.dataset import (
    CONFIGS,
    FAMILIES,
    ObjectConfig,
    load_object,
    sample_configuration,
)
from fmgrasp_env.errors import (
    DatasetError,
    EmptyRegionError,
    FMGraspError,
    InvalidParameterError,
    ModelNotFoundError,
    PerceptionError,
    PlannerError,
    PolicyConstructionError,
    PolicyError,
    PolicyImportError,
    PolicyNotFoundError,
    PolicyTypeError,
    RegionError,
    SceneError,
    UnknownObjectError,
    UnreachableGraspError,
)
from fmgrasp_env.paths import model_path, models_dir
from fmgrasp_env.sim.gripper import PG70, GripperGeometry

__version__ = "0.1.0"

#: Registered environment ids (``gym.make(id)`` after ``import fmgrasp_env``).
ENV_IDS = (
    "FMGrasp-v1",
    "FMGrasp-Cable-v1",
    "FMGrasp-Teddy-v1",
    "FMGrasp-Pipe-v1",
    "FMGrasp-Pliers-v1",
)


def _register_envs() -> None:
    from gymnasium.envs.registration import register, registry

    entry = "fmgrasp_env.envs.grasp_env:FMGraspEnv"  # a string: nothing heavy loads until gym.make
    for env_id in ENV_IDS:
        if env_id in registry:
            continue
        # "FMGrasp-vN" is the default object; "FMGrasp-<Family>-vN" fixes the family.
        parts = env_id.split("-")
        kwargs = {} if len(parts) == 2 else {"object": parts[1].lower()}
        # One step is a whole trial: gym.make wraps a TimeLimit of 1 step (spec.max_episode_steps
        # tells agents the horizon), which also reports truncated=True beside terminated=True.
        register(id=env_id, entry_point=entry, kwargs=kwargs, max_episode_steps=1)


_register_envs()

__all__ = [
    "CONFIGS",
    "ENV_IDS",
    "FAMILIES",
    "PG70",
    "DatasetError",
    "EmptyRegionError",
    "FMGraspError",
    "GripperGeometry",
    "InvalidParameterError",
    "ModelNotFoundError",
    "ObjectConfig",
    "PerceptionError",
    "PlannerError",
    "PolicyConstructionError",
    "PolicyError",
    "PolicyImportError",
    "PolicyNotFoundError",
    "PolicyTypeError",
    "RegionError",
    "SceneError",
    "UnknownObjectError",
    "UnreachableGraspError",
    "__version__",
    "load_object",
    "model_path",
    "models_dir",
    "sample_configuration",
]
