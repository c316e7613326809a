"""The resumable runner: a run is a list of steps over the spec's units, handed an executor.

``Runner(spec, run_dir, steps, executor).run()`` runs each ``Stage`` of ``steps`` over every unit
whose record is missing or out of date (its key differs: see ``pipeline.stage``) on the
executor, then each whole-run step (``Publish`` last). A unit whose record says some of its
items failed (a VLM that was down, a reply that stayed malformed) is run again too, unless
``retry_failed=False``: a failure is never the last word. ``default_steps()`` is the paper's
pipeline: the five stages of ``pipeline.stages``, then publish. A lock refuses a second run on
the same folder; a spec whose scenes cannot be built is refused before anything is written, and
so is one that would rebuild what the folder holds from another spec (``pipeline.spec_change``)
unless ``rebuild=True``.
"""
from __future__ import annotations

import fcntl
import time
from dataclasses import dataclass
from pathlib import Path

from .errors import counts_text, exit_status, status_text
from .files import write_atomic, write_json_atomic
from .run_folder import RunFolder
from .spec import Spec
from .stage import RunContext, Stage, StageReport, units_of


class RunLocked(Exception):
    pass


def lock_folder(folder: RunFolder):
    """Hold the run folder's lock (one fgeqa command writing it at a time); the open lock file,
    or ``RunLocked`` when another command holds it."""
    lock = open(folder.lock_path, "a")      # not "w": an existing lock file is left as it is
    try:
        fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        lock.close()
        raise RunLocked(f"{folder.root}: another fgeqa run is using this folder") from None
    return lock


def default_steps(spec: Spec | None = None) -> list:
    """The five stages in the paper's order, then publish; with a spec that aggregates visited
    states (``aggregate.states``), the expert corrections before publish."""
    from .publish import Publish
    from .stages import STAGES
    extra = []
    if spec is not None and spec.aggregate.states:
        from .stages.aggregate import Aggregate
        extra = [Aggregate()]
    return [*STAGES, *extra, Publish()]


class Runner:
    def __init__(self, spec: Spec, run_dir: str | Path, steps: list, executor, progress: bool = True,
                 retry_failed: bool = True, rebuild: bool = False):
        self.spec = spec
        self.folder = RunFolder(run_dir)
        self.steps = steps
        self.executor = executor
        self.progress = progress
        self.retry_failed = retry_failed
        self.rebuild = rebuild           # go ahead when the spec differs from the run's in what it builds
        self.reports: list[StageReport] = []
        self.stale: list[dict] = []      # review decisions that no longer apply, after the run
        self.change = None               # ``pipeline.spec_change.SpecChange``: how the spec differs from the run's
        self.kept = None                 # ``pipeline.generations.Generation`` kept before a rebuild

    @property
    def run_dir(self) -> Path:
        return self.folder.root

    def run(self, only_stage: int | None = None) -> list[StageReport]:
        """Every step in order; ``only_stage=N`` stops after the N-th (no publish)."""
        try:
            units = units_of(self.spec)        # builds user scenes: a bad file fails here, before any write
        except BaseException:
            self.executor.close()
            raise
        try:
            self.run_dir.mkdir(parents=True, exist_ok=True)
            lock = lock_folder(self.folder)
        except BaseException:
            self.executor.close()
            raise
        ctx = None
        try:
            self._check_spec(units)
            import yaml
            write_atomic(self.folder.spec_path, yaml.safe_dump(self.spec.to_dict(), sort_keys=True))
            ctx = RunContext(self.spec, self.run_dir)
            for number, step in enumerate(self.steps, start=1):
                if only_stage is not None and number > only_stage:
                    break
                if isinstance(step, Stage):
                    self.reports.append(self._run_stage(number, step, ctx, units))
                else:
                    c0 = time.process_time()
                    self.reports.append(step.run(ctx, units))
                    self.reports[-1].cpu_s = time.process_time() - c0
            from .decisions import stale_decisions
            self.stale = stale_decisions(self.run_dir)
            # timings of this invocation, for benchmarks; not part of the dataset (never hashed)
            write_json_atomic(self.folder.report_path,
                              {"workers": getattr(self.executor, "workers", None),
                               "executor": type(self.executor).__name__,
                               "transfer": getattr(self.executor, "transfer", None),
                               "stages": [r.__dict__ for r in self.reports], "stale_decisions": self.stale})
        finally:
            if ctx is not None:
                ctx.close()
            self.executor.close()
            fcntl.flock(lock, fcntl.LOCK_UN)
            lock.close()
        return self.reports

    def _check_spec(self, units) -> None:
        """Before anything is written: a spec that would rebuild what the run folder holds stops
        the run (``SpecChanged``) unless ``rebuild``; with it, the published dataset is kept as a
        generation first."""
        from .spec_change import SpecChanged, spec_change
        self.change = spec_change(self.spec, self.run_dir, self.steps, units)
        if self.change is None or not self.change.rebuilds:
            return
        if not self.rebuild:
            raise SpecChanged(self.change)
        from .decisions import now_iso
        from .generations import keep
        self.kept = keep(self.folder, self.spec.hash(), now_iso())

    def _run_stage(self, number: int, stage: Stage, ctx: RunContext, units) -> StageReport:
        from tqdm import tqdm
        report = StageReport(stage.title)
        jobs, t0 = [], time.perf_counter()
        for u in units:
            k = stage.key(ctx, u)
            rec = ctx.record(stage.name, u.id)
            if rec is not None and rec.get("key") == k:
                if self.retry_failed and rec.get("summary", {}).get("failed", 0):
                    report.retried += 1
                    jobs.append((stage, u, k))
                    continue
                report.skipped += 1
                report.merge(rec.get("summary", {}))
            else:
                jobs.append((stage, u, k))
        bar = tqdm(total=len(units), initial=report.skipped, desc=f"{number}. {stage.title}",
                   unit="target", disable=not self.progress, leave=True)
        for summary in self.executor.map(self.spec, self.run_dir, jobs):
            report.done += 1
            report.merge(summary)
            report.new_frames += summary.get("frames", 0)
            report.render_s += summary.get("render_s", 0.0)
            report.unit_s[summary.get("_unit", "")] = round(summary.get("_wall_s", 0.0), 4)
            report.unit_cpu_s[summary.get("_unit", "")] = round(summary.get("_cpu_s", 0.0), 4)
            bar.update(1)
        bar.close()
        report.wall_s = time.perf_counter() - t0
        return report


