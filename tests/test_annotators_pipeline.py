"""End to end: `fgeqa run` with stages 2 and 5 asking a VLM over the OpenAI-compatible API.

The loopback server answers from the scene's ground truth: for every image it is sent it finds
the stored view of the run folder that renders to those bytes and answers what the scene oracle
knows about it (visibility class, the QA its legible evidence supports). So the VLM-built run
must keep exactly the views and QA the ground truth supports, every verdict must come from the
VLM, and a stage rerun must be served from the response cache.
"""
from __future__ import annotations

import hashlib
import json
import os
import shutil
import subprocess
import sys
import threading
from pathlib import Path

import pytest

from pipeline.errors import EXIT_INCOMPLETE
from pipeline.run_folder import RunFolder
from vlm_server import Truth, VLMServer

ROOT = Path(__file__).resolve().parents[1]
KEY = "sk-e2e-" + hashlib.sha256(b"e2e").hexdigest()[:20]

SPEC = """\
name: vlm-e2e
seed: 11
environments:
  - {{name: urban_block, scenes: 1, targets_per_scene: 1}}
starts: {{per_target: 1, yaw_offsets_deg: [0.0, 30.0]}}
hemisphere: {{azimuth_step_deg: 60, elevations_deg: [40]}}
endpoints: {{max_per_target: 1}}
uav: {{max_speed_mps: 6.0}}
splits: {{val: 0.0, test: 0.0}}
annotators:
  visibility: {vlm}
  qa_generation: {vlm}
  qa_verification: {vlm}
  counterfactual: {vlm}
"""


class RunTruth:
    """Ground truth of every stored view of a run, keyed by the sha256 of the JPEG a client sends."""

    def __init__(self, spec_path: Path, run_dir: Path):
        from pipeline.spec import load_spec
        from pipeline.stage import RunContext, units_of
        self.spec = load_spec(spec_path)
        self.run_dir = run_dir
        self.ctx = RunContext(self.spec, run_dir)
        self.units = units_of(self.spec)
        self.index: dict[str, tuple[Truth, object]] = {}
        self.lock = threading.Lock()

    def _scan(self):
        from annotators.client import encode_image
        from annotators.oracle import OracleQAGenerator, OracleVisibility, questions_for
        from pipeline.views import annotator_view
        for unit in self.units:
            target = self.ctx.target(unit)
            for stage, field in (("1_initial_views", "views"), ("3_endpoints", "candidates")):
                rec = self.ctx.record(stage, unit.id)
                for r in (rec or {}).get(field, []):
                    view = annotator_view(self.ctx, stage, r, target)
                    sha = hashlib.sha256(encode_image(view.rgb)).hexdigest()
                    if sha in self.index:
                        continue
                    qa = OracleQAGenerator().generate([view])[0]
                    answers = {q: p.answer for p in target.evidence if view.evidence.parts[p.name].legible
                               for q in questions_for(target, p)}
                    truth = Truth(visibility=OracleVisibility().classify([view])[0].label,
                                  qa=[{"category": q.category, "question": q.question, "answer": q.answer,
                                       "reasoning": q.reasoning} for q in qa],
                                  answers=answers)
                    self.index[sha] = (truth, view)

    def __call__(self, jpeg: bytes) -> Truth | None:
        sha = hashlib.sha256(jpeg).hexdigest()
        with self.lock:
            if sha not in self.index:
                self._scan()
            hit = self.index.get(sha)
        return hit[0] if hit else None


def _run(spec: Path, run: Path) -> subprocess.CompletedProcess:
    env = dict(os.environ, FGEQA_E2E_KEY=KEY)
    return subprocess.run([sys.executable, "-m", "pipeline.cli", "run", str(spec), "--out", str(run), "--workers", "1"],
                          cwd=ROOT, env=env, capture_output=True, text=True, timeout=400)


