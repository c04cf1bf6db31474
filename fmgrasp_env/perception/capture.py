"""Wrist-camera capture and surface reconstruction (the paper's data acquisition, Sec. III-A).

The wrist RGB-D camera is moved through 15 reachable viewpoints around the object
(:mod:`~fmgrasp_env.perception.views`). Depth images are back-projected to the world (= robot
base) frame with the camera's actual pose (:mod:`~fmgrasp_env.perception.camera`), stitched and
cropped to the object's outline; the table plane is removed by RANSAC, the cloud is
voxel-downsampled (:mod:`~fmgrasp_env.perception.cloud`), normals are turned toward the camera
that saw each point, the unseen bottom is filled with table points under the object's footprint
(:mod:`~fmgrasp_env.perception.footprint`), and a screened Poisson surface is trimmed of
low-density parts, closed, and decimated to 3000 vertices
(:mod:`~fmgrasp_env.perception.reconstruct`).
"""

from __future__ import annotations

import dataclasses
import time
from typing import TYPE_CHECKING, NamedTuple

import numpy as np

from correspondence.mesh import Mesh
from fmgrasp_env.errors import PerceptionError
from fmgrasp_env.perception.camera import DepthView, backproject, camera_points, pixel_rays
from fmgrasp_env.perception.cloud import crop_to_workspace
from fmgrasp_env.perception.reconstruct import ReconstructionParams, reconstruct_surface
from fmgrasp_env.perception.views import CaptureParams, capture_views, view_targets

if TYPE_CHECKING:
    from fmgrasp_env.sim.robot import Robot
    from fmgrasp_env.sim.scene import Scene

#: Voxels along each side of one block of the sparse TSDF grid, and the blocks allocated at first
#: (the grid grows as needed; a 0.6 m cable under the Kinect preset used 2700 blocks of 8³).
TSDF_BLOCK = 8
TSDF_BLOCKS = 4000
#: ``ReconstructionParams.fusion`` choices.
FUSIONS = ("auto", "points", "tsdf")

__all__ = [
    "FUSIONS",
    "PerceptionResult",
    "capture_and_reconstruct",
    "object_points",
]


class PerceptionResult(NamedTuple):
    """Reconstruction of one object and how long it took."""

    mesh: Mesh
    """Watertight reconstructed surface, world frame, about ``target_vertices`` vertices."""
    cloud: np.ndarray
    """(k, 3) stitched, cropped, table-free, downsampled cloud, world frame, m."""
    normals: np.ndarray
    """(k, 3) outward unit normals of ``cloud``."""
    views: tuple[DepthView, ...]
    """The frames used."""
    capture_time: float
    """Wall time of view planning (IK) and rendering, s."""
    reconstruction_time: float
    """Wall time of cloud processing and meshing, s."""


def capture_and_reconstruct(
    scene: Scene,
    *,
    target_world: np.ndarray | None = None,
    table_height: float | None = None,
    capture: CaptureParams = CaptureParams(),
    reconstruction: ReconstructionParams = ReconstructionParams(),
    robot: Robot | None = None,
    seed: int | None = None,
) -> PerceptionResult:
    """Capture the scene's object with the wrist camera and reconstruct its surface.

    Args:
        scene: a scene with an object (the object is not moved).
        target_world: ``(3,)`` point or ``(t, 3)`` points to look at, m; default: points spread
            along the object's collision outline (:func:`object_points`,
            :func:`~fmgrasp_env.perception.views.view_targets`), and the cloud is cropped to
            that outline grown by ``reconstruction.crop_margin``.
        table_height: table z, m; default :data:`fmgrasp_env.sim.scene.TABLE_TOP_Z`.
        capture: viewpoints and depth noise.
        reconstruction: cloud and mesh settings.
        robot: IK solver to reuse.
        seed: seeds depth noise and RANSAC; ``None`` = no depth noise, RANSAC seed 0.

    Raises:
        PerceptionError: too few reachable views, too few points, no table plane, or no closed
            surface.
    """
    from fmgrasp_env.sim.scene import TABLE_TOP_Z

    table = TABLE_TOP_Z if table_height is None else float(table_height)
    t0 = time.perf_counter()
    targets, bounds = _aim(scene, target_world, table, capture, reconstruction)
    centre = targets.mean(axis=0)
    radius = reconstruction.workspace_radius + float(
        np.linalg.norm(targets[:, :2] - centre[:2], axis=1).max()
    )
    rng = np.random.default_rng(seed) if seed is not None else None
    views = capture_views(scene, target_world=targets, params=capture, robot=robot, rng=rng)
    t1 = time.perf_counter()
    if reconstruction.fusion not in FUSIONS:
        raise PerceptionError(
            f"unknown fusion {reconstruction.fusion!r}; valid: {', '.join(FUSIONS)}"
        )
    fusion = reconstruction.fusion
    if fusion == "auto":
        fusion = "points" if capture.noise.is_ideal or rng is None else "tsdf"
    crop = _Crop(centre, table, radius, reconstruction.workspace_height, bounds)
    if fusion == "tsdf":
        points, eyes = _tsdf(
            views, capture, crop, voxel=reconstruction.voxel_size,
            truncation=reconstruction.tsdf_truncation,
        )  # fmt: skip
    else:
        points, eyes = _stitch(views, capture, crop)
    mesh, cloud, normals = reconstruct_surface(
        points, eyes, table_height=table, target_world=centre,
        params=dataclasses.replace(reconstruction, workspace_radius=radius),
        seed=0 if seed is None else int(seed), bounds=bounds,
    )  # fmt: skip
    t2 = time.perf_counter()
    return PerceptionResult(mesh, cloud, normals, views, t1 - t0, t2 - t1)


