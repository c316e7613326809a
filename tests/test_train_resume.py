"""Resumption after a kill reaches the same bytes as an uninterrupted run; checkpoints round-trip."""
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import torch
import yaml
from safetensors.torch import load_file

sys.path.insert(0, str(Path(__file__).parent))
from synthetic_run import make_run  # noqa: E402

from train.config import Config, tiny_config  # noqa: E402
from train.data import Normalizer  # noqa: E402
from train.policy import Policy  # noqa: E402
from train.trainer import train  # noqa: E402


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    root = tmp_path_factory.mktemp("resume")
    return make_run(root / "run"), root


def _cli(manifest, out, cfg_path, *extra):
    return [sys.executable, "-m", "pipeline.cli", "train", str(manifest), "--stage", "1", "--out", str(out),
            "--config", str(cfg_path), "--quiet", *extra]


def test_resume_after_sigkill_matches_uninterrupted(run):
    manifest, root = run
    cfg = tiny_config(steps=60, save_every=5)
    cfg_path = root / "tiny.yaml"
    cfg_path.write_text(yaml.safe_dump(json.loads(json.dumps(cfg.to_dict()))))
    env = dict(os.environ, OMP_NUM_THREADS="1")
    subprocess.run(_cli(manifest, root / "a", cfg_path), check=True, env=env, capture_output=True)

    proc = subprocess.Popen(_cli(manifest, root / "b", cfg_path), env=env,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.time() + 120
    while not (root / "b/checkpoints/step-000010").exists():
        assert proc.poll() is None and time.time() < deadline, "run ended before it could be killed"
        time.sleep(0.02)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    assert not (root / "b/model.safetensors").exists(), "the run finished before the kill"
    subprocess.run(_cli(manifest, root / "b", cfg_path, "--resume"), check=True, env=env, capture_output=True)

    assert (root / "a/model.safetensors").read_bytes() == (root / "b/model.safetensors").read_bytes()
    last = "checkpoints/step-000060"
    for name in ("live.safetensors", "optimizer.safetensors"):
        a, b = load_file(str(root / "a" / last / name)), load_file(str(root / "b" / last / name))
        assert a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)
    loss = lambda d: [r.split(",")[2] for r in (root / d / "loss.csv").read_text().splitlines()[1:]]
    assert loss("a") == loss("b") and len(loss("a")) == 60


def test_stage2_resume_matches(run):
    manifest, root = run
    train(manifest, root / "s1", tiny_config(steps=10), progress=False)
    cfg = tiny_config(stage=2, steps=12, save_every=3)
    train(manifest, root / "u", cfg, init=root / "s1", progress=False)
    train(manifest, root / "r", cfg, init=root / "s1", progress=False, stop_after=7)  # last ckpt: step 6
    assert not (root / "r/model.safetensors").exists()
    train(manifest, root / "r", cfg, resume=True, progress=False)
    assert (root / "u/model.safetensors").read_bytes() == (root / "r/model.safetensors").read_bytes()


def test_checkpoint_round_trips(run):
    manifest, root = run
    out = root / "rt"
    train(manifest, out, tiny_config(steps=5, save_every=5), progress=False)
    policy = Policy.load(out)
    saved = load_file(str(out / "model.safetensors"))
    live = dict(policy.model.named_parameters())
    assert saved.keys() == live.keys() and all(torch.equal(saved[k], live[k]) for k in saved)
    meta = json.loads((out / "config.json").read_text())
    assert Config.from_dict(meta["config"]).model == policy.cfg.model
    assert policy.tok.to_json() == (out / "tokenizer.json").read_text()
    # EMA weights differ from the live weights after training
    ck = load_file(str(out / "checkpoints/step-000005/live.safetensors"))
    assert any(not torch.equal(ck[k], saved[k]) for k in saved)


def test_init_on_another_run_trains_with_the_checkpoints_statistics(run, monkeypatch):
    """Fine-tuning a model on a run whose statistics differ from those it was trained with (a
    rebuilt or another run) normalises that run's states and actions with the checkpoint's
    statistics, the ones it is flown with; not the states with one and the actions with another."""
    import shutil

    import train.trainer as trainer
    manifest, root = run
    train(manifest, root / "st", tiny_config(steps=4), progress=False)
    other = root / "other-run"
    shutil.copytree(Path(manifest).parent, other)
    m = json.loads((other / "manifest.json").read_text())
    m["stats"]["action"]["std"] = [2.0 * v for v in m["stats"]["action"]["std"]]
    (other / "manifest.json").write_text(json.dumps(m))
    seen = []

    class Recording(trainer.ActionDataset):
        def __init__(self, *a, **k):
            super().__init__(*a, **k)
            seen.append((self.state_norm, self.action_norm))

    monkeypatch.setattr(trainer, "ActionDataset", Recording)
    train(other / "manifest.json", root / "ft", tiny_config(steps=2), init=root / "st", progress=False)
    saved = json.loads((root / "ft" / "config.json").read_text())["stats"]
    first = json.loads((root / "st" / "config.json").read_text())["stats"]
    assert saved == first and seen
    for state_norm, action_norm in seen:
        np.testing.assert_array_equal(action_norm.scale, Normalizer(first["action"]).scale)
        np.testing.assert_array_equal(action_norm.shift, Normalizer(first["action"]).shift)
        assert not np.allclose(action_norm.scale, Normalizer(m["stats"]["action"]).scale)


def test_init_keeps_the_checkpoints_data_encoding_and_takes_this_runs_sampling(run):
    """What the model's inputs mean (the state frame, the normalisation) is the checkpoint's; which
    samples this training draws (recovery flights, a share of the targets, detours repeated) is
    the config's."""
    manifest, root = run
    first = tiny_config(steps=2).replace(data={"state_frame": "start", "perturbed": False})
    train(manifest, root / "enc", first, progress=False)
    on = tiny_config(steps=2).replace(data={"detour_repeat": 2})
    train(manifest, root / "enc-on", on, init=root / "enc", progress=False)
    data = json.loads((root / "enc-on" / "config.json").read_text())["config"]["data"]
    assert data["state_frame"] == "start" and data["normalization"] == "mean_std"
    assert data["perturbed"] is True and data["detour_repeat"] == 2