def summary_table(reports: list[StageReport]) -> str:
    """The run summary: per step, units done / skipped / retried (of those done), items that still
    fail, kept, dropped by reason, frames, frames/s and wall time."""
    rows = ["| stage | units done | skipped | retried | failed | kept | dropped (why) | frames | frames/s | wall s |",
            "| --- | ---: | ---: | ---: | ---: | ---: | --- | ---: | ---: | ---: |"]
    for r in reports:
        dropped = ", ".join(f"{k}: {v}" for k, v in sorted(r.dropped.items())) or "-"
        fps = f"{r.new_frames / r.wall_s:.1f}" if r.new_frames and r.wall_s > 0 else "-"
        rows.append(f"| {r.title} | {r.done} | {r.skipped} | {r.retried} | {r.failed} | {r.kept} | {dropped} | "
                    f"{r.frames} | {fps} | {r.wall_s:.1f} |")
    return "\n".join(rows)


def counterfactual_table(reports: list[StageReport]) -> str:
    """Per question category: QA the counterfactual checked on initial views, and the share it
    dropped as already answerable there; then where a pixel reader and the geometry disagreed."""
    tallies: dict = {}
    disagree: dict = {}
    for r in reports:
        tallies.update(r.tallies.get("counterfactual", {}))
        disagree.update(r.tallies.get("reader_disagreements", {}))
    if not tallies:
        return ""
    rows = ["| category | QA checked on initial views | answerable there (dropped) | drop rate |",
            "| --- | ---: | ---: | ---: |"]
    for cat, (checked, dropped) in sorted(tallies.items()):
        rows.append(f"| {cat} | {checked} | {dropped} | {100 * dropped / max(1, checked):.1f}% |")
    if disagree:
        rows.append("")
        rows.append("geometry and pixel reader disagreed on: " +
                    ", ".join(f"{k.replace('_', '-')} {v}" for k, v in sorted(disagree.items())))
    return "\n".join(rows)


@dataclass(frozen=True)
class Outcome:
    """What a finished run lost: the units whose items still fail, per stage, and (a run that
    published) whether it published nothing, with why."""
    failed: dict            # stage title -> (units, items)
    published: int | None   # episodes published; None: publish did not run (``--stage N``)
    why_empty: str = ""

    @property
    def empty(self) -> bool:
        return self.published == 0

    def exit_status(self, allow_failed: bool = False) -> int:
        return exit_status(bool(self.failed), self.empty, allow_failed)

    def line(self, out, seconds: float, retry_failed: bool = True, allow_failed: bool = False) -> str:
        """The run's last line: done, or what it lost and what to do about it."""
        manifest = "" if self.published is None else f"; manifest: {Path(out) / 'manifest.json'}"
        if not self.failed and not self.empty:
            return f"{out}: done in {seconds:.1f} s{manifest}"
        parts = []
        if self.failed:
            units = sum(u for u, _ in self.failed.values())
            per = ", ".join(f"{t}: {u} unit{'s' * (u != 1)}, {n} item{'s' * (n != 1)}"
                            for t, (u, n) in self.failed.items())
            rerun = ("a plain rerun (the same `fgeqa run` command) retries them" if retry_failed else
                     "a rerun without --no-retry-failed retries them")
            parts.append(f"{units} unit{'s' * (units != 1)} failed ({per}); {rerun}")
        if self.empty:
            parts.append(f"no episode published ({self.why_empty or 'nothing reached publishing'})")
        elif self.published is not None:
            parts.append(f"{self.published} episodes published{manifest}")
        status = self.exit_status(allow_failed)
        verdict = "INCOMPLETE" if self.failed else "EMPTY"
        return f"{out}: {verdict} after {seconds:.1f} s: " + "; ".join(parts) + "; " + status_text(status)


def outcome(reports: list[StageReport]) -> Outcome:
    """The ``Outcome`` of a run's step reports (the publish step's title is ``Publish.title``)."""
    from .publish import Publish
    failed = {r.title: (r.failed_units, r.failed) for r in reports if r.failed}
    pub = next((r for r in reports if r.title == Publish.title), None)
    if pub is None:
        return Outcome(failed, None)
    why = "; ".join(f"{r.title}: {counts_text(r.dropped)}" for r in reversed(reports) if counts_text(r.dropped))
    return Outcome(failed, pub.kept, why)
