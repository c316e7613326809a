"""Trainer throughput on a GPU: ``python bench/train_gpu.py [--batch-size N] [--steps N]``.

The same measurement as ``bench/train.py`` (stage 1, stage 2 step kinds, DataLoader alone) with
``--device cuda``; prints the Markdown section to paste into BENCHMARKS.md.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def main() -> int:
    import torch
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--batch-size", type=int, default=128)
    ap.add_argument("--steps", type=int, default=60)
    args = ap.parse_args()
    if not torch.cuda.is_available():
        print("bench/train_gpu.py: no CUDA device available", file=sys.stderr)
        return 2
    from bench.train import measure
    print(measure("cuda", steps=args.steps, batch_size=args.batch_size).replace(
        "## Trainer (compact ScoutVLA)", "## Trainer (compact ScoutVLA) on GPU"))
    return 0


if __name__ == "__main__":
    sys.exit(main())
