"""Trainer throughput: optimiser steps/s at the default batch, split into data and model time, and
main's previous trainer measured in the same run.

``main()`` returns the Markdown section for BENCHMARKS.md (``python -m bench train``). It measures
on ``$FGEQA_BENCH_RUN``, else ``runs/default``, else ``runs/smoke``, else a synthetic run written
to a temporary folder, and says which. The previous trainer (``BASELINE_COMMIT``: the last commit
before the frame cache, whose trainer decoded each sample's JPEGs in a DataLoader worker and ran
the model on one thread) is checked out with ``git worktree`` into a temporary folder and run on
the same manifest, config and steps, alternating with this trainer's stage 1 for a few rounds, each
side in a fresh process.
``bench/train_gpu.py`` runs the same measurement on a GPU.
"""
from __future__ import annotations

import contextlib
import csv
import dataclasses
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from bench import cpu_model, existing_run

ROOT = Path(__file__).resolve().parents[1]
BASELINE_COMMIT = "20cc021"
EVIDENCE_CONFIG = ROOT / "train" / "configs" / "evidence_224.yaml"


def pick_run(tmp: Path) -> tuple[Path, str]:
    found = existing_run()
    if found:
        return found[0] / "manifest.json", found[1]
    sys.path.insert(0, str(ROOT / "tests"))
    from synthetic_run import make_run
    return make_run(tmp / "run", n_episodes=16, frames=60), "synthetic (tests/synthetic_run.py, 16 episodes)"


def step_times(loss_csv: Path, skip: int = 6) -> dict[str, dict]:
    """Per step kind: each logged step's seconds per sample (from the wall time between logged
    steps, ``samples_per_s``), its median, and the median time spent gathering the batch
    (``data_s``, logged by the trainer). Medians, because a step that another process on the
    machine slowed says nothing about the trainer."""
    rows = list(csv.DictReader(loss_csv.open()))[skip:]
    out = {}
    for kind in sorted({r["kind"] for r in rows}):
        rs = [r for r in rows if r["kind"] == kind]
        sample_s = [1.0 / float(r["samples_per_s"]) for r in rs]
        data = [float(r["data_s"]) for r in rs] if "data_s" in rs[0] else None
        out[kind] = {"samples": sample_s, "sample_s": statistics.median(sample_s),
                     "data_s": statistics.median(data) if data else None}
    return out


def train_new(manifest: Path, out: Path, cfg, device: str, steps: int) -> tuple[dict, float]:
    """Stage 1, then stage 2 from it, for ``steps`` each; per step kind: seconds per step (median)
    and data seconds; and the seconds that setting up stage 1 and running it took."""
    from train.trainer import train
    B = cfg.train.batch_size
    t = time.perf_counter()
    s1 = cfg.replace(train={"stage": 1, "steps": steps, "save_every": steps, "warmup_steps": 2})
    train(manifest, out / "s1", s1, device=device, progress=False)
    setup_and_s1 = time.perf_counter() - t
    s2 = cfg.replace(train={"stage": 2, "steps": steps, "save_every": steps, "warmup_steps": 2})
    train(manifest, out / "s2", s2, init=out / "s1", device=device, progress=False)
    res = {}
    for stage in ("s1", "s2"):
        for kind, v in step_times(out / stage / "loss.csv").items():
            res[kind] = {"step_s": v["sample_s"] * B, "data_s": v["data_s"]}
    return res, setup_and_s1


STAGE1_SCRIPT = """
import json, sys, time
from train.config import Config
from train.trainer import train
cfg = Config().replace(train={"stage": 1, "steps": int(sys.argv[3]), "save_every": int(sys.argv[3]),
                              "warmup_steps": 2, "batch_size": int(sys.argv[4])})
train(sys.argv[1], sys.argv[2], cfg, progress=False)
"""


def trainer_process(tree: Path):
    """A function running the trainer of the source tree ``tree`` for one stage-1 run (manifest,
    out, steps, batch size) in a fresh process: both sides of the comparison start alike."""
    env = dict(os.environ, PYTHONPATH=str(tree))

    def run(manifest: Path, out: Path, steps: int, batch_size: int) -> None:
        subprocess.run([sys.executable, "-c", STAGE1_SCRIPT, str(manifest), str(out), str(steps), str(batch_size)],
                       cwd=tree, env=env, check=True)
    return run


