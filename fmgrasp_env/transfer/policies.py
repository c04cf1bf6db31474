"""Transfer policies: how a grasp planned on the source becomes a grasp on the deformed target.

A policy implements :class:`TransferPolicy`: given a :class:`~fmgrasp_env.envs.task.GraspTask` and an
IK check, return a :class:`Grasp`. The provided ones differ only in the correspondence they feed to
the same transfer and re-planning (:func:`fmgrasp_env.transfer.algorithm.transfer_grasp`), as in the paper:

- :class:`FunctionalMapPolicy` — ``correspondence.match(..., method="fm")``;
- :class:`CPDPolicy`, :class:`ICPPolicy` — the paper's baselines, started from the aligned
  centroids;
- :class:`CPDGlobalPolicy`, :class:`ICPGlobalPolicy` (``cpd_global``, ``icp_global``) — the same
  baselines started from a global rigid alignment (FPFH + RANSAC + point-to-plane ICP,
  ``init="global"``), as a practitioner runs them on a target at an unknown yaw;
- :class:`OraclePolicy` — the ground-truth correspondence, the upper bound that separates
  correspondence errors from planning and physics errors.

:func:`make_policy` also makes users' policies, by import path (``mypkg.mod:MyPolicy``) or by the
name an installed package declares in the ``fmgrasp.policies`` entry-point group
(:mod:`fmgrasp_env.transfer.plugins`).
"""

from __future__ import annotations

import dataclasses
import inspect
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any, ClassVar, Protocol, runtime_checkable

import numpy as np

from fmgrasp_env.caching import LRUCache, array_digest
from fmgrasp_env.envs.task import GraspTask
from fmgrasp_env.errors import (
    FMGraspError,
    InvalidParameterError,
    PolicyConstructionError,
    PolicyTypeError,
)
from fmgrasp_env.transfer import plugins
from fmgrasp_env.transfer.algorithm import TransferResult, transfer_grasp
from fmgrasp_env.transfer.params import STAGES, TransferParams
from fmgrasp_env.transfer.replan import ReplanParams

__all__ = [
    "POLICIES",
    "CPDGlobalPolicy",
    "CPDPolicy",
    "CorrespondencePolicy",
    "FunctionalMapPolicy",
    "Grasp",
    "ICPGlobalPolicy",
    "ICPPolicy",
    "OraclePolicy",
    "TransferPolicy",
    "check_policy_name",
    "make_policy",
    "split_policy_name",
]

Reachable = Callable[[np.ndarray], bool]


@dataclass(frozen=True, eq=False)
class Grasp:
    """A grasp for the environment to execute.

    Attributes:
        T_world_tool: ``(4, 4)`` tool pose (z = approach, y = closing axis), world frame.
        opening: jaw opening before closing, m.
        info: diagnostics (timings, residuals, ...) copied into the trial's record.
    """

    T_world_tool: np.ndarray
    opening: float
    info: dict[str, Any] = field(default_factory=dict)

    def to_action(self) -> np.ndarray:
        """The environment's action: position (3), quaternion w x y z (4), opening (1)."""
        from scipy.spatial.transform import Rotation

        x, y, z, w = Rotation.from_matrix(self.T_world_tool[:3, :3]).as_quat()
        return np.concatenate([self.T_world_tool[:3, 3], [w, x, y, z], [self.opening]])


@runtime_checkable
class TransferPolicy(Protocol):
    """What a user implements to plug in their own transfer method."""

    name: str

    def plan(self, task: GraspTask, reachable: Reachable) -> Grasp:
        """Return the grasp to execute on ``task``'s target (raise FMGraspError to give up)."""
        ...


