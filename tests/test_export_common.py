"""Runs shared by the export tests, built once per test session under pytest's base temp dir:
``synthetic`` (tests/synthetic_run.py, drawn frames) and ``smoke`` (``fgeqa run
manifests/smoke.yaml``, the real pipeline; skipped with the pipeline's error when it cannot run)."""
from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from synthetic_run import make_run

REPO = Path(__file__).resolve().parents[1]
RUN_KINDS = ("synthetic", "smoke")


def build_run(tmp_path_factory, kind: str) -> Path:
    base = tmp_path_factory.getbasetemp() / f"export-run-{kind}"
    failed = base.with_name(base.name + ".failed")
    if (base / "manifest.json").is_file():
        return base
    if failed.is_file():
        pytest.skip(failed.read_text())
    if kind == "synthetic":
        make_run(base)
        return base
    proc = subprocess.run([sys.executable, "-m", "pipeline.cli", "run", str(REPO / "manifests/smoke.yaml"),
                           "--out", str(base), "--quiet"], cwd=REPO, capture_output=True, text=True,
                          timeout=600)
    if proc.returncode != 0 or not (base / "manifest.json").is_file():
        tail = (proc.stderr or proc.stdout).strip().splitlines()[-1:] or ["no output"]
        failed.write_text(f"smoke run could not be built: {tail[0]}")
        pytest.skip(failed.read_text())
    return base


def export_run(tmp_path_factory, kind: str, *args: str) -> Path:
    """The run of ``kind`` exported with ``fgeqa export lerobot`` and extra ``args`` (cached)."""
    from pipeline.cli import main

    run = build_run(tmp_path_factory, kind)
    tag = "-".join(a.strip("-") for a in args) or "default"
    out = tmp_path_factory.getbasetemp() / f"lerobot-{kind}-{tag}"
    if not (out / "meta/info.json").is_file():
        assert main(["export", "lerobot", str(run), str(out), "--quiet", *args]) == 0
    return out


def test_synthetic_run_builds(tmp_path_factory):
    assert (build_run(tmp_path_factory, "synthetic") / "manifest.json").is_file()
