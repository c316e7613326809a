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

    srv.faults.clear()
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
    srv.inject("malformed", times=2, match=shas[1])     # a malformed reply is retried: fail both tries
    srv.inject("bad_body", times=2, match=shas[2])
    cache = tmp_path / "c.sqlite"
    vis = annotators.build("visibility", cfg(srv, timeout_s=0.25, max_retries=1), cache)
    out = vis.classify(views)
    assert [v.failed for v in out] == [True, True, True, False]
    assert not any(v.ok for v in out[:3])
    assert "timeout" in out[0].reason and "gave up after 2 attempts" in out[0].reason
    assert "malformed reply: no JSON object in" in out[1].reason and "gave up after 2 attempts" in out[1].reason
    assert "malformed response body" in out[2].reason and "gave up after 2 attempts" in out[2].reason
    assert out[3].label == "fully"
    # failures are not cached: a rerun asks again for exactly those three and now succeeds
    srv.faults.clear()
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
        assert sum(v.failed for v in out) == 1    # the 401; the malformed reply was asked again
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



def _open_and_write(path, tag, barrier, errors):
    from annotators.cache import ResponseCache
    try:
        barrier.wait(timeout=60)
        c = ResponseCache(path)
        for i in range(10):
            c.put(f"{tag}-{i}", "m", "r")
    except Exception as e:  # reported to the parent, which fails the test
        errors.put(f"{tag}: {e!r}")


def test_processes_that_open_a_new_cache_at_once_all_succeed(tmp_path):
    """Four processes released by one barrier onto a file none has created yet: SQLite may refuse
    the switch to WAL at once ("database is locked") instead of waiting; no process may fail."""
    import multiprocessing as mp
    ctx = mp.get_context("fork")
    errors = ctx.Queue()
    for r in range(40):
        path = str(tmp_path / f"race-{r}.sqlite")
        barrier = ctx.Barrier(4)
        procs = [ctx.Process(target=_open_and_write, args=(path, t, barrier, errors), daemon=True)
                 for t in "abcd"]
        for p in procs:
            p.start()
        for p in procs:
            p.join(timeout=60)
        assert [p.exitcode for p in procs] == [0, 0, 0, 0]
    failed = []
    while not errors.empty():
        failed.append(errors.get())
    assert not failed, failed


# -- malformed replies, the cache key, resources ------------------------------------------------

@pytest.mark.parametrize("kind", ["malformed", "missing_field", "wrong_type"])
def test_malformed_replies_are_retried_within_max_retries_and_never_cached(srv, tmp_path, kind):
    """A reply without a JSON object, without a field or with a wrong type is asked again like a
    5xx; only the good reply is cached. Past max_retries the unit fails, and the rest go on."""
    views = [synthetic_view(i) for i in range(4)]
    register_views(srv, views, ["fully", "partially", "invisible", "fully"])
    shas = [hashlib.sha256(encode_image(v.rgb)).hexdigest() for v in views]
    srv.inject(kind, times=2, match=shas[0])          # retried twice, then answered
    srv.inject(kind, times=10, match=shas[1])         # never answered well: fails after 3 attempts
    cache = tmp_path / "c.sqlite"
    vis = annotators.build("visibility", cfg(srv, max_retries=2), cache)
    out = vis.classify(views)
    assert [v.failed for v in out] == [False, True, False, False]
    assert [v.label for v in out[2:]] == ["invisible", "fully"] and out[0].label == "fully"
    assert "malformed reply" in out[1].reason and "gave up after 3 attempts" in out[1].reason
    assert srv.requests == 4 + 2 + 2 and vis.stats["retries"] == 4
    vis.close()
    from annotators.cache import ResponseCache
    stored = ResponseCache(cache)
    assert len(stored) == 3                            # the three good replies, nothing malformed
    srv.faults.clear()
    srv.reset_counts()
    again = annotators.build("visibility", cfg(srv), cache)
    assert [v.label for v in again.classify(views)] == ["fully", "partially", "invisible", "fully"]
    assert srv.requests == 1                           # only the unit that had failed is asked
    again.close()
    stored.close()


def test_every_third_reply_garbled_still_gives_every_answer_once_cached(srv, tmp_path):
    views = [synthetic_view(i) for i in range(24)]
    labels = ["fully", "partially", "invisible"] * 8
    register_views(srv, views, labels)
    srv.garble_every = 3
    cache = tmp_path / "c.sqlite"
    with annotators.build("visibility", cfg(srv, max_retries=4), cache) as vis:
        out = vis.classify(views)
        assert [v.label for v in out] == labels and not any(v.failed for v in out)
        assert vis.stats["retries"] == srv.requests - 24 > 0
    srv.garble_every = 0
    srv.reset_counts()
    with annotators.build("visibility", cfg(srv), cache) as vis:
        assert [v.label for v in vis.classify(views)] == labels
    assert srv.requests == 0


