"""The learning curve's report: its table and plot from a curve record (bench/learning_curve.py)."""
from __future__ import annotations

from bench.learning_curve import plot, table


def _summary(ev: float) -> dict:
    m = lambda x: {"mean": x, "std": 0.5}
    return {"ssr_evidence": m(ev), "ssr": m(ev + 2), "tdr": m(80.0), "collision_rate": m(20.0), "dt": m(4.0)}


def test_curve_table_and_plot_show_both_inference_modes(tmp_path):
    curve = {"items": 90, "seeds": 3, "test_targets": 47,
             "baselines": {b: _summary(0.0) for b in ("expert", "stay", "random", "blind")},
             "points": [{"share": s, "train_targets": n, "summary": _summary(n / 10), "sampled": _summary(n / 12)}
                        for s, n in ((0.25, 63), (0.5, 126), (1.0, 253))]}
    md = table(curve)
    assert "| reference, 100% of targets | 253 | 25.3 ± 0.5 |" in md
    assert "| reference, 25% of targets, from noise | 63 | 5.2 ± 0.5 |" in md
    assert md.count("from noise") == 3
    plot(curve, tmp_path / "curve.png")
    assert (tmp_path / "curve.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert not list(tmp_path.glob("*.tmp.png"))
    # another curve drawn beside it, and the plot redrawn from a curve record alone
    import json
    from bench.learning_curve import main
    (tmp_path / "curve.json").write_text(json.dumps(curve))
    assert main(["--out", str(tmp_path), "--plot-only", "--compare", f"held={tmp_path / 'curve.json'}",
                 "--plot", str(tmp_path / "both.png")]) == 0
    assert (tmp_path / "both.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    del curve["points"][0]["sampled"]       # a curve flown without --sampled: one row a size
    assert table(curve).count("from noise") == 2