class CorrespondencePolicy:
    """The paper's transfer (Kabsch, IK walk, re-planning) on top of a point-to-point map.

    Subclasses implement :meth:`source_to_target`.
    """

    name = "correspondence"

    def __init__(
        self,
        *,
        replan: ReplanParams | None = ReplanParams(),
        seed: int = 0,
        transfer: TransferParams | None = None,
    ) -> None:
        """
        Args:
            replan: the re-planning's parameters; None leaves re-planning out.
            seed: seed of the transfer (robust fits, re-planning search).
            transfer: every transfer parameter and the stages left out (default
                :class:`~fmgrasp_env.transfer.params.TransferParams`); ``replan`` overrides
                its re-planning parameters.
        """
        params = transfer if transfer is not None else TransferParams()
        if replan is None:
            params = params.without("replan")
        elif replan != params.replan:
            params = dataclasses.replace(params, replan=replan)
        self.transfer = params
        self.seed = seed

    @property
    def replan(self) -> ReplanParams | None:
        """The re-planning's parameters (None: re-planning left out)."""
        return self.transfer.replan if self.transfer.enabled("replan") else None

    def source_to_target(self, task: GraspTask) -> tuple[np.ndarray, dict[str, float]]:
        """``(n_source,)`` target vertex matched to each source vertex, and stage timings."""
        raise NotImplementedError

    def plan(self, task: GraspTask, reachable: Reachable) -> Grasp:
        t0 = time.perf_counter()
        s2t, timings = self.source_to_target(task)
        t1 = time.perf_counter()
        res: TransferResult = transfer_grasp(
            task.grasp_model,
            task.target_mesh.vertices,
            task.target_mesh.faces,
            s2t,
            reachable,
            params=self.transfer,
            seed=self.seed,
        )
        t2 = time.perf_counter()
        info: dict[str, Any] = {
            **res.info,
            "time_correspondence": t1 - t0,
            "time_transfer": t2 - t1,
        }
        info.update({f"time_{k}": v for k, v in timings.items()})
        if "cached" in timings:
            info["map_reused"] = 1.0  # the map of an earlier plan on the same meshes
        gt = task.ground_truth_source_to_target
        if gt is not None:
            # Diagnostic only (never used to plan): how far the region's matches are from truth.
            ids = task.grasp_model.region_vertex_ids
            V = task.target_mesh.vertices
            info["region_match_error"] = float(
                np.linalg.norm(V[s2t[ids]] - V[gt[ids]], axis=1).mean()
            )
        return Grasp(res.T_world_tool, res.opening, info)


#: Maps computed in this process, by content of both meshes, method and options (a map is a
#: deterministic function of them), so that the variants of one trial share one computation.
MATCH_CACHE = LRUCache(4)


class _MatchPolicy(CorrespondencePolicy):
    method = ""
    #: ``correspondence.match`` options this policy passes unless the caller overrides them.
    default_options: ClassVar[Mapping[str, Any]] = MappingProxyType({})
    #: Stages of the correspondence a policy name can leave out (``fm-orientation``): each name
    #: maps to the ``correspondence.match`` options that leave it out, applied in this order.
    switches: ClassVar[Mapping[str, Mapping[str, Any]]] = MappingProxyType({})

    def __init__(
        self,
        *,
        replan: ReplanParams | None = ReplanParams(),
        seed: int = 0,
        transfer: TransferParams | None = None,
        **match_options: Any,
    ) -> None:
        super().__init__(replan=replan, seed=seed, transfer=transfer)
        self.match_options = {**self.default_options, **match_options}
        #: The :class:`correspondence.Correspondence` of the last :meth:`plan` (for pictures).
        self.last_correspondence: Any = None

    def source_to_target(self, task: GraspTask) -> tuple[np.ndarray, dict[str, float]]:
        """The map of ``correspondence.match``; a map this process already computed for the
        same meshes and options (an ablation's variants of one trial differ only after it) is
        reused from :data:`MATCH_CACHE`, with ``timings`` ``{"cached": 0.0}``."""
        import correspondence as cr

        source, target = task.source_mesh_world, task.target_mesh
        key = array_digest(
            source.vertices, source.faces, target.vertices, target.faces, self.method,
            repr(sorted(self.match_options.items())),
        )  # fmt: skip
        res = MATCH_CACHE.peek("match", key)
        if res is not None:
            self.last_correspondence = res
            return np.asarray(res.source_to_target, dtype=np.int64), {"cached": 0.0}
        res = cr.match(source, target, method=self.method, **self.match_options)
        MATCH_CACHE.put("match", key, res)
        self.last_correspondence = res
        return np.asarray(res.source_to_target, dtype=np.int64), dict(res.timings)


