"""Review logs, quorum aggregation, Fleiss' kappa and terminal images — no run folder needed."""
from __future__ import annotations

import json
import multiprocessing as mp
import re
import warnings

import numpy as np
import pytest

from annotators.review import termimage
from annotators.review.agreement import agreement, fleiss_kappa
from pipeline.decisions import Replay, ReviewLog, ReviewLogWarning, aggregate, log_path, read_entries
from annotators.review.screen import Canvas, strip_ansi
from pipeline.errors import UserError


def test_undo_cancels_the_latest_keypress_and_then_the_one_before(tmp_path):
    log = ReviewLog(tmp_path, "endpoints")
    log.decide("alice", [{"item": "s/t0/c00", "decision": "accept"}, {"item": "s/t0/c01", "decision": "accept"}])
    log.decide("alice", [{"item": "s/t0/c01", "decision": "reject"}])
    log.decide("bob", [{"item": "s/t0/c01", "decision": "accept"}])
    assert log.undo("alice") == ["s/t0/c01"]           # alice's latest, not bob's
    assert log.replay.decision("alice", "s/t0/c01")["decision"] == "accept"
    assert log.undo("alice") == ["s/t0/c00", "s/t0/c01"]   # the whole first keypress
    assert log.replay.decision("alice", "s/t0/c00") is None
    assert log.undo("alice") == []
    # the file replays to the same state, and undo entries are new lines (nothing rewritten)
    entries = read_entries(log.path)
    assert [e["decision"] for e in entries] == ["accept", "accept", "reject", "accept", "undo", "undo", "undo"]
    again = Replay(entries)
    assert again.items_of("alice") == {} and again.decision("bob", "s/t0/c01")["decision"] == "accept"
    assert all(e["time"].endswith("Z") and e["reviewer"] in ("alice", "bob") for e in entries)


def test_aggregate_majority_ties_quorum_and_corrections(tmp_path):
    qa = ReviewLog(tmp_path, "qa")
    qa.decide("alice", [{"item": "u/c02#p", "decision": "correct", "answer": "kx4 27b"},
                        {"item": "u/c02#q", "decision": "reject", "reason": "subjective"},
                        {"item": "u/c03#p", "decision": "accept"}])
    qa.decide("bob", [{"item": "u/c02#p", "decision": "correct", "answer": "kx4 278"},
                      {"item": "u/c02#q", "decision": "reject", "reason": "wrong answer"},
                      {"item": "u/c03#p", "decision": "reject", "reason": "awkward phrasing"}])
    qa.decide("carol", [{"item": "u/c02#p", "decision": "correct", "answer": "kx4 27b"},
                        {"item": "u/c03#p", "decision": "reject", "reason": "awkward phrasing"}])
    agg = aggregate(tmp_path, "qa")
    assert agg == {
        "u/c02#p": {"decision": "correct", "answer": "kx4 27b", "reason": "", "reviewers": ["alice", "carol"]},
        "u/c02#q": {"decision": "reject", "answer": "", "reason": "subjective; wrong answer", "reviewers": ["alice", "bob"]},
        "u/c03#p": {"decision": "reject", "answer": "", "reason": "awkward phrasing", "reviewers": ["bob", "carol"]},
    }
    # a 1-1 tie: no decision in force
    ep = ReviewLog(tmp_path, "episodes")
    ep.decide("alice", [{"item": "e1", "decision": "defective", "reason": "target lost"}, {"item": "e2", "decision": "accept"}])
    ep.decide("bob", [{"item": "e1", "decision": "accept"}])
    assert aggregate(tmp_path, "episodes") == {"e2": {"decision": "accept", "reason": "", "reviewers": ["alice"]}}
    # quorum 2: a lone reviewer's decision is not enough; per-kind quorum
    (tmp_path / "reviews" / "review.yaml").write_text("quorum: {episodes: 2, qa: majority}\n")
    assert aggregate(tmp_path, "episodes") == {}
    assert len(aggregate(tmp_path, "qa")) == 3
    (tmp_path / "reviews" / "review.yaml").write_text("quorum: 3\n")
    assert aggregate(tmp_path, "qa") == {}
    # deterministic: the same decisions written again later give the same bytes
    assert json.dumps(aggregate(tmp_path, "qa"), sort_keys=True) == json.dumps(aggregate(tmp_path, "qa"), sort_keys=True)


