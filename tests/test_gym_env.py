"""The Gymnasium environment: check_env, the same numbers as ``fgeqa eval``, reward, terminated
vs truncated, and making it by its module-qualified id."""
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture()
def env(depot_run):
    import gymnasium
    import train.eval.gym_env  # noqa: F401  (registers it)
    e = gymnasium.make("fgeqa/FGEQA-v0", run=str(depot_run), split="all", render_mode="rgb_array")
    yield e
    e.close()


def test_check_env_passes(env):
    from gymnasium.utils.env_checker import check_env
    check_env(env.unwrapped, skip_render_check=False)
    obs, info = env.reset(seed=3)
    assert env.observation_space.contains(obs) and obs["fpv"].shape == (env.unwrapped.camera.height,
                                                                        env.unwrapped.camera.width, 3)
    assert np.array_equal(obs["fpv"], obs["initial"]) and np.array_equal(obs["state"], obs["initial_state"])
    assert obs["prompt"] == info["question"]


def test_same_numbers_as_fgeqa_eval(env, depot_run, tiny_checkpoint):
    """The checkpoint flown by ``evaluate`` and, through the environment, by ``fly_through``."""
    from train.eval.baselines import CheckpointPolicy
    from train.eval.evaluate import EvalConfig, evaluate
    from train.eval.gym_env import fly_through

    policy = CheckpointPolicy(tiny_checkpoint)
    m = evaluate(depot_run, [policy], EvalConfig(split="all", seeds=2, max_steps=30, gif_episodes=0), progress=False)
    recs = m.metrics["policies"][policy.name]["episodes"]
    e = gymnasium_env_with_cap(depot_run, 30)
    try:
        for rec in recs:
            item = next(i for i, (ep, qa) in enumerate(e.unwrapped.items) if ep["id"] == rec["episode"])
            got = fly_through(e, policy, item, rec["seed"])
            assert got["renders"] >= rec["renders"]        # the environment renders every step
            for k, v in got.items():
                if k not in ("renders", "chunks"):         # counts of the caller's re-plans
                    assert rec[k] == v, (rec["episode"], rec["seed"], k)
    finally:
        e.close()
    assert len(recs) == 4


def gymnasium_env_with_cap(run, max_steps):
    import gymnasium
    import train.eval.gym_env  # noqa: F401
    return gymnasium.make("fgeqa/FGEQA-v0", run=str(run), split="all", max_steps=max_steps)


def _expert_actions(info):
    from pipeline.geometry import Pose, command_between, encode_action
    poses = [Pose.from_state(s) for s in info.expert_states]
    n = len(poses) - 1
    return [encode_action(command_between(poses[k], poses[k + 1]), 1.0 if k == n - 1 else 0.0) for k in range(n)]


def test_reward_terminated_truncated(env, depot_run):
    obs, info = env.reset(options={"item": 0})
    ep_info = env.unwrapped.episode
    steps = 0
    for a in _expert_actions(ep_info):           # the recorded trajectory, flown as commands
        obs, reward, terminated, truncated, info = env.step(a)
        steps += 1
        if terminated or truncated:
            break
    assert terminated and not truncated and steps == ep_info.expert_frames - 1
    assert info["metrics"]["end"] == "stop" and info["metrics"]["evidence_legible"] and reward == 1.0
    with pytest.raises(RuntimeError, match="after the episode ended"):
        env.step(np.zeros(7))
    # staying and stopping at the initial view: terminated, but the evidence is not legible there
    env.reset(options={"item": 0})
    _, reward, terminated, truncated, info = env.step([0, 0, 0, 0, 1, 0, 1])
    assert terminated and reward == 0.0 and info["metrics"]["end"] == "stop" and not info["metrics"]["evidence_legible"]
    # diving into the ground: terminated by the collision, nothing earned
    env.reset(options={"item": 1})
    for _ in range(200):
        _, reward, terminated, truncated, info = env.step([0, 0, -1.0, 0, 1, 0, 0])
        if terminated or truncated:
            break
    assert terminated and not truncated and info["metrics"]["end"] == "collision" and reward == 0.0
    # the step cap: truncated
    capped = gymnasium_env_with_cap(depot_run, 5)
    try:
        capped.reset(options={"item": 0})
        for k in range(5):
            _, reward, terminated, truncated, info = capped.step([0, 0, 0, 0, 1, 0, 0])
        assert truncated and not terminated and info["metrics"]["end"] == "step_cap" and info["step"] == 5
    finally:
        capped.close()


def test_made_by_module_and_id(depot_run):
    """A process that imports only gymnasium makes the environment by its module-qualified id."""
    code = ("import gymnasium, sys; e = gymnasium.make('train.eval.gym_env:fgeqa/FGEQA-v0', run=sys.argv[1], "
            "split='all'); "
            "o, i = e.reset(seed=0); print(type(e.unwrapped).__name__, o['fpv'].shape); e.close()")
    r = subprocess.run([sys.executable, "-c", code, str(depot_run)], cwd=ROOT, capture_output=True, text=True,
                       env=dict(os.environ, PYTHONPATH=""))
    assert r.returncode == 0, r.stderr
    assert r.stdout.startswith("FGEQAEnv ")
