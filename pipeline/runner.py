"""The resumable stage runner.

A run folder holds one record per (stage, unit) — a unit is a target — written to a temporary
name and renamed into place when complete: a record that exists is finished work. Each record
carries its *key*, the hash of the spec sections the stage reads, the keys of the records it
read and the human decisions it applied. Rerunning skips every unit whose record has the
expected key, so a killed run resumes, and a changed parameter reruns only the stages after it.

    RUN/
      spec.yaml                     the spec as run
      stages/<stage>/<unit>.json    unit records
      stages/<stage>/<unit>/...     a unit's files (renders, episode MCAPs)
      reviews/                      the review CLI's decision logs
      shards/, manifest.json        the published dataset
"""
from __future__ import annotations

import fcntl
import hashlib
import json
import os
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass, field
from pathlib import Path

from .spec import ScenePlan, Spec

# Bumped when a record's layout changes. The code a stage runs is hashed into its key as well
# (``Stage.code``), so a changed generator or renderer reruns what it affects.
CODE_VERSION = "2"
WORLD_CODE = ("pipeline.world", "pipeline.geometry", "pipeline.views")
ANNOTATOR_CODE = ("annotators",)

_digests: dict[tuple[str, ...], str] = {}


def source_digest(modules: tuple[str, ...]) -> str:
    """sha256 of the source of the named modules (a package: the .py files directly in it)."""
    if modules not in _digests:
        import importlib.util
        h = hashlib.sha256()
        for name in modules:
            spec = importlib.util.find_spec(name)
            origin = Path(spec.origin)
            files = sorted(origin.parent.glob("*.py")) if origin.name == "__init__.py" else [origin]
            for f in files:
                h.update(f.name.encode())
                h.update(f.read_bytes())
        _digests[modules] = h.hexdigest()
    return _digests[modules]


class RunLocked(Exception):
    pass


def unit_filename(unit_id: str) -> str:
    return unit_id.replace("/", "__")


def write_json_atomic(path: Path, obj) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "w") as f:
        json.dump(obj, f, sort_keys=True, indent=1)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)