def _aim(
    scene: Scene,
    target_world: np.ndarray | None,
    table: float,
    capture: CaptureParams,
    reconstruction: ReconstructionParams,
) -> tuple[np.ndarray, tuple[np.ndarray, np.ndarray] | None]:
    """Look-at points ``(t, 3)`` and the crop box ``(lo (3,), hi (3,))`` (``None`` when the
    targets are given: the cloud is then cropped to a disc around them)."""
    if target_world is not None:
        return np.atleast_2d(np.asarray(target_world, dtype=np.float64)), None
    outline = object_points(scene)
    targets = view_targets(outline, spacing=capture.target_spacing)
    # Crop to the outline grown by a margin (keeps the table around it for RANSAC and
    # keeps the robot's own links out).
    margin = np.array([reconstruction.crop_margin] * 2 + [0.0])
    bounds = (
        np.r_[outline[:, :2].min(axis=0) - margin[:2], table - 0.05],
        np.r_[outline[:, :2].max(axis=0) + margin[:2], outline[:, 2].max() + 0.03],
    )
    return targets, bounds


class _Crop(NamedTuple):
    """The part of the workspace kept from the views: the box ``bounds`` (an object outline
    grown by a margin), or else a disc of ``radius`` around ``centre`` from the table up to
    ``height`` above it; world frame, m."""

    centre: np.ndarray
    table: float
    radius: float
    height: float
    bounds: tuple[np.ndarray, np.ndarray] | None

    def pixels(self, depth: np.ndarray, K: np.ndarray, T_world_cam: np.ndarray) -> np.ndarray:
        """Which pixels of a ``(h, w)`` depth image (m) back-project into the crop.

        For a box crop, one world coordinate at a time on ``(h, w)`` planes: the ``(h, w, 3)``
        stack and its matrix product were a fifth of a noisy capture's fusion time.
        """
        h, w = depth.shape
        if self.bounds is None:
            rows, cols = np.mgrid[0:h, 0:w]
            world = camera_points(cols, rows, depth.astype(np.float64), K)
            return self.mask(world @ T_world_cam[:3, :3].T + T_world_cam[:3, 3])
        z = depth.astype(np.float64)
        xh, yh = pixel_rays(K, h, w)
        x, y = xh * z, yh * z
        (R, t), (lo, hi) = (T_world_cam[:3, :3], T_world_cam[:3, 3]), self.bounds
        inside = np.ones((h, w), dtype=bool)
        for i in range(3):
            c = R[i, 0] * x + R[i, 1] * y - R[i, 2] * z + t[i]
            inside &= (c >= lo[i]) & (c <= hi[i])
        return inside

    def mask(self, points: np.ndarray) -> np.ndarray:
        """Which of the ``(..., 3)`` points lie in the crop."""
        if self.bounds is not None:
            return np.all((points >= self.bounds[0]) & (points <= self.bounds[1]), axis=-1)
        flat = crop_to_workspace(
            points.reshape(-1, 3), self.centre, table_height=self.table, radius=self.radius,
            height=self.height,
        )  # fmt: skip
        return flat.reshape(points.shape[:-1])


def _stitch(
    views: tuple[DepthView, ...], capture: CaptureParams, crop: _Crop
) -> tuple[np.ndarray, np.ndarray]:
    """Back-projected points ``(k, 3)`` of all views inside the crop and the eye ``(k, 3)``
    that saw each, m."""
    pts, eyes = [], []
    for v in views:
        p = backproject(
            v.depth, v.K, v.T_world_cam, min_depth=capture.min_depth,
            max_depth=capture.max_depth, stride=capture.pixel_stride,
        )  # fmt: skip
        p = p[crop.mask(p)]
        pts.append(p)
        eyes.append(np.broadcast_to(v.T_world_cam[:3, 3], p.shape))
    return np.concatenate(pts), np.concatenate(eyes)


