"""The Gymnasium environment: one episode = one grasp-transfer trial on a deformed object.

``reset`` places the target configuration at a seeded pose on the table, captures it with the
wrist camera and returns the stitched cloud; the task (grasp model on the rest configuration C0,
perceived target surface) is in ``info["task"]`` and ``env.unwrapped.task``. ``step(action)``
executes the grasp on the real actuators with the lift / rotate / shake protocol and ends the
episode.

Action: ``(8,)`` float64 — tool position (3, m, world frame), orientation quaternion (4, w x y z,
normalised here), jaw opening before closing (1, m). Any action in the space is scored; an
unreachable, colliding or degenerate grasp is a failed trial with the reason in ``info``.

Reward: ``w_lift·lift + w_rotate·rotation + w_shake·shake + w_part·part`` (defaults 1 each, so
the number of tests passed, 0-4); the test names are :data:`TESTS`, and ``info["is_success"]``
says whether all of them passed.

Bad input is refused where it enters (constructor arguments, ``reset`` options, custom mesh
files) with an :class:`~fmgrasp_env.errors.FMGraspError` naming the valid choices; after that,
``step`` does not raise: solver and physics failures are scored (:mod:`~fmgrasp_env.envs.failures`).
Temporary hull files live in one folder per environment that ``close()`` removes.

The environment composes parts defined elsewhere in this package: the trial protocol
(:mod:`~fmgrasp_env.envs.protocol`), the IK check (:mod:`~fmgrasp_env.envs.reachability`),
custom objects (:mod:`~fmgrasp_env.envs.custom_object`), the task handed to policies
(:mod:`~fmgrasp_env.envs.task`); trial videos are a wrapper (:mod:`~fmgrasp_env.envs.wrappers`).
"""

from __future__ import annotations

import functools
import operator
import os
import shutil
import time
from dataclasses import replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from scipy.spatial import cKDTree

from correspondence import Mesh
from fmgrasp_env.assets import dataset
from fmgrasp_env.caching import LRUCache, array_digest
from fmgrasp_env.envs.arguments import (
    config_index,
    positive_int,
    reset_target,
    reward_weights,
)
from fmgrasp_env.envs.custom_object import CustomObject
from fmgrasp_env.envs.failures import describe, physics_failure, trial_errors
from fmgrasp_env.envs.reachability import grasp_reachable
from fmgrasp_env.envs.rendering import DEFAULT_CAMERA, RENDER_MODES, EnvRenderer, check_view
from fmgrasp_env.envs.scratch import ScratchDir, forget_compiled_files
from fmgrasp_env.envs.source_model import region_point, surface_grasp_model
from fmgrasp_env.envs.task import GraspTask
from fmgrasp_env.errors import FMGraspError, UnknownObjectError
from fmgrasp_env.frames import transform_points
from fmgrasp_env.grasping.grasp_model import GraspModel
from fmgrasp_env.perception.cloud import sample_surface
from fmgrasp_env.perception.model_scan import SOURCE_MODES, SourceSurface, source_surface
from fmgrasp_env.sim.gripper import PG70

if TYPE_CHECKING:
    from fmgrasp_env.envs.protocol import TrialResult

__all__ = [
    "DEFAULT_CONFIG",
    "DEFAULT_OBJECT",
    "PERCEPTION_MODES",
    "SOURCE_POSITION",
    "TESTS",
    "FMGraspEnv",
]

