"""A flight as a unit of the run folder: its id, and the imported flights publish adds to a run."""
from __future__ import annotations

from ..run_folder import QA, RunFolder
from ..spec import ScenePlan
from ..stage import Unit
from . import SCENE_PREFIX

DOMAIN = "real"


def unit_id(flight_id: str) -> str:
    return f"{SCENE_PREFIX}{flight_id}/t0"


def make_unit(uid: str, environment: str = DOMAIN) -> Unit:
    return Unit(uid, ScenePlan(id=uid.split("/")[0], environment=environment, seed=0, n_targets=1), 0)


def real_units(folder: RunFolder) -> list[Unit]:
    """The imported flights of a run folder (publish adds them to a simulated run's targets)."""
    out = []
    for uid in folder.units(QA):
        rec = folder.record(QA, uid) or {}
        if rec.get("domain") == DOMAIN:
            out.append(make_unit(uid, rec.get("environment", DOMAIN)))
    return out
