"""Table points under the object's footprint, so the surface closes flat on the table.

The bottom face rests on the table and is never seen; points of the table plane inside the
object's footprint are added to the cloud with downward normals so Poisson closes the object
flat on the table instead of bulging below it. The footprint comes from where a coarse surface
of the cloud and its mirror image crosses the table plane (:func:`footprint_points`), or, as a
fallback, from the projection of everything low over the table (:func:`projection_footprint`).
"""

from __future__ import annotations

import numpy as np
from scipy import ndimage
from scipy.spatial import cKDTree

from fmgrasp_env.perception.cloud import voxel_downsample

__all__ = [
    "fill_outline",
    "footprint_points",
    "plane_section_points",
    "projection_footprint",
]


def plane_section_points(V: np.ndarray, F: np.ndarray, z: float, step: float) -> np.ndarray:
    """Samples of the curves where a mesh crosses a horizontal plane.

    Args:
        V: ``(v, 3)`` mesh vertices, m.
        F: ``(m, 3)`` mesh faces.
        z: height of the plane, m.
        step: spacing of the samples along each crossing segment (at most), m.

    Returns:
        ``(k, 2)`` xy samples, m (empty when the mesh does not cross the plane).
    """
    if np.any(np.abs(V[:, 2] - z) < 1e-9):
        # A surface meshed from a cloud mirrored about the plane (``footprint_points``) has
        # vertices on it, where the strict sign test below finds no crossing: a 1 cm ring
        # lying on the table gave no section at all. A micrometre off the plane, it does.
        z = z + 1e-6
    side = V[F, 2] > z  # (m, 3)
    crossing = side.any(axis=1) & ~side.all(axis=1)
    tri = V[F[crossing]]
    cuts = []
    for a, b in ((0, 1), (1, 2), (2, 0)):
        za, zb = tri[:, a, 2] - z, tri[:, b, 2] - z
        cut = (za * zb) < 0
        t = np.where(cut, za / np.where(cut, za - zb, 1.0), np.nan)[:, None]
        cuts.append(tri[:, a, :2] + t * (tri[:, b, :2] - tri[:, a, :2]))
    ends = np.stack(cuts, axis=1)  # (c, 3, 2), exactly two finite per triangle
    ok = np.isfinite(ends[..., 0])
    keep = ok.sum(axis=1) == 2
    pairs = ends[keep][ok[keep]].reshape(-1, 2, 2)
    if len(pairs) == 0:
        return np.zeros((0, 2))
    n = max(2, int(np.ceil(np.linalg.norm(pairs[:, 1] - pairs[:, 0], axis=1).max() / step)) + 1)
    w = np.linspace(0.0, 1.0, n)[None, :, None]
    return (pairs[:, :1] + w * (pairs[:, 1:] - pairs[:, :1])).reshape(-1, 2)


