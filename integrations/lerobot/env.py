"""FG-EQA as a LeRobot EnvHub environment: ``make_env(n_envs, use_async_envs, cfg=None)`` for ``lerobot-eval``.

lerobot 0.4's EnvHub loads this file (``lerobot.envs.utils._load_module_from_path``) and calls
``make_env``, which returns a ``gym.vector.VectorEnv`` over a run's split. Each of its environments
is ``train.eval.gym_env``'s ``fgeqa/FGEQA-v0`` (the evaluation's own closed loop), in LeRobot's
conventions (``integrations/lerobot/worker.py``):

- observation ``{"pixels": {"fpv", "initial"}, "agent_pos"}``: lerobot's ``preprocess_observation``
  turns them into ``observation.images.fpv``, ``observation.images.initial`` and
  ``observation.state``, the features of ``fgeqa export lerobot``, so a checkpoint trained on an
  export needs no rename map;
- action: a (7,) float32 ``Box``, one step in the export's action encoding;
- ``info["is_success"]``: the flight's evidence-SSR outcome (target detected, the question's
  evidence legible in the terminal view, and the run's shared answerer right about it, by its
  judge panel), so ``lerobot-eval``'s ``pc_success`` is ``fgeqa eval``'s evidence SSR;
- ``task_description`` and ``task``: the question.

The *flights* are every item of the split (``fgeqa eval``'s items) for each of ``seeds`` seeds,
seed by seed: F = items x seeds. ``reset(seed=s)`` flies flight ``s mod F`` (``lerobot-eval``
seeds its episodes with consecutive seeds, so ``--eval.n_episodes=F`` flies each once, whatever
``--seed`` and ``--eval.batch_size``); ``reset()`` without a seed flies the one after the last;
``options={"flight": f}`` picks one.

Settings, from ``cfg`` (``--env.type=fgeqa``'s fields, ``integrations/lerobot/config``) where set,
else from environment variables:

    run        FGEQA_RUN        the run folder (required)
    split      FGEQA_SPLIT      train | val | test | all (default test)
    seeds      FGEQA_SEEDS      seeds per item (default 1)
    episodes   FGEQA_EPISODES   the first N episodes of the split (default 0: all)
    qa         FGEQA_QA         first | all: an episode's first kept QA, or each (default first)
    max_steps  FGEQA_MAX_STEPS  step cap (default 0: three times the expert's frames)
    records    FGEQA_RECORDS    a JSONL file: each finished flight's record is appended to it
    python     FGEQA_PYTHON     the project's Python (default: the repository's .venv/bin/python)
    root       FGEQA_ROOT       the repository (default: the one this file lies in)

How it finds the project: the simulation runs in the project's own Python, in a worker process
per environment (``python -m integrations.lerobot.worker``, the repository on its path), and this
file speaks to it over a pipe. A lerobot venv pins torch < 2.11 and lacks the project's
dependencies; this file needs only the standard library, numpy and gymnasium, which lerobot has.
The repository is the one this file lies in (symbolic links followed: the offline hub cache links
to it, ``integrations/lerobot/hub_cache.py``), or ``FGEQA_ROOT``.
"""
from __future__ import annotations

import functools
import json
import os
import pickle
import struct
import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
from gymnasium import spaces

SPLITS = ("train", "val", "test", "all")
# (name, environment variable, type, default)
SETTINGS = (("run", "FGEQA_RUN", str, None), ("split", "FGEQA_SPLIT", str, "test"),
            ("seeds", "FGEQA_SEEDS", int, 1), ("episodes", "FGEQA_EPISODES", int, 0),
            ("qa", "FGEQA_QA", str, "first"), ("max_steps", "FGEQA_MAX_STEPS", int, 0),
            ("records", "FGEQA_RECORDS", str, None))
WORKER = "integrations.lerobot.worker"


# -- the wire: length-prefixed pickles of plain Python values (arrays as dtype, shape, bytes), so
# -- the two interpreters need not share a numpy version --------------------------------------------