@pytest.mark.parametrize("text,field", [("quorum: 0\n", "quorum"), ("quorum: two\n", "quorum"),
                                        ("quorom: 2\n", "quorom"), ("quorum: {endpoint: 2}\n", "quorum.endpoint")])
def test_bad_review_yaml_names_file_and_field(tmp_path, text, field):
    (tmp_path / "reviews").mkdir()
    (tmp_path / "reviews" / "review.yaml").write_text(text)
    with pytest.raises(UserError, match=re.escape("review.yaml: " + field)):
        aggregate(tmp_path, "endpoints")


def test_torn_last_line_is_read_up_to_the_last_whole_entry(tmp_path):
    log = ReviewLog(tmp_path, "endpoints")
    log.decide("alice", [{"item": "s/t0/c00", "decision": "reject"}])
    log.decide("alice", [{"item": "s/t0/c01", "decision": "accept"}])
    with open(log.path, "ab") as f:   # killed mid-write
        f.write(b'{"batch": "alice-1", "decision": "acc')
    with pytest.warns(ReviewLogWarning, match="torn last line 3"):
        entries = read_entries(log.path)
    assert [e["item"] for e in entries] == ["s/t0/c00", "s/t0/c01"]
    # the next append starts on a fresh line, so it is not lost with the torn fragment
    ReviewLog(tmp_path, "endpoints").decide("bob", [{"item": "s/t0/c00", "decision": "accept"}])
    with warnings.catch_warnings(record=True) as w:
        warnings.simplefilter("always")
        agg = aggregate(tmp_path, "endpoints")
    assert any("line 3" in str(x.message) for x in w)
    assert agg == {"s/t0/c01": {"decision": "accept", "reviewers": ["alice"]}}   # c00 is a 1-1 tie now


def _append_many(run, who, n):
    log = ReviewLog(run, "episodes")
    for i in range(n):
        log.decide(who, [{"item": f"e{i}", "decision": "accept", "note": "x" * 300},
                         {"item": f"f{i}", "decision": "defective", "reason": "bad render"}])


def test_concurrent_appends_never_interleave(tmp_path):
    ctx = mp.get_context("fork")
    procs = [ctx.Process(target=_append_many, args=(tmp_path, f"r{k}", 60)) for k in range(4)]
    for p in procs:
        p.start()
    for p in procs:
        p.join()
        assert p.exitcode == 0
    lines = log_path(tmp_path, "episodes").read_bytes().split(b"\n")
    assert lines[-1] == b""
    parsed = [json.loads(ln) for ln in lines[:-1]]
    assert len(parsed) == 4 * 60 * 2
    # each batch's two lines are adjacent (one write per batch)
    for a, b in zip(parsed[0::2], parsed[1::2]):
        assert a["batch"] == b["batch"]
    assert len(aggregate(tmp_path, "episodes")) == 120


def test_fleiss_kappa_matches_the_published_example():
    # Fleiss (1971) / the standard worked example: 10 items, 14 raters, 5 categories, kappa 0.210
    table = [[0, 0, 0, 0, 14], [0, 2, 6, 4, 2], [0, 0, 3, 5, 6], [0, 3, 9, 2, 0], [2, 2, 8, 1, 1],
             [7, 7, 0, 0, 0], [3, 2, 6, 3, 0], [2, 5, 3, 2, 2], [6, 5, 2, 1, 0], [0, 2, 2, 3, 7]]
    assert fleiss_kappa(table) == pytest.approx(0.2099, abs=5e-4)
    assert fleiss_kappa([[2, 0], [2, 0]]) is None           # one category only: undefined
    assert fleiss_kappa([[2, 0], [0, 2]]) == pytest.approx(1.0)
    with pytest.raises(ValueError):
        fleiss_kappa([[2, 0], [1, 0]])