def footprint_points(
    cloud: np.ndarray,
    normals: np.ndarray,
    table_z: float,
    cell: float,
    close_radius: float,
    full_depth: int = 5,
) -> np.ndarray:
    """Points on the table plane filling the object's footprint, which no camera sees.

    The cloud and its mirror image below the table are meshed together by a coarse Poisson
    solve; the surface then crosses the table plane smoothly where the object meets its
    reflection, i.e. around the footprint. The insides of those section curves, rasterised at
    ``cell``, closed by ``close_radius`` and eroded by one cell, are the footprint.

    Args:
        cloud: ``(k, 3)`` object points above the table, world frame, m.
        normals: ``(k, 3)`` outward unit normals of ``cloud``.
        table_z: table height, m.
        cell: raster cell of the footprint (the cloud's voxel size), m.
        close_radius: gaps in the section curves up to about twice this are bridged, m.
        full_depth: the Poisson octree is complete to this depth (see
            :class:`~fmgrasp_env.perception.reconstruct.ReconstructionParams`).

    Returns:
        ``(p, 3)`` table points (z = ``table_z``), one per footprint cell, m.
    """
    import open3d as o3d

    coarse, coarse_n = voxel_downsample(cloud, 2.0 * cell, normals)
    mirror = coarse * [1.0, 1.0, -1.0] + [0.0, 0.0, 2.0 * table_z]
    pts = np.concatenate([coarse, mirror])
    nrm = np.concatenate([coarse_n, coarse_n * [1.0, 1.0, -1.0]])
    pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(pts))
    pcd.normals = o3d.utility.Vector3dVector(nrm)
    extent = float(np.ptp(pts, axis=0).max()) * 1.1
    depth = int(np.clip(np.round(np.log2(extent / (2.0 * cell))), 5, 8))  # the section only
    mesh, _ = o3d.geometry.TriangleMesh.create_from_point_cloud_poisson(
        pcd, depth=depth, full_depth=full_depth, scale=1.1, linear_fit=False, n_threads=1
    )
    section = plane_section_points(
        np.asarray(mesh.vertices), np.asarray(mesh.triangles, dtype=np.int64), table_z, 0.5 * cell
    )
    if len(section) < 3:
        return np.zeros((0, 3))
    # The section curves are nearly closed; a small closing bridges their gaps without filling
    # the (wider) gaps between parts, e.g. the turns of a coiled cable.
    filled = fill_outline(section, table_z, cell, close_radius)
    # Where the closing does bridge parts, it encloses table the cameras saw from above (the
    # centre of a ring-shaped or coiled object), and Poisson would dome a membrane over it.
    # Every true footprint cell has the object's top above it, so cells with no cloud point
    # within two cells in xy go.
    near = cKDTree(cloud[:, :2]).query(filled[:, :2], distance_upper_bound=2.0 * cell)[0]
    return filled[np.isfinite(near)]


def fill_outline(xy: np.ndarray, table_z: float, cell: float, close_radius: float) -> np.ndarray:
    """Table points filling the region outlined by xy samples, one per cell.

    Rasterised, closed (dilate by ``close_radius``, fill holes, erode back; a plain closing
    does not bridge gaps in one-cell-thin outlines) and eroded by one more cell.

    Args:
        xy: ``(k, 2)`` outline samples, m.
        table_z: z given to the output points, m.
        cell: raster cell, m.
        close_radius: radius of the closing disc, m (0 = fill holes only).

    Returns:
        ``(p, 3)`` cell centres inside the outline, at ``table_z``, m.
    """
    r = int(np.ceil(close_radius / cell))
    pad = r + 2
    lo = xy.min(axis=0) - pad * cell
    ij = np.floor((xy - lo) / cell).astype(np.int64)
    grid = np.zeros(ij.max(axis=0) + pad + 1, dtype=bool)
    grid[ij[:, 0], ij[:, 1]] = True
    if r > 0:
        yy, xx = np.mgrid[-r : r + 1, -r : r + 1]
        disc = xx**2 + yy**2 <= r * r
        grid = ndimage.binary_fill_holes(ndimage.binary_dilation(grid, structure=disc))
        grid = ndimage.binary_erosion(grid, structure=disc, border_value=1)
    else:
        grid = ndimage.binary_fill_holes(grid)
    grid = ndimage.binary_erosion(grid)
    ii, jj = np.nonzero(grid)
    out = lo + (np.stack([ii, jj], axis=1) + 0.5) * cell
    return np.column_stack([out, np.full(len(out), table_z)])


def projection_footprint(
    cloud: np.ndarray, table_z: float, height: float, cell: float, close_radius: float
) -> np.ndarray:
    """Table points under every part of the cloud lower than ``height`` above the table.

    Args:
        cloud: ``(k, 3)`` object points, world frame, m.
        table_z: table height, m.
        height: points lower than ``table_z + height`` count as resting on the table, m.
        cell: raster cell, m.
        close_radius: gaps in the projection up to about twice this are bridged, m.

    Returns:
        ``(p, 3)`` table points, m (empty when fewer than 3 points are that low).
    """
    low = cloud[cloud[:, 2] < table_z + height]
    if len(low) < 3:
        return np.zeros((0, 3))
    return fill_outline(low[:, :2], table_z, cell, close_radius)
