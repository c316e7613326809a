"""FG-EQA as a LeRobot EnvHub environment (``integrations/lerobot/env.py``).

Without lerobot (always): ``env.py`` loaded the way lerobot's loader loads it (from a file path,
here through the offline hub cache's link), ``make_env``'s vector env checked (spaces, the keys
lerobot's ``preprocess_observation`` turns into the export's features, the task, ``is_success``),
and flown the way ``lerobot-eval``'s rollout flies it: each flight's ``is_success`` is the
evidence-SSR outcome ``fgeqa eval`` gives the same policy, item and seed.

With lerobot (``$FGEQA_LEROBOT_PYTHON``, a venv of its own): lerobot's own ``make_env`` loads it
offline, and ``lerobot-eval`` flies a ``lerobot-train`` ACT checkpoint over the smoke run's test
split with the success rate ``fgeqa eval`` gives the same checkpoint (served by
``train.serving.lerobot_server``), flight by flight."""
import collections
import importlib.util
import json
import math
import os
import subprocess
import sys
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
from conftest import LEROBOT_PYTHON, lerobot_missing

ROOT = Path(__file__).resolve().parents[1]
ENV_PY = ROOT / "integrations" / "lerobot" / "env.py"
HOVER_AND_STOP = np.array([0, 0, 0, 0, 1, 0, 1], np.float32)


def load_env_py(path: Path):
    """As ``lerobot.envs.utils._load_module_from_path`` does: a module from a file, not a package."""
    spec = importlib.util.spec_from_file_location("hub_env_fgeqa_FGEQA-v0", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="module")
def hub_env(tmp_path_factory):
    """``env.py`` as lerobot gets it offline: the hub cache's snapshot link (``hub_cache.py``)."""
    sys.path.insert(0, str(ENV_PY.parent))
    try:
        import hub_cache
    finally:
        sys.path.remove(str(ENV_PY.parent))
    cache = tmp_path_factory.mktemp("hub")
    link = hub_cache.fill(cache)
    assert link.is_symlink() and link.parent.parent.parent.name == "models--fgeqa--FGEQA-v0"
    assert (cache / "models--fgeqa--FGEQA-v0" / "refs" / "main").read_text() == link.parent.name
    return load_env_py(link)


class Replay:
    """An ``EvalPolicy`` that flies the recorded trajectory as commands for the episodes in ``full``
    and stops where it starts for the others (one chunk each)."""
    name = "replay"
    needs_image = False
    navigates = True
    blind = False
    answers = False

    def __init__(self, full: set):
        self.full = full

    def reset(self, episode, question, seed=0):
        from pipeline.geometry import Pose, command_between
        poses = [Pose.from_state(s) for s in episode.expert_states]
        if episode.id in self.full:
            commands = [command_between(poses[k], poses[k + 1]) for k in range(len(poses) - 1)]
            self.chunk = {"commands": np.array(commands),
                          "stop": np.r_[np.zeros(len(poses) - 2), 1.0]}
        else:
            self.chunk = {"commands": np.zeros((1, 5)), "stop": np.ones(1)}

    def act(self, observation):
        return self.chunk


def lerobot_rollouts(vec, n_episodes: int, start_seed: int, plan):
    """What ``lerobot-eval``'s ``eval_policy`` does with a vector env: batches of consecutive seeds,
    every environment stepped until all are done (a finished one is reset in the same step and
    its ``is_success`` read from ``info["final_info"]``). ``plan(info, i)``: environment i's actions
    for its flight. Returns {seed: (flight, is_success)}."""
    out = {}
    n = vec.num_envs
    for b in range(math.ceil(n_episodes / n)):
        seeds = [start_seed + b * n + i for i in range(n)]
        _, info = vec.reset(seed=seeds)
        queues = [collections.deque(plan(info, i)) for i in range(n)]
        done = np.zeros(n, bool)
        while not done.all():
            actions = np.stack([queues[i].popleft() if queues[i] else HOVER_AND_STOP for i in range(n)])
            _, _, terminated, truncated, info = vec.step(actions)
            if "final_info" in info:
                fi = info["final_info"]
                for i in np.flatnonzero(fi["_is_success"]):
                    if not done[i]:
                        out[seeds[i]] = (int(fi["flight"][i]), bool(fi["is_success"][i]))
            done |= terminated | truncated
    return {s: out[s] for s in sorted(out)[:n_episodes]}


