"""The VLM backends against a real loopback OpenAI-compatible server (tests/vlm_server.py)."""
from __future__ import annotations

import hashlib
import logging
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

import annotators
from annotators import AnnotatorConfig, JudgePanelConfig
from annotators.client import encode_image, parse_json_reply, VLMError
from annotators.oracle import OracleQAGenerator, questions_for
from vlm_server import VLMServer, synthetic_view

PLATE_Q = "What does the rear licence plate of the car read?"


def cfg(srv: VLMServer, **kw) -> AnnotatorConfig:
    base = dict(backend="vlm", model="test-vl", endpoint=srv.endpoint, concurrency=4, timeout_s=5.0,
                max_retries=3, backoff_s=0.01)
    base.update(kw)
    return AnnotatorConfig(**base)


def register_views(srv: VLMServer, views, labels):
    for v, label in zip(views, labels):
        qa = OracleQAGenerator().generate([v])[0]
        srv.register(encode_image(v.rgb), visibility=label,
                     qa=[{"category": q.category, "question": q.question, "answer": q.answer,
                          "reasoning": q.reasoning} for q in qa],
                     answers={phrasing: part.answer for part in v.target.evidence
                              if v.evidence.parts[part.name].legible
                              for phrasing in questions_for(v.target, part)})


@pytest.fixture
def srv():
    with VLMServer() as s:
        yield s


def test_visibility_and_cache_rerun_makes_zero_requests(srv, tmp_path):
    views = [synthetic_view(i) for i in range(6)]
    labels = ["fully", "partially", "invisible", "fully", "invisible", "partially"]
    register_views(srv, views, labels)
    cache = tmp_path / "cache.sqlite"
    vis = annotators.build("visibility", cfg(srv), cache)
    out = vis.classify(views)
    assert [v.label for v in out] == labels
    assert [v.ok for v in out] == [l != "invisible" for l in labels]
    assert all(v.source == "vlm:test-vl" and not v.failed for v in out)
    assert srv.requests == 6
    body = srv.bodies[0]
    assert body["n_images"] == 1 and body["model"] == "test-vl"
    assert body["response_format"]["type"] == "json_schema"
    assert body["response_format"]["json_schema"]["name"] == "visibility"

    srv.reset_counts()
    again = annotators.build("visibility", cfg(srv), cache).classify(views)
    assert [v.label for v in again] == labels
    assert srv.requests == 0


def test_generation_verification_counterfactual_answer(srv, tmp_path):
    terminal = synthetic_view(1, legible=("plate", "crates"))
    initial = synthetic_view(2, legible=("crates",))
    register_views(srv, [terminal, initial], ["fully", "partially"])
    cache = tmp_path / "c.sqlite"

    gen = annotators.build("qa_generation", cfg(srv), cache).generate([terminal])[0]
    assert not isinstance(gen, annotators.Verdict)
    assert {q.category for q in gen} == {"Text Recognition", "Object Counting"}
    assert all(q.id.startswith(terminal.view_id + "#vlm") and len(q.answer) <= 32 for q in gen)

    wrong = annotators.QA("x", "Text Recognition", PLATE_Q, "ABC 123", "guess")
    ver = annotators.build("qa_verification", cfg(srv), cache).verify([(terminal, q) for q in gen] + [(terminal, wrong)])
    assert [v.ok for v in ver] == [True] * len(gen) + [False]

    cf = annotators.build("counterfactual", cfg(srv), cache).answerable([(initial, q) for q in gen])
    by_cat = {q.category: v for q, v in zip(gen, cf)}
    assert by_cat["Object Counting"].ok and by_cat["Object Counting"].label == "3"
    assert not by_cat["Text Recognition"].ok

    ans = annotators.build("answerer", cfg(srv), cache).answer([(terminal, PLATE_Q), (initial, PLATE_Q), (None, PLATE_Q)])
    assert ans == ["K7X 3PL", "unknown", "unknown"]
    assert srv.by_task == {"qa_generation": 1, "qa_verification": 3, "counterfactual": 2, "answer": 3}


