"""Units run where the run folder is not (``pipeline.executors.transfer``), without Ray: a job
carries exactly what its stage declares, the worker's private folder never is the run folder,
and the driver's writes give the bytes a local run gives."""
from __future__ import annotations

import pickle
from pathlib import Path

import pytest

from depot_scene import make_depot
from pipeline.executors.transfer import Packer, Scratch, UnitResult, apply
from pipeline.files import write_atomic
from pipeline.runner import Runner, default_steps
from pipeline.spec import load_spec
from pipeline.stage import RunContext, Stage, Unit


class InProcessTransfer:
    """Every unit through the transfer path, pickled both ways as Ray would send it."""
    workers = 1

    def __init__(self):
        self.scratch = None
        self.moved = 0

    def connect(self):
        pass

    def map(self, spec, run_dir, jobs):
        ctx = RunContext(spec, run_dir)
        packer = Packer(ctx)
        self.scratch = self.scratch or Scratch(spec)
        for stage, unit, key in jobs:
            job = pickle.loads(pickle.dumps(packer.pack(stage, unit, key)))
            assert Path(run_dir).resolve() not in Path(self.scratch.root).resolve().parents
            result = pickle.loads(pickle.dumps(self.scratch.run(job, ctx.scene(unit.plan) if unit.plan.scene_file else None)))
            self.moved += job.nbytes + result.nbytes
            apply(ctx.folder, result)
            yield result.summary
        ctx.close()

    def close(self):
        if self.scratch is not None:
            self.scratch.close()


def tree(run: Path) -> dict[str, bytes]:
    """Every file of a run but the timings report (records hold no timings)."""
    return {p.relative_to(run).as_posix(): p.read_bytes() for p in sorted(run.rglob("*"))
            if p.is_file() and p.name not in ("run_report.json", ".lock")}


def test_declared_inputs_are_all_a_unit_needs(tmp_path):
    """Every stage of the pipeline, each unit run in a private folder from its job alone, gives
    the run folder a local worker gives, file for file (a stage reading an undeclared file or
    record would fail or differ here)."""
    spec = load_spec(make_depot(tmp_path / "depot"))
    local, moved = tmp_path / "local", tmp_path / "moved"
    from pipeline.executors.local import LocalExecutor
    Runner(spec, local, default_steps(), LocalExecutor(1), progress=False).run()
    ex = InProcessTransfer()
    Runner(spec, moved, default_steps(), ex, progress=False).run()
    assert tree(moved) == tree(local)
    assert ex.moved > 0


# -- the protocol, with a stage made for it -------------------------------------------------------

class Probe(Stage):
    """Reads a declared input file, its own previous record, a decision and the VLM cache; writes
    a file in its folder and one beside its record."""
    name = "9_probe"
    title = "probe"
    inputs = ("8_source", "7_undeclared")
    reads_files = ("8_source",)
    reuses_record = True

    def run_unit(self, ctx, unit, inputs):
        from annotators.cache import ResponseCache
        src = ctx.folder.path("8_source", inputs["8_source"]["view"]).read_bytes()
        hidden = ctx.folder.path("7_undeclared", "u__t0/secret.bin")
        old = ctx.record(self.name, unit.id)
        cache = ResponseCache(ctx.folder.cache_path)
        seeded = cache.get("k-driver")
        cache.put("k-worker", "m", "asked on the worker")
        cache.close()
        write_atomic(ctx.folder.path(self.name, ctx.folder.unit_file(self.name, unit.id, "out.bin")), src[::-1])
        write_atomic(ctx.folder.path(self.name, ctx.folder.unit_file(self.name, unit.id, suffix=".mcap")), b"mcap")
        return {"saw_undeclared_file": hidden.exists(), "previous": (old or {}).get("n", 0),
                "n": (old or {}).get("n", 0) + 1, "decision": ctx.decisions("endpoints").get("u/t0/c00"),
                "other_units_decisions": len(ctx.decisions("endpoints").by_item), "seeded": seeded,
                "summary": {"kept": 1}}


def test_a_job_carries_declared_files_own_record_decisions_and_replies(tmp_path):
    from annotators.cache import ResponseCache
    from pipeline.decisions import ReviewLog
    from pipeline.spec import ScenePlan, spec_from_dict
    spec = spec_from_dict({"name": "t"})
    run = tmp_path / "run"
    ctx = RunContext(spec, run)
    f = ctx.folder
    unit = Unit("u/t0", ScenePlan("u", "beach", 1, 1), 0)
    write_atomic(f.path("8_source", "u__t0/view.jpg"), b"pixels")
    f.write_record("8_source", "u/t0", {"view": "u__t0/view.jpg", "key": "a"})
    write_atomic(f.path("7_undeclared", "u__t0/secret.bin"), b"not for workers")
    f.write_record("7_undeclared", "u/t0", {"key": "b"})
    f.write_record("9_probe", "u/t0", {"n": 41, "key": "old"})
    ReviewLog(run, "endpoints").decide("alice", [{"item": "u/t0/c00", "decision": "reject"},
                                                 {"item": "v/t0/c00", "decision": "accept"}])
    driver_cache = ResponseCache(f.cache_path)
    driver_cache.put("k-driver", "m", "asked before")
    driver_cache.close()

    job = pickle.loads(pickle.dumps(Packer(ctx).pack(Probe(), unit, "key1")))
    assert set(job.records) == {"8_source", "7_undeclared", "9_probe"}
    assert set(job.files) == {("8_source", "u__t0/view.jpg")}
    assert set(job.decisions["endpoints"].by_item) == {"u/t0/c00"}          # this unit's items only
    from pipeline.executors.transfer import cache_rows
    scratch = Scratch(spec)
    try:
        scratch.seed_cache("run-1", cache_rows(f))
        result = pickle.loads(pickle.dumps(scratch.run(job)))
    finally:
        scratch.close()
    assert not Path(scratch.root).exists()
    assert sorted(result.files) == ["u__t0.mcap", "u__t0/out.bin"]
    assert [r[0] for r in result.cache_rows] == ["k-worker"]       # only what the unit added
    assert not f.path("9_probe", "u__t0/out.bin").exists()          # nothing written until apply
    apply(f, result)
    rec = f.record("9_probe", "u/t0")
    assert rec["key"] == "key1" and rec["previous"] == 41 and rec["n"] == 42
    assert rec["saw_undeclared_file"] is False
    assert rec["decision"]["decision"] == "reject" and rec["other_units_decisions"] == 1
    assert rec["seeded"] == "asked before"
    assert f.path("9_probe", "u__t0/out.bin").read_bytes() == b"slexip"
    assert f.path("9_probe", "u__t0.mcap").read_bytes() == b"mcap"
    cache = ResponseCache(f.cache_path)
    assert cache.get("k-worker") == "asked on the worker" and cache.get("k-driver") == "asked before"
    cache.close()


def test_a_result_cannot_write_outside_its_stage_folder(tmp_path):
    from pipeline.run_folder import RunFolder
    folder = RunFolder(tmp_path / "run")
    bad = UnitResult("9_probe", "u/t0", b"{}", {"../../escape.txt": b"x"})
    with pytest.raises(ValueError, match="not inside its stage folder"):
        apply(folder, bad)
    assert not (tmp_path / "escape.txt").exists() and not folder.record_path("9_probe", "u/t0").exists()
