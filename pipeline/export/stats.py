"""``fgeqa stats RUN --out FIGURE.png``: the paper's descriptive dataset statistics for a run.

The panels follow the paper's "Descriptive Data Analysis" figure, for one run of the toolkit:
answer lengths of the run's QA (simulated, real or both: ``RunStats.qa_label``) and of the generic VQA (in words), the most frequent answer
words of each (bar charts in place of word clouds), episodes per environment, trajectory lengths
(metres, the manifest's ``path_length_m``), episodes per target category and QA pairs per question
category. The same numbers go to ``FIGURE.md`` as Markdown tables.

QA pairs are counted once each (by QA id) even when several episodes share one.
"""
from __future__ import annotations

import json
import os
import re
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..files import atomic_path, write_atomic
from . import ExportError

TOP_WORDS = 15
_WORD = re.compile(r"[a-z0-9]+(?:['-][a-z0-9]+)*")
# Words that carry no semantic focus; left out of the frequent-word panels only.
STOPWORDS = frozenset("""a an the of and or in on at to for with by from is are was were be been it its
this that these those there their they he she his her as into onto than then so no not yes""".split())


def words(text: str) -> list[str]:
    return _WORD.findall(str(text).lower())


@dataclass
class RunStats:
    name: str
    episodes: int
    frames: int
    qa_answers: list[str] = field(default_factory=list)
    vqa_answers: list[str] = field(default_factory=list)
    environments: dict[str, int] = field(default_factory=dict)
    target_categories: dict[str, int] = field(default_factory=dict)
    question_categories: dict[str, int] = field(default_factory=dict)
    splits: dict[str, int] = field(default_factory=dict)
    path_lengths_m: list[float] = field(default_factory=list)
    path_lengths_by_domain: dict[str, list[float]] = field(default_factory=dict)   # "sim" | "real"
    qa_domains: set[str] = field(default_factory=set)      # the domains of the episodes the QA come from

    @property
    def qa_label(self) -> str:
        """What the run's QA are: "simulated QA", "real QA" (imported flights), or both."""
        kinds = [k for d, k in (("sim", "simulated"), ("real", "real")) if d in self.qa_domains]
        kinds += sorted(d for d in self.qa_domains if d not in ("sim", "real"))
        return f"{' and '.join(kinds) or 'simulated'} QA"

    def answer_lengths(self, which: str) -> list[int]:
        answers = self.qa_answers if which == "qa" else self.vqa_answers
        return [len(words(a)) for a in answers]

    def top_words(self, which: str, k: int = TOP_WORDS) -> list[tuple[str, int]]:
        answers = self.qa_answers if which == "qa" else self.vqa_answers
        c = Counter(w for a in answers for w in words(a) if w not in STOPWORDS)
        return sorted(c.items(), key=lambda kv: (-kv[1], kv[0]))[:k]


def _vqa_answers(path: Path) -> list[str]:
    from mcap.reader import make_reader

    from pipeline.shards import TOPIC_VQA_SAMPLE

    try:
        with open(path, "rb") as f:
            return [json.loads(m.data)["answer"]
                    for _s, _c, m in make_reader(f).iter_messages(topics=[TOPIC_VQA_SAMPLE])]
    except FileNotFoundError:
        raise ExportError(f"{path}: generic-VQA shard named in the manifest does not exist") from None
    except Exception as e:
        raise ExportError(f"{path}: generic-VQA shard cannot be read ({type(e).__name__}: {e})") from None