def test_vlm_judge_panel_and_agreement(srv, tmp_path):
    panel = annotators.build_panel(JudgePanelConfig(judges=(
        AnnotatorConfig(), cfg(srv, model="judge-a"), cfg(srv, model="judge-b"))), tmp_path / "j.sqlite")
    items = [("What colour?", "red", "Red."), ("How many?", "3", "three"), ("What colour?", "blue", "red"),
             ("Plate?", "K7X 3PL", "K7X 3PL please")]
    scores = panel.score(items)
    assert [s.scores for s in scores][:3] == [[5, 5, 5], [5, 5, 5], [1, 1, 1]]
    assert [s.correct for s in scores] == [True, True, False, False]
    assert srv.by_task == {"judge": 8}
    agr = panel.agreement(scores)
    assert agr["items"] == 4 and set(agr["pairwise_exact"].values()) == {1.0}
    assert agr["krippendorff_alpha_interval"] == pytest.approx(1.0)


def test_retries_on_429_500_and_dropped_connections(srv, tmp_path):
    views = [synthetic_view(i) for i in range(3)]
    register_views(srv, views, ["fully"] * 3)
    srv.inject("429", times=2, retry_after=0.02)
    srv.inject("500", times=1)
    srv.inject("drop", times=1)
    vis = annotators.build("visibility", cfg(srv, concurrency=1, max_retries=4), None)
    out = vis.classify(views)
    assert [v.label for v in out] == ["fully"] * 3 and not any(v.failed for v in out)
    assert vis.stats["retries"] == 4
    assert srv.requests == 7


def test_faults_end_as_failed_verdicts_and_are_not_cached(srv, tmp_path):
    views = [synthetic_view(i) for i in range(4)]
    register_views(srv, views, ["fully"] * 4)
    shas = [hashlib.sha256(encode_image(v.rgb)).hexdigest() for v in views]
    srv.inject("timeout", times=2, match=shas[0], seconds=0.6)
    srv.inject("malformed", times=1, match=shas[1])
    srv.inject("bad_body", times=1, match=shas[2])
    cache = tmp_path / "c.sqlite"
    vis = annotators.build("visibility", cfg(srv, timeout_s=0.25, max_retries=1), cache)
    out = vis.classify(views)
    assert [v.failed for v in out] == [True, True, True, False]
    assert not any(v.ok for v in out[:3])
    assert "timeout" in out[0].reason and "gave up after 2 attempts" in out[0].reason
    assert "malformed reply" in out[1].reason
    assert "malformed response body" in out[2].reason
    assert out[3].label == "fully"
    # failures are not cached: a rerun asks again for exactly those three and now succeeds
    srv.reset_counts()
    again = annotators.build("visibility", cfg(srv), cache).classify(views)
    assert [v.label for v in again] == ["fully"] * 4 and srv.requests == 3


def test_failed_generation_and_answers_are_recorded(srv):
    v = synthetic_view(5)
    register_views(srv, [v], ["fully"])
    srv.inject("500", times=10)
    gen = annotators.build("qa_generation", cfg(srv, max_retries=1), None).generate([v])
    assert isinstance(gen[0], annotators.Verdict) and gen[0].failed and "HTTP 500" in gen[0].reason
    ans = annotators.build("answerer", cfg(srv, max_retries=0), None)
    assert ans.answer([(v, PLATE_Q)]) == [""] and "HTTP 500" in ans.failures[0][1]


def test_server_without_json_schema_and_fenced_replies():
    with VLMServer(json_schema=False) as srv:
        views = [synthetic_view(i) for i in range(3)]
        register_views(srv, views, ["fully", "partially", "invisible"])
        srv.inject("fenced", times=3)
        vis = annotators.build("visibility", cfg(srv, concurrency=1), None)
        out = vis.classify(views)
        assert [v.label for v in out] == ["fully", "partially", "invisible"]
        assert vis.client.schema_supported is False
        assert srv.requests == 4   # one rejected response_format, then three without it
        assert srv.bodies[-1]["response_format"] is None


