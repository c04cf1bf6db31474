"""Every parameter of the transfer in one frozen :class:`TransferParams`, and the switches that
leave its stages out."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any

from fmgrasp_env.errors import InvalidParameterError
from fmgrasp_env.transfer.replan import ReplanParams
from fmgrasp_env.transfer.stages import (
    SlenderRoll,
    SurfaceRefine,
    SymmetryTurn,
    UprightRetry,
)

__all__ = ["STAGES", "RobustFitParams", "TransferParams"]

#: The stages that can be left out, in the order the transfer runs them.
STAGES = (
    "slender_roll",
    "symmetry_turn",
    "surface_refine",
    "upright_retry",
    "contacts_from_fit",
    "replan",
)

_FIT_STAGES = ("slender_roll", "symmetry_turn", "surface_refine")


@dataclass(frozen=True)
class RobustFitParams:
    """The robust rigid fit of the region's matches (RANSAC, then Tukey-weighted Kabsch).

    Attributes:
        n_hypotheses: RANSAC samples.
        refine_iters: reweighted Kabsch iterations.
    """

    n_hypotheses: int = 200
    refine_iters: int = 10


@dataclass(frozen=True)
class TransferParams:
    """Parameters of :func:`~fmgrasp_env.transfer.algorithm.transfer_grasp`.

    Each stage is a field holding its own frozen parameters; ``disable`` leaves stages out by
    name (see :data:`STAGES`). ``contacts_from_fit`` reads the region's matches, and so the
    contacts the re-planning aims at, off the final fit rather than off the map; ``replan`` is
    the paper's local re-planning (eq. 2).

    Attributes:
        fit: the robust fit.
        slender_roll, symmetry_turn, surface_refine: fit stages, in this order.
        upright_retry: the yaw-only refit tried when no transferred grasp passes the IK check.
        replan: the local re-planning's weights and search; its seed is the transfer's.
        ring_width: the ring of source vertices around the region that symmetry_turn
            consults, m.
        max_grasps: ranked grasps tried by the IK check before giving up.
        disable: names of stages left out.
    """

    fit: RobustFitParams = field(default_factory=RobustFitParams)
    slender_roll: SlenderRoll = field(default_factory=SlenderRoll)
    symmetry_turn: SymmetryTurn = field(default_factory=SymmetryTurn)
    surface_refine: SurfaceRefine = field(default_factory=SurfaceRefine)
    upright_retry: UprightRetry = field(default_factory=UprightRetry)
    replan: ReplanParams = field(default_factory=ReplanParams)
    ring_width: float = 0.05
    max_grasps: int = 50
    disable: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        disable = (self.disable,) if isinstance(self.disable, str) else tuple(self.disable)
        object.__setattr__(self, "disable", disable)
        bad = [s for s in disable if s not in STAGES]
        if bad:
            raise InvalidParameterError(
                f"unknown transfer stage {', '.join(map(repr, bad))}; valid: {', '.join(STAGES)}"
            )
        if self.max_grasps < 1:
            raise InvalidParameterError(f"max_grasps must be at least 1, got {self.max_grasps}")

    def enabled(self, name: str) -> bool:
        """Whether stage ``name`` runs."""
        if name not in STAGES:
            raise InvalidParameterError(
                f"unknown transfer stage {name!r}; valid: {', '.join(STAGES)}"
            )
        return name not in self.disable

    def fit_stages(self) -> tuple[Any, ...]:
        """The enabled fit stages, in order."""
        return tuple(getattr(self, n) for n in _FIT_STAGES if self.enabled(n))

    def without(self, *names: str) -> TransferParams:
        """A copy with ``names`` also disabled."""
        return dataclasses.replace(self, disable=tuple(dict.fromkeys((*self.disable, *names))))