def collect(run: str | os.PathLike) -> RunStats:
    from pipeline.manifest import ManifestError, load_manifest, resolve
    from pipeline.world.scene import CATEGORIES, ENVIRONMENTS

    try:
        m = load_manifest(run)
    except ManifestError as e:
        raise ExportError(str(e)) from None
    mpath = Path(m["_root"]) / "manifest.json"
    eps = m["episodes"]
    st = RunStats(name=m.get("name", ""), episodes=len(eps), frames=sum(int(e.get("frames", 0)) for e in eps))
    envs: Counter = Counter({env: 0 for env in ENVIRONMENTS})
    cats: Counter = Counter({c: 0 for c in CATEGORIES})
    targets: Counter = Counter()
    splits: Counter = Counter()
    seen: set[str] = set()
    for i, e in enumerate(eps):
        envs[e.get("environment", "?")] += 1
        targets[e.get("target_category", "?")] += 1
        splits[e.get("split", "?")] += 1
        if "path_length_m" in e:
            try:
                st.path_lengths_m.append(float(e["path_length_m"]))
                st.path_lengths_by_domain.setdefault(e.get("domain", "sim"), []).append(st.path_lengths_m[-1])
            except (TypeError, ValueError):
                raise ExportError(f"{mpath}: episodes[{i}].path_length_m: not a number ({e['path_length_m']!r})") from None
        for j, qa in enumerate(e.get("qa") or []):
            key = qa.get("id") or f"{e.get('id')}/{j}"
            if key in seen:
                continue
            seen.add(key)
            st.qa_domains.add(e.get("domain", "sim"))
            st.qa_answers.append(str(qa.get("answer", "")))
            cats[qa.get("category", "?")] += 1
    st.environments = dict(envs)
    st.question_categories = dict(cats)
    st.target_categories = dict(sorted(targets.items(), key=lambda kv: (-kv[1], kv[0])))
    st.splits = {s: splits[s] for s in ("train", "val", "test") if splits[s]} | \
        {s: n for s, n in splits.items() if s not in ("train", "val", "test")}
    vqa = m.get("generic_vqa")
    if vqa and vqa.get("path"):
        st.vqa_answers = _vqa_answers(resolve(m, vqa["path"]))
    return st


def _summary(x) -> str:
    if not len(x):
        return "n = 0"
    x = np.asarray(x, dtype=float)
    return f"n = {len(x)}, mean {x.mean():.1f}, median {np.median(x):.1f}, min {x.min():.1f}, max {x.max():.1f}"


def _length_hist(lengths: list[int]) -> list[tuple[str, int]]:
    """Answer-length counts: one bin per length 1..10, then 11-15, 16-20, >20."""
    c = Counter(lengths)
    top = min(10, max([5] + [k for k in c if k <= 10]))
    bins = [(str(k), c.get(k, 0)) for k in range(0, top + 1) if k or c.get(0)]
    for lo, hi in ((11, 15), (16, 20)):
        n = sum(v for k, v in c.items() if lo <= k <= hi)
        if n:
            bins.append((f"{lo}-{hi}", n))
    n = sum(v for k, v in c.items() if k > 20)
    if n:
        bins.append((">20", n))
    return bins


def _traj_bins(lengths: list[float]) -> list[tuple[str, int]]:
    if not lengths:
        return []
    x = np.asarray(lengths)
    width = 5.0 if x.max() - x.min() > 15 else 1.0
    lo = width * np.floor(x.min() / width)
    hi = width * (np.floor(x.max() / width) + 1)
    edges = np.arange(lo, hi + width / 2, width)
    counts, _ = np.histogram(x, edges)
    return [(f"{a:g}-{b:g}", int(n)) for a, b, n in zip(edges[:-1], edges[1:], counts)]


def paper_table(st: RunStats) -> str:
    """The run's trajectory lengths and environment balance beside the paper's figures
    (``pipeline.paper``), with whether the run matches them."""
    from pipeline.paper import MAX_ENVIRONMENT_SHARE, TRAJECTORY_FIGURE, paper_mean_text, within_paper_mean

    rows = ["| quantity | this run | paper | matches |", "| --- | ---: | ---: | --- |"]
    x = np.asarray(st.path_lengths_m, dtype=float)
    if len(x):
        p10, p50, p90 = np.percentile(x, [10, 50, 90])
        rows += [f"| trajectory length, mean (m) | {x.mean():.1f} | {paper_mean_text()} ({TRAJECTORY_FIGURE}) | "
                 f"{'yes' if within_paper_mean(float(x.mean())) else 'no'} |",
                 f"| trajectory length, median (m) | {p50:.1f} | | |",
                 f"| trajectory length, 10th-90th percentile (m) | {p10:.1f}-{p90:.1f} | | |",
                 f"| trajectory length, shortest-longest (m) | {x.min():.1f}-{x.max():.1f} | | |"]
    else:
        rows.append(f"| trajectory length, mean (m) | no episodes | {paper_mean_text()} ({TRAJECTORY_FIGURE}) | no |")
    if st.episodes:
        env, n = max(st.environments.items(), key=lambda kv: (kv[1], kv[0]))
        share = n / st.episodes
        rows.append(f"| largest environment's share of episodes | {100 * share:.1f}% ({env}) | "
                    f"about {100 * MAX_ENVIRONMENT_SHARE:.0f}% (Fig. 5e) | "
                    f"{'yes' if share <= MAX_ENVIRONMENT_SHARE + 0.005 else 'no'} |")
    return "\n".join(rows)