def test_api_key_reaches_only_the_authorization_header(srv, tmp_path, monkeypatch):
    secret = "sk-test-" + hashlib.sha256(b"not a real key").hexdigest()[:24]
    monkeypatch.setenv("FGEQA_TEST_KEY", secret)
    log_file = tmp_path / "annotators.log"
    handler = logging.FileHandler(log_file)
    root = logging.getLogger()
    old_level = root.level
    root.addHandler(handler)
    root.setLevel(logging.DEBUG)
    try:
        views = [synthetic_view(i) for i in range(3)]
        register_views(srv, views, ["fully"] * 3)
        srv.inject("429", times=1, retry_after=0.01)
        srv.inject("malformed", times=1)
        srv.inject("echo_auth", times=1)
        cache = tmp_path / "cache.sqlite"
        c = cfg(srv, api_key_env="FGEQA_TEST_KEY", max_retries=2)
        out = annotators.build("visibility", c, cache).classify(views)
        annotators.build("qa_generation", c, cache).generate(views)
        assert sum(v.failed for v in out) == 2
        reasons = " ".join(v.reason for v in out)
        assert "HTTP 401: " in reasons and "invalid key Bearer ***" in reasons and secret not in reasons
    finally:
        root.removeHandler(handler)
        root.setLevel(old_level)
        handler.close()
    assert set(srv.auth_headers) == {f"Bearer {secret}"}
    written = [p for p in tmp_path.iterdir() if p.is_file()]
    assert any(p.name.startswith("cache.sqlite") for p in written) and log_file.stat().st_size > 0
    for p in written:
        assert secret.encode() not in p.read_bytes(), p.name
    assert secret not in repr(c)


def test_missing_key_variable_and_bad_config(srv, monkeypatch):
    monkeypatch.delenv("FGEQA_NO_SUCH_KEY", raising=False)
    with pytest.raises(ValueError, match="api_key_env"):
        annotators.build("visibility", cfg(srv, api_key_env="FGEQA_NO_SUCH_KEY"), None)
    spec_cfg = annotators.AnnotatorsConfig(counterfactual=cfg(srv, api_key_env="FGEQA_NO_SUCH_KEY"))
    with pytest.raises(ValueError, match=r"annotators\.counterfactual\.api_key_env: environment variable FGEQA_NO_SUCH_KEY"):
        annotators.preflight(spec_cfg)
    annotators.preflight(annotators.AnnotatorsConfig())
    assert cfg(srv).identity() == cfg(srv, concurrency=1, timeout_s=1.0, endpoint="http://elsewhere/v1").identity()
    assert cfg(srv).identity() != cfg(srv, model="other").identity()
    with pytest.raises(ValueError, match="endpoint"):
        AnnotatorConfig(backend="vlm", model="m", endpoint="localhost:8000")
    with pytest.raises(ValueError, match="backend"):
        AnnotatorConfig(backend="gpt")
    with pytest.raises(ValueError, match="unknown question"):
        annotators.build("endpoints", AnnotatorConfig(), None)


def test_tolerant_parsing():
    assert parse_json_reply('```json\n{"a": 1}\n```') == {"a": 1}
    assert parse_json_reply('Answer: {"a": {"b": [1, 2]}} trailing {"c": 3}') == {"a": {"b": [1, 2]}}
    assert parse_json_reply('{broken {"a": 2}') == {"a": 2}
    assert parse_json_reply('<think>maybe {"a": 0}? no.</think>\n{"a": 3}') == {"a": 3}
    with pytest.raises(VLMError, match="malformed"):
        parse_json_reply("no json here")
    from annotators.vlm import parse_score
    assert parse_score("4") == 4 and parse_score("Score: 5.") == 5 and parse_score('{"score": 2}') == 2
    assert parse_score("<think>3 or 4... 1 is too low</think>4") == 4
    with pytest.raises(VLMError):
        parse_score("7 out of 10")


def test_cache_is_safe_across_processes(tmp_path):
    path = tmp_path / "shared.sqlite"
    code = textwrap.dedent(f"""
        import sys
        from annotators.cache import ResponseCache
        c = ResponseCache({str(path)!r})
        tag = sys.argv[1]
        for i in range(150):
            c.put(f"{{tag}}-{{i}}", "m", "reply " + tag + str(i))
            assert c.get(f"{{tag}}-{{i}}") is not None
    """)
    procs = [subprocess.Popen([sys.executable, "-c", code, tag]) for tag in ("a", "b")]
    assert [p.wait(timeout=60) for p in procs] == [0, 0]
    from annotators.cache import ResponseCache
    c = ResponseCache(path)
    assert len(c) == 300 and c.get("b-149") == "reply b149"
    assert Path(str(path)).exists()
