"""``fgeqa eval --conditions``: the robustness suite on the tiny depot run, and its bad input."""
from __future__ import annotations

import json

import numpy as np
import pytest

from conftest import fgeqa
from pipeline.errors import EXIT_BAD_INPUT
from pipeline.geometry import Camera, Pose
from pipeline.spec import UAVSpec
from pipeline.wind import WindSpec
from train.eval.rollout import EpisodeInfo, Flight


def test_suite_writes_the_table_and_the_sheet(depot_run, tmp_path):
    out = tmp_path / "suite"
    r = fgeqa("eval", depot_run, "--policy", "expert,stay", "--split", "all", "--seeds", "1",
              "--conditions", "fog:5,wind:5,noise:2", "--gif", "0", "--plots", "0", "--out", out, "--quiet")
    assert "mean drop" in r.stdout
    table = json.loads((out / "robustness.json").read_text())
    assert set(table) == {"expert", "stay"}
    rows = table["expert"]["conditions"]
    assert list(rows) == ["clean", "fog:5", "wind:5", "noise:2"]        # clean added, first
    assert rows["clean"]["ssr_evidence_drop"] == 0.0
    for label in rows:
        assert (out / label.replace(":", "-") / "metrics.json").is_file()
    assert (out / "terminal_views.jpg").stat().st_size > 1000
    # the wind moves the expert's replay off its recorded path: its flights end elsewhere
    clean = json.loads((out / "clean" / "metrics.json").read_text())["policies"]["expert"]["episodes"]
    windy = json.loads((out / "wind-5" / "metrics.json").read_text())["policies"]["expert"]["episodes"]
    assert any(a["terminal_pose"] != b["terminal_pose"] for a, b in zip(clean, windy))


@pytest.mark.parametrize("text,message", [("fog,smog", "unknown condition 'smog'"), ("fog:0", "severity must be 1-5")])
def test_bad_conditions_are_refused_and_nothing_written(depot_run, tmp_path, text, message):
    out = tmp_path / "bad"
    r = fgeqa("eval", depot_run, "--policy", "stay", "--conditions", text, "--out", out, check=False)
    assert r.returncode == EXIT_BAD_INPUT and "--conditions" in r.stderr and message in r.stderr
    assert not out.exists()


class _Air:
    """A world of open air: nothing to collide with, nothing rendered."""

    def segment_collides(self, a, b):
        return False


def _flight(wind: WindSpec, seed: int) -> Flight:
    start = Pose(0.0, 0.0, 6.0, 0.0, 0.0)
    info = EpisodeInfo("e", "s", "s/t0", "car", start, np.zeros((10, 6)), 0.0, Camera(32, 32),
                       UAVSpec(wind=wind), 10.0)
    return Flight(info, "q", _Air(), None, seed, 100)


def test_the_same_wind_acts_on_a_policys_commands():
    still, a, b = _flight(WindSpec(), 1), _flight(WindSpec((6.0, 6.0)), 1), _flight(WindSpec((6.0, 6.0)), 1)
    for f in (still, a, b):
        for _ in range(50):
            f.step(np.array([0.2, 0.0, 0.0, 0.0, 0.0]))
    assert still.pose.position.tolist() == pytest.approx([10.0, 0.0, 6.0])
    assert a.pose == b.pose and a.pose != still.pose
    assert 0 < np.linalg.norm(a.pose.position - still.pose.position) < 3.0