def markdown(st: RunStats) -> str:
    out = [f"## Descriptive statistics of run `{st.name}`", "",
           f"{st.episodes} episodes, {st.frames} frames; {len(st.qa_answers)} distinct {st.qa_label} pairs; "
           f"{len(st.vqa_answers)} generic VQA samples; splits: "
           + (", ".join(f"{k} {v}" for k, v in st.splits.items()) or "none") + ".", ""]

    def table(title: str, header: tuple[str, str], rows, note: str = ""):
        out.extend([f"### {title}", ""] + ([note, ""] if note else []))
        out.extend([f"| {header[0]} | {header[1]} |", "| --- | ---: |"])
        out.extend(f"| {k} | {v} |" for k, v in rows)
        out.append("")

    for which, label, letter in (("qa", st.qa_label, "a"), ("vqa", "generic VQA", "d")):
        lens = st.answer_lengths(which)
        table(f"({letter}) Answer length, {label} (words)", ("words", "answers"), _length_hist(lens), _summary(lens))
    table(f"(b) Most frequent answer words, {st.qa_label}", ("word", "count"), st.top_words("qa"))
    table("(c) Most frequent answer words, generic VQA", ("word", "count"), st.top_words("vqa"))
    n = max(1, st.episodes)
    table("(e) Episodes per environment", ("environment", "episodes (share)"),
          [(k, f"{v} ({100 * v / n:.1f}%)") for k, v in st.environments.items()])
    table("(f) Trajectory length (m)", ("length (m)", "episodes"), _traj_bins(st.path_lengths_m),
          _summary(st.path_lengths_m))
    if len(st.path_lengths_by_domain) > 1 or "real" in st.path_lengths_by_domain:
        table("(f) Trajectory length by domain (m)", ("domain", "episodes: mean, median, range"),
              [(d, _summary(v)) for d, v in sorted(st.path_lengths_by_domain.items())])
    out.extend(["### The run beside the paper", "", paper_table(st), ""])
    table("(g) Episodes per target category", ("target category", "episodes (share)"),
          [(k, f"{v} ({100 * v / n:.1f}%)") for k, v in st.target_categories.items()])
    nq = max(1, len(st.qa_answers))
    table("(h) QA pairs per question category", ("question category", "QA pairs (share)"),
          [(k, f"{v} ({100 * v / nq:.1f}%)") for k, v in st.question_categories.items()])
    return "\n".join(out)


