"""Grasp models on a source surface (a scan or the exact mesh), as dataset and custom objects
build them: the region selected on the surface, its grasps planned with the environment's
ranking, part labels carried from the true source."""

from __future__ import annotations

from dataclasses import replace
from types import SimpleNamespace
from typing import Any

import numpy as np

from fmgrasp_env.errors import RegionError
from fmgrasp_env.grasping.grasp_model import GraspModel, build_region_grasp_model

__all__ = ["WEIGHT_BY_COM", "region_point", "surface_grasp_model"]

#: The source grasp models weight the LoCoMo ranking by the centre of mass's lever
#: (:func:`~fmgrasp_env.grasping.grasp_model.build_grasp_model`): among grasps of similar score
#: the short lever holds in the shake. Measured on the dev split with the scanned source: the
#: pipe's shake 2 → 11 of 12 trials (fm and oracle), no other family changed
#: (``docs/decisions.md``).
WEIGHT_BY_COM = True


def region_point(region: object) -> np.ndarray:
    """A region selector that is neither a name nor a cluster id, as floats (shape unchecked:
    :func:`~fmgrasp_env.grasping.regions.select_region` refuses a point that is not 3-D).

    Raises:
        RegionError: it holds anything but numbers.
    """
    try:
        return np.asarray(region, dtype=np.float64).reshape(-1)
    except (TypeError, ValueError):
        raise RegionError(
            f"region {region!r} is neither a part name, a cluster id nor a 3D point"
        ) from None


def surface_grasp_model(
    surface: Any,
    region: Any,
    *,
    n_regions: int,
    seed: int,
    name: str,
    labels: np.ndarray | None = None,
    part_names: tuple[str, ...] = (),
    default_region: str = "",
) -> GraspModel:
    """Segment ``surface`` (a :class:`~fmgrasp_env.perception.model_scan.SourceSurface`),
    select ``region`` and plan its grasps where the surface stood.

    Args:
        surface: the source surface and its links to the true source.
        region: cluster id, part name (needs ``labels``) or 3D point (object frame).
        n_regions: k-means clusters.
        seed: k-means seed.
        name: what the model's ``region_name`` starts with (``"teddy"``, ``"custom"``).
        labels: ``(n_true,)`` part index of each true source vertex, carried to the surface;
            None for an unlabelled source.
        part_names: the parts' names.
        default_region: the part selected when ``region`` is None.
    """
    seen = SimpleNamespace(mesh=surface.mesh)
    if labels is not None:
        seen = SimpleNamespace(
            mesh=surface.mesh,
            labels=surface.carry_labels(labels),
            part_names=part_names,
            default_region=default_region,
        )
    gm = build_region_grasp_model(
        seen, region, n_regions=n_regions, seed=seed, T_world_object=surface.T_world_object,
        weight_by_com=WEIGHT_BY_COM,
    )  # fmt: skip
    return replace(gm, region_name=f"{name}: {gm.region_name}")
