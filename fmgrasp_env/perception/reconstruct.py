"""Surface reconstruction of a stitched cloud: crop, table removal, downsampling, outward
normals, the table-side bottom, a screened Poisson surface (open3d) trimmed of low-density
parts and closed, and quadric decimation to a target vertex count."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from correspondence.mesh import Mesh
from fmgrasp_env.errors import PerceptionError
from fmgrasp_env.perception.cloud import crop_to_workspace, remove_table_plane, voxel_downsample
from fmgrasp_env.perception.footprint import footprint_points, projection_footprint

__all__ = [
    "ReconstructionParams",
    "reconstruct_surface",
]


@dataclass(frozen=True)
class ReconstructionParams:
    """Cloud processing and surface reconstruction settings (lengths in m).

    Attributes:
        workspace_radius: points farther than this horizontally from the target are dropped.
        workspace_height: points higher than this above the table are dropped.
        crop_margin: with an object outline, the crop box is the outline grown by this (m).
        plane_distance: RANSAC inlier distance of the table plane.
        plane_margin: after RANSAC, points below ``plane + plane_margin`` are also dropped.
        voxel_size: voxel downsampling cell.
        normal_radius: neighbourhood radius of the normal estimate.
        close_bottom: add table points under the object's footprint
            (:mod:`fmgrasp_env.perception.footprint`).
        section_closing: gaps in the footprint section up to about twice this are bridged, m.
        fallback_height: if the surface does not close, the retry also puts table points under
            every part of the cloud lower than this, m.
        fallback_closing: gaps in that projection up to about twice this are bridged, m (the
            two sides of a lying cable leave an unseen strip between them).
        poisson_depth: octree depth; ``None`` chooses a cell of about 1.5 ``voxel_size``.
        poisson_full_depth: depth to which the Poisson octree is complete, in this solve and
            the footprint's (open3d's default 5). It puts a floor under the cost of every solve
            (200 points: 50 ms at 4, 183 ms at 5); 3 saves 0.2 s per target, but cost the dev
            split's oracle 9 of its 192 checks (``docs/decisions.md``), so 5 stays.
        density_quantile: Poisson vertices below this density quantile are trimmed if they
            are also farther than ``trim_distance`` from every input point.
        trim_distance: see ``density_quantile``.
        target_vertices: vertex count after quadric decimation (the paper: 3000).
        max_points: a cloud with more voxels than this is re-voxelised coarser (voxel and
            normal radius scaled by ``sqrt(n / max_points)``) to bound the Poisson time; 0 = off.
        fusion: how the views become one cloud: ``"points"`` stitches their back-projected
            pixels; ``"tsdf"`` integrates the depth images into a truncated signed-distance
            grid (open3d's sparse ``VoxelBlockGrid``, ``voxel_size`` cells,
            ``tsdf_truncation``) and takes its zero crossing, which averages each surface
            point over the views that saw it; ``"auto"`` is ``tsdf`` for a noisy sensor and
            ``points`` for exact depth (measured: ``benchmarks/perception.py``).
        tsdf_truncation: the TSDF's truncation distance, m.
        outlier_neighbours: statistical outlier removal on the voxelised cloud: points whose
            mean distance to this many neighbours exceeds the cloud's mean by
            ``outlier_std`` standard deviations go (0 = off).
        outlier_std: see ``outlier_neighbours``.
    """

    workspace_radius: float = 0.35
    crop_margin: float = 0.08
    workspace_height: float = 0.45
    plane_distance: float = 0.003
    plane_margin: float = 0.002
    voxel_size: float = 0.002
    normal_radius: float = 0.006
    close_bottom: bool = True
    fallback_height: float = 0.01
    section_closing: float = 0.004
    fallback_closing: float = 0.01
    poisson_depth: int | None = None
    poisson_full_depth: int = 5
    density_quantile: float = 0.01
    trim_distance: float = 0.02
    target_vertices: int = 3000
    max_points: int = 15000
    fusion: str = "auto"
    tsdf_truncation: float = 0.008
    outlier_neighbours: int = 0
    outlier_std: float = 2.0


def reconstruct_surface(
    points: np.ndarray,
    view_points: np.ndarray,
    *,
    table_height: float,
    target_world: np.ndarray,
    params: ReconstructionParams = ReconstructionParams(),
    seed: int = 0,
    bounds: tuple[np.ndarray, np.ndarray] | None = None,
) -> tuple[Mesh, np.ndarray, np.ndarray]:
    """Crop, remove the table, downsample, orient, Poisson-mesh, trim and decimate a cloud.

    Args:
        points: ``(k, 3)`` stitched world points, m.
        view_points: ``(k, 3)`` position of the camera that saw each point, m (orients normals).
        table_height: table z, m.
        target_world: ``(3,)`` centre of the workspace crop, m.
        params: settings.
        seed: RANSAC seed.
        bounds: ``(lo (3,), hi (3,))`` world box to crop to instead of the disc around the
            target (e.g. an object outline grown by a margin; it must reach below the table).

    Returns:
        ``(mesh, cloud (c, 3), normals (c, 3))``; the mesh is watertight, world frame.

    Raises:
        PerceptionError: empty cloud, no table plane, or no closed surface.
    """
    cloud, views, plane, params = _object_cloud(
        points, view_points, table_height=table_height, target_world=target_world,
        params=params, seed=seed, bounds=bounds,
    )  # fmt: skip
    normals = _outward_normals(cloud, views, params.normal_radius)
    bottoms = _bottom_candidates(cloud, normals, -plane[3], params)
    V, F = _first_closed_surface(cloud, normals, bottoms, params)
    V, F = _decimate(V, F, params.target_vertices)
    out = Mesh(V, F, "reconstruction", validate=False)
    if len(F) == 0 or not out.is_watertight:
        raise PerceptionError("the reconstructed surface is not closed; add views or lower trims")
    return out, cloud, normals


def _object_cloud(
    points: np.ndarray,
    view_points: np.ndarray,
    *,
    table_height: float,
    target_world: np.ndarray,
    params: ReconstructionParams,
    seed: int,
    bounds: tuple[np.ndarray, np.ndarray] | None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, ReconstructionParams]:
    """Cropped, voxelised, table-free cloud ``(c, 3)`` with its view points ``(c, 3)``.

    Also returns the table plane ``(4,)`` and ``params`` with the voxel size and normal
    radius actually used (coarser for clouds of more than ``params.max_points`` voxels).
    """
    if bounds is None:
        keep = crop_to_workspace(
            points, target_world, table_height=table_height, radius=params.workspace_radius,
            height=params.workspace_height,
        )  # fmt: skip
    else:
        keep = np.all((points >= bounds[0]) & (points <= bounds[1]), axis=1)
    points, view_points = points[keep], view_points[keep]
    if len(points) < 100:
        raise PerceptionError(f"only {len(points)} points in the workspace; is the object seen?")
    # Downsample first: RANSAC and normals then work on ~1e5 voxels instead of ~1e6 pixels.
    cloud, views = voxel_downsample(points, params.voxel_size, view_points)
    above, plane = remove_table_plane(
        cloud, table_height=table_height, distance=params.plane_distance,
        margin=params.plane_margin, seed=seed,
    )  # fmt: skip
    cloud, views = cloud[above], views[above]
    if params.outlier_neighbours > 0 and len(cloud) > params.outlier_neighbours:
        import open3d as o3d

        pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(cloud))
        _, kept_ids = pcd.remove_statistical_outlier(params.outlier_neighbours, params.outlier_std)
        kept = np.asarray(kept_ids, dtype=np.int64)
        cloud, views = cloud[kept], views[kept]
    if len(cloud) < 100:
        raise PerceptionError(f"only {len(cloud)} object points left after table removal")
    if params.max_points and len(cloud) > params.max_points:
        # Large objects: coarser voxels keep Poisson's cost bounded; thin ones keep 2 mm.
        scale = float(np.sqrt(len(cloud) / params.max_points))
        params = dataclasses.replace(
            params, voxel_size=params.voxel_size * scale, normal_radius=params.normal_radius * scale
        )
        cloud, views = voxel_downsample(cloud, params.voxel_size, views)
    return cloud, views, plane, params


def _outward_normals(cloud: np.ndarray, views: np.ndarray, radius: float) -> np.ndarray:
    """``(c, 3)`` unit normals (open3d, ``radius`` m, 30 neighbours) turned toward the camera
    that saw each point, i.e. outward."""
    import open3d as o3d

    pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(cloud))
    pcd.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(radius, 30))
    normals = np.asarray(pcd.normals)
    flip = np.einsum("ij,ij->i", normals, views - cloud) < 0
    normals[flip] *= -1.0  # toward the camera that saw the point = outward
    return normals


def _bottom_candidates(
    cloud: np.ndarray, normals: np.ndarray, table_z: float, params: ReconstructionParams
) -> list[np.ndarray]:
    """Table points ``(b, 3)`` to add under the object, one set per meshing attempt, in order."""
    if not params.close_bottom:
        return [np.zeros((0, 3))]
    section = footprint_points(
        cloud, normals, table_z, params.voxel_size, params.section_closing,
        full_depth=params.poisson_full_depth,
    )  # fmt: skip
    # Fallback when the section misses a part: everything low over the table is bottom.
    low = projection_footprint(
        cloud, table_z, params.fallback_height, params.voxel_size, params.fallback_closing
    )
    return [section, np.concatenate([section, low])]


def _first_closed_surface(
    cloud: np.ndarray, normals: np.ndarray, bottoms: list[np.ndarray], params: ReconstructionParams
) -> tuple[np.ndarray, np.ndarray]:
    """Poisson surface of the cloud plus the first bottom set that gives a watertight mesh
    (the last attempt's surface if none does)."""
    for k, bottom in enumerate(bottoms):
        pts = np.concatenate([cloud, bottom])
        nrm = np.concatenate([normals, np.tile([0.0, 0.0, -1.0], (len(bottom), 1))])
        # The retry also gives Poisson more room, so a stray sheet closes instead of ending on
        # the octree's boundary (the density trim then removes it if it is far from the data).
        V, F = _poisson_closed(pts, nrm, params, scale=1.1 if k == 0 else 1.5)
        if len(F) and Mesh(V.copy(), F.copy(), validate=False).is_watertight:
            break
    return V, F


def _decimate(V: np.ndarray, F: np.ndarray, target_vertices: int) -> tuple[np.ndarray, np.ndarray]:
    """Quadric decimation of a closed mesh to about ``target_vertices`` vertices, cleaned."""
    import open3d as o3d

    dense = o3d.geometry.TriangleMesh(
        o3d.utility.Vector3dVector(V), o3d.utility.Vector3iVector(F.astype(np.int32))
    )
    while len(dense.vertices) < target_vertices:  # thin objects: too few to decimate
        dense = dense.subdivide_midpoint(number_of_iterations=1)
    decimated = dense.simplify_quadric_decimation(
        target_number_of_triangles=max(4, 2 * target_vertices - 4)  # closed: F = 2V - 4
    )
    return _clean_closed(
        np.asarray(decimated.vertices), np.asarray(decimated.triangles, dtype=np.int64)
    )


def _poisson_closed(
    pts: np.ndarray, nrm: np.ndarray, params: ReconstructionParams, *, scale: float = 1.1
) -> tuple[np.ndarray, np.ndarray]:
    """Screened Poisson surface of an oriented cloud, cleaned and density-trimmed.

    Args:
        pts: ``(k, 3)`` points, m.
        nrm: ``(k, 3)`` outward unit normals.
        params: octree depth, voxel size and trim settings.
        scale: ratio of the octree's cube to the cloud's bounding box.

    Returns:
        ``V (v, 3)``, m, and ``F (m, 3)`` of the largest component, outward-wound.
    """
    import open3d as o3d

    depth = params.poisson_depth
    if depth is None:
        extent = float(np.ptp(pts, axis=0).max()) * scale
        depth = int(np.clip(np.round(np.log2(extent / (1.5 * params.voxel_size))), 6, 10))
    full = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(pts))
    full.normals = o3d.utility.Vector3dVector(nrm)
    poisson, density_o3d = o3d.geometry.TriangleMesh.create_from_point_cloud_poisson(
        full,
        depth=depth,
        full_depth=params.poisson_full_depth,
        scale=scale,
        linear_fit=False,
        n_threads=1,  # deterministic
    )
    Vp = np.asarray(poisson.vertices).copy()
    Fp = np.asarray(poisson.triangles, dtype=np.int64).copy()
    density = np.asarray(density_o3d, dtype=np.float64)
    V, F = _clean_closed(Vp, Fp)
    if params.density_quantile > 0 and len(Vp):
        # Trim low-density vertices far from the data (Poisson's extrapolated blobs); the
        # surface bridging unseen parts near the data is kept, so the mesh stays closed. If
        # trimming opens holes that cannot be filled, the untrimmed surface is used.
        low = density < np.quantile(density, params.density_quantile)
        far = cKDTree(pts).query(Vp)[0] > params.trim_distance
        if (low & far).any():
            Vt, Ft = _clean_closed(Vp, Fp[~(low & far)[Fp].any(axis=1)], fill_holes=True)
            if Mesh(Vt.copy(), Ft.copy(), validate=False).is_watertight:
                V, F = Vt, Ft
    return V, F


def _clean_closed(
    V: np.ndarray, F: np.ndarray, *, fill_holes: bool = False
) -> tuple[np.ndarray, np.ndarray]:
    """Merged duplicates, largest connected component, optional hole filling, outward faces."""
    import trimesh

    mesh = trimesh.Trimesh(V, F, process=True)  # merges duplicated vertices, drops degenerate
    parts = mesh.split(only_watertight=False)
    if len(parts) > 1:
        mesh = max(parts, key=lambda p: len(p.faces))
    if fill_holes and not mesh.is_watertight:
        trimesh.repair.fill_holes(mesh)
    trimesh.repair.fix_normals(mesh)  # consistent winding, outward (positive volume)
    return np.array(mesh.vertices, dtype=np.float64), np.array(mesh.faces, dtype=np.int64)
