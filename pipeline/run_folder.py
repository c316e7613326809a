"""The run folder: every path a run reads or writes is spelled here and nowhere else.

    RUN/
      spec.yaml                          the spec as run
      .lock                              held while a run writes
      stages/<stage>/<unit>.json         one record per (stage, unit): a record that exists is finished
      stages/<stage>/<unit>/...          a unit's rendered views (JPEG)
      stages/<stage>/<unit>.mcap         stage 4: the unit's episodes (and 6_aggregate: its corrections)
      reviews/<kind>.jsonl               the review decision logs (``pipeline.decisions``)
      reviews/review.yaml                the reviewers' quorum
      reviews/sheets/, reviews/plots/    what the review screens draw
      cache/vlm.sqlite                   the VLM reply cache
      shards/shard-NNNNN.mcap            the published episodes; shards/generic_vqa.mcap
      manifest.json                      the dataset
      generations/<name>/                an earlier published dataset kept by ``fgeqa run --rebuild``:
                                         manifest.json, shards/, generation.json (``pipeline.generations``)
      run_report.json                    timings of the last invocation (not part of the dataset)

A unit id ("<scene_id>/t<k>") names a target across the dataset; on disk its slashes become
``__`` (``unit_filename``). Record files and unit files are written to temporary names and
renamed (``pipeline.files``). Stage folder names are the constants below; the stages and every
reader of their records use them.
"""
from __future__ import annotations

import json
from pathlib import Path

from .files import write_json_atomic

INITIAL_VIEWS = "1_initial_views"
VISIBILITY = "2_visibility"
ENDPOINTS = "3_endpoints"
TRAJECTORIES = "4_trajectories"
QA = "5_qa"
STAGE_FOLDERS = (INITIAL_VIEWS, VISIBILITY, ENDPOINTS, TRAJECTORIES, QA)
AGGREGATE = "6_aggregate"      # expert corrections of visited states, only where a spec asks (``aggregate``)

REVIEW_KINDS = ("endpoints", "qa", "episodes")


def unit_filename(unit_id: str) -> str:
    """A unit id as a file name: ``urban_block-000/t0`` -> ``urban_block-000__t0``."""
    return unit_id.replace("/", "__")


def unit_id_of(filename: str) -> str:
    return filename.replace("__", "/")


class RunFolder:
    """Paths and records of one run folder. Reading never creates anything."""

    def __init__(self, root: str | Path):
        self.root = Path(root)

    def __repr__(self) -> str:
        return f"RunFolder({str(self.root)!r})"

    def __eq__(self, other) -> bool:
        return isinstance(other, RunFolder) and other.root == self.root

    def __hash__(self) -> int:
        return hash(self.root)

    # -- top level -------------------------------------------------------------------------------
    @property
    def spec_path(self) -> Path:
        return self.root / "spec.yaml"

    @property
    def lock_path(self) -> Path:
        return self.root / ".lock"

    @property
    def manifest_path(self) -> Path:
        return self.root / "manifest.json"

    @property
    def report_path(self) -> Path:
        return self.root / "run_report.json"

    @property
    def cache_path(self) -> Path:
        return self.root / "cache" / "vlm.sqlite"

    # -- stage records and unit files ----------------------------------------------------------
    def stage_dir(self, stage: str) -> Path:
        return self.root / "stages" / stage

    def record_path(self, stage: str, unit_id: str) -> Path:
        return self.stage_dir(stage) / f"{unit_filename(unit_id)}.json"

    def unit_file(self, stage: str, unit_id: str, name: str = "", suffix: str = "") -> str:
        """A unit's file as records store it, relative to the stage folder: ``<unit>/<name>``
        for a file in the unit's folder, ``<unit><suffix>`` for one beside its record."""
        return f"{unit_filename(unit_id)}/{name}" if name else f"{unit_filename(unit_id)}{suffix}"

    def path(self, stage: str, rel: str) -> Path:
        """A path a record of ``stage`` stores (``unit_file``), made absolute."""
        return self.stage_dir(stage) / rel

    def unit_files(self, stage: str, unit_id: str) -> list[str]:
        """Every finished file of the unit in ``stage`` (as ``unit_file`` names them, sorted):
        those in its folder and those beside its record, not the record itself nor a temporary."""
        d, stem = self.stage_dir(stage), unit_filename(unit_id)
        inside = [p for p in (d / stem).rglob("*") if p.is_file()] if (d / stem).is_dir() else []
        beside = [p for p in d.glob(f"{stem}.*") if p.is_file() and p.name != f"{stem}.json"] if d.is_dir() else []
        return sorted(p.relative_to(d).as_posix() for p in inside + beside if not p.name.startswith("."))

    def record(self, stage: str, unit_id: str) -> dict | None:
        """The unit's record, or None when the unit has not finished that stage."""
        p = self.record_path(stage, unit_id)
        if not p.is_file():
            return None
        try:
            return json.loads(p.read_text())
        except json.JSONDecodeError:
            return None   # cannot happen with atomic writes; treated as not done

    def write_record(self, stage: str, unit_id: str, rec: dict) -> None:
        write_json_atomic(self.record_path(stage, unit_id), rec)

    def units(self, stage: str) -> list[str]:
        """Unit ids with a record in ``stage``, sorted."""
        d = self.stage_dir(stage)
        return sorted(unit_id_of(p.stem) for p in d.glob("*.json")) if d.is_dir() else []

    # -- reviews ---------------------------------------------------------------------------------
    @property
    def reviews_dir(self) -> Path:
        return self.root / "reviews"

    def review_log(self, kind: str) -> Path:
        if kind not in REVIEW_KINDS:
            raise ValueError(f"unknown review kind {kind!r} (one of {', '.join(REVIEW_KINDS)})")
        return self.reviews_dir / f"{kind}.jsonl"

    @property
    def review_config(self) -> Path:
        return self.reviews_dir / "review.yaml"

    def review_sheet(self, unit_id: str) -> Path:
        return self.reviews_dir / "sheets" / f"{unit_filename(unit_id)}.png"

    def review_plot(self, item_id: str) -> Path:
        return self.reviews_dir / "plots" / f"{unit_filename(item_id)}.png"

    # -- the published dataset -------------------------------------------------------------------
    @property
    def shards_dir(self) -> Path:
        return self.root / "shards"

    @property
    def new_shards_dir(self) -> Path:
        """Where publish builds the next shards before swapping them in."""
        return self.root / "shards.new"

    @staticmethod
    def shard_name(index: int) -> str:
        return f"shard-{index:05d}.mcap"

    @staticmethod
    def shard_rel(name: str) -> str:
        """A shard's path as the manifest lists it (relative to the run folder)."""
        return f"shards/{name}"

    GENERIC_VQA = "generic_vqa.mcap"

    # -- earlier generations of the published dataset ---------------------------------------------
    @property
    def generations_dir(self) -> Path:
        return self.root / "generations"

    def generation_dir(self, name: str) -> Path:
        return self.generations_dir / name

    GENERATION_FILE = "generation.json"
