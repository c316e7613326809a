"""The robustness suite: the same items flown under each named condition (``pipeline.conditions``).

``fgeqa eval RUN --policy P --conditions fog:3,noise,wind:5`` (or ``--conditions FILE.yaml``)
runs the whole evaluation once per condition, ``clean`` first (added when not named): the run's
spec with the condition's fields pinned, so the scenes are relit (dusk, fog, flare's low sun), the
flights pushed by the wind, and every view the policy sees, the initial one included, and the
terminal view the answerer and the pixel rule judge go through the condition's camera. Each
condition's full report is written under ``OUT/<condition>/``; ``OUT/robustness.md`` (and
``robustness.json``) holds per condition and policy the evidence SSR, TDR and collisions and
their drop from clean, and the mean drop over the conditions (ImageNet-C's summary);
``OUT/terminal_views.jpg`` shows, per condition, the terminal views of the first items flown by
the first policy (seed 0).
"""
from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np

from pipeline.conditions import Condition

METRICS = (("ssr_evidence", "evidence SSR"), ("tdr", "TDR"), ("collision_rate", "collisions"))
SHEET_ITEMS = 4
SHEET_TILE = 160


def with_clean(conditions: list[Condition]) -> list[Condition]:
    return conditions if any(c.name == "clean" for c in conditions) else [Condition("clean")] + conditions


def folder_name(c: Condition) -> str:
    return c.label.replace(":", "-")


def run_suite(run, policies, cfg, conditions: list[Condition], out_dir, progress: bool = True):
    """Evaluate under every condition, write the reports; returns (the suite's table dict, the
    per-condition metrics)."""
    from .evaluate import evaluate
    from .report import write_report
    out = Path(out_dir)
    results = {}
    for c in with_clean(conditions):
        sub = dataclasses.replace(cfg, condition="" if c.name == "clean" else c.label)
        r = evaluate(run, policies, sub, progress=progress)
        write_report(r, out / folder_name(c))
        results[c.label] = r.metrics
    table = suite_table(results)
    (out / "robustness.json").write_text(json.dumps(table, indent=1) + "\n")
    (out / "robustness.md").write_text(suite_markdown(table))
    terminal_sheet(run, results, out / "terminal_views.jpg")
    return table, results


def _mean(summary: dict, key: str):
    """A metric's mean over seeds in an evaluation's summary (``metrics.aggregate``), or None."""
    s = summary.get(key)
    return s["mean"] if isinstance(s, dict) else None


def suite_table(results: dict) -> dict:
    """{policy: {condition: {metric: value, metric_drop: clean - value}}, "mean_drop": {...}}."""
    out = {}
    clean = results["clean"]["policies"]
    for name in clean:
        rows = {}
        for label, m in results.items():
            row = {}
            for key, _ in METRICS:
                v, c = _mean(m["policies"][name]["summary"], key), _mean(clean[name]["summary"], key)
                row[key] = v
                row[f"{key}_drop"] = None if v is None or c is None else round(c - v, 4)
            rows[label] = row
        others = [r for lab, r in rows.items() if lab != "clean"]
        mean_drop = {}
        for key, _ in METRICS:
            d = [r[f"{key}_drop"] for r in others if r[f"{key}_drop"] is not None]
            mean_drop[key] = round(sum(d) / len(d), 4) if d else None
        out[name] = {"conditions": rows, "mean_drop": mean_drop}
    return out


def _f(v, signed=False):
    if v is None:
        return "--"
    return f"{v:+.1f}" if signed else f"{v:.1f}"


def suite_markdown(table: dict) -> str:
    head = "| condition | " + " | ".join(f"{t} (%) | drop" for _, t in METRICS) + " |"
    lines = ["# Robustness suite", "", "Drop: the clean figure minus the condition's (points); "
             "for collisions a negative drop is more collisions.", ""]
    for name, t in table.items():
        lines += [f"## {name}", "", head, "| --- |" + " --- | --- |" * len(METRICS)]
        for label, r in t["conditions"].items():
            lines.append(f"| {label} | " + " | ".join(f"{_f(r[k])} | {_f(r[k + '_drop'], True)}" for k, _ in METRICS) + " |")
        md = t["mean_drop"]
        lines.append("| **mean drop** | " + " | ".join(f" | {_f(md[k], True)}" for k, _ in METRICS) + " |")
        lines.append("")
    return "\n".join(lines)


def terminal_sheet(run, results: dict, path: Path, items: int = SHEET_ITEMS) -> Path | None:
    """One row per condition: the terminal views of the first ``items`` flights of the first
    policy that navigates (seed 0), rendered again as the evaluation saw them."""
    import cv2

    from pipeline.conditions import parse_one
    from pipeline.geometry import Pose
    from pipeline.manifest import load_manifest
    from pipeline.shards import encode_jpeg
    from pipeline.spec import spec_from_manifest
    from pipeline.world import build_scene, open_world

    from .evaluate import condition_shot
    m = load_manifest(run)
    base = spec_from_manifest(m)
    eps = {e["id"]: e for e in m["episodes"]}
    rows = []
    for label, metrics in results.items():
        pol = next((p for p in metrics["policies"].values() if p["navigates"]), None)
        if pol is None:
            return None
        spec = base if label == "clean" else parse_one(label, "condition").apply(base)
        plans = {p.id: p for p in spec.scene_plans()}
        recs = [r for r in pol["episodes"] if r["seed"] == 0][:items]
        tiles = []
        for r in recs:
            ep = eps[r["episode"]]
            with open_world(build_scene(plans[ep["scene"]], spec), spec) as world:
                pose = Pose(*r["terminal_pose"])
                before = Pose(*r["previous_pose"]) if r.get("previous_pose") else None
                rgb = world.render(pose, spec.camera.camera(), condition_shot(spec, ep, r["steps"], before)).rgb
            tile = cv2.resize(rgb, (SHEET_TILE, SHEET_TILE), interpolation=cv2.INTER_AREA)
            cv2.putText(tile, label, (4, 14), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (255, 255, 0), 1, cv2.LINE_AA)
            tiles.append(tile)
        tiles += [np.zeros((SHEET_TILE, SHEET_TILE, 3), np.uint8)] * (items - len(tiles))
        rows.append(np.concatenate(tiles, axis=1))
    path.write_bytes(encode_jpeg(np.concatenate(rows, axis=0), 85))
    return path