def test_vector_env_in_lerobots_conventions(hub_env, depot_run, tmp_path, monkeypatch):
    from gymnasium import spaces

    from pipeline.export.lerobot import VIDEO_KEYS
    monkeypatch.setenv("FGEQA_PYTHON", sys.executable)
    records = tmp_path / "flights.jsonl"
    vec = hub_env.make_env(n_envs=2, use_async_envs=False,
                           cfg=SimpleNamespace(run=str(depot_run), split="all", seeds=2, records=str(records)))
    try:
        import gymnasium
        assert isinstance(vec, gymnasium.vector.SyncVectorEnv) and vec.num_envs == 2
        assert vec.autoreset_mode == gymnasium.vector.AutoresetMode.SAME_STEP
        obs_space, act_space = vec.single_observation_space, vec.single_action_space
        assert set(obs_space.spaces) == {"pixels", "agent_pos"}
        # lerobot's preprocess_observation: pixels.<cam> -> observation.images.<cam>, agent_pos -> observation.state
        assert {f"observation.images.{k}" for k in obs_space["pixels"].spaces} == set(VIDEO_KEYS)
        assert obs_space["agent_pos"].shape == (6,) and obs_space["agent_pos"].dtype == np.float32
        assert isinstance(act_space, spaces.Box) and act_space.shape == (7,) and act_space.dtype == np.float32
        assert vec.get_attr("flights") == (4, 4) and vec.get_attr("items") == (2, 2)
        obs, info = vec.reset(seed=[7, 8])                       # flights 7 mod 4 and 8 mod 4
        assert list(info["flight"]) == [3, 0] and list(info["eval_seed"]) == [1, 0]
        first = {"pixels": {k: v[0] for k, v in obs["pixels"].items()}, "agent_pos": obs["agent_pos"][0]}
        assert obs_space.contains(first) and first["pixels"]["fpv"].dtype == np.uint8
        tasks = vec.call("task_description")
        assert list(tasks) == list(info["question"]) == list(vec.call("task")) and all(tasks)
        assert np.array_equal(obs["pixels"]["fpv"], obs["pixels"]["initial"])
        cap = vec.call("_max_episode_steps")[0]
        assert cap == max(3 * e["frames"] for e in json.loads((depot_run / "manifest.json").read_text())["episodes"]
                          if e.get("qa"))
        assert vec.envs[0].render().shape == obs_space["pixels"]["fpv"].shape
    finally:
        vec.close()