class FunctionalMapPolicy(_MatchPolicy):
    """Functional-map correspondence (the paper's method, our pipeline): the library's defaults
    (:class:`correspondence.FMOptions`) with the cue of an object resting on the table, and no
    ranking of the sign-flip symmetry candidates (the energy minimiser is kept).

    * ``upright=5.0``: each vertex's height above the surface's lowest point joins the
      descriptors (soft bins). Intrinsic descriptors cannot tell the top of a flat object from
      its bottom, so a pliers could be matched turned over (its halves swapped) and a cord's
      cross-sections twisted; heights above the table can, and they do not depend on where or
      at what heading the object lies. Chosen on the dev split (48 targets, planning only, ideal
      sensor): region matches more than 20 mm off 20 -> 9, median error 8.8 -> 6.2 mm; without
      it (the ablation's ``table_heights``) the dev split's flips go 11 -> 25 of 48 and its part
      test 45 -> 41 (2026-12-25).
    * ``symmetry="off"``: the ranking of the symmetry candidates by one turn about the vertical
      and a shift (``symmetry="yaw"``, :func:`correspondence.symmetry.yaw_residual`) was the
      default until the ablation of 2026-12-25 left it out to 3 more checks on test and 18 on
      validation (flips 15 -> 14 and 15 -> 13) and 1 more on dev; over four ablation runs it
      cost 21 checks (``docs/decisions.md``). The library keeps the option.
    * ``extrinsic_start="registered"``: one more start, the map of each target vertex to the
      nearest source vertex after a rigid alignment of the source onto the target (FPFH +
      RANSAC + ICP), beside the 30-function start (``correspondence.FMOptions``). The two
      placements differ, but a rigid fit of a deformed object still lands each part near
      itself, where the intrinsic energy may swap a pliers' halves or turn a cord end for end.
      Chosen on the dev split (48 targets, planning only): region matches more than 20 mm off
      12 -> 5, median error 6.5 -> 5.7 mm, +0.17 s per match.
    """

    name = "fm"
    method = "fm"
    default_options: ClassVar[Mapping[str, Any]] = MappingProxyType(
        {"upright": 5.0, "symmetry": "off", "extrinsic_start": "registered"}
    )
    #: The symmetry cues and refinement of the map, each switchable for the ablation:
    #: ``orientation`` the orientation-preserving term of Ren et al., ``table_heights`` the
    #: heights above the table among the descriptors, ``bijective`` the map's consistency with
    #: its inverse in the refinement (plain ZoomOut instead), ``registered_start`` the
    #: nearest-point start after a rigid alignment (the 20- and 30-function starts instead).
    switches: ClassVar[Mapping[str, Mapping[str, Any]]] = MappingProxyType(
        {
            "orientation": MappingProxyType({"orientation": "none"}),
            "table_heights": MappingProxyType({"upright": 0.0}),
            "bijective": MappingProxyType({"refine": "zoomout"}),
            "registered_start": MappingProxyType({"extrinsic_start": "off"}),
        }
    )


class CPDPolicy(_MatchPolicy):
    """Non-rigid Coherent Point Drift on the vertex sets (paper baseline)."""

    name = "cpd"
    method = "cpd"


class ICPPolicy(_MatchPolicy):
    """Rigid ICP with open3d (paper baseline)."""

    name = "icp"
    method = "icp"


class CPDGlobalPolicy(CPDPolicy):
    """CPD started from a global rigid alignment (``init="global"``) instead of the centroids."""

    name = "cpd_global"
    default_options: ClassVar[Mapping[str, Any]] = MappingProxyType({"init": "global"})


class ICPGlobalPolicy(ICPPolicy):
    """ICP started from a global rigid alignment (``init="global"``) instead of the centroids."""

    name = "icp_global"
    default_options: ClassVar[Mapping[str, Any]] = MappingProxyType({"init": "global"})


class OraclePolicy(CorrespondencePolicy):
    """Ground-truth correspondence: same transfer, perfect map (upper bound)."""

    name = "oracle"

    def source_to_target(self, task: GraspTask) -> tuple[np.ndarray, dict[str, float]]:
        if task.ground_truth_source_to_target is None:
            raise FMGraspError("OraclePolicy needs a task with ground truth; this one has none")
        return task.ground_truth_source_to_target, {}


#: Policy classes by name, for the CLI and ``make_policy``. Names hold no ``-``: it starts the
#: transfer stages a name leaves out (:func:`split_policy_name`).
POLICIES: dict[str, type[CorrespondencePolicy]] = {
    "fm": FunctionalMapPolicy,
    "cpd": CPDPolicy,
    "icp": ICPPolicy,
    "oracle": OraclePolicy,
    "cpd_global": CPDGlobalPolicy,
    "icp_global": ICPGlobalPolicy,
}


def split_policy_name(name: str) -> tuple[str, tuple[str, ...]]:
    """A policy name and the transfer stages it leaves out: ``"fm-replan"`` → ``("fm", ("replan",))``."""
    base, *stages = name.split("-")
    return base, tuple(stages)


def policy_switches(cls: type) -> Mapping[str, Mapping[str, Any]]:
    """The correspondence stages a policy class's name can leave out (empty for most)."""
    return getattr(cls, "switches", MappingProxyType({}))


def _split_stages(cls: type, stages: tuple[str, ...]) -> tuple[tuple[str, ...], tuple[str, ...]]:
    """``stages`` as (correspondence switches of ``cls``, transfer stages), each validated.

    Raises:
        InvalidParameterError: a name that is neither (the message lists both kinds).
    """
    switches = policy_switches(cls)
    own = tuple(s for s in stages if s in switches)
    rest = tuple(s for s in stages if s not in switches)
    bad = [s for s in rest if s not in STAGES]
    if bad:
        valid = ", ".join((*STAGES, *switches))
        raise InvalidParameterError(
            f"unknown transfer stage {', '.join(map(repr, bad))}; valid: {valid}"
        )
    return own, rest


