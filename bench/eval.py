"""Evaluation throughput: closed-loop flights (episodes) per second for each kind of policy.

``main()`` returns the Markdown section for BENCHMARKS.md. It measures on ``$FGEQA_BENCH_RUN``,
else ``runs/default``, else ``runs/smoke``, else the tiny depot run of the tests built in a
temporary folder, and says which. Each policy flies the first ``EPISODES`` test (else all)
episodes once (one seed), terminal view, evidence, shared answerer and judges included, reports
off. Times are CPU time of this process (the cores are shared); wall time beside it.

An image policy (``looking``: random commands, but it asks for the current view at every re-plan)
shows what rendering for the policy costs; a trained checkpoint is added when
``$FGEQA_BENCH_CKPT`` or ``runs/train-stage2`` exists.
"""
from __future__ import annotations

import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from bench import existing_run

ROOT = Path(__file__).resolve().parents[1]
COMMAND = "python -m bench eval"
EPISODES = 8


def pick_run(tmp: Path) -> tuple[Path, str]:
    found = existing_run()
    if found:
        return found
    sys.path.insert(0, str(ROOT / "tests"))
    from depot_scene import make_depot
    spec = make_depot(tmp / "spec")
    subprocess.run([sys.executable, "-m", "pipeline.cli", "run", str(spec), "--out", str(tmp / "run"),
                    "--workers", "1", "--quiet"], cwd=ROOT, check=True, capture_output=True)
    return tmp / "run", "tiny depot run of the tests (96 px)"


def bench_items(run: Path):
    """The bench's flights: the run's manifest, the split flown (test where it has QA, else all)
    and its config (the first ``EPISODES`` episodes, one seed, no plots)."""
    from pipeline.manifest import load_manifest
    from train.eval.evaluate import EvalConfig
    m = load_manifest(run)
    split = "test" if any(e["split"] == "test" and e.get("qa") for e in m["episodes"]) else "all"
    return m, split, EvalConfig(split=split, seeds=1, episodes=EPISODES, plot_episodes=0, gif_episodes=0)


def main() -> str:
    import torch

    from train.eval.baselines import CheckpointPolicy, RandomPolicy, load_policy
    from train.eval.evaluate import evaluate

    class Looking(RandomPolicy):
        name = "looking"
        needs_image = True

    torch.set_num_threads(1)
    with tempfile.TemporaryDirectory() as tmp:
        run, source = pick_run(Path(tmp))
        m, split, cfg = bench_items(run)
        policies = [load_policy(n) for n in ("expert", "stay", "random")] + [Looking()]
        ckpt = os.environ.get("FGEQA_BENCH_CKPT") or (ROOT / "runs/train-stage2")
        if (Path(ckpt) / "config.json").is_file():
            policies.append(CheckpointPolicy(ckpt))
        rows = []
        for p in policies:
            c0, w0 = time.process_time(), time.perf_counter()
            res = evaluate(run, [p], cfg, progress=False).metrics
            cpu, wall = time.process_time() - c0, time.perf_counter() - w0
            eps = res["policies"][p.name]["episodes"]
            steps = sum(e["steps"] for e in eps) / len(eps)
            renders = sum(e["renders"] for e in eps) / len(eps)
            rows.append(f"| {p.name} | {len(eps)} | {steps:.0f} | {renders:.1f} | {len(eps) / cpu:.2f} | "
                        f"{1000 * cpu / len(eps):.0f} | {len(eps) / wall:.2f} |")
        cam = m["camera"]
    lines = [
        "## Evaluation (closed loop)", "",
        f"Command: `{COMMAND}` (part of `make bench`). Machine: {platform.machine()}, {os.cpu_count()} logical "
        f"CPUs, Python {platform.python_version()}, torch {torch.__version__} (1 thread). Data: {source}, "
        f"split `{split}`, first {EPISODES} episodes, one seed, {cam['width']}x{cam['height']} px.", "",
        "A flight: the closed loop to its end, the terminal render and its evidence, the shared (oracle) "
        "answer and the judges. Renders are views rendered for the policy besides the terminal one; "
        "scene building is included (once per scene).", "",
        "| policy | flights | mean steps | renders / flight | flights/s (CPU) | ms / flight (CPU) | flights/s (wall) |",
        "| --- | ---: | ---: | ---: | ---: | ---: | ---: |", *rows, ""]
    return "\n".join(lines)


if __name__ == "__main__":
    sys.path[0] = str(ROOT)
    print(main())
