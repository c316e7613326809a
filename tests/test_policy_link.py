"""The policy link on replies from the field: NaN actions, an empty image, a LeRobot server in a
Python without its dependencies, and a server killed in the middle of an evaluation."""
from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from train.serving import protocol
from train.serving.client import PolicyClient, PolicyServerError
from train.serving.server import PolicyServer, Served

ROOT = Path(__file__).resolve().parents[1]


class Chunk(Served):
    name = "field-bot"

    def __init__(self, actions):
        self.actions = actions

    def act(self, observation):
        return self.actions


def _observation(step: int = 0, size: int = 8) -> dict:
    rgb = np.full((size, size, 3), 90, np.uint8)
    return {"rgb": rgb, "initial_rgb": rgb, "state": np.zeros(6), "initial_state": np.zeros(6),
            "question": "what is written on the sign?", "step": step, "seed": 3}


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_non_finite_actions_are_refused_naming_server_and_step(bad):
    from train.eval.remote import RemotePolicy, RemotePolicyError
    chunk = np.tile([0.1, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0], (5, 1))
    chunk[2, 2] = bad
    with PolicyServer(Chunk(chunk), port=0) as srv:
        policy = RemotePolicy(srv.url)
        with pytest.raises(RemotePolicyError) as e:
            policy.act(_observation(step=7))
    msg = str(e.value)
    assert f"{srv.url} (policy 'field-bot'): reply to step 7" in msg, msg
    assert "'actions' row 2 (dz)" in msg and "not finite" in msg, msg
    # a finite chunk from the same kind of server is flown
    with PolicyServer(Chunk(np.nan_to_num(chunk, posinf=0.0, neginf=0.0, nan=0.0)), port=0) as srv:
        out = RemotePolicy(srv.url).act(_observation(step=7))
        assert np.isfinite(out["commands"]).all() and out["commands"].shape == (5, 5)


def test_an_empty_image_is_refused_at_the_protocol_check():
    empty = dict(_observation(), rgb=np.zeros((0, 0, 3), np.uint8), initial_rgb=np.zeros((0, 0, 3), np.uint8))
    with pytest.raises(protocol.ProtocolError, match=r"observation key 'fpv': an empty image \(0x0 pixels\)"):
        protocol.read_observation(protocol.observation_message(empty))
    with pytest.raises(protocol.ProtocolError, match=r"'fpv': an empty image \(0x5 pixels\)"):
        protocol.read_answer_request(protocol.answer_message(np.zeros((0, 5, 3), np.uint8), "q"))
    with PolicyServer(Chunk(np.zeros((2, 7))), port=0) as srv:
        client = PolicyClient(srv.url)
        with pytest.raises(PolicyServerError) as e:
            client.act(empty)
        assert "an empty image (0x0 pixels)" in str(e.value) and "Traceback" not in str(e.value), str(e.value)
        assert client.act(_observation()).shape == (2, 7)      # the connection survives it


@pytest.mark.parametrize("module", ["websockets", "lerobot"])
def test_lerobot_server_without_a_dependency_fails_at_start_in_one_line(tmp_path, module):
    stubs = tmp_path / "stubs" / module
    stubs.mkdir(parents=True)
    (stubs / "__init__.py").write_text(f"raise ImportError(\"No module named '{module}' (stub)\")\n")
    ckpt = tmp_path / "pretrained_model"
    ckpt.mkdir()
    (ckpt / "config.json").write_text("{}")
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(tmp_path / "stubs"), str(ROOT)]))
    r = subprocess.run([sys.executable, "-m", "train.serving.lerobot_server", str(ckpt), "--port", "0"], cwd=ROOT,
                       env=env, capture_output=True, text=True, timeout=60)
    assert r.returncode == 2, (r.stdout, r.stderr)
    assert "serving" not in r.stdout and "Traceback" not in r.stderr, (r.stdout, r.stderr)
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"error: {module} cannot be imported"), lines
    assert f"pip install {module}" in lines[0]


SERVER = """
import os, signal, sys
import numpy as np
from train.serving.server import PolicyServer, Served

class Dies(Served):
    name = "doomed"
    starts = 0
    def reset(self, observation):
        Dies.starts += 1
        if Dies.starts > int(sys.argv[1]):       # killed as the next flight starts
            os.kill(os.getpid(), signal.SIGKILL)
    def act(self, observation):
        return np.tile([0.2, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0], (5, 1))

srv = PolicyServer(Dies(), port=0)
print(srv.url, flush=True)
srv.serve_forever()
"""


def test_a_server_killed_mid_evaluation_is_reported_as_lost_after_n_of_m_flights(depot_run, tmp_path):
    from train.eval.evaluate import EvalConfig, evaluate
    from train.eval.remote import RemotePolicy, RemotePolicyError
    script = tmp_path / "server.py"
    script.write_text(SERVER)
    proc = subprocess.Popen([sys.executable, str(script), "2"], cwd=ROOT, stdout=subprocess.PIPE, text=True,
                            env=dict(os.environ, PYTHONPATH=str(ROOT)))
    try:
        url = proc.stdout.readline().strip()
        assert url.startswith("ws://"), url
        policy = RemotePolicy(url)
        cfg = EvalConfig(split="all", seeds=3, max_steps=4, plot_episodes=0, gif_episodes=0)
        with pytest.raises(RemotePolicyError) as e:
            evaluate(depot_run / "manifest.json", [policy], cfg, progress=False)
        proc.wait(timeout=30)
        assert proc.returncode == -9          # it was killed, not stopped
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    msg = str(e.value)
    assert f"lost the server {url} (policy 'doomed') after 2 of 6 flights" in msg, msg
    assert "cannot be reached again" in msg and "cannot connect" not in msg.split(":")[0], msg
    # a server that was never there is still "cannot connect"
    time.sleep(0.1)
    with pytest.raises(PolicyServerError, match="cannot connect"):
        PolicyClient(url)
