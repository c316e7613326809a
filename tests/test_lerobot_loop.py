"""A lerobot-train checkpoint flown closed-loop: export the smoke run, train ACT a few steps with
LeRobot's own ``lerobot-train`` on the CPU, serve it (``train.serving.lerobot_server``), and
``fgeqa eval --policy act=ws://...``. Needs a Python with lerobot 0.4 in ``$FGEQA_LEROBOT_PYTHON``
(a venv of its own: lerobot pins torch < 2.11; docs/policy.md, "LeRobot checkpoints")."""
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
from conftest import LEROBOT_PYTHON, lerobot_missing

ROOT = Path(__file__).resolve().parents[1]


pytestmark = pytest.mark.skipif(bool(lerobot_missing()), reason=lerobot_missing() or "lerobot present")

TRAIN_STEPS = 2


def test_act_checkpoint_in_the_closed_loop(smoke_run, tmp_path):
    env = dict(os.environ, HF_HUB_OFFLINE="1", PYTHONUNBUFFERED="1", WANDB_MODE="disabled")
    export = tmp_path / "lerobot"
    r = subprocess.run([sys.executable, "-m", "pipeline.cli", "export", "lerobot", str(smoke_run), str(export)],
                       cwd=ROOT, capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    out = tmp_path / "act"
    train = [str(Path(LEROBOT_PYTHON).parent / "lerobot-train"), "--dataset.repo_id=local/smoke",
             f"--dataset.root={export}", "--policy.type=act", "--policy.device=cpu", "--policy.push_to_hub=false",
             "--policy.pretrained_backbone_weights=null", "--policy.chunk_size=10", "--policy.n_action_steps=10",
             f"--steps={TRAIN_STEPS}", "--batch_size=2", f"--save_freq={TRAIN_STEPS}", "--log_freq=1",
             "--num_workers=0", "--wandb.enable=false", f"--output_dir={out}"]
    r = subprocess.run(train, cwd=tmp_path, env=env, capture_output=True, text=True, timeout=1800)
    assert r.returncode == 0, (r.stdout + r.stderr)[-4000:]
    pretrained = out / "checkpoints" / "last" / "pretrained_model"
    assert (pretrained / "model.safetensors").is_file() and (pretrained / "policy_postprocessor.json").is_file()

    log = open(tmp_path / "serve.log", "w")
    server = subprocess.Popen([LEROBOT_PYTHON, "-m", "train.serving.lerobot_server", str(pretrained), "--port", "0"],
                              cwd=ROOT, env=dict(env, PYTHONPATH=str(ROOT)), stdout=subprocess.PIPE, stderr=log,
                              text=True)
    try:
        line = server.stdout.readline()
        assert " on ws://" in line, (tmp_path / "serve.log").read_text()
        url = line.split(" on ")[-1].strip()
        ev = tmp_path / "eval"
        r = subprocess.run([sys.executable, "-m", "pipeline.cli", "eval", str(smoke_run), "--policy", f"act={url}",
                            "--policy", "expert", "--split", "all", "--episodes", "2", "--seeds", "1",
                            "--max-steps", "40", "--gif", "0", "--out", str(ev), "--quiet"],
                           cwd=ROOT, capture_output=True, text=True, timeout=600)
        assert r.returncode == 0, r.stdout + r.stderr
    finally:
        server.terminate()
        server.wait(timeout=30)
        log.close()
    m = json.loads((ev / "metrics.json").read_text())
    act = m["policies"]["act"]
    assert act["answers"] == "shared" and len(act["episodes"]) == 2
    for e in act["episodes"]:
        assert e["end"] in ("stop", "collision", "step_cap") and 0 <= e["steps"] <= 40
    assert "| act |" in (ev / "table1.md").read_text() and "| act " in r.stdout
    assert " act step=0 " in (tmp_path / "serve.log").read_text()