def _tsdf(
    views: tuple[DepthView, ...],
    capture: CaptureParams,
    crop: _Crop,
    *,
    voxel: float,
    truncation: float,
) -> tuple[np.ndarray, np.ndarray]:
    """The views fused in a TSDF grid: its zero-crossing points ``(k, 3)`` and, standing in
    for the eye of each, the point moved 0.1 m along its outward TSDF normal, m.

    The grid is sparse (open3d's ``VoxelBlockGrid``: blocks of ``TSDF_BLOCK``³ voxels only where
    a depth pixel falls within the truncation), so every crop gets ``voxel``-sized cells. A dense
    cube over the crop (``UniformTSDFVolume``) had to coarsen its cells on long objects: 4.7 mm on
    the 0.6 m cable, whose 9 mm cord then gave so few points that Poisson ballooned it into a
    50 mm ridge (median 9 mm from the true surface, 2.2 mm with this grid). Pixels outside the
    crop are left out of the integration, so the robot's own links and far parts of the table
    do not enter the volume.
    """
    import open3d as o3d
    import open3d.core as o3c

    grid = o3d.t.geometry.VoxelBlockGrid(
        attr_names=("tsdf", "weight"),
        attr_dtypes=(o3c.float32, o3c.float32),
        attr_channels=(o3c.SizeVector([1]), o3c.SizeVector([1])),
        voxel_size=float(voxel),
        block_resolution=TSDF_BLOCK,
        block_count=TSDF_BLOCKS,
        device=o3c.Device("CPU:0"),
    )
    multiplier = float(truncation) / float(voxel)
    far = float(capture.max_depth)
    flip = np.diag([1.0, -1.0, -1.0, 1.0])  # MuJoCo camera (y up, looks -z) -> OpenCV
    for v in views:
        depth = np.nan_to_num(v.depth.astype(np.float32), nan=0.0, posinf=0.0)
        depth[(depth < capture.min_depth) | (depth > capture.max_depth)] = 0.0
        depth[~crop.pixels(depth, v.K, v.T_world_cam)] = 0.0
        # Our pixel centres are at +0.5 (backproject); open3d's at the integer index.
        K = np.array(v.K, dtype=np.float64)
        K[0, 2] -= 0.5
        K[1, 2] -= 0.5
        intrinsic = o3c.Tensor.from_numpy(K)
        extrinsic = o3c.Tensor.from_numpy(np.linalg.inv(v.T_world_cam @ flip))
        image = o3d.t.geometry.Image(o3c.Tensor.from_numpy(np.ascontiguousarray(depth)))
        blocks = grid.compute_unique_block_coordinates(
            image, intrinsic, extrinsic, 1.0, far, trunc_voxel_multiplier=multiplier
        )
        grid.integrate(
            blocks, image, intrinsic, extrinsic, 1.0, far, trunc_voxel_multiplier=multiplier
        )
    # Every voxel seen by one view or more (each view adds weight 1): open3d's default of 3
    # left holes where few views reached (2 of 16 kinect targets open, teddy Chamfer 8.7 mm;
    # with one view 2.7 mm and all closed, as the dense volume's zero crossings were).
    pcd = grid.extract_point_cloud(weight_threshold=0.5)
    points = pcd.point.positions.numpy().astype(np.float64)
    if len(points) == 0 or "normals" not in pcd.point:
        return points, points.copy()
    normals = pcd.point.normals.numpy().astype(np.float64)
    return points, points + 0.1 * normals


def object_points(scene: Scene) -> np.ndarray:
    """World corners of the bounding boxes of the object's collision geoms.

    A coarse outline from the simulator (like a detector's box), used only to aim the camera.

    Returns:
        ``(8 g, 3)`` corners, m, for ``g`` collision geoms.

    Raises:
        PerceptionError: the scene has no object.
    """
    m, d = scene.model, scene.data
    corners = []
    for g in scene.object_geoms:
        centre, half = m.geom_aabb[g, :3], m.geom_aabb[g, 3:]
        local = centre + _CUBE * half
        corners.append(local @ d.geom_xmat[g].reshape(3, 3).T + d.geom_xpos[g])
    if not corners:
        raise PerceptionError("the scene has no object to capture")
    return np.concatenate(corners)


_CUBE = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], float)
