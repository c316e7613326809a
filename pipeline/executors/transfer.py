"""Units that run where the run folder is not: what a job carries there and what comes back.

A worker on a node with no shared disk never opens the run folder. The driver packs a
``UnitJob`` with everything the unit reads:

- the records of its input stages (``Stage.inputs``) and, for a stage that reuses its own work
  (``Stage.reuses_record``), its previous record;
- the files of the input stages it opens (``Stage.reads_files``: the views it annotates);
- the review decisions about the unit's items (the only ones a unit applies);
- for a user scene, the scene built from its files (``RunContext.use_scene``), once per scene.

The worker (``Scratch``) lays these out in a private run folder of its own, runs the stage there
exactly as a local worker would (``Stage.execute``) and sends back a ``UnitResult``: the
record's bytes, every file the unit wrote (``RunFolder.unit_files``) and the VLM replies it
added to its cache. The driver (``apply``) writes the files, then the record last, each through
a temporary name (``pipeline.files``): a record that exists is still finished work, and a task
retried after a lost node, or a driver killed mid-write, leaves nothing half-written.

The VLM reply cache: each worker keeps one in its scratch folder for the whole run, starts from
the driver's ``RUN/cache/vlm.sqlite`` (sent once per run through the object store) and returns
the replies a unit added; the driver stores them in the run's cache before the record. So the
run's cache ends complete, and a rerun asks nothing already asked, wherever its units land.
"""
from __future__ import annotations

import shutil
import tempfile
from dataclasses import dataclass, field
from pathlib import Path, PurePosixPath

from ..files import write_atomic
from ..run_folder import REVIEW_KINDS, RunFolder
from ..stage import RunContext, Stage, Unit


@dataclass
class UnitJob:
    stage: Stage
    unit: Unit
    key: str
    records: dict[str, bytes]                   # stage -> the unit's record file, as stored
    files: dict[tuple[str, str], bytes]         # (stage, unit file) -> bytes
    decisions: dict                             # review kind -> the ``Decisions`` about this unit

    @property
    def nbytes(self) -> int:
        return sum(map(len, self.records.values())) + sum(map(len, self.files.values()))


@dataclass
class UnitResult:
    stage: str
    unit: str
    record: bytes
    files: dict[str, bytes]                     # unit file (relative to the stage folder) -> bytes
    cache_rows: list = field(default_factory=list)
    summary: dict = field(default_factory=dict)

    @property
    def nbytes(self) -> int:
        return len(self.record) + sum(map(len, self.files.values()))


class Packer:
    """On the driver: packs each unit's job from the run folder (the review decisions read once,
    when it is made: they do not change while a stage runs)."""

    def __init__(self, ctx: RunContext):
        self.folder = ctx.folder
        self.decisions = {kind: ctx.decisions(kind) for kind in REVIEW_KINDS}

    def pack(self, stage: Stage, unit: Unit, key: str) -> UnitJob:
        folder = self.folder
        wanted = list(stage.inputs) + ([stage.name] if stage.reuses_record else [])
        records = {}
        for s in wanted:
            p = folder.record_path(s, unit.id)
            if p.is_file():
                records[s] = p.read_bytes()
        files = {(s, rel): folder.path(s, rel).read_bytes()
                 for s in stage.reads_files for rel in folder.unit_files(s, unit.id)}
        return UnitJob(stage, unit, key, records, files,
                       {kind: d.for_unit(unit.id) for kind, d in self.decisions.items()})


def _inside(rel: str) -> str:
    p = PurePosixPath(rel)
    if p.is_absolute() or ".." in p.parts or not p.parts:
        raise ValueError(f"unit file {rel!r} is not inside its stage folder")
    return rel


def apply(folder: RunFolder, result: UnitResult) -> None:
    """On the driver: the unit's files, its VLM replies, then its record (last)."""
    for rel, data in sorted(result.files.items()):
        write_atomic(folder.path(result.stage, _inside(rel)), data)
    if result.cache_rows:
        from annotators.cache import ResponseCache
        cache = ResponseCache(folder.cache_path)
        try:
            cache.add_rows(result.cache_rows)
        finally:
            cache.close()
    write_atomic(folder.record_path(result.stage, result.unit), result.record, fsync=True)


def cache_rows(folder: RunFolder) -> list:
    """The run's VLM replies, to start the workers' caches from ([] when there are none)."""
    if not folder.cache_path.is_file():
        return []
    from annotators.cache import ResponseCache
    cache = ResponseCache(folder.cache_path)
    try:
        return cache.rows_since(0)
    finally:
        cache.close()


class Scratch:
    """A worker's private run folder and its context, kept for the worker's life (the world and
    annotator caches stay warm across units; the stage folders are emptied for each job)."""

    def __init__(self, spec):
        self.root = Path(tempfile.mkdtemp(prefix="fgeqa-unit-"))
        self.ctx = RunContext(spec, self.root)
        self.seeded: set[str] = set()

    def seed_cache(self, name: str, rows) -> None:
        """Start the scratch cache from the driver's replies (once per ``name``)."""
        if name in self.seeded:
            return
        self.seeded.add(name)
        if rows:
            self._cache().add_rows(rows)

    def _cache(self):
        from annotators.cache import ResponseCache
        if not hasattr(self, "_response_cache"):
            self._response_cache = ResponseCache(self.ctx.folder.cache_path)
        return self._response_cache

    def run(self, job: UnitJob, scene=None) -> UnitResult:
        folder, ctx = self.ctx.folder, self.ctx
        shutil.rmtree(self.root / "stages", ignore_errors=True)
        for s, data in job.records.items():
            write_atomic(folder.record_path(s, job.unit.id), data)
        for (s, rel), data in job.files.items():
            write_atomic(folder.path(s, _inside(rel)), data)
        ctx.given_decisions = job.decisions
        if scene is not None:
            ctx.use_scene(scene)
        mark = self._cache().mark()
        summary = job.stage.execute(ctx, job.unit, job.key)
        name = job.stage.name
        files = {rel: folder.path(name, rel).read_bytes() for rel in folder.unit_files(name, job.unit.id)}
        rows = self._cache().rows_since(mark)
        return UnitResult(name, job.unit.id, folder.record_path(name, job.unit.id).read_bytes(), files, rows, summary)

    def close(self) -> None:
        self.ctx.close()
        if hasattr(self, "_response_cache"):
            self._response_cache.close()
        shutil.rmtree(self.root, ignore_errors=True)