#: Target of ``gym.make("FMGrasp-v1")``: family and configuration (1..4; 0 is the source C0).
DEFAULT_OBJECT = "teddy"
DEFAULT_CONFIG = 1
#: Where the rest configuration C0 stood when its grasps were planned (world frame), m.
SOURCE_POSITION = (0.55, 0.0, 0.0)
#: ``perception=`` choices: wrist views → Poisson mesh, or the true target surface.
PERCEPTION_MODES = ("reconstruct", "true")
#: The trial's tests in the order the protocol runs them: the ``info`` keys of the results,
#: the reward terms and the order of ``weights``.
TESTS = ("lift", "rotation", "shake", "part")
#: Reward weight of each test in :data:`TESTS` (so the reward counts the tests passed).
REWARD_WEIGHTS = (1.0, 1.0, 1.0, 1.0)
#: k-means clusters of the source segmentation (the paper's N_C).
N_REGIONS = 7
#: Points in each observation.
N_POINTS = 2048
#: With ``perception="true"``, at least this many surface samples form the target cloud.
MIN_TRUE_CLOUD = 4096
#: Mass (kg) and sliding friction coefficient of a custom object.
CUSTOM_MASS = 0.2
CUSTOM_FRICTION = 0.8
#: Action bounds of the tool position, world frame, m (the jaw opening is bounded by the PG 70).
POSITION_LOW = (-1.5, -1.5, -0.5)
POSITION_HIGH = (1.5, 1.5, 1.5)
#: ``depth_noise=True``: Kinect-like wrist depth, σ = 1 mm + 2.5 mm/m² · z², 1 mm quantisation
#: (:class:`~fmgrasp_env.perception.camera.DepthNoise` fields, m, 1/m, m).
KINECT_DEPTH_NOISE = (0.001, 0.0025, 0.001)
#: Reconstructions memoised per environment (the oldest is dropped first).
PERCEPTION_CACHE_SIZE = 8
#: Sampled configurations (``reset(options={"magnitude": m})``) memoised per environment, with
#: their hull files; trials that share a seed share one (the oldest is dropped first).
SAMPLED_CACHE_SIZE = 4
#: Default size of ``render()`` frames, px (``width=`` / ``height=`` change it).
RENDER_HEIGHT = 480
RENDER_WIDTH = 640


def _source_pose() -> np.ndarray:
    """``(4, 4)`` pose of the source C0 while its grasps are planned, world frame, m."""
    T = np.eye(4)
    T[:3, 3] = SOURCE_POSITION
    return T


@functools.lru_cache(maxsize=32)
def _dataset_grasp_model(
    family: str, region: str | int, n_regions: int, seed: int, source: str, noise: Any
) -> tuple[GraspModel, SourceSurface]:
    """The source surface of C0 (its scan or its exact mesh), segmented, the region selected
    and its grasps planned (cached per process); part labels reach a scan by nearest vertices."""
    obj = dataset.load_object(family, 0)
    surface = source_surface(obj, source, T_world_model=_source_pose(), noise=noise)
    gm = surface_grasp_model(
        surface, region, n_regions=n_regions, seed=seed, name=family, labels=obj.labels,
        part_names=obj.part_names, default_region=obj.default_region,
    )  # fmt: skip
    return gm, surface


def _sensor_noise(sensor: str, depth_noise: bool) -> Any:
    """The wrist camera's :class:`~fmgrasp_env.perception.camera.DepthNoise`: the ``sensor``
    preset, or the axial model of ``depth_noise=True``."""
    from fmgrasp_env.perception.camera import DepthNoise, sensor_model

    return DepthNoise(*KINECT_DEPTH_NOISE) if depth_noise else sensor_model(sensor)


def _quat_wxyz_to_matrix(q: np.ndarray) -> np.ndarray:
    """``(3, 3)`` rotation of the unit quaternion ``q`` = (w, x, y, z)."""
    from scipy.spatial.transform import Rotation

    w, x, y, z = q
    return Rotation.from_quat([x, y, z, w]).as_matrix()


def _remove_files(_key: tuple[str, str], obj: Any) -> None:
    """``on_evict`` of the sampled configurations: delete the entry's hull folder."""
    shutil.rmtree(Path(obj.mesh_path).parent, ignore_errors=True)
    forget_compiled_files()


def _action_failure(a: np.ndarray) -> str:
    """Why the flattened action ``a`` cannot be executed, or ``""``."""
    if a.shape != (8,) or not np.all(np.isfinite(a)):
        return "invalid action: expected 8 finite numbers"
    if np.linalg.norm(a[3:7]) < 1e-6:
        return "invalid action: zero quaternion"
    return ""


def _action_pose(a: np.ndarray) -> np.ndarray:
    """``(4, 4)`` TCP pose of a valid action (its quaternion normalised), world frame, m."""
    T = np.eye(4)
    T[:3, :3] = _quat_wxyz_to_matrix(a[3:7] / np.linalg.norm(a[3:7]))
    T[:3, 3] = a[:3]
    return T


