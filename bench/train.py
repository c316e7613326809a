"""Trainer throughput: training samples/s per stage and the DataLoader's samples/s alone.

``main()`` returns the Markdown section for BENCHMARKS.md. It measures on ``$FGEQA_BENCH_RUN``,
else ``runs/default``, else ``runs/smoke``, else a synthetic run written to a temporary folder,
and says which. ``bench/train_gpu.py`` runs the same measurement on a GPU.
"""
from __future__ import annotations

import csv
import sys
import tempfile
import time
from pathlib import Path

from bench import existing_run

ROOT = Path(__file__).resolve().parents[1]


def pick_run(tmp: Path) -> tuple[Path, str]:
    found = existing_run()
    if found:
        return found[0] / "manifest.json", found[1]
    sys.path.insert(0, str(ROOT / "tests"))
    from synthetic_run import make_run
    return make_run(tmp / "run", n_episodes=16, frames=60), "synthetic (tests/synthetic_run.py, 16 episodes)"


def loader_rate(manifest: Path, cfg, workers: int, batches: int = 40) -> float:
    from torch.utils.data import DataLoader
    from pipeline.manifest import load_manifest
    from train.data import ActionDataset, StepBatches
    from train.tokenizer import manifest_texts, train_tokenizer
    m = load_manifest(manifest)
    tok = train_tokenizer(manifest_texts(m), cfg.model.vocab_size)
    mc = cfg.model
    ds = ActionDataset(m, "train", tok.to_json(), mc.image_size, mc.action_horizon, mc.max_question_tokens)
    B = cfg.train.batch_size
    dl = DataLoader(ds, batch_sampler=StepBatches(len(ds), B, 0, 0, batches + 5), num_workers=workers,
                    prefetch_factor=4 if workers else None)
    it = iter(dl)
    for _ in range(5):   # start-up and first reads of each episode's JPEGs
        next(it)
    t = time.perf_counter()
    for _ in range(batches):
        next(it)
    return batches * B / (time.perf_counter() - t)


def train_rates(manifest: Path, out: Path, cfg, device: str, steps: int) -> dict[str, float]:
    """Run stage 1 then stage 2 for ``steps`` each; samples/s per step kind (warm-up steps dropped)."""
    from train.trainer import train
    s1 = cfg.replace(train={"stage": 1, "steps": steps, "save_every": steps, "warmup_steps": 2})
    train(manifest, out / "s1", s1, device=device, progress=False)
    s2 = cfg.replace(train={"stage": 2, "steps": steps, "save_every": steps, "warmup_steps": 2})
    train(manifest, out / "s2", s2, init=out / "s1", device=device, progress=False)
    rates = {}
    for stage in ("s1", "s2"):
        rows = list(csv.DictReader((out / stage / "loss.csv").open()))[6:]
        for kind in sorted({r["kind"] for r in rows}):
            # samples/s from the wall time between logged steps: includes waiting for data
            xs = [float(r["samples_per_s"]) for r in rows if r["kind"] == kind]
            inv = sum(1 / x for x in xs) / len(xs)
            rates[kind] = 1 / inv
    return rates


EVIDENCE_CONFIG = ROOT / "train" / "configs" / "evidence_224.yaml"


def measure(device: str = "cpu", steps: int = 26, batch_size: int | None = None) -> str:
    import torch
    from train.config import Config, load_config_file
    cfg = Config()
    if batch_size:
        cfg = cfg.replace(train={"batch_size": batch_size})
    big = Config.from_dict(load_config_file(EVIDENCE_CONFIG), str(EVIDENCE_CONFIG)).replace(train={"batch_size": cfg.train.batch_size})
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        manifest, source = pick_run(tmp)
        rates = train_rates(manifest, tmp, cfg, device, steps)
        big_rates = train_rates(manifest, tmp / "evidence_224", big, device, steps)
        loader = {w: loader_rate(manifest, cfg, w) for w in (1, 2)}
    tc = cfg.train
    B = tc.batch_size
    r = tc.action_per_language
    s2_rate = (r + 1) / (r / rates["action"] + 1 / rates["language"])
    need = max(rates.values())
    frames = 20_000
    est_s1 = tc.stage1_steps * B / rates["all"]
    est_s2 = tc.stage2_steps * B / s2_rate
    dev = torch.cuda.get_device_name(0) if device.startswith("cuda") else f"CPU, {torch.get_num_threads()} threads"
    lines = [
        "## Trainer (compact ScoutVLA)", "",
        f"Data: {source}. Device: {dev}. Compact config (image {cfg.model.image_size}px, width "
        f"{cfg.model.width}, depth {cfg.model.depth}, expert width {cfg.model.expert_width}), batch {B}, "
        f"{steps} steps per stage (first 6 dropped). Command: `python -m bench` "
        f"(or `python bench/train_gpu.py` on a GPU).", "",
        "| what | samples/s |", "|---|---:|",
        f"| stage 1 training (flow matching, everything trainable) | {rates['all']:.1f} |",
        f"| stage 2 action steps (action expert, knowledge insulation) | {rates['action']:.1f} |",
        f"| stage 2 language steps (LoRA + LMAdapter) | {rates['language']:.1f} |",
        f"| stage 2 overall (3:1 schedule) | {s2_rate:.1f} |",
        f"| DataLoader alone, 1 worker | {loader[1]:.1f} |",
        f"| DataLoader alone, 2 workers | {loader[2]:.1f} |", "",
        f"DataLoader (1 worker) / fastest training consumer: {loader[1] / need:.1f}x (target >= 3x).", "",
        f"Estimated default run with the default schedule ({tc.stage1_steps} + {tc.stage2_steps} steps x "
        f"batch {B}; stage 1 ~{tc.stage1_steps * B / frames:.1f} epochs of a {frames}-frame run): "
        f"stage 1 {est_s1 / 60:.1f} min, "
        f"stage 2 {est_s2 / 60:.1f} min, total {(est_s1 + est_s2) / 60:.1f} min (target < 30 min on 2 CPU cores).",
        "",
        f"`{EVIDENCE_CONFIG.relative_to(ROOT)}` (views at {big.model.image_size}px in {big.model.patch_size}px "
        f"patches, {big.model.patches_per_image} per view, so the answer head sees the evidence at the size the "
        f"pixel rule calls legible): stage 1 {big_rates['all']:.1f} samples/s "
        f"({big_rates['all'] / rates['all']:.2f}x the default), stage 2 action {big_rates['action']:.1f}, "
        f"language {big_rates['language']:.1f} samples/s.",
        "",
    ]
    return "\n".join(lines)


def main() -> str:
    return measure("cpu")


if __name__ == "__main__":
    sys.path[0] = str(ROOT)   # run as a script: `train` must be the package, not this file
    print(main())
