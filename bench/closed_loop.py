"""Why the loop does (not) close: train variants of stage 1, fly each closed loop, measure each cause.

    python -m bench.closed_loop --run runs/default --out runs/closed-loop [--only NAME,...]

Every row of ``ROWS`` is one cause under test: a training variant (config overrides of
``train.config``) and how it is flown (``train.config.InferConfig`` overrides). Rows that share a
training variant share its checkpoint; a checkpoint already trained under OUT is reused, so a
killed driver resumes. For each row: the closed loop on the run's **train** split (the targets it
learned from: ``--episodes`` of them, ``--seeds`` seeds), the open-loop chunk error on the same
episodes (``train.eval.open_loop``), and the closed-loop drift (the terminal distance to the
recorded endpoint against the chunks flown). Writes ``OUT/ablation.json`` and ``OUT/ablation.md``.
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from collections import defaultdict
from dataclasses import dataclass, field
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


@dataclass(frozen=True)
class Row:
    name: str
    cause: str
    train: str                                  # the training variant (a key of VARIANTS), or a
                                                # checkpoint folder relative to the repository
    infer: dict = field(default_factory=dict)   # InferConfig overrides


# training variants: config sections -> field overrides
VARIANTS = {
    "main": {},
    "start": {"data": {"state_frame": "start"}},
    "start-k4": {"data": {"state_frame": "start"}, "train": {"flow_samples": 4}},
    "start-long": {"data": {"state_frame": "start"}, "train": {"stage1_steps": 3600}},
    "start-noperturb": {"data": {"state_frame": "start", "perturbed": False}},
    "start-224": {"data": {"state_frame": "start"}, "model": {"image_size": 224, "patch_size": 28}},
}

REF = "runs/ref-stage1"     # fgeqa train ... --config train/configs/start_frame.yaml --out runs/ref-stage1
TARGET = "runs/target-stage1"   # 4,000 steps: reference.yaml's first phase (after `make train`: runs/train-stage1/phases/1-reference)
RECIPE = "runs/train-stage1"   # make train
SAMPLED = {"noise_scale": 1.0}   # the flow from Gaussian noise (InferConfig flies the noise's mean)

ROWS = [
    Row("main", "main's recipe (world-frame state, 1,200 steps, chunks of 10)", "main"),
    Row("start", "state relative to the start pose", "start"),
    Row("start-k4", "flow-matching variance: 4 (t, noise) draws per sample, one prefix pass", "start-k4"),
    Row("start-noperturb", "recovery samples: none (perturbed episodes left out)", "start-noperturb"),
    Row("start-224", "input resolution 224 px (28 px patches)", "start-224"),
    Row("ref-1200", "underfitting: the reference recipe after 1,200 of its 4,000 steps", f"{REF}/checkpoints/step-001200"),
    Row("ref-2400", "underfitting: after 2,400 steps", f"{REF}/checkpoints/step-002400"),
    Row("ref", "the reference recipe: start frame, 4 draws, 4,000 steps", REF),
    Row("ref-exec5", "chunk execution: fly 5 of 10 commands, then re-plan", REF, {"execute": 5}),
    Row("ref-ens", "chunk execution: re-plan every step, temporal ensembling (0.5)", REF, {"ensemble": 0.5}),
    Row("ref-stop0.5", "stop threshold 0.5 (earlier)", REF, {"stop_threshold": 0.5}),
    Row("ref-stop0.95", "stop threshold 0.95 (later)", REF, {"stop_threshold": 0.95}),
    Row("target-1200", "state relative to the target's pose, after 1,200 of 4,000 steps",
        f"{TARGET}/checkpoints/step-001200"),
    Row("target", "state relative to the target's pose (privileged: where it is, which way it faces); "
        "the reference recipe otherwise", TARGET),
    Row("target-more", "underfitting: 4,000 more steps of everything at half the peak rate (8,000 in all)",
        "runs/target2-stage1"),   # fgeqa train ... --config train/configs/target_more.yaml --init runs/target-stage1
    # the run rebuilt with the turn onto the endpoint's aim (pipeline.trajectory._turn); 2,000 more steps:
    # fgeqa train ... --config train/configs/target_more.yaml --init runs/target2-stage1 --steps 2000
    Row("turn", "flyable last step: the run rebuilt with the turn onto the endpoint's aim within the rates; "
        "2,000 more steps from target-more (10,000 in all)", "runs/turn-stage1"),
    Row("turn-statsbug", "the same before the trainer fix: actions normalised with the rebuilt run's "
        "statistics, flown with the checkpoint's", "runs/turn-badstats-stage1"),   # trained before 37157c8
    # the reference checkpoint, trained from scratch on the rebuilt run (`make train`'s stage 1), and how it is
    # flown; the rows that test the rest fly it from Gaussian noise, as it was trained
    Row("reference", "the reference checkpoint: the target recipe from scratch on the rebuilt run, 12,000 steps, "
        "the flow from Gaussian noise", RECIPE, SAMPLED),
    Row("reference-exec5", "chunk execution: fly 5 of 10 commands, then re-plan", RECIPE,
        {**SAMPLED, "execute": 5}),
    Row("reference-ens", "chunk execution: re-plan every step, temporal ensembling (0.5)", RECIPE,
        {**SAMPLED, "ensemble": 0.5}),
    Row("reference-stop0.5", "stop threshold 0.5 (earlier)", RECIPE, {**SAMPLED, "stop_threshold": 0.5}),
    Row("reference-noise0", "one deterministic chunk: the flow started from the noise's mean", RECIPE,
        {"noise_scale": 0.0}),
]


def train_variant(manifest: Path, out: Path, name: str, progress: bool) -> tuple[Path, float]:
    from train.config import Config
    from train.trainer import train
    if name not in VARIANTS:    # a checkpoint trained elsewhere
        ckpt = ROOT / name
        if not (ckpt / "model.safetensors").is_file():
            raise SystemExit(f"python -m bench.closed_loop: {ckpt}: no checkpoint (train it first)")
        return ckpt, float("nan")
    ckpt = out / name
    if (ckpt / "model.safetensors").is_file():
        return ckpt, json.loads((ckpt / "bench_time.json").read_text())["seconds"]
    cfg = Config().replace(**VARIANTS[name]) if VARIANTS[name] else Config()
    cfg = cfg.replace(train={"stage": 1})
    t = time.perf_counter()
    train(manifest, ckpt, cfg, resume=(ckpt / "checkpoints").exists(), progress=progress)
    secs = time.perf_counter() - t
    (ckpt / "bench_time.json").write_text(json.dumps({"seconds": secs}))
    return ckpt, secs


def drift(records: list[dict]) -> list[dict]:
    """Terminal distance to the recorded endpoint by the number of chunks flown."""
    bins = defaultdict(list)
    for r in records:
        bins[min(r["chunks"] // 5 * 5, 30)].append(r["endpoint_distance_m"])
    return [{"chunks": f"{b}-{b + 4}" if b < 30 else "30+", "n": len(v), "de_m": sum(v) / len(v)}
            for b, v in sorted(bins.items())]


def run(run_dir: Path, out: Path, rows: list[Row], episodes: int, seeds: int, open_loop_frames: int,
        progress: bool = True, workers: int = 1) -> dict:
    from pipeline.manifest import load_manifest
    from train.data import attach_target_states, load_episodes
    from train.eval.baselines import checkpoint_value, load_policy
    from train.eval.evaluate import EvalConfig, evaluate
    from train.eval.open_loop import open_loop_errors
    manifest = run_dir / "manifest.json"
    m = load_manifest(manifest)
    eps = sorted(load_episodes(m, "train"), key=lambda e: e.id)
    eps = [e for e in eps if e.qa][:episodes or None]
    attach_target_states(m, eps)    # for the rows whose state is relative to the target
    results = {}
    path = out / "ablation.json"
    if path.is_file():
        results = json.loads(path.read_text())
    for row in rows:
        if row.name in results:
            continue
        ckpt, secs = train_variant(manifest, out, row.train, progress)
        # as a --policy value, so that --workers processes can load it again
        pol = load_policy(checkpoint_value(row.name, ckpt, row.infer))
        t = time.perf_counter()
        res = evaluate(manifest, [pol], EvalConfig(split="train", seeds=seeds, episodes=episodes,
                                                   plot_episodes=0, gif_episodes=0, workers=workers),
                       progress=progress)
        flown = time.perf_counter() - t
        entry = res.metrics["policies"][row.name]
        ol = open_loop_errors(pol.policy, eps, open_loop_frames)
        results[row.name] = {"cause": row.cause, "train": row.train, "infer": row.infer,
                             "train_seconds": round(secs, 1), "eval_seconds": round(flown, 1),
                             "summary": entry["summary"], "end_reasons": entry["end_reasons"],
                             "drift": drift(entry["episodes"]), "open_loop": ol}
        tmp = path.with_suffix(".tmp")
        tmp.write_text(json.dumps(results, indent=1))
        tmp.replace(path)
        print(f"{row.name}: {_line(results[row.name])}", flush=True)
    (out / "ablation.md").write_text(table(results, episodes, seeds))
    return results


def _m(s: dict, k: str) -> str:
    v = s.get(k)
    return "--" if not v else f"{v['mean']:.1f}"


def _line(r: dict) -> str:
    s = r["summary"]
    ol = r["open_loop"]["per_step"]
    return (f"evidence SSR {_m(s, 'ssr_evidence')}, TDR {_m(s, 'tdr')}, collisions {_m(s, 'collision_rate')}, "
            f"DE {s['de']['mean']:.2f} m, open-loop error at step 1/10 {ol[0]['position_m']:.3f}/"
            f"{ol[-1]['position_m']:.3f} m")


def table(results: dict, episodes: int, seeds: int) -> str:
    lines = [f"Closed loop on the train split (first {episodes or 'all'} episodes with QA, {seeds} seed(s)); "
             "open-loop chunk error on the same episodes.", "",
             "| row | cause tested | evidence SSR (%) | SSR (%) | TDR (%) | collisions (%) | DE (m) | DT (m) | "
             "open-loop error, step 1 / 5 / 10 (m) | stop | train (min) |",
             "| --- | --- | ---: | ---: | ---: | ---: | ---: | ---: | --- | --- | ---: |"]
    for name, r in results.items():
        s, ol = r["summary"], r["open_loop"]["per_step"]
        steps = {p["step"]: p["position_m"] for p in ol}
        ends = ", ".join(f"{k} {v}" for k, v in r["end_reasons"].items())
        lines.append(f"| {name} | {r['cause']} | {_m(s, 'ssr_evidence')} | {_m(s, 'ssr')} | {_m(s, 'tdr')} | "
                     f"{_m(s, 'collision_rate')} | {s['de']['mean']:.2f} | {s['dt']['mean']:.2f} | "
                     f"{steps.get(1, 0):.3f} / {steps.get(5, 0):.3f} / {steps.get(10, 0):.3f} | {ends} | "
                     f"{r['train_seconds'] / 60:.1f} |".replace("nan", "--"))
    bins = sorted({d["chunks"] for r in results.values() for d in r["drift"]}, key=lambda b: int(b.split("-")[0].rstrip("+")))
    lines += ["", "Closed-loop drift: mean terminal distance to the recorded endpoint (m) [flights] by chunks flown", "",
              "| row | " + " | ".join(bins) + " |", "| --- |" + " ---: |" * len(bins)]
    for name, r in results.items():
        d = {x["chunks"]: x for x in r["drift"]}
        lines.append(f"| {name} | " + " | ".join(f"{d[b]['de_m']:.2f} [{d[b]['n']}]" if b in d else "" for b in bins) + " |")
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m bench.closed_loop", description=__doc__.splitlines()[0])
    ap.add_argument("--run", default=str(ROOT / "runs/default"), help="run folder (default runs/default)")
    ap.add_argument("--out", default=str(ROOT / "runs/closed-loop"), help="output folder")
    ap.add_argument("--only", help="comma list of rows to run (default all): " + ", ".join(r.name for r in ROWS))
    ap.add_argument("--episodes", type=int, default=48, help="train episodes flown (default 48; 0 = all)")
    ap.add_argument("--seeds", type=int, default=1)
    ap.add_argument("--open-loop-frames", type=int, default=6, help="frames per episode for the open-loop error")
    ap.add_argument("--workers", type=int, default=1, help="processes flying scenes (the numbers do not change)")
    ap.add_argument("--quiet", action="store_true")
    a = ap.parse_args(argv)
    rows = ROWS if not a.only else [r for r in ROWS if r.name in a.only.split(",")]
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    run(Path(a.run), out, rows, a.episodes, a.seeds, a.open_loop_frames, progress=not a.quiet,
        workers=a.workers)
    print((out / "ablation.md").read_text())
    return 0


if __name__ == "__main__":
    sys.path[0] = str(ROOT)
    sys.exit(main())
