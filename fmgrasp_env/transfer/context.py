"""What every transfer stage reads: the source's grasp model, the target surface, the map, and
the work derived from them once per transfer (normals, the ring around the region, the
table-top prior).

World frame, metres (``docs/conventions.md``).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
from typing import TYPE_CHECKING, Any

import numpy as np
from scipy.spatial import cKDTree

from correspondence.mesh import Mesh
from fmgrasp_env.caching import LRUCache, array_digest
from fmgrasp_env.transfer.rigid import robust_rigid_transform, yaw_rotation

if TYPE_CHECKING:
    from fmgrasp_env.transfer.params import TransferParams

__all__ = ["TransferContext", "context_ring"]

#: Fewest ring vertices for the ring to vote (a region that is nearly the whole object has none).
MIN_RING_VERTICES = 10


def context_ring(source_vertices: np.ndarray, region_ids: np.ndarray, width: float) -> np.ndarray:
    """Ids of the source vertices outside the region within ``width`` (m) of it."""
    outside = np.setdiff1d(np.arange(len(source_vertices)), region_ids)
    if len(outside):
        d = cKDTree(source_vertices[region_ids]).query(source_vertices[outside])[0]
        outside = outside[d < width]
    return outside


@dataclass
class TransferContext:
    """The inputs of one transfer and what is derived from them once.

    Attributes:
        model: :class:`~fmgrasp_env.grasping.grasp_model.GraspModel` on the source X.
        target_vertices: ``(n_t, 3)`` target surface Y, world frame.
        target_faces: ``(m_t, 3)``.
        source_to_target: ``(n_s,)`` matched target vertex of each source vertex.
        params: the transfer's parameters.
        cache: where source-only work (ring, self-symmetries) is kept across transfers.
        seed: the transfer's base seed.
    """

    model: Any
    target_vertices: np.ndarray
    target_faces: np.ndarray
    source_to_target: np.ndarray
    params: TransferParams
    cache: LRUCache
    seed: int = 0

    @cached_property
    def source_vertices(self) -> np.ndarray:
        """``(n_s, 3)`` source vertices in the world frame."""
        return self.model.vertices_world

    @cached_property
    def region_ids(self) -> np.ndarray:
        """``(k,)`` source vertex ids of the region."""
        return self.model.region_vertex_ids

    @cached_property
    def region_points(self) -> np.ndarray:
        """``(k, 3)`` V_X: the region's source vertices, world frame."""
        return self.source_vertices[self.region_ids]

    @cached_property
    def region_matches(self) -> np.ndarray:
        """``(k, 3)`` V_Y: the target vertices the map matches to the region's vertices."""
        return self.target_vertices[self.source_to_target[self.region_ids]]

    @cached_property
    def source_normals(self) -> np.ndarray:
        """``(n_s, 3)`` unit vertex normals of the source, world frame."""
        return self.model.mesh.vertex_normals @ self.model.T_world_object[:3, :3].T

    @cached_property
    def target_normals(self) -> np.ndarray:
        """``(n_t, 3)`` unit vertex normals of the target."""
        return Mesh(self.target_vertices, self.target_faces, validate=False).vertex_normals

    @cached_property
    def target_tree(self) -> cKDTree:
        """k-d tree of the target vertices."""
        return cKDTree(self.target_vertices)

    @cached_property
    def ring(self) -> np.ndarray:
        """Ids of the source vertices around the region (``params.ring_width``); cached per source."""
        width = self.params.ring_width
        key = array_digest(self.source_vertices, self.region_ids, width)
        return self.cache.get(
            "ring", key, lambda: context_ring(self.source_vertices, self.region_ids, width)
        )

    @cached_property
    def ring_points(self) -> np.ndarray:
        """``(r, 3)`` the ring's source vertices, world frame."""
        return self.source_vertices[self.ring]

    @cached_property
    def ring_matches(self) -> np.ndarray:
        """``(r, 3)`` the target vertices the map matches to the ring's vertices."""
        return self.target_vertices[self.source_to_target[self.ring]]

    @property
    def ring_votes(self) -> bool:
        """Whether the ring is large enough to choose among candidate fits."""
        return len(self.ring) >= MIN_RING_VERTICES

    @cached_property
    def table_prior(self) -> np.ndarray:
        """``(3, 3)``: the whole object's yaw about the table normal, from its robust fit.

        Both shapes rest on the table, so world z is the one direction their frames share; the
        object turned about it when it was placed. Only the yaw of the whole object's fit is
        kept: the tilt of a long thin object's fit is itself ill-posed.
        """
        whole = robust_rigid_transform(
            self.source_vertices, self.target_vertices[self.source_to_target], seed=self.seed
        )
        return yaw_rotation(whole.T[:3, :3])
