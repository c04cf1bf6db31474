"""The stages of the transfer, each a small frozen dataclass that owns its parameters.

A *fit stage* takes the region's current :class:`RegionFit` and returns a new one, with its own
diagnostics added to ``info`` (each named once; they reach ``Grasp.info`` and ``trials.csv``
unchanged). Every stage can be left out by name (``TransferParams(disable=("replan",))``);
``docs/decisions.md`` records why each exists, what it was measured to do, and the ablations
that removed three grasp stages (``off_region_contacts``, ``clear_opening``, ``replan_rescue``)
and two fit stages (``refine_guard``, ``ring_vote``).

World frame, metres, radians (``docs/conventions.md``).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np

from fmgrasp_env.caching import array_digest
from fmgrasp_env.frames import transform_points
from fmgrasp_env.transfer.context import TransferContext
from fmgrasp_env.transfer.rigid import (
    SLENDER_RATIO,
    RigidFit,
    fit_weights,
    long_axis,
    refit_statistics,
    roll_from_prior,
    yaw_fit,
)
from fmgrasp_env.transfer.surface import refine_region_fit, region_symmetries

__all__ = [
    "RegionFit",
    "SlenderRoll",
    "SurfaceRefine",
    "SymmetryTurn",
    "UprightRetry",
    "context_choice",
]


@dataclass(frozen=True)
class RegionFit:
    """A rigid fit of the region, as it passes through the fit stages.

    Attributes:
        T: ``(4, 4)`` source world -> target world.
        fit: the robust fit's statistics on the region's matches (inliers, RMS, threshold).
        matches: ``(k, 3)`` the points later stages fit the region against (the map's matches,
            or the fit's own image once a stage has overruled them).
        seed: the RANSAC seed this fit started from.
        fixed_axis: ``(3,)`` source-frame long axis whose roll a prior fixed (None: free).
        info: diagnostics the stages wrote.
    """

    T: np.ndarray
    fit: RigidFit
    matches: np.ndarray
    seed: int = 0
    fixed_axis: np.ndarray | None = None
    info: dict[str, Any] = field(default_factory=dict)

    def replace(self, **changes: Any) -> RegionFit:
        """A copy with ``changes`` applied."""
        return dataclasses.replace(self, **changes)

    def with_info(self, **info: Any) -> RegionFit:
        """A copy with ``info`` merged into the diagnostics."""
        return dataclasses.replace(self, info={**self.info, **info})


def context_choice(
    transforms: Sequence[np.ndarray],
    ring_source: np.ndarray,
    ring_matches: np.ndarray,
    margin: float,
) -> int:
    """Index of the transform that lays ``ring_source`` nearest ``ring_matches`` (median
    distance); the first wins unless another beats it by the factor ``margin``."""
    scores = [
        float(np.median(np.linalg.norm(transform_points(T, ring_source) - ring_matches, axis=1)))
        for T in transforms
    ]
    k = int(np.argmin(scores))
    return k if scores[k] < margin * scores[0] else 0


@dataclass(frozen=True)
class SlenderRoll:
    """A slender region takes its roll about its long axis from the whole object's yaw.

    Matches that scatter by about a slender region's own diameter leave its roll to chance.
    Both shapes rest on the table, so the whole object's turn about the table normal
    (:attr:`TransferContext.table_prior`) supplies it; the fitted long axis is kept. Applies
    when the region is slender (:func:`~fmgrasp_env.transfer.rigid.long_axis`); later stages
    keep the roll (``RegionFit.fixed_axis``).

    Attributes:
        slender: slenderness ratio of :func:`~fmgrasp_env.transfer.rigid.long_axis`.
    """

    name: ClassVar[str] = "slender_roll"
    slender: float = SLENDER_RATIO

    def __call__(self, fit: RegionFit, ctx: TransferContext) -> RegionFit:
        P, Q = ctx.region_points, ctx.region_matches
        axis = long_axis(P, self.slender)
        if axis is None:
            return fit
        threshold = fit.fit.threshold
        T = roll_from_prior(fit.T, P, Q, threshold, ctx.table_prior, self.slender)
        return fit.replace(T=T, fit=refit_statistics(T, P, Q, threshold), fixed_axis=axis)


@dataclass(frozen=True)
class SymmetryTurn:
    """A region with rigid self-symmetries takes the turn its surroundings agree with.

    A region that a rigid turn lays onto itself (a spoked hand-wheel, a round knob) fits every
    such turn of its matches equally well; the ring of source vertices around it is not
    symmetric. Among the fit and the fit composed with each self-map
    (:func:`~fmgrasp_env.transfer.surface.region_symmetries`), the one whose image of the ring
    lands nearest the ring's own matches wins; another turn replaces the fit only if it is
    nearer by the factor ``margin``. Applies when the region's roll is free and the ring has
    enough vertices. Diagnostic ``region_symmetry``: the self-map chosen (-1: the fit kept).

    Attributes:
        margin: factor by which a turn must beat the fit's ring distance.
        step: angle between the starting turns of the self-map search, rad.
        min_angle: smallest turn that counts as a symmetry, rad.
        min_normal_agreement: mean normal cosine a self-map needs.
    """

    name: ClassVar[str] = "symmetry_turn"
    margin: float = 0.5
    step: float = float(np.deg2rad(30.0))
    min_angle: float = float(np.deg2rad(30.0))
    min_normal_agreement: float = 0.95

    def self_maps(self, ctx: TransferContext, seed: int) -> list[np.ndarray]:
        """The region's self-symmetries ``(4, 4)``, cached per source (none when the ring is
        too small to decide among them)."""
        P = ctx.region_points
        N = ctx.source_normals[ctx.region_ids]
        key = array_digest(ctx.source_vertices, N, ctx.region_ids, ctx.params.ring_width, seed,
                           self.step, self.min_angle, self.min_normal_agreement)  # fmt: skip

        def compute() -> list[np.ndarray]:
            if not ctx.ring_votes:
                return []
            return region_symmetries(
                P,
                N,
                step=self.step,
                min_angle=self.min_angle,
                min_normal_agreement=self.min_normal_agreement,
                seed=seed,
            )

        return ctx.cache.get("symmetries", key, compute)

    def __call__(self, fit: RegionFit, ctx: TransferContext) -> RegionFit:
        if fit.fixed_axis is not None:
            return fit.with_info(region_symmetry=-1)
        syms = self.self_maps(ctx, fit.seed)
        if not syms:
            return fit.with_info(region_symmetry=-1)
        k = context_choice(
            [fit.T] + [fit.T @ S for S in syms], ctx.ring_points, ctx.ring_matches, self.margin
        )
        if k == 0:
            return fit.with_info(region_symmetry=-1)
        T = fit.T @ syms[k - 1]
        return fit.replace(T=T, matches=transform_points(T, ctx.region_points)).with_info(
            region_symmetry=k - 1
        )


@dataclass(frozen=True)
class SurfaceRefine:
    """The region's fit is refined on the target surface, along the directions it pins.

    Degeneracy-aware point-to-plane ICP (:func:`~fmgrasp_env.transfer.surface.refine_region_fit`):
    the surface settles the pose where its shape pins it, and the matches keep their say along
    the directions it does not (a straight handle slides along itself). A roll a prior fixed is
    kept. Diagnostic ``region_refine_shift``: mean displacement of the region's points, m.

    Attributes:
        max_distance: pairs further apart are not used, m.
        min_normal_agreement: nor pairs whose normals' cosine is below this.
        degenerate: eigenvalue ratio below which a direction is left to the matches.
        iterations: ICP iterations.
    """

    name: ClassVar[str] = "surface_refine"
    max_distance: float = 0.01
    min_normal_agreement: float = 0.5
    degenerate: float = 0.01
    iterations: int = 30

    def __call__(self, fit: RegionFit, ctx: TransferContext) -> RegionFit:
        P = ctx.region_points
        T, _ = refine_region_fit(
            fit.T,
            P,
            ctx.source_normals[ctx.region_ids],
            ctx.target_vertices,
            ctx.target_normals,
            fit.matches,
            fit.fit.threshold,
            max_distance=self.max_distance,
            min_normal_agreement=self.min_normal_agreement,
            degenerate=self.degenerate,
            iterations=self.iterations,
            fixed_axis=fit.fixed_axis,
        )
        return fit.replace(T=T).with_info(region_refine_shift=_mean_shift(T, fit.T, P))


@dataclass(frozen=True)
class UprightRetry:
    """When no ranked grasp's transfer passes the IK check, the region turns about the table
    normal only.

    Both shapes rest on the table, and a region's true motion is mostly a turn about its
    normal plus a shift (what placing and deforming an object on a table does); the tilt is
    the part of a free fit that scattered matches on a flat or slender region leave least
    determined, and a tilt of tens of degrees swings every grasp's approach toward the table,
    out of reach. The retry fits the matches the staged fit was last fitted against
    (:attr:`RegionFit.matches`) with the rotation confined to yaw
    (:func:`~fmgrasp_env.transfer.rigid.yaw_fit`), weighting each by its Tukey weight under the
    staged fit (uniformly if none is an inlier), and walks the ranked grasps again. It runs only when the free fit left
    nothing reachable, where the trial would otherwise fail. Diagnostic ``upright_retry``:
    1 when the retry's fit was used.
    """

    name: ClassVar[str] = "upright_retry"

    def __call__(self, fit: RegionFit, ctx: TransferContext) -> np.ndarray:
        """The yaw-only ``T (4, 4)`` of the region's matches, weighted under ``fit``."""
        P, Q = ctx.region_points, fit.matches
        w = fit_weights(fit.T, P, Q, fit.fit.threshold)
        return yaw_fit(P, Q, w if w.sum() > 1e-9 else None)


def _mean_shift(T: np.ndarray, T0: np.ndarray, P: np.ndarray) -> float:
    return float(np.linalg.norm(transform_points(T, P) - transform_points(T0, P), axis=1).mean())
