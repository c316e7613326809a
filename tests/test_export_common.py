"""Runs shared by the export tests, built once per test session: ``synthetic``
(tests/synthetic_run.py, drawn frames, several shards and all three splits, under pytest's base
temp dir) and ``smoke`` (conftest's ``smoke_run``: ``fgeqa run manifests/smoke.yaml``, the real
pipeline)."""
from __future__ import annotations

from pathlib import Path

from synthetic_run import make_run

RUN_KINDS = ("synthetic", "smoke")


def synthetic_run(tmp_path_factory) -> Path:
    base = tmp_path_factory.getbasetemp() / "export-run-synthetic"
    if not (base / "manifest.json").is_file():
        make_run(base)
    return base


def get_run(request, kind: str) -> Path:
    if kind == "smoke":
        return request.getfixturevalue("smoke_run")
    return synthetic_run(request.getfixturevalue("tmp_path_factory"))


def export_run(tmp_path_factory, kind: str, run: Path, *args: str) -> Path:
    """``run`` (of ``kind``) exported with ``fgeqa export lerobot`` and extra ``args`` (cached)."""
    from pipeline.cli import main

    tag = "-".join(a.strip("-") for a in args) or "default"
    out = tmp_path_factory.getbasetemp() / f"lerobot-{kind}-{tag}"
    if not (out / "meta/info.json").is_file():
        assert main(["export", "lerobot", str(run), str(out), "--quiet", *args]) == 0
    return out


def test_synthetic_run_builds(tmp_path_factory):
    assert (synthetic_run(tmp_path_factory) / "manifest.json").is_file()