def test_is_success_is_fgeqa_evals_evidence_outcome(hub_env, depot_run, tmp_path, monkeypatch):
    """A policy flown by ``evaluate`` and, as lerobot-eval flies it, through the vector env: the
    same evidence-SSR outcome for every (item, seed), and the same flights."""
    import gymnasium

    import train.eval.gym_env  # noqa: F401  (registers fgeqa/FGEQA-v0)
    from train.eval.evaluate import EvalConfig, evaluate
    from train.eval.metrics import evidence_success
    from train.serving.protocol import chunk_actions

    ref = gymnasium.make("fgeqa/FGEQA-v0", run=str(depot_run), split="all")
    items = ref.unwrapped.items
    policy = Replay(full={items[0][0]["id"]})
    m = evaluate(depot_run, [policy], EvalConfig(split="all", seeds=2, gif_episodes=0), progress=False).metrics
    recs = {(r["episode"], r["seed"]): r for r in m["policies"]["replay"]["episodes"]}
    assert {evidence_success(r) for r in recs.values()} == {True, False}     # both outcomes are tested

    def plan(info, i):
        ref.reset(options={"item": int(info["item"][i])})
        policy.reset(ref.unwrapped.episode, info["question"][i], int(info["flight_seed"][i]))
        return list(chunk_actions(policy.act({})).astype(np.float32))

    monkeypatch.setenv("FGEQA_PYTHON", sys.executable)
    records = tmp_path / "flights.jsonl"
    vec = hub_env.make_env(n_envs=2, use_async_envs=False,
                           cfg=SimpleNamespace(run=str(depot_run), split="all", seeds=2, records=str(records)))
    try:
        got = lerobot_rollouts(vec, n_episodes=4, start_seed=1000, plan=plan)      # lerobot-eval's default seed
    finally:
        vec.close()
        ref.close()
    assert sorted(f for f, _ in got.values()) == [0, 1, 2, 3]                 # each flight once
    for f, success in got.values():
        ep, _ = items[f % len(items)]
        assert success == evidence_success(recs[(ep["id"], f // len(items))]), f
    assert 100.0 * np.mean([s for _, s in got.values()]) == m["policies"]["replay"]["summary"]["ssr_evidence"]["mean"]
    flown = [json.loads(line) for line in records.read_text().splitlines()]
    assert {r["reset_seed"] for r in flown} >= set(got)
    flown = {(r["episode"], r["seed"]): r for r in flown if r["reset_seed"] is not None}   # not the autoresets
    assert flown.keys() == recs.keys()
    for key, r in flown.items():
        for k in ("end", "steps", "terminal_pose", "detected", "evidence_legible", "legible_parts", "answer",
                  "score", "correct"):
            assert r[k] == recs[key][k], (key, k)


def test_bad_settings_name_their_source(hub_env, depot_run, tmp_path, monkeypatch):
    for var in ("FGEQA_RUN", "FGEQA_SPLIT", "FGEQA_SEEDS"):
        monkeypatch.delenv(var, raising=False)
    with pytest.raises(ValueError, match="--env.run .*FGEQA_RUN"):
        hub_env.make_env(1)
    monkeypatch.setenv("FGEQA_RUN", str(tmp_path / "nowhere"))
    with pytest.raises(ValueError, match=r"^FGEQA_RUN: '.*nowhere' is not a run folder"):
        hub_env.make_env(1)
    monkeypatch.setenv("FGEQA_RUN", str(depot_run))
    monkeypatch.setenv("FGEQA_SPLIT", "tset")
    with pytest.raises(ValueError, match=r"^FGEQA_SPLIT: unknown split 'tset'; one of train, val, test, all"):
        hub_env.make_env(1)
    with pytest.raises(ValueError, match=r"^--env.split: unknown split 'nope'"):
        hub_env.make_env(1, cfg=SimpleNamespace(split="nope"))
    monkeypatch.setenv("FGEQA_SPLIT", "all")
    monkeypatch.setenv("FGEQA_SEEDS", "two")
    with pytest.raises(ValueError, match=r"^FGEQA_SEEDS: 'two' is not a whole number"):
        hub_env.make_env(1)
    monkeypatch.delenv("FGEQA_SEEDS")
    monkeypatch.setenv("FGEQA_PYTHON", str(tmp_path / "python"))
    with pytest.raises(ValueError, match=r"^FGEQA_PYTHON: .* is not an executable Python"):
        hub_env.make_env(1)
    # a split without items: the worker's message, raised in this process
    monkeypatch.setenv("FGEQA_PYTHON", sys.executable)
    empty = [s for s in ("train", "val", "test") if not any(
        e["split"] == s and e.get("qa") for e in json.loads((depot_run / "manifest.json").read_text())["episodes"])]
    if empty:
        with pytest.raises(ValueError, match=f"no episodes with QA in split '{empty[0]}'"):
            hub_env.make_env(1, cfg=SimpleNamespace(split=empty[0]))


# -- with lerobot ------------------------------------------------------------------------------------

needs_lerobot = pytest.mark.skipif(bool(lerobot_missing()), reason=lerobot_missing() or "lerobot present")


def _lerobot_env(tmp_path: Path) -> dict:
    """Offline: the hub cache filled in ``tmp_path``, the repository on the path (the plugin config)."""
    cache = tmp_path / "hub"
    r = subprocess.run([sys.executable, str(ENV_PY.parent / "hub_cache.py"), "--cache", str(cache)],
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    return dict(os.environ, HF_HUB_OFFLINE="1", HF_HUB_CACHE=str(cache), PYTHONPATH=str(ROOT), WANDB_MODE="disabled",
                PYTHONUNBUFFERED="1", FGEQA_PYTHON=sys.executable)


@needs_lerobot
def test_lerobots_own_loader(smoke_run, tmp_path):
    """lerobot's ``make_env`` (``--env.type=fgeqa``) downloads nothing and gives the export's keys."""
    code = """if 1:
        import sys
        from integrations.lerobot.config import FGEQAEnvConfig
        from lerobot.envs.factory import make_env
        from lerobot.envs.utils import add_envs_task, preprocess_observation
        from lerobot.policies.factory import make_policy
        envs = make_env(FGEQAEnvConfig(run=sys.argv[1], split="test"), n_envs=1, trust_remote_code=True)
        (suite, tasks), = envs.items()
        vec = tasks[0]
        obs, info = vec.reset(seed=[0])
        o = add_envs_task(vec, preprocess_observation(obs))
        print(sorted(o), tuple(o["observation.images.fpv"].shape), o["task"][0] == info["question"][0])
        vec.close()
    """
    r = subprocess.run([LEROBOT_PYTHON, "-c", code, str(smoke_run)], cwd=tmp_path, env=_lerobot_env(tmp_path),
                       capture_output=True, text=True, timeout=1800)
    assert r.returncode == 0, r.stdout + r.stderr
    assert r.stdout.split("\n")[-2].startswith(
        "['observation.images.fpv', 'observation.images.initial', 'observation.state', 'task'] (1, 3, ")
    assert r.stdout.rstrip().endswith("True")


@needs_lerobot
def test_lerobot_eval_success_is_fgeqa_evals_evidence_ssr(smoke_run, tmp_path):
    """``lerobot-eval`` on the smoke run's test split and ``fgeqa eval`` of the same ACT
    checkpoint (2 training steps, CPU): the same flights and the same evidence SSR."""
    env = _lerobot_env(tmp_path)
    bin_dir = Path(LEROBOT_PYTHON).parent
    export = tmp_path / "lerobot"
    r = subprocess.run([sys.executable, "-m", "pipeline.cli", "export", "lerobot", str(smoke_run), str(export)],
                       cwd=ROOT, capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    out = tmp_path / "act"
    r = subprocess.run([str(bin_dir / "lerobot-train"), "--dataset.repo_id=local/smoke", f"--dataset.root={export}",
                        "--policy.type=act", "--policy.device=cpu", "--policy.push_to_hub=false",
                        "--policy.pretrained_backbone_weights=null", "--policy.chunk_size=10",
                        "--policy.n_action_steps=10", "--steps=2", "--batch_size=2", "--save_freq=2", "--log_freq=1",
                        "--num_workers=0", "--wandb.enable=false", f"--output_dir={out}"],
                       cwd=tmp_path, env=env, capture_output=True, text=True, timeout=2400)
    assert r.returncode == 0, (r.stdout + r.stderr)[-4000:]
    pretrained = out / "checkpoints" / "last" / "pretrained_model"

    items = sum(1 for e in json.loads((smoke_run / "manifest.json").read_text())["episodes"]
                if e["split"] == "test" and e.get("qa"))
    records = tmp_path / "flights.jsonl"
    r = subprocess.run([str(bin_dir / "lerobot-eval"), "--env.discover_packages_path=integrations.lerobot.config",
                        "--env.type=fgeqa", f"--env.run={smoke_run}", "--env.split=test", f"--env.records={records}",
                        f"--policy.path={pretrained}", "--policy.device=cpu", "--eval.batch_size=1",
                        f"--eval.n_episodes={items}", "--trust_remote_code=true", f"--output_dir={tmp_path / 'le'}"],
                       cwd=tmp_path, env=env, capture_output=True, text=True, timeout=1800)
    assert r.returncode == 0, (r.stdout + r.stderr)[-4000:]
    info = json.loads((tmp_path / "le" / "eval_info.json").read_text())
    pc_success = info["overall"]["pc_success"]

    log = open(tmp_path / "serve.log", "w")
    server = subprocess.Popen([LEROBOT_PYTHON, "-m", "train.serving.lerobot_server", str(pretrained), "--port", "0"],
                              cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=log, text=True)
    try:
        line = server.stdout.readline()
        assert " on ws://" in line, (tmp_path / "serve.log").read_text()
        ev = tmp_path / "eval"
        r = subprocess.run([sys.executable, "-m", "pipeline.cli", "eval", str(smoke_run), "--policy",
                            f"act={line.split(' on ')[-1].strip()}", "--split", "test", "--seeds", "1", "--gif", "0",
                            "--out", str(ev), "--quiet"], cwd=ROOT, capture_output=True, text=True, timeout=1800)
        assert r.returncode == 0, r.stdout + r.stderr
    finally:
        server.terminate()
        server.wait(timeout=30)
        log.close()
    act = json.loads((ev / "metrics.json").read_text())["policies"]["act"]
    print(f"lerobot-eval pc_success {pc_success}; fgeqa eval evidence SSR {act['summary']['ssr_evidence']['mean']}")
    assert pc_success == pytest.approx(act["summary"]["ssr_evidence"]["mean"], abs=1e-6)
    flown = {(x["episode"], x["seed"]): x for x in map(json.loads, records.read_text().splitlines())
             if x["reset_seed"] is not None}
    evald = {(x["episode"], x["seed"]): x for x in act["episodes"]}
    assert flown.keys() == evald.keys() and len(flown) == items
    for key, x in flown.items():
        for k in ("end", "steps", "terminal_pose", "detected", "evidence_legible", "correct"):
            assert x[k] == evald[key][k], (key, k)
