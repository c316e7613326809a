"""The two text benchmarks on small real inputs: the legibility calibration on one target's
renders, and the run measurement on the smoke run."""
from __future__ import annotations

import json

import pytest

pytest.importorskip("rapidocr_onnxruntime")


def test_legibility_calibration_on_the_cabin_number():
    from bench.legibility import BINS, Plan, main, rates, render_views, thresholds
    plan = Plan(resolutions=((224, (0,)),), categories=("cabin",), preprocessing_views=2)
    views = render_views(plan)
    assert len(views) == len(BINS)                         # one view per glyph-height bin
    assert all(v.rgb.shape == (224, 224, 3) and v.style == "house_number" for v in views)
    binned = rates([(v.glyph_px, True) for v in views])
    assert all(n == 1 for n, _ in binned.values())
    # thresholds read off a binned rate
    fake = {b: (10, 0 if b[0] < 6 else 1 if b[0] < 8 else 10) for b in BINS}
    assert thresholds(fake) == (8, 6)
    section = main(plan, docs=False)
    assert "| 3-4 | 1 |" in section and "house_number" in section and "s per 224² frame" in section


def test_run_measurement_counts_every_text_qa(smoke_run):
    from bench.evidence import main, measure
    m = measure(smoke_run)
    manifest = json.loads((smoke_run / "manifest.json").read_text())
    n = sum(q["category"] == "Text Recognition" for e in manifest["episodes"] for q in e["qa"])
    assert sum(c["qa"] for c in m["counts"].values()) == n
    assert all(0 <= c["terminal"] <= c["qa"] and 0 <= c["initial"] <= c["qa"] for c in m["counts"].values())
    assert m["frames"] == 2 * sum(any(q["category"] == "Text Recognition" for q in e["qa"])
                                  for e in manifest["episodes"])
    section = main(smoke_run)
    assert "| **all** |" in section


def test_run_measurement_without_a_run_gives_no_section(tmp_path):
    from bench.evidence import main
    assert main(tmp_path / "nothing") is None
