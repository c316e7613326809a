"""What there is to review in a run folder, read from the stage records.

- endpoints: every stage-3 candidate (``<unit>/cNN``), grouped by target;
- qa: every generated QA that passed the self-consistency filter (a human decision only matters
  for those; ``--all`` lists the rest too), with its endpoint and the episodes flying to it;
- episodes: every stage-4 episode that has QA left after stage 5 (the candidates for publishing,
  whether or not a reviewer already marked them defective); all stage-4 episodes without stage 5.
"""
from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

STAGE1, STAGE3, STAGE4, STAGE5 = "1_initial_views", "3_endpoints", "4_trajectories", "5_qa"


def _user_error(msg: str):
    from pipeline.errors import UserError
    return UserError(msg)


@dataclass
class Target:
    unit: str
    record: dict
    candidates: list[dict] = field(default_factory=list)

    def __post_init__(self):
        self.ids = [c["id"] for c in self.candidates]


class RunData:
    """Read-only access to a run folder's stage records (cached per process)."""

    def __init__(self, run_dir: Path, kind: str = "endpoints"):
        self.run = Path(run_dir)
        if not self.run.is_dir():
            raise _user_error(f"{self.run}: no such run folder")
        need = {"endpoints": STAGE3, "qa": STAGE5, "episodes": STAGE4, "status": STAGE3}[kind]
        d = self.run / "stages" / need
        if not d.is_dir() or not any(d.glob("*.json")):
            raise _user_error(f"{d}: no stage records (run `fgeqa run SPEC --out {self.run}` first)")
        self._records: dict[tuple[str, str], dict | None] = {}

    def stage_dir(self, stage: str) -> Path:
        return self.run / "stages" / stage

    def record(self, stage: str, unit: str) -> dict | None:
        k = (stage, unit)
        if k not in self._records:
            p = self.stage_dir(stage) / f"{unit.replace('/', '__')}.json"
            try:
                self._records[k] = json.loads(p.read_text())
            except FileNotFoundError:
                self._records[k] = None
            except json.JSONDecodeError as e:
                raise _user_error(f"{p}: not valid JSON ({e})") from None
        return self._records[k]

    def units(self, stage: str = STAGE3) -> list[str]:
        out = []
        for p in sorted(self.stage_dir(stage).glob("*.json")):
            rec = self.record(stage, p.stem.replace("__", "/"))
            if rec is not None:
                out.append(rec.get("unit", p.stem.replace("__", "/")))
        return sorted(out)

    # -- endpoints ------------------------------------------------------------------------------
    def targets(self) -> list[Target]:
        out = []
        for u in self.units(STAGE3):
            rec = self.record(STAGE3, u)
            out.append(Target(u, rec, sorted(rec.get("candidates", []), key=lambda c: c["index"])))
        return out

    def image_path(self, stage: str, rel: str) -> Path:
        return self.stage_dir(stage) / rel

    # -- QA --------------------------------------------------------------------------------------
    def qa_items(self, include_all: bool = False) -> list[dict]:
        """[{id, unit, endpoint, candidate, qa, episodes: [{episode, start_view, kept}]}]."""
        out = []
        for u in self.units(STAGE5):
            r5 = self.record(STAGE5, u)
            r3 = self.record(STAGE3, u) or {"candidates": []}
            r4 = self.record(STAGE4, u) or {"episodes": []}
            r1 = self.record(STAGE1, u) or {"views": []}
            cands = {c["id"]: c for c in r3["candidates"]}
            views = {v["id"]: v for v in r1["views"]}
            kept = {eid: {q["id"] for q in qs} for eid, qs in r5.get("qa", {}).items()}
            for g in r5.get("generated", []):
                sc = g.get("filters", {}).get("self_consistency", {})
                if not include_all and not sc.get("ok", False):
                    continue
                eps = [{"episode": e["id"], "start_view": views.get(e["start"]), "kept": g["id"] in kept.get(e["id"], set())}
                       for e in r4["episodes"] if e["endpoint"] == g["endpoint"]]
                out.append({"id": g["id"], "unit": u, "endpoint": g["endpoint"], "candidate": cands.get(g["endpoint"]),
                            "qa": g, "episodes": eps})
        return out

    # -- episodes -----------------------------------------------------------------------------------
    def episode_items(self) -> list[dict]:
        """[{id, unit, episode (stage-4 meta), mcap (path), qa: [kept QA]}]."""
        out = []
        for u in self.units(STAGE4):
            r4 = self.record(STAGE4, u)
            r5 = self.record(STAGE5, u)
            for e in r4["episodes"]:
                qa = (r5 or {}).get("qa", {}).get(e["id"], [])
                if r5 is not None and not qa:
                    continue
                out.append({"id": e["id"], "unit": u, "episode": e, "mcap": self.stage_dir(STAGE4) / r4["mcap"],
                            "qa": qa, "endpoint": self._candidate(u, e["endpoint"])})
        return out

    def _candidate(self, unit: str, cid: str) -> dict | None:
        r3 = self.record(STAGE3, unit) or {"candidates": []}
        return next((c for c in r3["candidates"] if c["id"] == cid), None)

    # -- all ---------------------------------------------------------------------------------------
    def item_ids(self, kind: str) -> list[str]:
        if kind == "endpoints":
            return [cid for t in self.targets() for cid in t.ids]
        if kind == "qa":
            return [q["id"] for q in self.qa_items(include_all=True)]
        if kind == "episodes":
            return [e["id"] for e in self.episode_items()]
        raise ValueError(kind)
