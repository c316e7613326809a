"""The families of paths a recorded flight may take, tried in order until one does not collide.

Its own module below both the spec (which validates ``trajectory.first`` against the names) and
the planner (``pipeline.trajectory``, which flies them), so neither imports the other for them.
"""
from __future__ import annotations

from dataclasses import dataclass, replace


@dataclass(frozen=True)
class Variant:
    """A family of paths. ``orbit`` paths circle the target (which way round, how high an arc);
    ``lift`` paths are a cubic Bezier that rises straight up from the start, crosses above the
    obstacles and comes straight down onto the endpoint (for street canyons and tree cover).
    ``held`` orbits keep the higher end's height through the middle (``TrajectorySpec.altitude``);
    ``look_ahead_deg`` is the spec's look-ahead (``TrajectorySpec.look_ahead_deg``), flown along."""
    name: str
    long_way: bool = False
    arc_m: float = 0.0
    lift_m: float = 0.0        # > 0: a lift path, its control points this far above the higher end
    held: bool = False
    look_ahead_deg: float = 0.0


# Tried in order; the first that does not collide is flown.
VARIANTS = (Variant("direct"), Variant("arc4", arc_m=4.0), Variant("long_way", long_way=True),
            Variant("lift6", lift_m=6.0), Variant("arc8", arc_m=8.0), Variant("lift12", lift_m=12.0),
            Variant("long_way_arc8", long_way=True, arc_m=8.0), Variant("lift20", lift_m=20.0),
            Variant("lift30", lift_m=30.0))


VARIANT_NAMES = tuple(v.name for v in VARIANTS)


def variants(altitude: str = "linear", first: str = "", look_ahead_deg: float = 0.0) -> tuple[Variant, ...]:
    """``VARIANTS`` with the spec's altitude profile (``TrajectorySpec.altitude``) and look-ahead,
    the one named ``first`` (``TrajectorySpec.first``) moved to the front."""
    vs = sorted(VARIANTS, key=lambda v: v.name != first) if first else VARIANTS
    return tuple(replace(v, held=altitude != "linear", look_ahead_deg=look_ahead_deg) for v in vs)
