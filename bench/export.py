"""LeRobot export throughput: frames per second, single process, of ``export_lerobot`` (h264, the
default crf) on the largest run available: ``runs/default`` if it exists, else ``runs/smoke``,
else a synthetic run (tests/synthetic_run.py) built for the occasion. Every frame is decoded
from JPEG once and encoded into two videos (fpv and initial view)."""
from __future__ import annotations

import os
import platform
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SYNTHETIC_EPISODES = 40
SYNTHETIC_FRAMES = 60


def _pick_run(tmp: Path) -> tuple[Path, str]:
    for name in ("default", "smoke"):
        run = ROOT / "runs" / name
        if (run / "manifest.json").is_file():
            return run, f"`runs/{name}`"
    sys.path.insert(0, str(ROOT / "tests"))
    from synthetic_run import make_run

    make_run(tmp / "synthetic", n_episodes=SYNTHETIC_EPISODES, frames=SYNTHETIC_FRAMES)
    return tmp / "synthetic", (f"a synthetic run ({SYNTHETIC_EPISODES} episodes of ~{SYNTHETIC_FRAMES} drawn "
                               f"frames; `runs/default` and `runs/smoke` did not exist)")


def main() -> str:
    from pipeline.export.lerobot import DEFAULT_CRF, ExportConfig, export_lerobot

    rows = []
    with tempfile.TemporaryDirectory() as tmpdir:
        tmp = Path(tmpdir)
        run, what = _pick_run(tmp)
        for codec in ("h264", "av1"):
            out = tmp / f"lerobot-{codec}"
            t0 = time.perf_counter()
            try:
                res = export_lerobot(run, out, ExportConfig(codec=codec, progress=False))
            except Exception as e:  # av1 may be missing from this PyAV build
                rows.append(f"| {codec} | - | - | - | - | not run: {e} |")
                continue
            dt = time.perf_counter() - t0
            size = sum(p.stat().st_size for p in out.rglob("*") if p.is_file())
            rows.append(f"| {codec} ({res.encoder}{' veryfast' if codec == 'h264' else ''}, crf {DEFAULT_CRF[codec]}) | {res.episodes} | {res.frames} | "
                        f"{dt:.1f} | **{res.frames / dt:.0f}** | {size / 1e6:.1f} MB |")
    cpu = platform.processor() or platform.machine()
    return "\n".join([
        "## LeRobot export throughput",
        "",
        f"`fgeqa export lerobot` (`pipeline.export.lerobot.export_lerobot`), one process, on {what}; "
        f"{os.cpu_count()} CPU cores visible ({cpu}). Frames/s counts episode frames; each is decoded "
        "from the shard's JPEG and encoded into both videos, and the time includes checksums, parquet, "
        "stats and the atomic rename. Command: `python -m bench export`.",
        "",
        "| codec | episodes | frames | seconds | frames/s | dataset size |",
        "| --- | ---: | ---: | ---: | ---: | ---: |",
        *rows,
    ])


if __name__ == "__main__":
    print(main())