def _leave_out(kwargs: dict[str, Any], stages: tuple[str, ...], cls: type) -> None:
    """Put ``stages`` into a policy's constructor keywords: its own correspondence switches as
    match options (in the class's order), the rest into ``transfer=`` (validated)."""
    own, rest = _split_stages(cls, stages)
    switches = policy_switches(cls)
    for name in switches:
        if name in own:
            kwargs.update(switches[name])
    if rest:
        kwargs["transfer"] = (kwargs.pop("transfer", None) or TransferParams()).without(*rest)


def check_policy_name(name: str) -> None:
    """Raise unless :func:`make_policy` can make ``name`` (a user's policy is made once to see).

    Warns once if an installed entry point declares a provided policy's name: the provided
    one wins.

    Raises:
        PolicyError: unknown name (the message lists the valid ones), or a user's policy that
            does not import, is not a policy or whose constructor fails
            (:func:`make_policy`).
        InvalidParameterError: unknown stage (the message lists the valid ones), or stages
            left out of a policy that has none.
    """
    base, stages = split_policy_name(name)
    if base in POLICIES:
        plugins.warn_if_shadowed(base)
        _split_stages(POLICIES[base], stages)
    else:
        make_policy(name, seed=0)


def _make_user_policy(name: str, **kwargs: Any) -> TransferPolicy:
    """An import path's or entry point's policy (the rules: :func:`make_policy`)."""
    base, stages = split_policy_name(name)
    factory, origin = plugins.find_policy(name, base, provided=POLICIES)
    is_class = inspect.isclass(factory)
    if is_class and not callable(getattr(factory, "plan", None)):
        raise PolicyTypeError(
            f"{origin}: class {factory.__qualname__} has no plan(task, reachable)"
        )
    if not callable(factory):
        raise PolicyTypeError(
            f"{origin} is a {type(factory).__name__}, neither a policy class nor a factory"
        )
    if stages:
        if not (is_class and issubclass(factory, CorrespondencePolicy)):
            raise InvalidParameterError(
                f"{origin}: transfer stages ({', '.join(stages)}) can be left out only of the "
                "provided policies and of CorrespondencePolicy subclasses"
            )
        _leave_out(kwargs, stages, factory)
    if "seed" in kwargs and not plugins.accepts(factory, "seed"):
        del kwargs["seed"]
    try:
        policy = factory(**kwargs)
    except Exception as exc:
        raise PolicyConstructionError(
            f"{origin}: {factory.__qualname__}({', '.join(f'{k}=...' for k in kwargs)}) raised "
            f"{type(exc).__name__}: {' '.join(str(exc).split())}"
        ) from exc
    if not callable(getattr(policy, "plan", None)):
        raise PolicyTypeError(
            f"{origin}: {factory.__qualname__}() returned an instance of {type(policy).__name__}, "
            "which has no plan(task, reachable)"
        )
    transfer_stages = _split_stages(factory, stages)[1] if stages else ()
    if transfer_stages and any(policy.transfer.enabled(s) for s in transfer_stages):
        raise PolicyConstructionError(
            f"{origin}: its constructor does not pass transfer= on to CorrespondencePolicy, "
            f"so {', '.join(stages)} cannot be left out"
        )
    return policy


def make_policy(name: str, **kwargs: Any) -> TransferPolicy:
    """A policy by name: a provided one, an installed entry point or an import path.

    - A provided name (``fm``, ``cpd``, ``icp``, ``oracle``, ``cpd_global``, ``icp_global``)
      makes that class with ``kwargs``. Provided names win over entry points of the same name.
    - The name of an entry point in the ``fmgrasp.policies`` group, or an import path
      ``module:attr`` (the module is also searched for in the current directory), names a
      class implementing :class:`TransferPolicy` or a factory returning one. It is called with
      ``kwargs``, but without ``seed`` unless its signature takes it.

    A name may leave transfer stages out, each after a ``-``: ``"fm-replan-surface_refine"``
    is :class:`FunctionalMapPolicy` with ``TransferParams(disable=("replan", "surface_refine"))``
    (the stage names: :data:`~fmgrasp_env.transfer.params.STAGES`); a policy class's own
    correspondence switches (:attr:`FunctionalMapPolicy.switches`: ``fm-orientation``) become its
    match options. A provided policy keeps that
    name. A user's policy can leave stages out only if it is a :class:`CorrespondencePolicy`
    subclass; they reach it as its ``transfer=`` argument.

    Raises:
        PolicyError: see :func:`check_policy_name`.
        InvalidParameterError: see :func:`check_policy_name`.
    """
    base, stages = split_policy_name(name)
    if base not in POLICIES:
        return _make_user_policy(name, **kwargs)
    _leave_out(kwargs, stages, POLICIES[base])
    policy = POLICIES[base](**kwargs)
    policy.name = name
    return policy