def _initial_info() -> dict[str, Any]:
    """Step ``info`` of a trial that did not run: every test failed, nothing measured."""
    return {
        **dict.fromkeys(TESTS, False),
        "reached": False,
        "ik_feasible": False,
        "failure": "",
        # No NaN in info (Gymnasium compares step info for determinism and NaN != NaN):
        # contacts a pad did not make are zeros with ``contact_found`` False.
        "slip_translation": 0.0,
        "slip_rotation": 0.0,
        "contacts_world": np.zeros((2, 3)),
        "contact_found": np.zeros(2, dtype=bool),
        "grip_force": np.zeros(2),
        "sim_time": 0.0,
        "is_success": False,
    }


def _result_info(result: TrialResult) -> dict[str, Any]:
    """The step ``info`` entries a finished trial measured (NaN replaced by zeros)."""
    return {
        **{name: bool(getattr(result, name)) for name in TESTS},
        "reached": bool(result.reached),
        "slip_translation": float(np.nan_to_num(result.slip_translation)),
        "slip_rotation": float(np.nan_to_num(result.slip_rotation)),
        "contacts_world": np.nan_to_num(np.asarray(result.contacts_world, dtype=float)),
        "contact_found": np.isfinite(np.asarray(result.contacts_world)).all(axis=1),
        "grip_force": np.nan_to_num(np.asarray(result.grip_force, dtype=float)),
        "sim_time": float(result.sim_time),
    }


