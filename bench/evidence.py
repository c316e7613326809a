"""Truth in pixels, measured on a built run: does an OCR reader read each Text Recognition answer
in the episode's terminal frame, and not in its initial frame?

For every episode of the run's manifest with a Text Recognition QA, the first frame (the initial
view) and the last frame (the terminal view, at the endpoint) are read from the MCAP shard and
read by ``annotators.ocr``; a frame reads the answer when ``reads_answer`` accepts it. The
benchmark's premise, as the project measures it: the reader reads the answer in at least
``TERMINAL_TARGET`` of terminal frames and in at most ``INITIAL_TARGET`` of initial frames.

``python -m bench evidence`` reads ``runs/default`` (or the folder in ``$FGEQA_BENCH_RUN``);
``python -m bench.evidence RUN`` any run. Without a run it says so and gives no section.
"""
from __future__ import annotations

import os
import sys
import time
from collections import defaultdict
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
COMMAND = "python -m bench evidence"
DEFAULT_RUN = ROOT / "runs" / "default"
TERMINAL_TARGET = 0.70
INITIAL_TARGET = 0.05
TEXT = "Text Recognition"


def text_episodes(run: Path) -> tuple[dict, list]:
    """The run's manifest, and every episode with a Text Recognition QA as (episode, its text
    QAs, first frame, last frame), the frames as the shards store them, shard by shard."""
    from pipeline.manifest import load_manifest, resolve
    from pipeline.shards import ShardReader

    manifest = load_manifest(run)
    by_shard = defaultdict(list)
    for ep in manifest["episodes"]:
        qas = [q for q in ep.get("qa", []) if q.get("category") == TEXT]
        if qas:
            by_shard[ep["shard"]].append((ep, qas))
    out = []
    for shard, eps in sorted(by_shard.items()):
        with ShardReader(resolve(manifest, shard)) as reader:
            for ep, qas in eps:
                stored = reader.episode(ep["id"])
                out.append((ep, qas, stored.rgb(0), stored.rgb(len(stored) - 1)))
    return manifest, out


def measure(run: Path) -> dict:
    """Per target category: text QAs, terminal frames reading the answer, initial frames reading
    it, and the examples that miss; plus the reader's time."""
    from annotators.ocr import read_text, reads_answer

    manifest, episodes = text_episodes(run)
    counts = defaultdict(lambda: {"qa": 0, "terminal": 0, "initial": 0})
    if episodes:
        import numpy as np
        read_text(np.zeros((32, 32, 3), np.uint8))      # the engine's one-off start-up, not timed
    misses, frames, t_read = [], 0, 0.0
    for ep, qas, first_rgb, last_rgb in episodes:
        t = time.perf_counter()
        first, last = read_text(first_rgb), read_text(last_rgb)
        t_read += time.perf_counter() - t
        frames += 2
        for qa in qas:
            c = counts[ep.get("target_category", "?")]
            term, init = reads_answer(last, qa["answer"]), reads_answer(first, qa["answer"])
            c["qa"] += 1
            c["terminal"] += term
            c["initial"] += init
            if not term or init:
                misses.append((ep["id"], qa["answer"], " | ".join(r.text for r in last),
                               " | ".join(r.text for r in first)))
    return {"counts": dict(counts), "misses": misses, "frames": frames, "seconds": t_read,
            "episodes": len(manifest["episodes"])}


def _share(k: int, n: int) -> str:
    return f"{k} / {n} ({k / n:.0%})" if n else "–"


def main(run: str | os.PathLike | None = None) -> str | None:
    run = Path(run or os.environ.get("FGEQA_BENCH_RUN") or DEFAULT_RUN)
    if not (run / "manifest.json").is_file():
        print(f"bench evidence: no run at {run} (build one with `make dataset`, or set FGEQA_BENCH_RUN); skipped",
              file=sys.stderr)
        return None
    from bench import cpu_model
    run = run.resolve()
    m = measure(run)
    counts = m["counts"]
    total = {k: sum(c[k] for c in counts.values()) for k in ("qa", "terminal", "initial")}
    rows = ["| target category | text QAs | terminal frames reading the answer | initial frames reading it |",
            "| --- | --- | --- | --- |"]
    for cat in sorted(counts):
        c = counts[cat]
        rows.append(f"| {cat} | {c['qa']} | {_share(c['terminal'], c['qa'])} | {_share(c['initial'], c['qa'])} |")
    rows.append(f"| **all** | {total['qa']} | {_share(total['terminal'], total['qa'])} | "
                f"{_share(total['initial'], total['qa'])} |")
    n = total["qa"]
    verdict = ""
    if n:
        term_ok = total["terminal"] >= TERMINAL_TARGET * n
        init_ok = total["initial"] <= INITIAL_TARGET * n
        verdict = (f"Target: terminal ≥ {TERMINAL_TARGET:.0%} ({'met' if term_ok else 'not met'}), "
                   f"initial ≤ {INITIAL_TARGET:.0%} ({'met' if init_ok else 'not met'}).")
    examples = "\n".join(f"- `{eid}` answer {ans!r}: terminal read {last!r}, initial read {first!r}"
                         for eid, ans, last, first in m["misses"][:8])
    per_frame = m["seconds"] / max(m["frames"], 1)
    return f"""## Text evidence in the pixels of a run

`{COMMAND}` on `{run.relative_to(ROOT) if run.is_relative_to(ROOT) else run}` ({m['episodes']} episodes), {cpu_model()}:
the first (initial) and last (terminal) frame of every episode with a Text Recognition QA, read by
the OCR reader (`annotators.ocr`, {per_frame:.2f} s a frame); a frame counts when the reader's text
contains the QA's answer.

{chr(10).join(rows)}

{verdict}
{('Some misses (terminal not read, or initial read):' + chr(10) + chr(10) + examples) if examples else ''}
"""


if __name__ == "__main__":
    out = main(sys.argv[1] if len(sys.argv) > 1 else None)
    print(out if out is not None else "no run")
