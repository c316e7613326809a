"""``fgeqa stats RUN --out FIGURE.png``: the descriptive panels and their Markdown table."""
from __future__ import annotations

import json
from collections import Counter

import numpy as np
import pytest
from PIL import Image

from pipeline.cli import main
from pipeline.export.stats import collect, markdown, words
from pipeline.manifest import load_manifest, resolve
from pipeline.shards import read_vqa_shard
from pipeline.world.scene import CATEGORIES, ENVIRONMENTS
from test_export_common import RUN_KINDS, get_run


@pytest.fixture(scope="module", params=RUN_KINDS)
def run(request):
    return get_run(request, request.param)


def test_numbers_match_the_manifest(run):
    m = load_manifest(run)
    st = collect(run)
    eps = m["episodes"]
    assert st.episodes == len(eps) and st.frames == sum(e["frames"] for e in eps)
    qa = {q["id"]: q for e in eps for q in e["qa"]}
    assert sorted(st.qa_answers) == sorted(q["answer"] for q in qa.values())
    assert st.question_categories == {c: sum(q["category"] == c for q in qa.values()) for c in CATEGORIES}
    assert st.environments == {env: sum(e["environment"] == env for e in eps) for env in ENVIRONMENTS}
    assert st.target_categories == dict(Counter(e["target_category"] for e in eps))
    np.testing.assert_allclose(sorted(st.path_lengths_m), sorted(e["path_length_m"] for e in eps))
    vqa = read_vqa_shard(resolve(m, m["generic_vqa"]["path"])) if m.get("generic_vqa") else []
    assert sorted(st.vqa_answers) == sorted(s["answer"] for s in vqa)
    assert st.answer_lengths("qa") == [len(words(a)) for a in st.qa_answers]


def test_words():
    assert words("Two red cars, one isn't.") == ["two", "red", "cars", "one", "isn't"]
    assert words("AB-123 plate") == ["ab-123", "plate"]


def test_figure_and_table(run, tmp_path, capsys):
    fig = tmp_path / "figs" / "stats.png"
    assert main(["stats", str(run), "--out", str(fig)]) == 0
    printed = capsys.readouterr().out
    md = fig.with_suffix(".md").read_text()
    assert printed.strip() == md.strip()
    with Image.open(fig) as im:
        assert im.format == "PNG" and im.size[0] >= 1600 and im.size[1] >= 800
        px = np.asarray(im.convert("RGB"))
    assert (px < 200).any(axis=2).mean() > 0.02, "the figure is (almost) blank"
    st = collect(run)
    for title in ("(a) Answer length, simulated QA (words)", "(d) Answer length, generic VQA (words)",
                  "(b) Most frequent answer words", "(e) Episodes per environment", "(f) Trajectory length (m)",
                  "(g) Episodes per target category", "(h) QA pairs per question category"):
        assert title in md
    for env, n in st.environments.items():
        assert f"| {env} | {n} (" in md
    for cat, n in st.question_categories.items():
        assert f"| {cat} | {n} (" in md
    word, count = st.top_words("qa")[0]
    assert f"| {word} | {count} |" in md
    assert f"mean {np.mean(st.path_lengths_m):.1f}" in md
    assert not list(fig.parent.glob("*.tmp*"))


def test_bad_input(tmp_path, capsys):
    assert main(["stats", str(tmp_path), "--out", str(tmp_path / "f.png")]) == 2
    assert "manifest" in capsys.readouterr().err
    (tmp_path / "manifest.json").write_text(json.dumps({"format": "nope"}))
    assert main(["stats", str(tmp_path), "--out", str(tmp_path / "f.png")]) == 2
    assert "format" in capsys.readouterr().err
    assert not (tmp_path / "f.png").exists()


def test_contact_sheets_show_both_views_and_the_verdicts(smoke_run, tmp_path, capsys):
    out = tmp_path / "sheets"
    assert main(["stats", str(smoke_run), "--sheets", str(out), "--per-category", "3"]) == 0
    m = load_manifest(smoke_run)
    cats = {q["category"] for e in m["episodes"] for q in e["qa"]}
    written = sorted(p.name for p in out.glob("*.png"))
    assert written == sorted(f"evidence_{c.lower().replace(' ', '_')}.png" for c in cats)
    for p in out.glob("*.png"):
        with Image.open(p) as im:
            w, h = im.size
        assert w == 2 * 224 + 470 and h >= 224 + 28          # initial | terminal | text, a row per episode
    from pipeline.export.sheets import _verdict, _view_evidence
    from pipeline.run_folder import ENDPOINTS, INITIAL_VIEWS, RunFolder
    ep = m["episodes"][0]
    qa = ep["qa"][0]
    folder = RunFolder(smoke_run)
    ter = _verdict(_view_evidence(folder, ENDPOINTS, ep["target"], ep["endpoint"], "candidates"),
                   qa["evidence"], qa["category"], "terminal")
    ini = _verdict(_view_evidence(folder, INITIAL_VIEWS, ep["target"], ep["start"], "views"),
                   qa["evidence"], qa["category"], "initial")
    assert ter[1] is True and ter[0].startswith("terminal: legible")         # every published QA
    assert ini[1] is False and ini[0].startswith("initial: not answerable")


def test_stats_alone_prints_the_tables_and_writes_nothing(smoke_run, capsys):
    before = sorted(p for p in smoke_run.rglob("*"))
    assert main(["stats", str(smoke_run)]) == 0
    printed = capsys.readouterr().out
    st = collect(smoke_run)
    assert printed.strip() == markdown(st).strip()
    assert "### The run beside the paper" in printed
    assert f"| trajectory length, mean (m) | {np.mean(st.path_lengths_m):.1f} | 35–45 m (Fig. 5f) |" in printed
    assert sorted(p for p in smoke_run.rglob("*")) == before


def test_the_paper_check_says_whether_the_run_matches():
    from pipeline.export.stats import RunStats, paper_table
    envs = {e: 10 for e in ENVIRONMENTS}
    ok = RunStats("ok", 90, 0, environments=envs, path_lengths_m=[30.0, 40.0, 50.0])
    rows = paper_table(ok).splitlines()
    assert rows[2] == "| trajectory length, mean (m) | 40.0 | 35–45 m (Fig. 5f) | yes |"
    assert "| trajectory length, shortest-longest (m) | 30.0-50.0 | | |" in rows
    assert rows[-1].startswith("| largest environment's share of episodes | 11.1% (") and rows[-1].endswith("| yes |")
    short = RunStats("short", 110, 0, environments=dict(envs, beach=30), path_lengths_m=[18.0, 19.2])
    rows = paper_table(short).splitlines()
    assert rows[2] == "| trajectory length, mean (m) | 18.6 | 35–45 m (Fig. 5f) | no |"
    assert rows[-1] == "| largest environment's share of episodes | 27.3% (beach) | about 20% (Fig. 5e) | no |"
    empty = RunStats("empty", 0, 0)
    assert paper_table(empty).splitlines()[2] == "| trajectory length, mean (m) | no episodes | 35–45 m (Fig. 5f) | no |"