def sha256_file(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


@dataclass(frozen=True)
class Unit:
    """A target: the unit of work of every stage."""
    id: str              # "<scene_id>/t<k>"
    plan: ScenePlan
    index: int           # the target's index in its scene


class RunContext:
    """What a stage's unit sees: the spec, the run folder, and per-process caches."""

    def __init__(self, spec: Spec, run_dir: Path):
        self.spec = spec
        self.run_dir = Path(run_dir)
        self._world = None
        self._world_id = None
        self._scene = None
        self._annotators: dict = {}

    # -- files -------------------------------------------------------------------------
    def stage_dir(self, stage: str) -> Path:
        return self.run_dir / "stages" / stage

    def record_path(self, stage: str, unit_id: str) -> Path:
        return self.stage_dir(stage) / f"{unit_filename(unit_id)}.json"

    def unit_dir(self, stage: str, unit_id: str) -> Path:
        return self.stage_dir(stage) / unit_filename(unit_id)

    def record(self, stage: str, unit_id: str) -> dict | None:
        p = self.record_path(stage, unit_id)
        if not p.is_file():
            return None
        try:
            return json.loads(p.read_text())
        except json.JSONDecodeError:
            return None   # cannot happen with atomic writes; treated as not done

    # -- the world ------------------------------------------------------------------------
    def scene(self, plan: ScenePlan):
        """The scene's data (meshes, targets), cached for the process."""
        if self._scene is None or self._scene.id != plan.id:
            from .world import build_scene
            self._scene = build_scene(plan.environment, plan.seed, plan.id, plan.n_targets, plan.scene_file or None)
        return self._scene

    def target(self, unit: "Unit"):
        """The unit's target. Its scene-local ``id`` addresses the World; ``unit.id`` names it in
        the dataset (unique across scenes)."""
        return self.scene(unit.plan).targets[unit.index]

    def world(self, plan: ScenePlan):
        """The scene's World, cached for the process (units of a scene run back to back)."""
        if self._world_id != plan.id:
            if self._world is not None:
                self._world.close()
            from .world.simulator import World
            self._world = World(self.scene(plan), renderer=self.spec.camera.renderer, uav_radius=self.spec.uav.radius_m)
            self._world_id = plan.id
        return self._world

    def camera(self):
        from .geometry import Camera
        c = self.spec.camera
        return Camera(width=c.width, height=c.height, fov_deg=c.fov_deg)

    def annotator(self, question: str):
        if question not in self._annotators:
            import annotators
            cfg = getattr(self.spec.annotators, question)
            self._annotators[question] = annotators.build(question, cfg, self.run_dir / "cache" / "vlm.sqlite")
        return self._annotators[question]

    def close(self):
        if self._world is not None:
            self._world.close()
            self._world = None
            self._world_id = None


class Stage:
    """One paper phase. Subclasses set the class attributes and implement ``run_unit``."""

    name: str = ""                 # folder name, e.g. "1_initial_views"
    title: str = ""                # for progress bars and the summary
    sections: tuple[str, ...] = ()  # the spec sections it reads (its provenance)
    inputs: tuple[str, ...] = ()    # the stages whose records of the same unit it reads
    code: tuple[str, ...] = ()      # modules whose source decides its output (besides its own)

    def extra_key(self, ctx: RunContext, unit: Unit) -> str:
        """Anything else the result depends on (e.g. human review decisions)."""
        return ""

    def fingerprint(self, stage: str, rec: dict) -> str:
        """What this stage takes from an input record; by default all of it (its key)."""
        return rec["key"]

    def key(self, ctx: RunContext, unit: Unit) -> str:
        ins = []
        for s in self.inputs:
            rec = ctx.record(s, unit.id)
            ins.append(self.fingerprint(s, rec) if rec else None)
        code = source_digest(self.code + (type(self).__module__,))
        blob = json.dumps([CODE_VERSION, code, self.name, ctx.spec.part_hash(*self.sections), ins,
                           self.extra_key(ctx, unit), unit.plan.seed, unit.id])
        return hashlib.sha256(blob.encode()).hexdigest()

    def run_unit(self, ctx: RunContext, unit: Unit, inputs: dict[str, dict]) -> dict:
        raise NotImplementedError


# -- executing units ---------------------------------------------------------------------------

_CTX: RunContext | None = None


def _die_with_parent() -> None:
    """A worker must not outlive a killed run and race the rerun on the same unit (Linux)."""
    try:
        import ctypes
        import signal
        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        pass


def _init_worker(spec: Spec, run_dir: str, pool_worker: bool = False) -> None:
    global _CTX
    if pool_worker:
        _die_with_parent()
    _CTX = RunContext(spec, Path(run_dir))


def execute_unit(stage_name: str, unit: Unit, key: str) -> dict:
    """Run one unit and write its record; returns the record's summary. Runs in any process."""
    from .stages import STAGES
    ctx = _CTX
    stage = next(s for s in STAGES if s.name == stage_name)
    inputs = {s: ctx.record(s, unit.id) for s in stage.inputs}
    t0 = time.perf_counter()
    out = stage.run_unit(ctx, unit, inputs)
    rec = dict(out, unit=unit.id, stage=stage_name, key=key)
    write_json_atomic(ctx.record_path(stage_name, unit.id), rec)
    summary = dict(rec.get("summary", {}))
    summary["_wall_s"] = time.perf_counter() - t0
    return summary


def _execute_in_worker(args):
    return execute_unit(*args)


class LocalExecutor:
    """A process pool, one worker per core by default, kept for the whole run (workers keep
    their scene cache across stages); one worker runs in-process."""

    def __init__(self, workers: int):
        self.workers = max(1, workers)
        self._pool = None

    def map(self, spec: Spec, run_dir: Path, jobs: list[tuple[str, Unit, str]]):
        if not jobs:
            return
        if self.workers == 1:
            if _CTX is None or _CTX.run_dir != Path(run_dir):
                _init_worker(spec, str(run_dir))
            for job in jobs:
                yield execute_unit(*job)
            return
        if self._pool is None:
            import multiprocessing as mp
            self._pool = ProcessPoolExecutor(self.workers, mp_context=mp.get_context("spawn"),
                                             initializer=_init_worker, initargs=(spec, str(run_dir), True))
        futures = [self._pool.submit(_execute_in_worker, job) for job in jobs]
        for f in as_completed(futures):
            yield f.result()

    def close(self):
        global _CTX
        if self._pool is not None:
            self._pool.shutdown()
            self._pool = None
        if _CTX is not None:
            _CTX.close()
            _CTX = None


class RayExecutor:
    """Runs units as Ray tasks. The run folder must be on storage every node sees."""

    def __init__(self, workers: int, address: str | None = None):
        self.workers = workers
        self.address = address

    def map(self, spec: Spec, run_dir: Path, jobs):
        import ray
        if not ray.is_initialized():
            if self.address:
                ray.init(address=self.address, log_to_driver=False)
            else:
                ray.init(num_cpus=max(1, self.workers), include_dashboard=False, log_to_driver=False)

        @ray.remote
        def task(spec, run_dir, job):
            if _CTX is None or _CTX.run_dir != Path(run_dir):
                _init_worker(spec, run_dir)
            return execute_unit(*job)

        spec_ref = ray.put(spec)
        pending = [task.remote(spec_ref, str(run_dir), job) for job in jobs]
        while pending:
            done, pending = ray.wait(pending, num_returns=1)
            yield ray.get(done[0])

    def close(self):
        pass


@dataclass
class StageReport:
    title: str
    done: int = 0
    skipped: int = 0
    failed: int = 0
    frames: int = 0
    new_frames: int = 0          # frames rendered by this run (frames/s counts these)
    render_s: float = 0.0        # time inside the renderer, summed over the units this run did
    wall_s: float = 0.0
    dropped: dict = field(default_factory=dict)
    kept: int = 0


def _merge(report: StageReport, summary: dict) -> None:
    report.frames += summary.get("frames", 0)
    report.kept += summary.get("kept", 0)
    report.failed += summary.get("failed", 0)
    for reason, n in summary.get("dropped", {}).items():
        report.dropped[reason] = report.dropped.get(reason, 0) + n


class Runner:
    def __init__(self, spec: Spec, run_dir: Path, executor, progress: bool = True):
        self.spec = spec
        self.run_dir = Path(run_dir)
        self.executor = executor
        self.progress = progress
        self.reports: list[StageReport] = []

    def units(self) -> list[Unit]:
        units = []
        for plan in self.spec.scene_plans():
            n = plan.n_targets
            if plan.scene_file:
                from .world.user_scene import load_scene_file
                n = len(load_scene_file(plan.scene_file, scene_id=plan.id, seed=plan.seed).targets)
            units += [Unit(f"{plan.id}/t{k}", plan, k) for k in range(n)]
        return units

    def run(self, only_stage: int | None = None) -> list[StageReport]:
        from tqdm import tqdm

        from .stages import STAGES
        self.run_dir.mkdir(parents=True, exist_ok=True)
        lock = open(self.run_dir / ".lock", "w")
        try:
            fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            raise RunLocked(f"{self.run_dir}: another fgeqa run is using this folder") from None
        try:
            import yaml
            (self.run_dir / "spec.yaml").write_text(yaml.safe_dump(self.spec.to_dict(), sort_keys=True))
            ctx = RunContext(self.spec, self.run_dir)
            units = self.units()
            for number, stage in enumerate(STAGES, start=1):
                if only_stage is not None and number > only_stage:
                    break
                report = StageReport(stage.title)
                jobs, t0 = [], time.perf_counter()
                for u in units:
                    k = stage.key(ctx, u)
                    rec = ctx.record(stage.name, u.id)
                    if rec is not None and rec.get("key") == k:
                        report.skipped += 1
                        _merge(report, rec.get("summary", {}))
                    else:
                        jobs.append((stage.name, u, k))
                bar = tqdm(total=len(units), initial=report.skipped, desc=f"{number}. {stage.title}",
                           unit="target", disable=not self.progress, leave=True)
                for summary in self.executor.map(self.spec, self.run_dir, jobs):
                    report.done += 1
                    _merge(report, summary)
                    report.new_frames += summary.get("frames", 0)
                    report.render_s += summary.get("render_s", 0.0)
                    bar.update(1)
                bar.close()
                report.wall_s = time.perf_counter() - t0
                self.reports.append(report)
            if only_stage is None:
                from .publish import publish
                t0 = time.perf_counter()
                pub = publish(ctx, units)
                self.reports.append(StageReport("publish shards + manifest", done=1 if pub["written"] else 0,
                                                skipped=0 if pub["written"] else 1, frames=pub["frames"],
                                                kept=pub["episodes"], dropped=pub["dropped"],
                                                wall_s=time.perf_counter() - t0))
            ctx.close()
            # timings of this invocation, for benchmarks; not part of the dataset (never hashed)
            write_json_atomic(self.run_dir / "run_report.json",
                              {"workers": getattr(self.executor, "workers", None),
                               "executor": type(self.executor).__name__,
                               "stages": [r.__dict__ for r in self.reports]})
        finally:
            self.executor.close()
            fcntl.flock(lock, fcntl.LOCK_UN)
            lock.close()
        return self.reports


def summary_table(reports: list[StageReport]) -> str:
    rows = ["| stage | units done | skipped | failed | kept | dropped (why) | frames | frames/s | wall s |",
            "| --- | ---: | ---: | ---: | ---: | --- | ---: | ---: | ---: |"]
    for r in reports:
        dropped = ", ".join(f"{k}: {v}" for k, v in sorted(r.dropped.items())) or "-"
        fps = f"{r.new_frames / r.wall_s:.1f}" if r.new_frames and r.wall_s > 0 else "-"
        rows.append(f"| {r.title} | {r.done} | {r.skipped} | {r.failed} | {r.kept} | {dropped} | {r.frames} | {fps} | {r.wall_s:.1f} |")
    return "\n".join(rows)
