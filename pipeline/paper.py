"""The paper's reported dataset figures that the toolkit checks itself against, in one place.

``fgeqa plan`` and ``fgeqa stats`` compare a spec's planned and a run's actual trajectory lengths
with ``TRAJECTORY_MEAN_M``; the environment balance with ``MAX_ENVIRONMENT_SHARE``.
"""
from __future__ import annotations

# "both simulated and real-world perception flights average between 35 and 45 meters" (Fig. 5f)
TRAJECTORY_MEAN_M = (35.0, 45.0)
TRAJECTORY_FIGURE = "Fig. 5f"
# the largest of the nine environments holds "roughly 20%" of the 40K episodes (Fig. 5e)
MAX_ENVIRONMENT_SHARE = 0.20


def within_paper_mean(mean_m: float) -> bool:
    lo, hi = TRAJECTORY_MEAN_M
    return lo <= mean_m <= hi


def paper_mean_text() -> str:
    lo, hi = TRAJECTORY_MEAN_M
    return f"{lo:g}–{hi:g} m"
