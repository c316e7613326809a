"""Shared fixtures. ``smoke_run`` builds manifests/smoke.yaml once per test session (real renders,
offline annotators) for every test that reads a real run."""
from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(Path(__file__).parent))


def fgeqa(*args, check=True, **kw) -> subprocess.CompletedProcess:
    """Run the ``fgeqa`` command line in a subprocess, as a user would."""
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    return subprocess.run([sys.executable, "-m", "pipeline.cli", *map(str, args)], cwd=ROOT, env=env,
                          capture_output=True, text=True, check=check, **kw)


STAGE_ROWS = ("initial views", "visibility filter", "endpoints + review", "trajectories", "QA + filters",
              "expert corrections", "publish shards + manifest")


def copy_run(src: Path, dst: Path, lock: bool = True) -> Path:
    """A copy of a built run folder to change in a test (without its lock file unless ``lock``)."""
    import shutil
    shutil.copytree(src, dst)
    if not lock:
        (dst / ".lock").unlink(missing_ok=True)
    return dst


def steps_done(stdout: str) -> dict[str, int]:
    """Units each step ran, from the summary table ``fgeqa run`` prints."""
    out = {}
    for line in stdout.splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if line.startswith("| ") and cells[0] in STAGE_ROWS:
            out[cells[0]] = int(cells[1])
    return out


@pytest.fixture(scope="session")
def smoke_run(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("smoke") / "run"
    r = fgeqa("run", ROOT / "manifests" / "smoke.yaml", "--out", out, "--workers", "2", "--quiet", check=False)
    assert r.returncode == 0, r.stdout + r.stderr
    return out


@pytest.fixture(scope="module")
def depot(tmp_path_factory) -> Path:
    """The depot scene file spec (``depot_scene.make_depot``): a user scene with one target."""
    from depot_scene import make_depot
    return make_depot(tmp_path_factory.mktemp("depot"))


@pytest.fixture(scope="session")
def depot_run(tmp_path_factory) -> Path:
    """The depot spec run through all five stages (two items with QA, split "all")."""
    from depot_scene import make_depot
    root = tmp_path_factory.mktemp("depotrun")
    spec = make_depot(root / "spec")
    r = fgeqa("run", spec, "--out", root / "run", "--workers", "1", "--quiet", check=False)
    assert r.returncode == 0, r.stdout + r.stderr
    return root / "run"


@pytest.fixture(scope="session")
def tiny_checkpoint(depot_run, tmp_path_factory) -> Path:
    """A stage-2 checkpoint of the tiny config (it flies and answers), four steps a stage on the
    depot run."""
    from train.config import tiny_config
    from train.trainer import train
    root = tmp_path_factory.mktemp("tinyckpt")
    train(depot_run / "manifest.json", root / "s1", tiny_config(steps=4, save_every=4), progress=False)
    train(depot_run / "manifest.json", root / "s2", tiny_config(stage=2, steps=4, save_every=4), init=root / "s1",
          progress=False)
    return root / "s2"


LEROBOT_PYTHON = os.environ.get("FGEQA_LEROBOT_PYTHON", "")


def lerobot_missing() -> str:
    """Why the tests that need lerobot (a venv of its own, ``$FGEQA_LEROBOT_PYTHON``) are skipped, or ""."""
    if not LEROBOT_PYTHON:
        return "FGEQA_LEROBOT_PYTHON is not set (a Python with lerobot 0.4, websockets and msgpack)"
    r = subprocess.run([LEROBOT_PYTHON, "-c", "import lerobot, websockets, msgpack"], capture_output=True, text=True)
    if r.returncode:
        return f"{LEROBOT_PYTHON} cannot import lerobot, websockets and msgpack: {r.stderr.strip().splitlines()[-1:]}"
    return ""
