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

from pipeline.errors import UserError
from pipeline.run_folder import ENDPOINTS as STAGE3
from pipeline.run_folder import INITIAL_VIEWS as STAGE1
from pipeline.run_folder import QA as STAGE5
from pipeline.run_folder import TRAJECTORIES as STAGE4
from pipeline.run_folder import RunFolder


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
        self.folder = RunFolder(run_dir)
        self.run = self.folder.root
        if not self.run.is_dir():
            raise UserError(f"{self.run}: no such run folder")
        need = {"endpoints": STAGE3, "qa": STAGE5, "episodes": STAGE4, "status": STAGE3}[kind]
        if not self.folder.units(need):
            raise UserError(f"{self.folder.stage_dir(need)}: no stage records (run `fgeqa run SPEC --out {self.run}` first)")
        self._records: dict[tuple[str, str], dict | None] = {}

    @property
    def max_answer_chars(self) -> int:
        """The run spec's limit on answers (a reviewer's correction obeys it too)."""
        from pipeline.spec import SpecError, load_spec
        try:
            return load_spec(self.folder.spec_path).qa.max_answer_chars
        except SpecError:
            from pipeline.world.scene import MAX_ANSWER_CHARS
            return MAX_ANSWER_CHARS

    def contents(self, kind: str) -> dict[str, str]:
        """Every item of ``kind`` the run holds now, with the hash of what a reviewer judges."""
        from pipeline.decisions import current_items
        return current_items(self.run, kind)

    def record(self, stage: str, unit: str) -> dict | None:
        k = (stage, unit)
        if k not in self._records:
            p = self.folder.record_path(stage, unit)
            try:
                self._records[k] = json.loads(p.read_text())
            except FileNotFoundError:
                self._records[k] = None
            except json.JSONDecodeError as e:
                raise UserError(f"{p}: not valid JSON ({e})") from None
        return self._records[k]

    def units(self, stage: str = STAGE3) -> list[str]:
        return sorted(rec.get("unit", u) for u in self.folder.units(stage)
                      if (rec := self.record(stage, u)) is not None)

    # -- endpoints ------------------------------------------------------------------------------
    def targets(self) -> list[Target]:
        out = []
        for u in self.units(STAGE3):
            rec = self.record(STAGE3, u)
            out.append(Target(u, rec, sorted(rec.get("candidates", []), key=lambda c: c["index"])))
        return out

    def image_path(self, stage: str, rel: str) -> Path:
        return self.folder.path(stage, rel)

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
                out.append({"id": e["id"], "unit": u, "episode": e, "mcap": self.folder.path(STAGE4, r4["mcap"]),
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
