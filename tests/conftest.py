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
