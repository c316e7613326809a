"""The endpoint screen with many candidates (two-digit numbers, pages), driven key by key."""
from __future__ import annotations

import json

import cv2
import numpy as np
import pytest

from annotators.review.endpoints import EndpointScreen, layout
from annotators.review.items import RunData
from pipeline.decisions import ReviewLog

UNIT = "s-000/t0"


@pytest.fixture
def big_run(tmp_path):
    """A stage-3 record with 30 candidates (as a 6-azimuth x 5-elevation hemisphere gives)."""
    d = tmp_path / "stages" / "3_endpoints"
    (d / "s-000__t0").mkdir(parents=True)
    rng = np.random.default_rng(1)
    cands = []
    for i in range(30):
        img = f"s-000__t0/c{i:02d}.jpg"
        cv2.imwrite(str(d / img), (rng.random((48, 48, 3)) * 255).astype(np.uint8))
        cands.append({"id": f"{UNIT}/c{i:02d}", "index": i, "image": img, "pose": [0, 0, 5, 0, -0.5],
                      "elevation_deg": 25.0, "azimuth_deg": 12.0 * i, "blocked": i == 29,
                      "evidence": {"visible_fraction": 0.9, "completeness": 1.0, "unoccluded": 0.8, "pixels": 100,
                                   "distance": 6.0, "parts": {}},
                      "legible": ["plate"] if i % 3 == 0 else [], "occlusion": 0.2, "auto": i % 3 == 0,
                      "accepted": i % 3 == 0, "reviewer": "auto"})
    (d / "s-000__t0.json").write_text(json.dumps({"unit": UNIT, "candidates": cands, "selected": [0]}))
    return tmp_path


def keep_set(screen):
    return {c["index"] for c in screen.targets[0].candidates if screen.keep(c)}


def test_two_digit_numbers_timeout_enter_and_undo(big_run):
    log = ReviewLog(big_run, "endpoints")
    s = EndpointScreen(RunData(big_run), log, "eve", "halfblock")
    auto = set(range(0, 30, 3))
    assert keep_set(s) == auto
    s.handle("1")
    s.handle("2")                       # 12: two digits reach the largest number (29), acts at once
    assert keep_set(s) == auto - {12}
    s.handle("5")                       # no number 50..59: acts at once
    assert keep_set(s) == auto - {12} | {5}
    s.handle("1")
    assert s.digits == "1" and s.key_timeout() > 0      # could still become 10..19
    s.on_timeout()                      # the pause: 1 alone
    assert keep_set(s) == auto - {12} | {5, 1}
    s.handle("2")
    s.handle("enter")                   # Enter takes the pending number, it does not confirm
    assert keep_set(s) == auto - {12} | {5, 1, 2} and s.pos == 0
    s.handle("2")
    s.handle("backspace")               # edit the number: nothing toggled
    assert s.digits == ""
    s.handle("u")                       # takes back the toggle of 2
    assert keep_set(s) == auto - {12} | {5, 1}
    s.handle("enter")
    assert s.item_done(0)
    assert len(log.replay.items_of("eve")) == 30


def test_many_candidates_fit_a_small_terminal_in_pages(big_run):
    s = EndpointScreen(RunData(big_run), ReviewLog(big_run, "endpoints"), "eve", "halfblock")
    per, cols, tw, ir = layout(30, 80, 19)
    assert per < 30 and tw >= 20 and ir >= 2
    frame = s.frame(80, 24)
    text = frame.plain()
    lines = text.splitlines()
    assert len(lines) <= 24 and max(len(ln) for ln in lines) <= 80
    assert "page 1/" in text
    s.handle("]")
    assert "page 2/" in s.frame(80, 24).plain()
    # a wide terminal shows all 30 at once; the blocked view says so
    big = s.frame(240, 70)
    assert "page" not in big.plain() and "BLOCKED" in big.plain()
    rendered = big.render()
    assert rendered.count("\u2580") > 30 * 20 and "\x1b[38;2;" in rendered
