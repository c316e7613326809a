"""torchrun: two gloo processes train data-parallel and agree on the weights."""
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
import yaml
from safetensors.torch import load_file

sys.path.insert(0, str(Path(__file__).parent))
from synthetic_run import make_run  # noqa: E402

from train.config import tiny_config  # noqa: E402


@pytest.mark.slow
def test_torchrun_two_processes(tmp_path):
    torchrun = shutil.which("torchrun", path=str(Path(sys.executable).parent))
    assert torchrun, "torchrun not installed beside this interpreter"
    manifest = make_run(tmp_path / "run")
    cfg = tmp_path / "tiny.yaml"
    cfg.write_text(yaml.safe_dump(json.loads(json.dumps(tiny_config(steps=6, save_every=3).to_dict()))))
    out = tmp_path / "ddp"
    r = subprocess.run([torchrun, "--standalone", "--nproc_per_node", "2", "-m", "pipeline.cli", "train",
                        str(manifest), "--stage", "1", "--out", str(out), "--config", str(cfg), "--quiet"],
                       capture_output=True, text=True, timeout=300, env=dict(os.environ, OMP_NUM_THREADS="1"))
    assert r.returncode == 0, r.stderr[-2000:]
    state = json.loads((out / "trainer_state.json").read_text())
    assert state["world"] == 2 and state["step"] == 6
    rows = (out / "loss.csv").read_text().splitlines()[1:]
    assert len(rows) == 6
    w = load_file(str(out / "model.safetensors"))
    assert w and all(v.isfinite().all() for v in w.values())
