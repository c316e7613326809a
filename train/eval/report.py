"""Reports of an evaluation: metrics.json, the paper's tables in Markdown, plots and a GIF.

OUT/
  metrics.json        every number: per policy, per seed, per item (see ``evaluate``)
  table1.md           end-to-end performance in the layout of the paper's Table 1 (mean +- std)
  table2.md           trained checkpoints only, in the layout of the ablation table (Table 2)
  table3.md           terminal-view answerability (Table 3): rows view sources, columns answerers
  report.md           both tables, collision rates, end reasons and QAC per question category
  trajectories.png    top-down paths (expert vs each policy) for the first items, target marked
  rollouts.gif        the first items flown by each policy side by side (seed 0)

Everything is written into a temporary folder beside OUT and moved in when complete.
"""
from __future__ import annotations

import json
import os
import shutil
import tempfile
from pathlib import Path

import numpy as np

from .evaluate import EvalResult

T1_COLS = [("ssr", "SSR (%) ↑"), ("ssr_evidence", "evidence SSR (%) ↑"), ("tdr", "TDR (%) ↑"),
           ("dt", "DT (m) ↓"), ("atl", "ATL (m)"), ("qas", "QAS ↑"), ("qac", "QAC (%) ↑")]


def _ms(v) -> str:
    return "--" if v is None else f"{v['mean']:.2f} ± {v['std']:.2f}"


def table1(metrics: dict) -> str:
    """Rows policies, columns SSR TDR DT ATL QAS QAC (mean ± std over seeds)."""
    head = "| Type | Method | " + " | ".join(c for _, c in T1_COLS) + " |"
    lines = [head, "|" + " --- |" * 2 + " ---: |" * len(T1_COLS)]
    for name, p in metrics["policies"].items():
        method = name if p["answers"] != "own" else f"{name} (own answers)"
        lines.append(f"| {p['type']} | {method} | " + " | ".join(_ms(p['summary'][k]) for k, _ in T1_COLS) + " |")
        if "shared_answerer" in p:
            s = p["shared_answerer"]["summary"]
            lines.append(f"| {p['type']} | {name} (shared answerer) | "
                         + " | ".join(_ms(s[k]) for k, _ in T1_COLS) + " |")
    n = metrics["items"]
    lines.append("")
    lines.append(f"{metrics['run']} run, split `{metrics['split']}`: {n} items ({metrics['episodes']} episodes, "
                 f"QA per episode: {metrics['qa']}), seeds {len(metrics['seeds'])}; answers of policies without "
                 f"a language head by the {metrics['answerer']}; judges: {', '.join(metrics['judges'])}. "
                 "Evidence SSR: detected, the question's evidence legible in the terminal view by the pixel "
                 "rule, and correct. \"--\": not applicable (no navigation).")
    return "\n".join(lines) + "\n"


def table2(metrics: dict) -> str | None:
    """The ablation layout (Table 2): trained models only; QA metrics "--" without an answer head."""
    models = {n: p for n, p in metrics["policies"].items() if p["type"].startswith("Stage-")}
    if not models:
        return None
    lines = ["| Model | " + " | ".join(c for _, c in T1_COLS) + " |", "| --- |" + " ---: |" * len(T1_COLS)]
    for name, p in models.items():
        own = p["answers"] == "own"
        cells = [_ms(p["summary"][k]) if own or k in ("tdr", "dt", "atl") else "--" for k, _ in T1_COLS]
        lines.append(f"| {name} ({p['type'].lower()}) | " + " | ".join(cells) + " |")
    if any(p["answers"] != "own" for p in models.values()):
        lines += ["", "\"--\": a model without a trained answer head (a stage-1 checkpoint, or one trained "
                  "--no-lmadapter) gives no short answers of its own, so SSR and the QA metrics are not "
                  "applicable; Table 1 scores its views with the shared answerer."]
    return "\n".join(lines) + "\n"


def _f(v, fmt="{:.2f}") -> str:
    return "--" if v is None else fmt.format(v)