def test_cache_key_covers_every_request_field():
    from annotators.cache import request_key
    base = {"model": "m", "temperature": 0.0, "max_tokens": 1024,
            "messages": [{"role": "system", "content": "sys"},
                         {"role": "user", "content": [{"type": "text", "text": "user"},
                                                      {"type": "image_url", "image_url": {"url": "data:a"}}]}],
            "response_format": {"type": "json_schema", "json_schema": {"name": "n", "schema": {"type": "object"},
                                                                       "strict": True}}}

    def variant(path, value):
        import copy
        b = copy.deepcopy(base)
        node = b
        for k in path[:-1]:
            node = node[k]
        if value is KeyError:
            del node[path[-1]]
        else:
            node[path[-1]] = value
        return b
    variants = [(("model",), "m2"), (("temperature",), 0.7), (("max_tokens",), 64),
                (("messages", 0, "content"), "sys2"), (("messages", 1, "content", 0, "text"), "user2"),
                (("messages", 1, "content", 1, "image_url", "url"), "data:b"),
                (("response_format", "json_schema", "schema"), {"type": "array"}),
                (("response_format",), KeyError)]
    keys = {request_key(base)} | {request_key(variant(p, v)) for p, v in variants}
    assert len(keys) == len(variants) + 1
    assert request_key(dict(reversed(list(base.items())))) == request_key(base)   # order-free


def test_a_changed_request_field_is_not_served_from_the_cache(srv, tmp_path):
    """max_tokens, temperature, response_format on or off, the model, the image encoding: each
    asks again; where and how fast the model is reached does not."""
    views = [synthetic_view(i) for i in range(3)]
    register_views(srv, views, ["fully"] * 3)
    cache = tmp_path / "c.sqlite"
    for change, asks in [({}, 3), ({}, 0), ({"concurrency": 1, "timeout_s": 9.0, "max_retries": 0}, 0),
                         ({"max_tokens": 64}, 3), ({"temperature": 0.5}, 3), ({"json_schema": False}, 3),
                         ({"model": "other-vl"}, 3), ({"jpeg_quality": 60}, 3), ({"max_tokens": 64}, 0)]:
        srv.reset_counts()
        with annotators.build("visibility", cfg(srv, **change), cache) as vis:
            assert not any(v.failed for v in vis.classify(views))   # (other JPEG bytes: other truth)
        assert srv.requests == asks, change


def _fds() -> int:
    """Open file descriptors, after collecting garbage (sockets left by earlier tests close then,
    not in the middle of this test's count)."""
    import gc
    import os
    gc.collect()
    return len(os.listdir("/proc/self/fd"))


def _until(cond, timeout=5.0) -> bool:
    import time
    end = time.monotonic() + timeout
    while not cond():
        if time.monotonic() > end:
            return False
        time.sleep(0.02)
    return True


def test_one_pool_for_the_run_and_close_releases_every_connection(srv, tmp_path):
    """Batch after batch reuses one thread pool and its keep-alive connections; close() ends the
    threads and closes every HTTP and SQLite connection (the server sees them closed, and the
    process's open file descriptors are back where they were)."""
    import threading

    def pool_threads():
        return sum(t.name.startswith(("VLMVisibility", "VLMJudge")) for t in threading.enumerate())
    views = [synthetic_view(i) for i in range(24)]
    register_views(srv, views, ["fully"] * 24)
    fds = _fds()
    vis = annotators.build("visibility", cfg(srv, concurrency=4), tmp_path / "c.sqlite")
    panel = annotators.build_panel(JudgePanelConfig(judges=(AnnotatorConfig(), cfg(srv, model="judge-a"))),
                                   tmp_path / "c.sqlite")
    for k in range(3):
        assert not any(v.failed for v in vis.classify(views[8 * k: 8 * (k + 1)]))
        assert all(s.scored for s in panel.score([("q", "red", f"red {i}") for i in range(8 * k, 8 * (k + 1))]))
        assert 0 < pool_threads() <= 8                  # two pools of 4, whatever the batches
    assert srv.connections_opened <= 8, srv.connections_opened    # on keep-alive, per pool thread
    assert srv.open_connections > 0
    vis.close()
    panel.close()
    assert _until(lambda: srv.open_connections == 0), srv.open_connections
    assert pool_threads() == 0
    assert _until(lambda: _fds() <= fds), (_fds(), fds)
    # a closed annotator still works (it opens what it needs again), and closes again
    assert vis.classify(views[:2])[0].label == "fully"
    vis.close()
    assert _until(lambda: srv.open_connections == 0 and _fds() <= fds)


def test_close_is_a_no_op_on_the_oracle_and_offline_judges():
    for q in annotators.QUESTIONS:
        with annotators.build(q, AnnotatorConfig()) as a:
            pass
        a.close()
    annotators.build_panel(JudgePanelConfig()).close()
