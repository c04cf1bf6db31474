"""The validation families: held out from every tuning decision, hard for intrinsic matching.

The four dataset families (:data:`~fmgrasp_env.assets.families.FAMILY_TYPES`) are the ones the
pipeline was tuned on (``docs/decisions.md``). These four were added afterwards and are never
used for tuning; each has a near-symmetry that the Laplacian spectrum cannot resolve: a mirror
plane (crab), a five-fold rotation (starfish), two near-mirror halves (tongs) and two near-alike
ends (hose).
"""

from fmgrasp_env.assets.families.base import Family
from fmgrasp_env.assets.families.crab import Crab
from fmgrasp_env.assets.families.hose import Hose
from fmgrasp_env.assets.families.starfish import Starfish
from fmgrasp_env.assets.families.tongs import Tongs

#: Validation family registry, in the dataset's order.
VALIDATION_TYPES: dict[str, type[Family]] = {
    "crab": Crab,
    "starfish": Starfish,
    "tongs": Tongs,
    "hose": Hose,
}

__all__ = ["VALIDATION_TYPES", "Crab", "Hose", "Starfish", "Tongs"]