def table3(metrics: dict) -> str:
    t = metrics["terminal_view_answerability"]
    cols = t["answerers"] + ["mean"]
    labels = dict(t["answerer_labels"], mean="Mean (seeing answerers)")
    lines = ["| View source | Metric | " + " | ".join(labels[c] for c in cols) + " |",
             "| --- | --- |" + " ---: |" * len(cols)]
    for src, row in t["rows"].items():
        lines.append(f"| {src} | QAS | " + " | ".join(_f(row[c]["qas"]) for c in cols) + " |")
        lines.append("|  | QAC (%) | " + " | ".join(_f(row[c]["qac"]) for c in cols) + " |")
    lines.append("")
    lines.append("Terminal views held fixed (every seed's); each answerer answers the original question "
                 "from them; the same judge panel scores. The mean leaves out the answerers given no image.")
    by_cat = t.get("by_category", {})
    if by_cat:
        lines += ["", "QAC (%) by question category (items in brackets):", "",
                  "| View source | Category | " + " | ".join(labels[c] for c in cols[:-1]) + " |",
                  "| --- | --- |" + " ---: |" * (len(cols) - 1)]
        for src, cats in by_cat.items():
            for cat, row in cats.items():
                cells = [f"{_f(row[c]['qac'], '{:.1f}')} ({row[c].get('items', 0)})" if c in row else "--"
                         for c in cols[:-1]]
                lines.append(f"| {src} | {cat} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def details(metrics: dict) -> str:
    cats = sorted({c for p in metrics["policies"].values() for c in p["per_category"]})
    lines = ["| Method | collisions (%) | SSR, no collision (%) | unscored | panel incomplete | end reasons | "
             "collisions: what was hit |",
             "| --- | ---: | ---: | ---: | ---: | --- | --- |"]
    for name, p in metrics["policies"].items():
        s = p["summary"]
        ends = ", ".join(f"{k} {v}" for k, v in p["end_reasons"].items())
        hits = ", ".join(f"{k} {v}" for k, v in p.get("collided_with", {}).items()) or "--"
        lines.append(f"| {name} | {_ms(s['collision_rate'])} | {_ms(s['ssr_no_collision'])} | "
                     f"{s.get('unscored', 0)} | {s.get('panel_incomplete', 0)} | {ends} | {hits} |")
    lines += ["", "unscored: items (over all seeds) fewer than a majority of the judges could score, counted "
              "as score 1 and not correct; panel incomplete: items some judge failed on; what was hit: 'target' "
              "is the flight's own target, else the obstacle's kind or the ground.",
              "", "QAC (%) per question category, pooled over seeds (items in brackets):", "",
              "| Method | " + " | ".join(cats) + " |", "| --- |" + " ---: |" * len(cats)]
    for name, p in metrics["policies"].items():
        cells = []
        for c in cats:
            v = p["per_category"].get(c)
            cells.append("--" if v is None else f"{_f(v['qac'], '{:.1f}')} ({v['n']})")
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def plot_trajectories(plots: list[dict], path: Path) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Rectangle

    n = len(plots)
    cols = min(n, 2)
    rows = (n + cols - 1) // cols
    fig, axes = plt.subplots(rows, cols, figsize=(6 * cols, 5.5 * rows), squeeze=False)
    colours = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for ax, pl in zip(axes.flat, plots):
        for x0, y0, x1, y1 in pl["footprints"]:
            ax.add_patch(Rectangle((x0, y0), x1 - x0, y1 - y0, color="0.75", alpha=0.5, lw=0, zorder=0))
        e = np.asarray(pl["expert"])
        ax.plot(e[:, 0], e[:, 1], "k--", lw=2, label="expert (recorded)")
        for j, (name, pts) in enumerate(pl["paths"].items()):
            p = np.asarray(pts)
            c = colours[j % len(colours)]
            ax.plot(p[:, 0], p[:, 1], "-", color=c, lw=1.5, label=f"{name} ({pl['ends'][name]})")
            ax.plot(p[-1, 0], p[-1, 1], "o", color=c, ms=6)
        ax.plot(e[0, 0], e[0, 1], "ks", ms=7, label="start")
        ax.plot(pl["target"][0], pl["target"][1], "r*", ms=16, label="target")
        allp = np.concatenate([e[:, :2]] + [np.asarray(p)[:, :2] for p in pl["paths"].values()]
                              + [np.asarray([pl["target"][:2]])])
        lo, hi = allp.min(0) - 5, allp.max(0) + 5
        ax.set_xlim(lo[0], hi[0])
        ax.set_ylim(lo[1], hi[1])
        ax.set_aspect("equal")
        ax.set_xlabel("x (m)")
        ax.set_ylabel("y (m)")
        q = pl["question"]
        ax.set_title(f"{pl['episode']}\n{q if len(q) < 60 else q[:57] + '...'}", fontsize=9)
        ax.legend(fontsize=7, loc="best")
    for ax in list(axes.flat)[n:]:
        ax.axis("off")
    fig.tight_layout()
    fig.savefig(path, dpi=80)
    plt.close(fig)


def write_gif(gifs: list[dict], path: Path, fps: float = 5.0) -> None:
    """Rows items, columns policies; each tile holds its last frame once its flight has ended."""
    from PIL import Image, ImageDraw
    names = list(gifs[0]["frames"])
    h, w = gifs[0]["frames"][names[0]][0].shape[:2]
    label_h = 12
    length = max(len(f) for g in gifs for f in g["frames"].values())
    canvas_w, canvas_h = w * len(names), (h + label_h) * len(gifs)
    out = []
    for t in range(length):
        im = Image.new("RGB", (canvas_w, canvas_h), (255, 255, 255))
        draw = ImageDraw.Draw(im)
        for r, g in enumerate(gifs):
            for c, name in enumerate(names):
                fr = g["frames"][name]
                tile = Image.fromarray(np.ascontiguousarray(fr[min(t, len(fr) - 1)]))
                im.paste(tile, (c * w, r * (h + label_h) + label_h))
                draw.text((c * w + 2, r * (h + label_h)), name[: max(4, w // 6)], fill=(0, 0, 0))
        out.append(im.quantize(colors=128, method=Image.Quantize.MEDIANCUT, dither=Image.Dither.NONE))
    out[0].save(path, save_all=True, append_images=out[1:], duration=int(1000 / fps), loop=0, optimize=True)


def write_report(result: EvalResult, out_dir: str | Path) -> Path:
    out = Path(out_dir)
    out.parent.mkdir(parents=True, exist_ok=True)
    stage = Path(tempfile.mkdtemp(prefix=f".{out.name}.partial-", dir=out.parent))
    try:
        m = result.metrics
        (stage / "metrics.json").write_text(json.dumps(m, indent=1, sort_keys=False) + "\n")
        t1, t3 = table1(m), table3(m)
        (stage / "table1.md").write_text(t1)
        (stage / "table3.md").write_text(t3)
        t2 = table2(m)
        parts = ["# Evaluation", "", "## End-to-end active perception (Table 1 layout)", "", t1]
        if t2:
            (stage / "table2.md").write_text(t2)
            parts += ["## Trained models (Table 2 layout)", "", t2]
        parts += ["## Terminal-view answerability (Table 3 layout)", "", t3, "## Collisions and categories", "",
                  details(m)]
        if result.plots:
            plot_trajectories(result.plots, stage / "trajectories.png")
            parts += ["## Trajectories", "", "![top-down trajectories](trajectories.png)", ""]
        if result.gif:
            write_gif(result.gif, stage / "rollouts.gif")
            parts += ["## Rollouts", "", "![rollouts](rollouts.gif)", ""]
        (stage / "report.md").write_text("\n".join(parts))
        out.mkdir(parents=True, exist_ok=True)
        for f in sorted(stage.iterdir()):
            os.replace(f, out / f.name)
    finally:
        shutil.rmtree(stage, ignore_errors=True)
    return out
