"""Grasp transfer by region correspondence: the paper's Algorithm 1, as a pipeline of stages.

Given a :class:`~fmgrasp_env.grasping.grasp_model.GraspModel` on the source X, a target surface
Y and a point-to-point correspondence:

1. the region's vertices V_X and their matches V_Y;
2. a robust rigid fit T with R V_X + t ≈ V_Y (:func:`~fmgrasp_env.transfer.rigid.robust_rigid_transform`),
   passed through the fit stages (:mod:`fmgrasp_env.transfer.stages`), from several RANSAC
   seeds among which the ring around the region votes;
3. the first ranked grasp whose transfer g_Y = T g_i passes the IK check (if none does, the
   same walk with the region's fit turned about the table normal only,
   :class:`~fmgrasp_env.transfer.stages.UprightRetry`);
4. local re-planning of g_Y (:func:`~fmgrasp_env.transfer.replan.replan`, the paper's eq. 2);
5. the grasp with its diagnostics (:class:`TransferResult`, ``info``).

Every stage is named in :data:`~fmgrasp_env.transfer.params.STAGES` and can be left out with
``TransferParams(disable=(...))``. World frame, metres, radians (``docs/conventions.md``).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from fmgrasp_env.caching import LRUCache, default_source_cache
from fmgrasp_env.errors import EmptyRegionError, UnreachableGraspError
from fmgrasp_env.frames import transform_points
from fmgrasp_env.grasping.contacts import finger_contacts
from fmgrasp_env.transfer.context import TransferContext
from fmgrasp_env.transfer.params import TransferParams
from fmgrasp_env.transfer.replan import Reachable, matched_contacts, replan_transferred
from fmgrasp_env.transfer.rigid import robust_rigid_transform
from fmgrasp_env.transfer.stages import RegionFit

__all__ = ["TransferResult", "fit_region", "transfer_grasp"]


@dataclass(frozen=True)
class TransferResult:
    """A transferred, checked and re-planned grasp with its diagnostics.

    Attributes:
        T_world_tool: ``(4, 4)`` final grasp g'_Y.
        opening: jaw opening before closing, m.
        T_region: ``(4, 4)`` rigid transform of the region, source world -> target world.
        grasp_index: rank of the source grasp transferred (0 = best).
        target_contacts: ``(2, 3)`` p_Y: the matches of the source finger contacts.
        info: diagnostics, each named once by the step that measured it: ``region_residual``
            (RMS of the fit's inliers, m), ``inlier_fraction``, ``grasp_index``,
            ``grasps_tried`` (IK checks made: of both walks when the upright retry ran),
            ``upright_retry`` (1 when the retry's fit was used, 0 when it was not needed;
            absent when the stage is left out), ``contact_error_before`` / ``_after`` (mean
            pad-contact error of g_Y / g'_Y, m), and those of the fit stages
            (``region_symmetry``, ``region_refine_shift``, ...). The ``region_*`` values and
            ``inlier_fraction`` describe the staged fit, also when the retry replaced it.
    """

    T_world_tool: np.ndarray
    opening: float
    T_region: np.ndarray
    grasp_index: int
    target_contacts: np.ndarray
    info: dict[str, Any] = field(default_factory=dict)


def fit_region(ctx: TransferContext, seed: int) -> RegionFit:
    """The robust fit of the region's matches from RANSAC seed ``seed``, through the fit stages."""
    p = ctx.params.fit
    fit = robust_rigid_transform(
        ctx.region_points,
        ctx.region_matches,
        n_hypotheses=p.n_hypotheses,
        refine_iters=p.refine_iters,
        seed=seed,
    )
    region = RegionFit(T=fit.T, fit=fit, matches=ctx.region_matches, seed=seed)
    for stage in ctx.params.fit_stages():
        region = stage(region, ctx)
    return region


def transfer_grasp(
    model: Any,
    target_vertices: np.ndarray,
    target_faces: np.ndarray,
    source_to_target: np.ndarray,
    reachable: Reachable,
    *,
    params: TransferParams = TransferParams(),
    seed: int = 0,
    cache: LRUCache | None = None,
) -> TransferResult:
    """Algorithm 1 of the paper.

    Args:
        model: :class:`~fmgrasp_env.grasping.grasp_model.GraspModel` on the source.
        target_vertices: ``(n_t, 3)`` target surface Y in the world frame.
        target_faces: ``(m_t, 3)``.
        source_to_target: ``(n_s,)`` for each source vertex its matched target vertex.
        reachable: IK check of a tool pose.
        params: every parameter, and the stages left out.
        seed: seed of the robust fits and the re-planning search.
        cache: where source-only work is kept (default: the process-wide one).

    Raises:
        EmptyRegionError: the model has no grasps or no region vertices.
        UnreachableGraspError: none of the first ``max_grasps`` transferred grasps is
            reachable, under the staged fit nor (``upright_retry``) its yaw-only refit.
    """
    grasps = model.grasps
    if len(grasps) == 0 or len(model.region_vertex_ids) < 3:
        raise EmptyRegionError(f"grasp model of {model.region_name or 'region'} has no grasps")
    ctx = TransferContext(
        model, target_vertices, target_faces, np.asarray(source_to_target), params,
        cache if cache is not None else default_source_cache(), seed,
    )  # fmt: skip
    best = fit_region(ctx, seed)
    info: dict[str, Any] = {
        "region_residual": best.fit.rms,
        "inlier_fraction": float(best.fit.inliers.mean()),
        **best.info,
    }
    return _walk(ctx, best, info, reachable)


def _contacts_map(ctx: TransferContext, T: np.ndarray) -> np.ndarray:
    """The map with the region's matches read off the fit (``contacts_from_fit``)."""
    s2t = np.array(ctx.source_to_target, copy=True)
    if ctx.params.enabled("contacts_from_fit"):
        s2t[ctx.region_ids] = ctx.target_tree.query(transform_points(T, ctx.region_points))[1]
    return s2t


def _first_reachable(T: np.ndarray, grasps: np.ndarray, reachable: Reachable) -> int:
    """Index of the first of ``grasps (n, 4, 4)`` whose transfer ``T g`` passes IK, or -1."""
    for i, g in enumerate(grasps):
        if reachable(T @ g):
            return i
    return -1


def _walk(
    ctx: TransferContext, best: RegionFit, info: dict[str, Any], reachable: Reachable
) -> TransferResult:
    """Steps 3-5: the IK walk over the ranked grasps, then the local re-planning."""
    params, model, T = ctx.params, ctx.model, best.T
    grasps = model.grasps
    tv, tf = ctx.target_vertices, ctx.target_faces
    n = min(params.max_grasps, len(grasps))
    chosen = _first_reachable(T, grasps.T_world_tool[:n], reachable)
    tried = n if chosen < 0 else chosen + 1
    retry = params.enabled("upright_retry")
    if retry:
        info["upright_retry"] = 0.0
    if chosen < 0 and retry:
        T_up = params.upright_retry(best, ctx)
        chosen = _first_reachable(T_up, grasps.T_world_tool[:n], reachable)
        if chosen >= 0:
            T = T_up
            tried = n + chosen + 1
            info["upright_retry"] = 1.0
    if chosen < 0:
        retried = " (and turned about the table normal only)" if retry else ""
        raise UnreachableGraspError(
            f"none of the first {n} transferred grasps of {model.region_name or 'the region'} "
            f"passes the IK check{retried}"
        )
    s2t = _contacts_map(ctx, T)
    g_Y = T @ grasps.T_world_tool[chosen]
    opening = float(grasps.opening[chosen])
    p_Y = matched_contacts(model, chosen, tv, s2t)
    info.update(grasp_index=chosen, grasps_tried=tried)
    if not params.enabled("replan"):
        c, _ = finger_contacts(tv, tf, g_Y, opening)
        err = float(np.linalg.norm(c - p_Y, axis=1).mean())
        info.update(contact_error_before=err, contact_error_after=err)
        return TransferResult(g_Y, opening, T, chosen, p_Y, info)
    replan_params = dataclasses.replace(params.replan, seed=ctx.seed)
    rp = replan_transferred(model, chosen, T, p_Y, opening, tv, tf, reachable, replan_params)
    info.update(
        contact_error_before=rp.contact_error_before,
        contact_error_after=rp.contact_error_after if rp.reachable else rp.contact_error_before,
    )
    final = rp.T_world_tool if rp.reachable else g_Y
    return TransferResult(final, opening, T, chosen, p_Y, info)
