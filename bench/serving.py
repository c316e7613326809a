"""What the websocket costs: the compact model's closed loop in process vs behind ``fgeqa serve``.

The same checkpoint flies the same episodes and seed twice through ``evaluate`` (the whole loop:
renders, chunks, terminal view, answers, judges): once as ``CheckpointPolicy`` in this process,
once as ``ws://`` through ``fgeqa serve`` in a second process on loopback (the flights are the
same, bit for bit: tested in tests/test_serving.py). Each is timed ``ROUNDS`` times, alternating,
and the fastest of each is kept (the cores are shared with other work). Both use one torch thread.

Data: ``$FGEQA_BENCH_RUN``, else ``runs/default``, else ``runs/smoke``, else the tests' depot run.
Checkpoint: ``$FGEQA_BENCH_CKPT``, else ``runs/train-stage2``, else the default model config
trained for one step (its weights do not change the time of a forward pass).
"""
from __future__ import annotations

import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
COMMAND = "python -m bench serving"
ROUNDS = 2


def _checkpoint(run: Path, tmp: Path) -> tuple[Path, str]:
    ckpt = os.environ.get("FGEQA_BENCH_CKPT") or ROOT / "runs/train-stage2"
    if (Path(ckpt) / "config.json").is_file():
        return Path(ckpt), str(ckpt)
    from train.config import Config, TrainConfig
    from train.trainer import train
    cfg = Config(train=TrainConfig(steps=1, save_every=1, warmup_steps=0))
    train(run / "manifest.json", tmp / "ckpt", cfg, progress=False)
    return tmp / "ckpt", "the default model config, trained 1 step"


def _serve(ckpt: Path) -> tuple[subprocess.Popen, str]:
    proc = subprocess.Popen([sys.executable, "-m", "pipeline.cli", "serve", str(ckpt), "--port", "0", "--quiet"],
                            cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    line = proc.stdout.readline()
    if " on ws://" not in line:
        proc.kill()
        raise RuntimeError(f"fgeqa serve did not start: {line!r}")
    return proc, line.split(" on ")[-1].strip()


def main() -> str:
    import torch

    from bench.eval import EPISODES, bench_items, pick_run
    from bench import cpu_model
    from train.eval.baselines import CheckpointPolicy
    from train.eval.evaluate import evaluate
    from train.eval.remote import RemotePolicy

    torch.set_num_threads(1)
    with tempfile.TemporaryDirectory() as tmp:
        run, source = pick_run(Path(tmp))
        m, split, cfg = bench_items(run)
        ckpt, ckpt_source = _checkpoint(run, Path(tmp))
        proc, url = _serve(ckpt)
        try:
            local, remote = CheckpointPolicy(ckpt), RemotePolicy(url)
            remote.name = local.name
            best = {"in process": float("inf"), "over ws": float("inf")}
            for _ in range(ROUNDS):
                for label, p in (("in process", local), ("over ws", remote)):
                    t0 = time.perf_counter()
                    res = evaluate(run, [p], cfg, progress=False).metrics
                    best[label] = min(best[label], time.perf_counter() - t0)
                    eps = res["policies"][p.name]["episodes"]
            remote.client.close()
        finally:
            proc.terminate()
            proc.wait(timeout=30)
        flights, chunks = len(eps), sum(e["renders"] + 1 for e in eps)
    extra = best["over ws"] - best["in process"]
    lines = [
        "## Policy server round trip (websocket, loopback)", "",
        f"Command: `{COMMAND}` (part of `make bench`). Machine: {cpu_model()}, {platform.machine()}, "
        f"{os.cpu_count()} logical CPUs, Python {platform.python_version()}, torch {torch.__version__} "
        f"(1 thread each side). Data: {source}, split `{split}`, first {EPISODES} episodes, one seed. "
        f"Checkpoint: {ckpt_source}. Fastest of {ROUNDS} alternating rounds.", "",
        "| closed loop | flights | requests | wall (s) | ms / request |", "| --- | ---: | ---: | ---: | ---: |",
        *(f"| {k} | {flights} | {chunks} | {v:.2f} | {1000 * v / chunks:.1f} |" for k, v in best.items()), "",
        f"The websocket adds {100 * extra / best['in process']:+.1f}% to the closed loop's wall time "
        f"({1000 * extra / chunks:+.2f} ms a request: msgpack both ways and the loopback hop; the "
        "model runs in the server's process instead of this one).", ""]
    return "\n".join(lines)


if __name__ == "__main__":
    sys.path[0] = str(ROOT)
    print(main())