@pytest.mark.slow
def test_vlm_backend_flows_through_stages_2_and_5(tmp_path):
    with VLMServer() as srv:
        vlm = ("{backend: vlm, model: test-vl, endpoint: %s, api_key_env: FGEQA_E2E_KEY, concurrency: 4, "
               "backoff_s: 0.01}" % srv.endpoint)
        spec = tmp_path / "spec.yaml"
        spec.write_text(SPEC.format(vlm=vlm))
        run = tmp_path / "run"
        truth = RunTruth(spec, run)
        srv.truth_fn = truth
        srv.inject("429", times=1, retry_after=0.01)
        srv.inject("500", times=1)
        proc = _run(spec, run)
        assert proc.returncode == 0, proc.stderr[-3000:]
        first = dict(srv.by_task)
        assert set(first) == {"visibility", "qa_generation", "qa_verification", "counterfactual"}, first

        # stage 2: every verdict came from the VLM and equals the ground truth
        from annotators.oracle import OracleVisibility
        rec2 = json.loads((run / "stages" / "2_visibility" / "urban_block-000__t0.json").read_text())
        assert rec2["views"] and all(v["source"] == "vlm:test-vl" and not v["failed"] for v in rec2["views"])
        labels = {v.view_id: v for _t, v in truth.index.values()}
        for v in rec2["views"]:
            assert v["label"] == OracleVisibility().classify([labels[v["id"]]])[0].label

        # stage 5: the kept QA are the VLM's, verified and counterfactual-checked by the VLM, and true
        manifest = json.loads((run / "manifest.json").read_text())
        qa = [q for e in manifest["episodes"] for q in e["qa"]]
        assert manifest["episodes"] and qa
        print(f"e2e: {len(manifest['episodes'])} episodes, {len(qa)} QA, requests {first}")
        target = truth.ctx.target(truth.units[0])
        truth_of = {p.name: p.answer for p in target.evidence}
        from annotators.oracle import match_part
        for q in qa:
            assert "#vlm" in q["id"] and q["evidence"] == ""
            assert q["answer"] == truth_of[match_part(target, q["question"]).name]
        rec5 = json.loads((run / "stages" / "5_qa" / "urban_block-000__t0.json").read_text())
        for eqa in rec5["qa"].values():
            for q in eqa:
                assert q["filters"]["self_consistency"]["source"] == "vlm:test-vl"
                assert q["filters"]["counterfactual"]["source"] == "vlm:test-vl"

        # the key went only into Authorization headers, never into the run folder
        assert set(srv.auth_headers) == {f"Bearer {KEY}"}
        assert (run / "cache" / "vlm.sqlite").is_file()
        for p in run.rglob("*"):
            if p.is_file():
                assert KEY.encode() not in p.read_bytes(), p
        assert KEY not in proc.stdout + proc.stderr

        # stage 5 rerun from scratch: every answer from the cache, zero requests, same manifest
        srv.reset_counts()
        shutil.rmtree(run / "stages" / "5_qa")
        proc = _run(spec, run)
        assert proc.returncode == 0, proc.stderr[-3000:]
        assert srv.requests == 0
        again = json.loads((run / "manifest.json").read_text())
        assert [e["qa"] for e in again["episodes"]] == [e["qa"] for e in manifest["episodes"]]


@pytest.mark.slow
def test_one_candidates_malformed_qa_reply_does_not_fail_the_target(tmp_path):
    """Stage 5 with a VLM whose QA-generation reply for one selected endpoint is malformed on
    every try: after its retries that candidate is recorded as failed, with the reason, and the
    target keeps the QA of its other endpoint, through to the manifest."""
    from annotators.client import encode_image
    from pipeline.views import annotator_view

    with VLMServer() as srv:
        vlm = ("{backend: vlm, model: test-vl, endpoint: %s, api_key_env: FGEQA_E2E_KEY, concurrency: 4, "
               "backoff_s: 0.01, max_retries: 2}" % srv.endpoint)
        spec = tmp_path / "spec.yaml"
        spec.write_text(SPEC.format(vlm=vlm).replace("max_per_target: 1", "max_per_target: 2"))
        run = tmp_path / "run"
        truth = RunTruth(spec, run)
        srv.truth_fn = truth
        env = dict(os.environ, FGEQA_E2E_KEY=KEY)
        proc = subprocess.run([sys.executable, "-m", "pipeline.cli", "run", str(spec), "--out", str(run),
                               "--workers", "1", "--stage", "4"], cwd=ROOT, env=env, capture_output=True,
                              text=True, timeout=400)
        assert proc.returncode == 0, proc.stderr[-3000:]
        unit = truth.units[0]
        rec3 = truth.ctx.record("3_endpoints", unit.id)
        selected = [rec3["candidates"][i] for i in rec3["selected"]]
        assert len(selected) == 2, rec3["selected"]
        target = truth.ctx.target(unit)
        bad, good = selected
        sha = hashlib.sha256(encode_image(annotator_view(truth.ctx, "3_endpoints", bad, target).rgb)).hexdigest()
        srv.inject("malformed", times=10 ** 6, match=sha)
        srv.reset_counts()
        proc = _run(spec, run)
        # the target lost one endpoint's QA: the run says so in its exit status and last line
        assert proc.returncode == EXIT_INCOMPLETE, proc.stderr[-3000:]
        last = proc.stdout.strip().splitlines()[-1]
        assert "1 unit failed (QA + filters: 1 unit, 1 item); a plain rerun" in last and "episodes published" in last
        assert srv.by_task["qa_generation"] == 1 + 3 >= 4     # the good one once, the bad one 3 times

    rec5 = RunFolder(run).record("5_qa", unit.id)
    assert rec5["summary"]["dropped"].get("generation_failed") == 1 and rec5["summary"]["failed"] == 1
    (failure,) = rec5["failures"]
    assert failure["endpoint"] == bad["id"] and failure["step"] == "generation"
    assert "malformed reply: no JSON object" in failure["reason"] and "gave up after 3 attempts" in failure["reason"]
    assert {g["endpoint"] for g in rec5["generated"]} == {good["id"]}
    assert rec5["summary"]["kept"] > 0
    manifest = json.loads((run / "manifest.json").read_text())
    assert manifest["episodes"] and all(e["endpoint"] == good["id"] for e in manifest["episodes"])


