"""Open-loop evaluation: a checkpoint against the recorded pilot, frame by frame.

Real episodes have no simulator to fly in, so ``fgeqa eval RUN --open-loop`` feeds the policy each
recorded observation (the frame, the episode's initial frame, the state, the first kept QA's
question) and compares the first action of the chunk it predicts with the pilot's action at that
frame, in the manifest's units: translation error (m, the body-frame ``dx, dy, dz``), yaw and
gimbal error (degrees), the stop score's absolute error, and how often the stop decision
(score > ``pipeline.geometry.STOP_THRESHOLD``) agrees. A stage-2 checkpoint with its LMAdapter also
answers every kept QA on the episode's **terminal** frame, scored by the spec's judge panel (QAS,
QAC); a stage-1 checkpoint answers nothing and its QA columns say so.
"""
from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from pipeline.files import write_atomic, write_json_atomic
from pipeline.geometry import STOP_THRESHOLD, wrap_angle


def _errors(pred_cmd, pred_stop: float, cmd, stop: float) -> dict:
    return {"translation_m": float(np.linalg.norm(np.asarray(pred_cmd[:3]) - np.asarray(cmd[:3]))),
            "yaw_deg": abs(math.degrees(wrap_angle(float(pred_cmd[3]) - float(cmd[3])))),
            "gimbal_deg": abs(math.degrees(float(pred_cmd[4]) - float(cmd[4]))),
            "stop_abs": abs(pred_stop - stop),
            "stop_agrees": float((pred_stop > STOP_THRESHOLD) == (stop > STOP_THRESHOLD))}


def open_loop(run: str | Path, ckpt: str | Path, split: str = "all", domain: str = "", every: int = 1,
              device: str = "cpu", seed: int = 0, progress: bool = True) -> dict:
    from tqdm import tqdm

    import annotators
    from annotators.config import AnnotatorsConfig
    from pipeline.manifest import load_manifest
    from ..data import load_episodes
    from ..policy import Policy
    from .metrics import answer_summary
    manifest = load_manifest(run)
    splits = sorted({e["split"] for e in manifest["episodes"]}) if split == "all" else [split]
    episodes = [e for sp in splits for e in load_episodes(manifest, sp)
                if not domain or e.meta.get("domain", "sim") == domain]
    if not episodes:
        raise ValueError(f"no episodes in split {split!r}" + (f" with domain {domain!r}" if domain else ""))
    policy = Policy.load(ckpt, device)
    meta = policy.meta
    answers = int(meta.get("stage", 1)) == 2 and bool(policy.cfg.model.lm_adapter)
    rows, qa_items, per_episode = [], [], []
    for ep in tqdm(episodes, desc="open-loop", unit="episode", disable=not progress):
        question = ep.qa[0]["question"] if ep.qa else ""
        initial = ep.rgb(0)
        errs = []
        for k in range(0, len(ep), max(1, every)):
            out = policy.act({"rgb": ep.rgb(k), "initial_rgb": initial, "state": ep.states[k],
                              "question": question}, seed=seed + k)
            errs.append(_errors(out["commands"][0], float(out["stop"][0]), ep.commands[k], float(ep.actions[k, 6])))
        rows += errs
        mean = {key: float(np.mean([e[key] for e in errs])) for key in errs[0]}
        per_episode.append({"id": ep.id, "domain": ep.meta.get("domain", "sim"), "frames": len(errs), **mean})
        if answers:
            terminal = ep.rgb(len(ep) - 1)
            for q in ep.qa:
                qa_items.append((ep.id, q, policy.answer(terminal, q["question"])))
    metrics = {"checkpoint": str(ckpt), "stage": int(meta.get("stage", 1)), "split": split, "domain": domain or "all",
               "episodes": len(episodes), "frames": len(rows),
               "action": {key: float(np.mean([r[key] for r in rows])) for key in rows[0]},
               "per_episode": per_episode}
    if answers:
        spec = manifest.get("spec") or {}
        judges = AnnotatorsConfig().judges
        if spec.get("annotators", {}).get("judges"):
            from pipeline.spec import _convert
            judges = _convert(type(judges), spec["annotators"]["judges"], "manifest.json: spec.annotators.judges")
        panel = annotators.build_panel(judges)
        try:
            scores = panel.score([(q["question"], q["answer"], a) for _, q, a in qa_items]) if qa_items else []
        finally:
            panel.close()
        metrics["qa"] = dict(answer_summary(scores), items=len(qa_items))
        metrics["answers"] = [{"episode": eid, "question": q["question"], "reference": q["answer"], "answer": a,
                               "score": s.mean} for (eid, q, a), s in zip(qa_items, scores)]
    else:
        metrics["qa"] = None
    return metrics


def report(metrics: dict) -> str:
    a = metrics["action"]
    lines = [f"## Open-loop evaluation ({metrics['episodes']} episodes, {metrics['frames']} frames, "
             f"domain {metrics['domain']}, split {metrics['split']})", "",
             f"checkpoint `{metrics['checkpoint']}` (stage {metrics['stage']})", "",
             "| translation error (m) | yaw error (deg) | gimbal error (deg) | stop abs error | stop agrees |",
             "| ---: | ---: | ---: | ---: | ---: |",
             f"| {a['translation_m']:.3f} | {a['yaw_deg']:.2f} | {a['gimbal_deg']:.2f} | {a['stop_abs']:.3f} | "
             f"{100 * a['stop_agrees']:.1f}% |", ""]
    q = metrics["qa"]
    if q is None:
        lines.append("QA on terminal frames: -- (a stage-1 checkpoint has no language head)")
    else:
        lines.append(f"QA on terminal frames: {q['items']} items, " + ", ".join(
            f"{k} {v:.2f}" if isinstance(v, float) else f"{k} {v}" for k, v in q.items() if k != "items"))
    return "\n".join(lines) + "\n"


def write(metrics: dict, out: str | Path) -> Path:
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    write_json_atomic(out / "open_loop.json", json.loads(json.dumps(metrics)))
    write_atomic(out / "open_loop.md", report(metrics))
    return out