def pack(x):
    if isinstance(x, np.ndarray):
        return {"__ndarray__": (x.dtype.str, x.shape, np.ascontiguousarray(x).tobytes())}
    if isinstance(x, np.generic):
        return x.item()
    if isinstance(x, dict):
        return {k: pack(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [pack(v) for v in x]
    return x


def unpack(x):
    if isinstance(x, dict):
        if "__ndarray__" in x:
            dtype, shape, data = x["__ndarray__"]
            return np.frombuffer(data, dtype=np.dtype(dtype)).reshape(shape).copy()
        return {k: unpack(v) for k, v in x.items()}
    if isinstance(x, list):
        return [unpack(v) for v in x]
    return x


def send(stream, message: dict) -> None:
    data = pickle.dumps(pack(message), protocol=4)
    stream.write(struct.pack("!Q", len(data)) + data)
    stream.flush()


def receive(stream) -> dict | None:
    """The next message, or None at the end of the stream."""
    head = stream.read(8)
    if len(head) < 8:
        return None
    n = struct.unpack("!Q", head)[0]
    data = stream.read(n)
    if len(data) < n:
        return None
    return unpack(pickle.loads(data))


def space_from(d: dict) -> spaces.Space:
    """A Gymnasium space from the worker's description of it (``worker.describe_space``)."""
    if d["type"] == "Dict":
        return spaces.Dict({k: space_from(v) for k, v in d["spaces"].items()})
    if d["type"] == "Box":
        return spaces.Box(np.asarray(d["low"]), np.asarray(d["high"]), tuple(d["shape"]), np.dtype(d["dtype"]))
    raise ValueError(f"FG-EQA worker: a space of type {d['type']!r} this env.py does not know")


# -- settings --------------------------------------------------------------------------------------

def settings(cfg=None, environ=None) -> dict:
    """The run, split, seeds, ... from ``cfg``'s attributes where they are set, else from the
    environment; a bad value raises ``ValueError`` naming the field or variable it came from."""
    environ = os.environ if environ is None else environ
    out, source = {}, {}
    for name, var, kind, default in SETTINGS:
        value = getattr(cfg, name, None) if cfg is not None else None
        where = f"--env.{name}"
        if value is None and environ.get(var, "") != "":
            value, where = environ[var], var
        if value is None:
            value, where = default, f"{var} (default)"
        if value is not None and kind is int:
            try:
                value = int(value)
            except (TypeError, ValueError):
                raise ValueError(f"{where}: {value!r} is not a whole number") from None
        out[name], source[name] = value, where
    if out["run"] is None:
        raise ValueError("FG-EQA: no run folder: set --env.run (lerobot-eval --env.type=fgeqa) or the "
                         "environment variable FGEQA_RUN to a folder written by `fgeqa run`")
    run = Path(out["run"]).expanduser().resolve()
    if not (run / "manifest.json").is_file():
        raise ValueError(f"{source['run']}: {out['run']!r} is not a run folder (no manifest.json in {run})")
    out["run"] = str(run)
    if out["split"] not in SPLITS:
        raise ValueError(f"{source['split']}: unknown split {out['split']!r}; one of {', '.join(SPLITS)}")
    if out["qa"] not in ("first", "all"):
        raise ValueError(f"{source['qa']}: {out['qa']!r} is not 'first' or 'all'")
    if out["seeds"] < 1:
        raise ValueError(f"{source['seeds']}: must be at least 1, got {out['seeds']}")
    for name in ("episodes", "max_steps"):
        if out[name] < 0:
            raise ValueError(f"{source[name]}: must not be negative, got {out[name]}")
    if out["records"] is not None:
        out["records"] = str(Path(out["records"]).expanduser().resolve())
    return out


def project_root(cfg=None, environ=None) -> Path:
    environ = os.environ if environ is None else environ
    given = getattr(cfg, "root", None) or environ.get("FGEQA_ROOT") or ""
    root = Path(given).expanduser().resolve() if given else Path(__file__).resolve().parents[2]
    if not (root / "train" / "eval" / "gym_env.py").is_file():
        where = "FGEQA_ROOT" if given else f"{Path(__file__).resolve()}"
        raise ValueError(f"{where}: {root} is not the FG-EQA repository (no train/eval/gym_env.py); set FGEQA_ROOT "
                         "to the repository's folder")
    return root


def project_python(root: Path, cfg=None, environ=None) -> str:
    environ = os.environ if environ is None else environ
    given = getattr(cfg, "python", None) or environ.get("FGEQA_PYTHON") or ""
    python = given or str(root / ".venv" / "bin" / "python")
    if not os.access(python, os.X_OK):
        where = "FGEQA_PYTHON" if given else f"{root}/.venv"
        raise ValueError(f"{where}: {python} is not an executable Python; set FGEQA_PYTHON to the Python that "
                         "runs the FG-EQA project (its venv's bin/python)")
    return python


# -- one environment: a proxy of its worker ----------------------------------------------------------

class FGEQAHubEnv(gym.Env):
    """One FG-EQA environment in LeRobot's conventions; the simulation runs in a worker process of
    the project's Python (``integrations/lerobot/worker.py``), this object forwards to it."""

    def __init__(self, run_settings: dict, python: str, root: str):
        self.render_mode = "rgb_array"
        path = [p for p in (str(root), os.environ.get("PYTHONPATH", "")) if p]
        env = dict(os.environ, PYTHONPATH=os.pathsep.join(path))
        self._python = python
        self._proc = subprocess.Popen([python, "-m", WORKER], stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                      env=env)
        try:
            spec = self._call({"op": "init", "settings": run_settings})["spec"]
        except BaseException:
            self.close()
            raise
        self.observation_space = space_from(spec["observation_space"])
        self.action_space = space_from(spec["action_space"])
        self.metadata = {"render_modes": ["rgb_array"], "render_fps": spec["fps"]}
        self._max_episode_steps = int(spec["max_episode_steps"])   # what lerobot-eval's rollout caps at
        self.flights, self.items, self.seeds = int(spec["flights"]), int(spec["items"]), int(spec["seeds"])
        self.task_description = self.task = ""
        self._frame = None

    def _call(self, message: dict) -> dict:
        if self._proc is None:
            raise RuntimeError("FG-EQA environment: used after close()")
        try:
            send(self._proc.stdin, message)
            reply = receive(self._proc.stdout)
        except BrokenPipeError:
            reply = None
        if reply is None:
            code = self._proc.wait()
            self._proc = None
            raise RuntimeError(f"FG-EQA worker ({self._python} -m {WORKER}) exited with code {code}; its messages "
                               "are above, on standard error")
        if "error" in reply:
            if reply["kind"] == "value":
                raise ValueError(reply["error"])
            raise RuntimeError(f"FG-EQA worker: {reply['error']}\n{reply['traceback']}")
        return reply

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        r = self._call({"op": "reset", "seed": seed, "options": options})
        self._frame = r["obs"]["pixels"]["fpv"]
        self.task_description = self.task = r["info"]["question"]
        return r["obs"], r["info"]

    def step(self, action):
        r = self._call({"op": "step", "action": np.asarray(action, dtype=np.float32)})
        self._frame = r["obs"]["pixels"]["fpv"]
        return r["obs"], float(r["reward"]), bool(r["terminated"]), bool(r["truncated"]), r["info"]

    def render(self):
        return self._frame

    def close(self):
        proc, self._proc = self._proc, None
        if proc is not None:
            try:
                send(proc.stdin, {"op": "close"})
                receive(proc.stdout)
                proc.stdin.close()
                proc.wait(timeout=30)
            except (BrokenPipeError, OSError, subprocess.TimeoutExpired):
                proc.kill()
                proc.wait()
            finally:
                proc.stdout.close()

    def __del__(self):
        if getattr(self, "_proc", None) is not None:
            self._proc.kill()


def make_env(n_envs: int = 1, use_async_envs: bool = False, cfg=None) -> gym.vector.VectorEnv:
    """``n_envs`` FG-EQA environments (settings from ``cfg`` or the environment, see the module
    docstring) in a vector env that resets a finished one in the same step, which is where
    ``lerobot-eval`` reads ``info["final_info"]["is_success"]``."""
    if n_envs < 1:
        raise ValueError(f"n_envs: must be at least 1, got {n_envs}")
    run_settings = settings(cfg)
    root = project_root(cfg)
    python = project_python(root, cfg)
    make_one = functools.partial(FGEQAHubEnv, run_settings, python, str(root))
    cls = gym.vector.AsyncVectorEnv if use_async_envs else gym.vector.SyncVectorEnv
    vec = cls([make_one] * n_envs, autoreset_mode=gym.vector.AutoresetMode.SAME_STEP)
    flights, items, seeds = (vec.get_attr(k)[0] for k in ("flights", "items", "seeds"))
    print(f"FG-EQA: {run_settings['run']}, split {run_settings['split']}: {items} items x {seeds} seed(s) = "
          f"{flights} flights; --eval.n_episodes={flights} flies each once (seed s flies flight s mod {flights})",
          file=sys.stderr)
    return vec


if __name__ == "__main__":       # a quick look: python integrations/lerobot/env.py (settings from FGEQA_*)
    v = make_env(1)
    o, i = v.reset(seed=0)
    print(json.dumps({k: (list(x.shape) if hasattr(x, "shape") else x) for k, x in
                      {"fpv": o["pixels"]["fpv"], "initial": o["pixels"]["initial"], "agent_pos": o["agent_pos"],
                       "task": v.call("task_description")[0]}.items()}))
    v.close()