@pytest.mark.slow
def test_a_vlm_outage_during_stage_5_then_a_plain_rerun_gives_the_same_shards(tmp_path):
    """Stages 1-4 done, the server goes down for stage 5: every QA request fails after its
    retries and the units are recorded as failed. The server comes back, a plain rerun retries
    them (without --no-retry-failed) and the dataset equals an uninterrupted run's, byte for byte."""
    from depot_scene import tree_digest
    with VLMServer() as srv:
        vlm = ("{backend: vlm, model: test-vl, endpoint: %s, api_key_env: FGEQA_E2E_KEY, concurrency: 2, "
               "max_retries: 1, backoff_s: 0.01, timeout_s: 5}" % srv.endpoint)
        spec = tmp_path / "spec.yaml"
        spec.write_text(SPEC.replace("visibility: {vlm}", "visibility: {{backend: oracle}}").format(vlm=vlm))
        ref, out = tmp_path / "ref", tmp_path / "out"
        truth = RunTruth(spec, ref)
        srv.truth_fn = truth
        assert _run(spec, ref).returncode == 0
        assert json.loads((ref / "manifest.json").read_text())["episodes"]

        env = dict(os.environ, FGEQA_E2E_KEY=KEY)
        base = [sys.executable, "-m", "pipeline.cli", "run", str(spec), "--out", str(out), "--workers", "1"]
        assert subprocess.run(base + ["--stage", "4"], cwd=ROOT, env=env, capture_output=True).returncode == 0
        port = srv.port
        srv.stop()                                                   # the outage
        down = _run(spec, out)
        assert down.returncode == EXIT_INCOMPLETE, down.stderr[-2000:]
        last = down.stdout.strip().splitlines()[-1]
        assert "1 unit failed (QA + filters: 1 unit," in last and "a plain rerun" in last, last
        assert "no episode published (publish shards + manifest: no_qa_left: " in last, last
        rec5 = RunFolder(out).record("5_qa", "urban_block-000/t0")
        assert rec5["summary"]["failed"] > 0 and rec5["failures"]
        assert "connection error" in rec5["failures"][0]["reason"]
        skipped = subprocess.run(base + ["--no-retry-failed"], cwd=ROOT, env=env, capture_output=True, text=True)
        assert "| QA + filters | 0 | 1 | 0 |" in skipped.stdout, skipped.stdout
        assert skipped.returncode == EXIT_INCOMPLETE
        assert "a rerun without --no-retry-failed retries them" in skipped.stdout.strip().splitlines()[-1]
        assert tree_digest(out) != tree_digest(ref)

        srv.start(port)                                              # back on the same address
        srv.reset_counts()
        back = _run(spec, out)
        assert back.returncode == 0, back.stderr[-2000:]
        assert " done in " in back.stdout.strip().splitlines()[-1]
        assert "| QA + filters | 1 | 0 | 1 | 0 |" in back.stdout, back.stdout   # done 1, retried 1, failed 0
        assert srv.requests > 0
        assert tree_digest(out) == tree_digest(ref)
