"""Benchmarks: each ``bench/<name>.py`` with a ``main() -> str`` returns its BENCHMARKS.md section.

Run them all with ``make bench`` (``python -m bench``) or some with ``python -m bench world``.
"""

import os
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def existing_run() -> tuple[Path, str] | None:
    """The run a benchmark should measure ($FGEQA_BENCH_RUN, else runs/default, else runs/smoke):
    its folder and its name as BENCHMARKS.md shows it (relative to the repository)."""
    for cand in (os.environ.get("FGEQA_BENCH_RUN"), ROOT / "runs/default", ROOT / "runs/smoke"):
        if cand and (Path(cand) / "manifest.json").is_file():
            p = Path(cand).resolve()
            return p, (str(p.relative_to(ROOT)) if p.is_relative_to(ROOT) else p.name)
    return None


def cpu_model() -> str:
    """``lscpu``'s model name: every timing says the CPU it ran on."""
    import platform
    import subprocess
    try:
        out = subprocess.run(["lscpu"], capture_output=True, text=True, check=True).stdout
        for line in out.splitlines():
            if line.startswith("Model name:"):
                return line.split(":", 1)[1].strip()
    except (OSError, subprocess.CalledProcessError):
        pass
    return platform.processor() or platform.machine() or "unknown CPU"