def test_agreement_uses_the_largest_group_of_equally_rated_items():
    e = lambda d: {"decision": d}
    by_item = {"a": {"x": e("accept"), "y": e("accept")}, "b": {"x": e("accept"), "y": e("reject")},
               "c": {"x": e("reject"), "y": e("reject"), "z": e("reject")}, "d": {"x": e("accept")}}
    a = agreement(by_item, ("accept", "reject"))
    assert (a.raters, a.items, a.multi_rated) == (2, 2, 3)
    # items a, b: P = (1 + 0) / 2; p_accept = 3/4, p_reject = 1/4; Pe = 10/16
    assert a.kappa == pytest.approx((0.5 - 10 / 16) / (1 - 10 / 16))
    assert "over 2 items of 3 multi-reviewed rated by 2 reviewers" in a.describe()


def test_halfblock_encodes_two_pixels_per_cell():
    rgb = np.zeros((4, 3, 3), np.uint8)
    rgb[0] = [255, 0, 0]
    rgb[1] = [0, 0, 255]
    rgb[2:, :, 1] = 200
    lines = termimage.halfblock(rgb, 3, 2)
    assert len(lines) == 2 and all(strip_ansi(ln) == "▀▀▀" for ln in lines)
    assert lines[0].startswith("\x1b[38;2;255;0;0;48;2;0;0;255m")
    assert "\x1b[38;2;0;200;0;48;2;0;200;0m" in lines[1]
    assert lines[0].count("\x1b[38;2") == 1   # repeated colours are not re-sent


def test_image_protocol_detection_and_payloads():
    d = termimage.detect
    assert d({"TERM": "xterm-256color"}) == "halfblock"
    assert d({"TERM": "xterm-kitty"}) == "kitty"
    assert d({"TERM": "xterm-256color", "KITTY_WINDOW_ID": "1"}) == "kitty"
    assert d({"TERM": "xterm-256color", "TERM_PROGRAM": "iTerm.app"}) == "iterm"
    assert d({"TERM": "foot"}) == "sixel"
    assert d({"TERM": "screen-256color", "KITTY_WINDOW_ID": "1"}) == "halfblock"   # inside tmux/screen
    assert d({"TERM": "xterm-kitty", "FGEQA_IMAGES": "ascii"}) == "ascii"
    assert d({"TERM": "dumb"}) == "ascii"
    rgb = (np.random.default_rng(0).random((60, 80, 3)) * 255).astype(np.uint8)
    k = termimage.kitty(rgb, 8, 3)
    assert k.startswith("\x1b_Ga=T,f=100,c=8,r=3") and k.endswith("m=0;" + k.split("m=0;")[-1])
    assert all(len(ch.split(";", 1)[1].split("\x1b")[0]) <= 4096 for ch in k.split("\x1b_G")[1:])
    s = termimage.sixel(rgb, 4, 2, cell_px=(5, 6))
    assert s.startswith('\x1bPq"1;1;20;12') and s.endswith("\x1b\\") and s.count("-") == 2
    i = termimage.iterm(rgb, 8, 3)
    assert i.startswith("\x1b]1337;File=inline=1;") and i.endswith("\x07")


def test_canvas_places_images_and_text_in_cells():
    cv = Canvas(30, 6, "halfblock")
    c, r = cv.image(1, 2, np.full((40, 80, 3), 128, np.uint8), 20, 10)
    assert (c, r) == (20, 5)   # 2:1 image in half-blocks: 20 cells wide, 5 rows (10 px) tall
    cv.text(0, 0, "a very long caption that does not fit", width=10)
    plain = cv.plain().splitlines()
    assert plain[0] == "a very lo…"
    assert plain[1] == "  " + "▀" * 20
    cv = Canvas(30, 6, "kitty")
    cv.image(1, 2, np.full((40, 80, 3), 128, np.uint8), 20, 10)
    assert "\x1b[2;3H\x1b_Ga=T" in cv.render()