class FMGraspEnv(gym.Env):
    """Grasp transfer onto a deformed object, scored in MuJoCo physics.

    Args:
        object: dataset family (``cable``, ``teddy``, ``pipe``, ``pliers``) — or ``None`` with
            ``source_mesh`` / ``target_mesh`` files for a custom object.
        config: target configuration 1..4 (0 is the model itself); ``reset(options={"config"})``
            overrides it per episode.
        region: the source region: a part name (mapped to the k-means cluster that overlaps it
            most; default the family's), a cluster id, or a 3D point (the cluster nearest to
            it; in the dataset object's frame, or in a custom source mesh file's own frame). A
            cluster id keeps its meaning only within one ``source`` mode: the scan and the
            exact mesh are segmented separately.
        n_regions: k-means clusters (the paper: 7, :data:`N_REGIONS`).
        perception: ``"reconstruct"`` (wrist views → Poisson mesh, the paper's pipeline) or
            ``"true"`` (the true target surface, for fast experiments).
        source: the surface the grasp model is built on: ``"reconstruct"`` (the paper's: the
            model object C0 scanned once with the same wrist views and reconstruction, at a
            fixed seeded placement, stored on disk; :mod:`~fmgrasp_env.perception.model_scan`)
            or ``"model"`` (the exact C0 mesh). Part names reach a scan from the true C0 by
            nearest vertices; the part test and the oracle's ground truth stay on the true
            object.
        n_points: size of the observed cloud.
        render_mode: ``rgb_array``, ``depth_array`` or ``human``.
        width, height: size of ``render()`` frames, px (at most the scene's 1280 x 960
            framebuffer).
        camera_name: the camera ``render()`` looks through: ``scene_camera`` (the workcell
            from the front right) or ``pg70_wrist_camera``.
        source_mesh, target_mesh: custom object files; ``target_to_source``: optional
            ground-truth file (one source index per target vertex, per line);
            ``source_labels``: optional part-label file of the source (JSON, see
            :func:`~fmgrasp_env.envs.custom_object.read_part_labels`), so that ``region`` can
            name a part.
        mass, friction: of a custom object (kg, coefficient).
        weights: reward weights for (lift, rotate, shake, part), see :data:`TESTS`.
        video_path: if set, the next ``step`` records its whole trial to this MP4.
        depth_noise: wrist-depth noise on (:data:`KINECT_DEPTH_NOISE`, axial noise only) for
            ``perception="reconstruct"``; kept as the alias of that model.
        sensor: the wrist camera's depth errors, a preset of
            :data:`~fmgrasp_env.perception.camera.SENSORS` (``ideal``, ``kinect``, ``d435``:
            axial and lateral noise, missing pixels at grazing incidence and depth edges,
            flying pixels), for the targets and the scanned source alike.

    ``reset(options=...)`` accepts ``config`` (1..4) or ``magnitude`` (a new configuration drawn
    by :func:`fmgrasp_env.assets.dataset.sample_configuration` with that deformation magnitude).

    Raises:
        InvalidParameterError: a non-integral ``config``, a non-positive ``n_points`` or
            ``n_regions``, bad ``weights``, render size or camera; see also :class:`CustomObject
            <fmgrasp_env.envs.custom_object.CustomObject>` for custom meshes.
        UnknownObjectError: an unknown object, configuration, perception or render mode.
    """

    metadata = {  # noqa: RUF012  (Gymnasium declares it as a class attribute)
        "render_modes": list(RENDER_MODES),
        "render_fps": 30,
    }

    def __init__(
        self,
        object: str | None = DEFAULT_OBJECT,
        config: int = DEFAULT_CONFIG,
        *,
        region: str | int | None = None,
        n_regions: int = N_REGIONS,
        perception: str = "reconstruct",
        source: str = "reconstruct",
        n_points: int = N_POINTS,
        render_mode: str | None = None,
        width: int = RENDER_WIDTH,
        height: int = RENDER_HEIGHT,
        camera_name: str = DEFAULT_CAMERA,
        source_mesh: str | os.PathLike[str] | None = None,
        target_mesh: str | os.PathLike[str] | None = None,
        target_to_source: str | os.PathLike[str] | None = None,
        source_labels: str | os.PathLike[str] | None = None,
        mass: float = CUSTOM_MASS,
        friction: float = CUSTOM_FRICTION,
        weights: tuple[float, float, float, float] = REWARD_WEIGHTS,
        video_path: str | os.PathLike[str] | None = None,
        depth_noise: bool = False,
        sensor: str = "ideal",
    ) -> None:
        if perception not in PERCEPTION_MODES:
            raise UnknownObjectError(
                f"unknown perception {perception!r}; valid: {', '.join(PERCEPTION_MODES)}"
            )
        if source not in SOURCE_MODES:
            raise UnknownObjectError(f"unknown source {source!r}; valid: {', '.join(SOURCE_MODES)}")
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise UnknownObjectError(
                f"unknown render_mode {render_mode!r}; valid: {', '.join(self.metadata['render_modes'])}"
            )
        self.custom = object is None
        self.config = config_index(config, self.custom)
        self.n_regions = positive_int("n_regions", n_regions)
        self.n_points = positive_int("n_points", n_points)
        self.weights = reward_weights(weights, TESTS)
        self.render_width, self.render_height, self.camera_name = check_view(
            width, height, camera_name
        )
        if self.custom:
            if source_mesh is None or target_mesh is None:
                raise UnknownObjectError("a custom object needs source_mesh and target_mesh files")
            self._custom = CustomObject(
                source_mesh, target_mesh, target_to_source, mass, friction, source_labels
            )
            self.family = "custom"
        else:
            if source_labels is not None:
                raise UnknownObjectError("source_labels is for custom objects (object=None)")
            dataset.family(str(object))  # validates the name
            self.family = str(object)
        self.region = region
        self.perception = perception
        self.source = source
        self.render_mode = render_mode
        self._view = (
            EnvRenderer(render_mode, self.render_width, self.render_height, self.camera_name)
            if render_mode is not None
            else None
        )
        self.video_path = video_path
        self.depth_noise = bool(depth_noise)
        if self.depth_noise and sensor != "ideal":
            raise UnknownObjectError(
                f"depth_noise=True is the axial noise model; it cannot be combined with "
                f"sensor={sensor!r} (use one of them)"
            )
        self.sensor = sensor
        self._noise = _sensor_noise(sensor, self.depth_noise)
        # Same seed, same scene, same views: perception results are memoised per (target, seed)
        # so that comparing policies on one trial pays for the capture once.
        self._perception_cache = LRUCache(PERCEPTION_CACHE_SIZE)
        #: Hull files of sampled configurations, removed by ``close()``.
        self._files = ScratchDir(f"fmgrasp_{self.family}_")
        self._sampled = LRUCache(SAMPLED_CACHE_SIZE, on_evict=_remove_files)
        self._n_sampled = 0
        self.observation_space = spaces.Dict(
            {
                "points": spaces.Box(-np.inf, np.inf, (n_points, 3), np.float32),
                "normals": spaces.Box(-1.0, 1.0, (n_points, 3), np.float32),
            }
        )
        lo = np.array([*POSITION_LOW, -1, -1, -1, -1, 0.0])
        hi = np.array([*POSITION_HIGH, 1, 1, 1, 1, PG70.max_opening])
        self.action_space = spaces.Box(lo, hi, dtype=np.float64)
        self.task: GraspTask | None = None
        self._scene: Any = None
        self._robot: Any = None
        self._target: Any = None
        self._target_region: np.ndarray = np.zeros(0, dtype=np.int64)
        self._surface: SourceSurface | None = None
        #: Wall-clock seconds of the last reset / step by stage (planning, perception, trial).
        self.timings: dict[str, float] = {}

    # -- set-up -----------------------------------------------------------------------------------
    def _grasp_model(self) -> tuple[GraspModel, SourceSurface]:
        """The grasp model and the source surface it was planned on."""
        noise = self._noise
        if self.custom:
            return self._custom.grasp_model(
                self.region, self.n_regions, T_world_source=_source_pose(),
                source=self.source, noise=noise,
            )  # fmt: skip
        fam = dataset.family(self.family)
        region = fam.default_region if self.region is None else self.region
        if isinstance(region, np.ndarray | list | tuple):
            region = tuple(float(x) for x in region_point(region))
        return _dataset_grasp_model(self.family, region, self.n_regions, 0, self.source, noise)

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        """Place the target at a seeded pose, perceive it and hand out the task.

        Args:
            seed: seeds ``self.np_random`` (placement, perception, observation sampling).
            options: ``config`` (1..4) or ``magnitude`` (a newly sampled configuration);
                other keys are refused
                (:data:`~fmgrasp_env.envs.arguments.RESET_OPTIONS`).

        Returns:
            The observed cloud (``points``, ``normals``: ``(n_points, 3)``, world frame, m) and
            ``info`` with ``task`` (:class:`~fmgrasp_env.envs.task.GraspTask`), ``config`` (-1
            when sampled) and ``T_world_object`` (``(4, 4)`` true object pose).
        """
        config, magnitude = reset_target(options, self.config, self.custom)
        super().reset(seed=seed)
        from fmgrasp_env.sim.robot import Robot
        from fmgrasp_env.sim.scene import build_scene

        t0 = time.perf_counter()
        gm, self._surface = self._grasp_model()
        t_plan = time.perf_counter() - t0
        config, target = self._load_target(config, magnitude)
        self._target = target
        key = (config, None if magnitude is None else float(magnitude), seed, repr(self._noise))
        self._scene = build_scene(target, rng=self.np_random)
        self._robot = Robot(self._scene)
        if self._view is not None:
            self._view.new_scene()
        T_world_object = self._scene.T_world_object()
        true_world = transform_points(T_world_object, target.mesh.vertices)
        t1 = time.perf_counter()
        mesh, cloud, normals = self._perceive(target, true_world, key, seed)
        t_perc = time.perf_counter() - t1
        gt = self._ground_truth(self._surface, mesh, true_world)
        # The part test is scored on the true object: the true source vertices of the region
        # (through the surface's links), carried to the target by the ground truth (identity
        # on dataset vertex ids).
        true_region = self._surface.true_region(gm.region_vertex_ids)
        self._target_region = (
            true_region if not self.custom else self._custom.target_region(true_region)
        )
        self.task = GraspTask(
            family=self.family,
            config=config if not self.custom else -1,
            grasp_model=gm,
            target_mesh=mesh,
            target_cloud=cloud,
            target_normals=normals,
            table_height=0.0,
            ground_truth_source_to_target=gt,
            timings={"planning": t_plan, "perception": t_perc},
        )
        self.timings = dict(self.task.timings)
        obs = self._observation(cloud, normals)
        info = {"task": self.task, "config": config, "T_world_object": T_world_object}
        return obs, info

    def _load_target(self, config: int, magnitude: float | None) -> tuple[int, Any]:
        """The episode's target object and its configuration index (-1 when sampled)."""
        if self.custom:
            return config, self._custom.target
        if magnitude is not None:
            seed = int(self.np_random.integers(1 << 31))
            return -1, self._sampled_target(magnitude, seed)
        return config, dataset.load_object(self.family, config)

    def _perceive(
        self, target: Any, true_world: np.ndarray, key: tuple, seed: int | None
    ) -> tuple[Mesh, np.ndarray, np.ndarray]:
        """The perceived target surface and the stitched cloud with its normals (world, m).

        ``perception="reconstruct"`` captures the wrist views and reconstructs a mesh (memoised
        by ``key`` when ``seed`` is given); ``"true"`` samples the true surface ``true_world``
        (``(n, 3)``, the target's vertices at its placed pose).
        """
        perception_seed = int(self.np_random.integers(1 << 31))
        digest = array_digest(*key)
        if self.perception == "reconstruct" and seed is not None:
            cached = self._perception_cache.peek("perception", digest)
            if cached is not None:
                return cached
        if self.perception == "reconstruct":
            from fmgrasp_env.perception.capture import capture_and_reconstruct
            from fmgrasp_env.perception.views import CaptureParams

            rec = capture_and_reconstruct(
                self._scene,
                robot=self._robot,
                seed=perception_seed,
                capture=CaptureParams(noise=self._noise),
            )
            if seed is not None:
                self._perception_cache.put("perception", digest, (rec.mesh, rec.cloud, rec.normals))
            return rec.mesh, rec.cloud, rec.normals
        mesh = target.mesh.copy_with(true_world, name=f"{self.family}_target")
        cloud, normals = sample_surface(
            mesh.vertices, mesh.faces, max(self.n_points, MIN_TRUE_CLOUD), self.np_random
        )
        return mesh, cloud, normals

    def _sampled_target(self, magnitude: float, seed: int) -> Any:
        """The configuration of magnitude ``magnitude`` drawn with ``seed``, its hulls on disk."""
        key = array_digest(magnitude, seed)
        cached = self._sampled.peek("sampled", key)
        if cached is not None and Path(cached.mesh_path).is_file():
            return cached
        # A new folder name each time: MuJoCo's asset cache is keyed by path and mtime.
        self._n_sampled += 1
        hull_dir = self._files.subdir(f"sampled_{self._n_sampled:05d}")
        obj = dataset.sample_configuration(self.family, magnitude, seed, hull_dir=hull_dir)
        mesh_path = hull_dir / "surface.obj"
        obj.mesh.save(mesh_path)
        return self._sampled.put("sampled", key, replace(obj, mesh_path=mesh_path))

    def _ground_truth(
        self, surface: SourceSurface, mesh: Mesh, true_world: np.ndarray
    ) -> np.ndarray | None:
        """``(n_source,)`` for each vertex of the source surface the perceived target vertex at
        its material point: through the true source vertex nearest to it, then the true target
        vertex of that (identity for the dataset), then the nearest perceived vertex."""
        if self.custom:
            idx = self._custom.source_to_true_target()
            if idx is None:
                return None
            idx = idx[surface.to_true]
        else:
            idx = surface.to_true
        return cKDTree(mesh.vertices).query(true_world[idx])[1].astype(np.int64)

    def _observation(self, cloud: np.ndarray, normals: np.ndarray) -> dict[str, np.ndarray]:
        n = len(cloud)
        if n == 0:
            pts = np.zeros((self.n_points, 3))
            nrm = np.zeros((self.n_points, 3))
        else:
            idx = self.np_random.choice(n, self.n_points, replace=n < self.n_points)
            pts, nrm = cloud[idx], normals[idx]
        return {
            "points": pts.astype(np.float32),
            "normals": np.clip(nrm, -1, 1).astype(np.float32),
        }

    # -- IK check for policies ---------------------------------------------------------------------
    def reachable(self, T_world_tool: np.ndarray) -> bool:
        """The IK check (the paper's feasibility test) of a ``(4, 4)`` TCP pose (world, m).

        See :func:`~fmgrasp_env.envs.reachability.grasp_reachable`.
        """
        if self._robot is None:
            raise FMGraspError("call reset() before reachable()")
        return grasp_reachable(self._robot, T_world_tool)

    # -- step ---------------------------------------------------------------------------------------
    def step(self, action: np.ndarray) -> tuple[dict[str, np.ndarray], float, bool, bool, dict]:
        """Execute the grasp ``action`` in a whole trial; the episode then terminates.

        Args:
            action: ``(8,)`` tool position (m, world), quaternion (w x y z), jaw opening (m).

        Returns:
            A new sample of the observed cloud, the reward (weighted count of the passed
            :data:`TESTS`), ``terminated=True``, ``truncated=False`` and ``info`` (the test
            results, ``is_success`` (all passed), ``reached``, ``ik_feasible``, ``failure``,
            slip (m, rad), contacts (world, m), grip forces (N) and ``sim_time`` (s)).

        Solver and physics failures (:mod:`~fmgrasp_env.envs.failures`) are scored as a failed
        trial with the reason in ``info["failure"]``; nothing raises after ``reset``.
        """
        if self._scene is None or self.task is None:
            raise FMGraspError("call reset() before step()")
        a = np.asarray(action, dtype=float).reshape(-1)
        info = _initial_info()
        # Wall-clock figures live in ``self.timings``, not in ``info``: Gymnasium requires the
        # same seed and action to give identical step info.
        self.timings = dict(self.task.timings)
        failure = _action_failure(a)
        if not failure:
            failure = self._execute(a, info)
        info["failure"] = failure
        info["is_success"] = all(info[name] for name in TESTS)
        reward = self._reward(info)
        obs = self._observation(self.task.target_cloud, self.task.target_normals)
        if self.render_mode == "human":
            self.render()
        return obs, reward, True, False, info

    def _execute(self, a: np.ndarray, info: dict[str, Any]) -> str:
        """Run the trial of a valid action; fill ``info`` and ``self.timings``; the failure.

        A trial whose simulation went unstable fails every test, with the physics as reason.
        """
        T = _action_pose(a)
        opening = float(np.clip(a[7], 0.0, PG70.max_opening))
        t0 = time.perf_counter()
        try:
            info["ik_feasible"] = self.reachable(T)
        except trial_errors() as exc:
            self.timings["trial"] = time.perf_counter() - t0
            return f"ik: {describe(exc)}"
        result, failure = self._run_trial(T, opening)
        self.timings["trial"] = time.perf_counter() - t0
        if result is not None:
            failure = result.failure
            info.update(_result_info(result))
            self.timings["trial_physics"] = float(result.wall_time)
        unstable = physics_failure(self._scene)
        if unstable:
            info.update(dict.fromkeys(TESTS, False))
            failure = unstable
        return failure

    def _run_trial(self, T: np.ndarray, opening: float) -> tuple[TrialResult | None, str]:
        """:func:`~fmgrasp_env.envs.protocol.run_trial` on the episode's scene, recording a
        video when ``video_path`` is set; a raised error of :func:`~fmgrasp_env.envs.failures.
        trial_errors` (IK, MuJoCo, the package's own) becomes the failure."""
        from fmgrasp_env.envs.protocol import run_trial

        recorder = None
        try:
            if self.video_path is not None:
                from fmgrasp_env.sim.render import VideoRecorder

                Path(self.video_path).parent.mkdir(parents=True, exist_ok=True)
                recorder = VideoRecorder(self._scene, Path(self.video_path))
            result = run_trial(
                self._scene,
                T,
                opening,
                robot=self._robot,
                region_vertices=self._target_region,
                vertices=self._target.mesh.vertices,
                recorder=recorder,
            )
        except trial_errors() as exc:
            return None, describe(exc)
        finally:
            if recorder is not None:
                recorder.close()
        return result, ""

    def _reward(self, info: dict[str, Any]) -> float:
        """``Σ weights[i] · info[TESTS[i]]``, summed in the order of :data:`TESTS`."""
        terms = [self.weights[i] * info[name] for i, name in enumerate(TESTS)]
        return float(functools.reduce(operator.add, terms))

    # -- rendering ----------------------------------------------------------------------------------
    def render(self) -> np.ndarray | None:
        """A frame of the current scene through ``camera_name`` (``(height, width, 3)`` uint8
        for ``rgb_array``, ``(height, width)`` float32 m for ``depth_array``), or None."""
        if self._view is None or self._scene is None:
            return None
        return self._view.render(self._scene)

    def close(self) -> None:
        """Free the renderer, the memoised targets and every temporary file of this environment.

        The environment can be reset again afterwards (the files are then written anew).
        """
        if self._view is not None:
            self._view.close()
        self._sampled.clear()
        self._perception_cache.clear()
        self._files.close()
        if self.custom:
            self._custom.close()
        self._scene = self._robot = self._target = None
        self.task = None