def draw(st: RunStats, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.ticker import MaxNLocator

    note = {"ha": "right", "va": "top", "fontsize": 10,
            "bbox": {"boxstyle": "round", "facecolor": "white", "alpha": 0.85, "edgecolor": "#cccccc"}}

    fig, axes = plt.subplots(2, 4, figsize=(22, 10.5), dpi=100)
    fig.suptitle(f"FG-EQA run '{st.name}': {st.episodes} episodes, {st.frames} frames, "
                 f"{len(st.qa_answers)} {st.qa_label} pairs, {len(st.vqa_answers)} generic VQA samples",
                 fontsize=15)
    blue, orange, green, purple = "#3b75af", "#ef8636", "#519e3e", "#8d69b8"

    def empty(ax, title):
        ax.set_title(title, fontsize=12)
        ax.text(0.5, 0.5, "no generic VQA in this run" if "generic" in title else "no data", ha="center", va="center", fontsize=12, color="grey",
                transform=ax.transAxes)
        ax.set_xticks([])
        ax.set_yticks([])

    def bars(ax, rows, title, xlabel, ylabel, colour, horizontal=False, share_of=None):
        if not rows or not any(v for _k, v in rows):
            return empty(ax, title)
        labels = [str(k) for k, _ in rows]
        values = [v for _, v in rows]
        ax.set_title(title, fontsize=12)
        if horizontal:
            y = np.arange(len(rows))[::-1]
            ax.barh(y, values, color=colour)
            ax.set_yticks(y, labels, fontsize=10)
            ax.set_xlabel(xlabel)
            top = max(values)
            for yy, v in zip(y, values):
                txt = f"{v}" if not share_of else f"{v} ({100 * v / share_of:.0f}%)"
                ax.text(v + top * 0.01, yy, txt, va="center", fontsize=9)
            ax.set_xlim(0, top * 1.25)
        else:
            x = np.arange(len(rows))
            ax.bar(x, values, color=colour)
            ax.set_xticks(x, labels, fontsize=10, rotation=0 if len(rows) <= 14 else 45)
            ax.set_xlabel(xlabel)
            ax.set_ylabel(ylabel)
        (ax.xaxis if horizontal else ax.yaxis).set_major_locator(MaxNLocator(integer=True))
        ax.grid(axis="x" if horizontal else "y", alpha=0.3)
        ax.set_axisbelow(True)

    for ax, which, label, colour, letter in ((axes[0, 0], "qa", st.qa_label, blue, "a"),
                                              (axes[0, 3], "vqa", "generic VQA", orange, "d")):
        lens = st.answer_lengths(which)
        bars(ax, _length_hist(lens), f"({letter}) Answer length, {label}", "answer length (words)",
             "answers", colour)
        if lens:
            ax.text(0.97, 0.95, f"n={len(lens)}\nmean {np.mean(lens):.1f} words", transform=ax.transAxes, **note)
    bars(axes[0, 1], st.top_words("qa"), f"(b) Most frequent answer words, {st.qa_label}", "count", "", blue,
         horizontal=True)
    bars(axes[0, 2], st.top_words("vqa"), "(c) Most frequent answer words, generic VQA", "count", "", orange,
         horizontal=True)
    bars(axes[1, 0], list(st.environments.items()), "(e) Episodes per environment", "episodes", "", green,
         horizontal=True, share_of=max(1, st.episodes))
    ax = axes[1, 1]
    if st.path_lengths_m:
        x = np.asarray(st.path_lengths_m)
        nb = min(30, max(5, int(np.sqrt(len(x)) * 2)))
        doms = sorted(st.path_lengths_by_domain)
        if len(doms) > 1 or doms == ["real"]:   # the paper's Fig. 5f/g: real and simulated side by side
            colours = {"sim": green, "real": orange}
            ax.hist([st.path_lengths_by_domain[d] for d in doms], bins=np.histogram_bin_edges(x, nb),
                    color=[colours.get(d, purple) for d in doms], edgecolor="white",
                    label=[f"{d} (n={len(st.path_lengths_by_domain[d])}, mean "
                           f"{np.mean(st.path_lengths_by_domain[d]):.1f} m)" for d in doms])
            ax.legend(loc="upper left", fontsize=9)
        else:
            ax.hist(x, bins=nb, color=green, edgecolor="white")
        ax.axvline(x.mean(), color="black", ls="--", lw=1)
        ax.text(0.97, 0.95, f"n={len(x)}\nmean {x.mean():.1f} m (dashed)\nmedian {np.median(x):.1f} m",
                transform=ax.transAxes, **note)
        ax.yaxis.set_major_locator(MaxNLocator(integer=True))
        ax.set_title("(f) Trajectory length", fontsize=12)
        ax.set_xlabel("path length (m)")
        ax.set_ylabel("episodes")
        ax.grid(axis="y", alpha=0.3)
        ax.set_axisbelow(True)
    else:
        empty(ax, "(f) Trajectory length")
    bars(axes[1, 2], list(st.target_categories.items()), "(g) Episodes per target category", "episodes", "",
         purple, horizontal=True, share_of=max(1, st.episodes))
    bars(axes[1, 3], list(st.question_categories.items()), "(h) QA pairs per question category", "QA pairs", "",
         purple, horizontal=True, share_of=max(1, len(st.qa_answers)))
    fig.tight_layout(rect=(0, 0, 1, 0.96))
    try:
        with atomic_path(path, suffix=".png") as tmp:
            fig.savefig(tmp, format="png")
    finally:
        plt.close(fig)


def write_stats(run: str | os.PathLike, out: str | os.PathLike) -> str:
    """Draw the figure at ``out`` (PNG) and write its numbers to ``out`` with suffix ``.md``;
    returns the Markdown."""
    out = Path(out)
    if out.suffix.lower() != ".png":
        raise ExportError(f"--out: {out}: the figure is written as PNG; give a path ending in .png")
    st = collect(run)
    out.parent.mkdir(parents=True, exist_ok=True)
    md = markdown(st)
    draw(st, out)
    write_atomic(out.with_suffix(".md"), md + "\n")
    return md