@contextlib.contextmanager
def baseline_trainer(tmp: Path):
    """``trainer_process`` of ``BASELINE_COMMIT``, from a ``git worktree`` removed afterwards;
    None where git cannot check it out."""
    tree = tmp / "baseline"
    r = subprocess.run(["git", "-C", str(ROOT), "worktree", "add", "--detach", str(tree), BASELINE_COMMIT],
                       capture_output=True, text=True)
    if r.returncode:
        print(f"bench train: no baseline ({r.stderr.strip()})", file=sys.stderr)
        yield None
        return
    try:
        yield trainer_process(tree)
    finally:
        subprocess.run(["git", "-C", str(ROOT), "worktree", "remove", "--force", str(tree)], capture_output=True)


def model_profile(cfg, manifest: Path, tokenizer: Path, steps: int = 5) -> dict:
    """Where a stage-1 step's model time goes: torch's profiler over ``steps`` forward and backward
    passes of the flow loss on a real batch of the run's train split at the config's batch size
    (its questions' lengths set the prefix's), tokenised by the ``tokenizer.json`` that a training
    on the run wrote. Returns each op's share of the self time, the matrix products' share and
    their rate (their FLOPs as the profiler counts them over their time)."""
    import torch
    from torch.profiler import ProfilerActivity, profile
    from pipeline.manifest import load_manifest
    from train.data import ActionDataset, action_inputs, load_episodes
    from train.model import ScoutVLA
    from train.tokenizer import TextTokenizer
    mc, B = cfg.model, cfg.train.batch_size
    m = load_manifest(manifest)
    tok = TextTokenizer.load(tokenizer)
    episodes = load_episodes(m, "train")
    ds = ActionDataset(m, episodes[::max(1, len(episodes) // B)], tok.to_json(), mc.image_size,
                       mc.action_horizon, mc.max_question_tokens, cfg.data.normalization, cfg.train.seed)
    batch = action_inputs(ds.batch(range(0, len(ds), max(1, len(ds) // B))[:B]), mc.image_slots)
    model = ScoutVLA(dataclasses.replace(mc, vocab_size=tok.vocab_size)).train()

    def step(i):
        model.zero_grad(set_to_none=True)
        model.flow_loss(batch, torch.Generator().manual_seed(i), False, cfg.train.flow_samples).backward()

    for i in range(2):
        step(i)
    with profile(activities=[ProfilerActivity.CPU], with_flops=True) as prof:
        for i in range(steps):
            step(i)
    ops = prof.key_averages()
    total = sum(o.self_cpu_time_total for o in ops)
    mm = [o for o in ops if o.key in ("aten::mm", "aten::addmm", "aten::bmm")]
    mm_us = sum(o.self_cpu_time_total for o in mm)
    flops = sum(o.flops for o in mm)
    shares = sorted(((o.key, o.self_cpu_time_total / total) for o in ops), key=lambda kv: -kv[1])
    return {"steps": steps, "step_s": total / 1e6 / steps, "matmul_share": mm_us / total,
            "matmul_gflops": flops / max(mm_us, 1) / 1e3, "top": shares[:6]}


def measure(device: str = "cpu", steps: int = 26, batch_size: int | None = None, baseline: bool = True,
            rounds: int = 4, round_steps: int = 56) -> str:
    """On a CPU, stage 1 of the baseline and of this trainer alternate for ``rounds`` rounds of
    ``round_steps`` steps, each a fresh process, so that a change in the machine's load falls on
    both; each side's figure is the median step (the first 6 of a round dropped)."""
    import torch
    from train.config import Config, load_config_file
    cfg = Config()
    if batch_size:
        cfg = cfg.replace(train={"batch_size": batch_size})
    big = Config.from_dict(load_config_file(EVIDENCE_CONFIG), str(EVIDENCE_CONFIG)).replace(
        train={"batch_size": cfg.train.batch_size})
    B = cfg.train.batch_size
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        manifest, source = pick_run(tmp)
        old_steps, new_steps, ratios = [], [], []
        rates, setup_s = train_new(manifest, tmp / "r0", cfg, device, steps)
        if baseline and device == "cpu":
            with baseline_trainer(tmp) as run_baseline:
                run_new = trainer_process(ROOT)
                for r in range(rounds if run_baseline else 0):
                    run_baseline(manifest, tmp / f"b{r}", round_steps, B)
                    run_new(manifest, tmp / f"n{r}", round_steps, B)
                    old, new = (step_times(tmp / f"{side}{r}" / "loss.csv")["all"] for side in "bn")
                    old_steps += [x * B for x in old["samples"]]
                    new_steps += [x * B for x in new["samples"]]
                    ratios.append(old["sample_s"] / new["sample_s"])
        if new_steps:
            rates["all"]["step_s"] = statistics.median(new_steps)
        old = statistics.median(old_steps) if old_steps else None
        big_rates, _ = train_new(manifest, tmp / "evidence_224", big, device, steps)
        prof = model_profile(cfg, manifest, tmp / "r0" / "s1" / "tokenizer.json") if device == "cpu" else None
    tc = cfg.train
    threads = torch.get_num_threads()
    dev = torch.cuda.get_device_name(0) if device.startswith("cuda") else f"{cpu_model()}, {threads} torch threads"
    r = tc.action_per_language
    s2_step = (r * rates["action"]["step_s"] + rates["language"]["step_s"]) / (r + 1)
    lines = [
        "## Trainer (compact ScoutVLA)", "",
        f"Data: {source}. Device: {dev}. Compact config (image {cfg.model.image_size}px, width "
        f"{cfg.model.width}, depth {cfg.model.depth}, expert width {cfg.model.expert_width}), batch {B}, "
        f"{steps} steps per stage (first 6 dropped). Command: `python -m bench train` "
        f"(or `python bench/train_gpu.py` on a GPU).", "",
        "| step kind | steps/s | s/step | of which data (gathering the batch) | of which model |",
        "|---|---:|---:|---:|---:|"]
    names = {"all": "stage 1 (flow matching, everything trainable)",
             "action": "stage 2 action steps (action expert, knowledge insulation)",
             "language": "stage 2 language steps (LoRA + LMAdapter)"}
    for kind in ("all", "action", "language"):
        v = rates[kind]
        lines.append(f"| {names[kind]} | {1 / v['step_s']:.2f} | {v['step_s']:.3f} | {v['data_s']:.4f} s | "
                     f"{v['step_s'] - v['data_s']:.3f} s |")
    lines += ["", f"Frames are decoded and resized once per run into memory (`train.data.FrameCache`); "
                  f"setting up stage 1 and its {steps} steps took {setup_s:.0f} s in all."]
    if old:
        lines += ["", f"Main's previous trainer (commit {BASELINE_COMMIT}: JPEGs decoded per sample in a "
                      f"DataLoader worker, the model on one thread), same manifest, config, batch and steps, "
                      f"alternating with this trainer's stage 1 for {len(ratios)} rounds of {round_steps} steps in the same "
                      f"run, each side a fresh process: "
                      f"stage 1 at {1 / old:.2f} steps/s ({old:.3f} s/step, the median of {len(old_steps)} steps); "
                      f"this trainer {1 / rates['all']['step_s']:.2f} steps/s (median of {len(new_steps)}): "
                      f"**{old / rates['all']['step_s']:.2f}x** (round by round "
                      f"{', '.join(f'{x:.2f}x' for x in ratios)})."]
    if prof:
        top = ", ".join(f"{k.replace('aten::', '')} {v:.0%}" for k, v in prof["top"])
        lines += ["", f"Where the model's time goes (torch's profiler, {prof['steps']} stage-1 forward and backward passes, "
                      f"{prof['step_s']:.3f} s each): {top}. The matrix products are "
                      f"{prof['matmul_share']:.0%} of it and run at {prof['matmul_gflops']:.0f} GFLOPS."]
        if old:
            floor = prof["matmul_share"] * rates["all"]["step_s"]
            lines += [f"A step that were nothing but its matrix products, at that rate, would take {floor:.3f} s: "
                      f"{old / floor:.2f}x the previous trainer; that is the most that fusing or removing "
                      f"everything else could give at this batch, resolution and precision."]
    est_s1 = tc.stage1_steps * rates["all"]["step_s"]
    est_s2 = tc.stage2_steps * s2_step
    lines += ["", f"The default schedule ({tc.stage1_steps} + {tc.stage2_steps} steps at batch {B}) at these rates: "
                  f"stage 1 {est_s1 / 60:.1f} min, stage 2 {est_s2 / 60:.1f} min.", "",
              f"`{EVIDENCE_CONFIG.relative_to(ROOT)}` (views at {big.model.image_size}px in "
              f"{big.model.patch_size}px patches): stage 1 {1 / big_rates['all']['step_s']:.2f} steps/s "
              f"({rates['all']['step_s'] / big_rates['all']['step_s']:.2f}x the default), stage 2 action "
              f"{1 / big_rates['action']['step_s']:.2f}, language {1 / big_rates['language']['step_s']:.2f} steps/s.", ""]
    return "\n".join(lines)


def main() -> str:
    return measure("cpu")


if __name__ == "__main__":
    sys.path[0] = str(ROOT)   # run as a script: `train` must be the package, not this file
    print(main())
