"""The project side of the LeRobot EnvHub environment: ``fgeqa/FGEQA-v0`` in LeRobot's conventions.

``LeRobotFGEQA`` wraps ``train.eval.gym_env.FGEQAEnv`` (made with ``answer=True``: the shared
answerer and the judge panel score each terminal view, as ``fgeqa eval`` does); it adds no
simulation of its own. What it changes is the interface:

    FGEQAEnv                 LeRobotFGEQA             what lerobot-eval feeds the policy
    fpv, initial (uint8)     pixels.fpv, .initial     observation.images.fpv, .initial
    state (6,) float64       agent_pos (6,) float32   observation.state
    prompt                   task_description, task   task
    action (7,) float64      action (7,) float32      the policy's action, unnormalised
    info["metrics"]          info["is_success"]       success: metrics["success_evidence"]

and the episodes: flight f of F = items x seeds is item ``f mod items`` flown as ``fgeqa eval``'s
seed ``f // items``; ``reset(seed=s)`` flies flight ``s mod F``, ``reset()`` the one after the last,
``options={"flight": f}`` flight f (``integrations/lerobot/env.py``, whose proxy runs this module
as ``python -m integrations.lerobot.worker`` in the project's Python and speaks to it over its
standard input and output).
"""
from __future__ import annotations

import json
import os
import sys
import traceback

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from integrations.lerobot.env import receive, send


class LeRobotFGEQA(gym.Env):
    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}

    def __init__(self, run, split: str = "test", seeds: int = 1, episodes: int = 0, qa: str = "first",
                 max_steps: int = 0, records: str | None = None):
        from train.eval.gym_env import FGEQAEnv
        if seeds < 1:
            raise ValueError(f"seeds: must be at least 1, got {seeds}")
        self.inner = FGEQAEnv(run, split=split, qa=qa, episodes=episodes, max_steps=max_steps,
                              render_mode="rgb_array", answer=True)
        inner = self.inner
        self.render_mode = "rgb_array"
        self.metadata = dict(self.metadata, render_fps=inner.fps)
        self.items, self.seeds = len(inner.items), seeds
        self.flights = self.items * seeds
        image = inner.observation_space["fpv"]
        self.observation_space = spaces.Dict({
            "pixels": spaces.Dict({"fpv": image, "initial": image}),
            "agent_pos": spaces.Box(-np.inf, np.inf, (6,), np.float32)})
        a = inner.action_space
        self.action_space = spaces.Box(a.low.astype(np.float32), a.high.astype(np.float32), dtype=np.float32)
        # lerobot-eval's rollout stops every environment at this many steps: the longest flight's cap
        self._max_episode_steps = max(max_steps or 3 * int(ep["frames"]) for ep, _ in inner.items)
        self.records = records
        self.flight, self.reset_seed = -1, None
        self.task_description = self.task = ""

    @staticmethod
    def _observation(o: dict) -> dict:
        return {"pixels": {"fpv": o["fpv"], "initial": o["initial"]}, "agent_pos": o["state"].astype(np.float32)}

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        options = options or {}
        if "flight" in options:
            f = int(options["flight"])
            if not 0 <= f < self.flights:
                raise ValueError(f"options['flight']: {f} is not in [0, {self.flights})")
        elif seed is not None:
            f = int(seed) % self.flights
        else:
            f = (self.flight + 1) % self.flights
        self.flight, self.reset_seed = f, seed
        obs, info = self.inner.reset(options={"item": f % self.items, "eval_seed": f // self.items})
        self.task_description = self.task = info["question"]
        return self._observation(obs), dict(info, flight=f, eval_seed=f // self.items, is_success=False)

    def step(self, action):
        obs, reward, terminated, truncated, info = self.inner.step(np.asarray(action, dtype=np.float64))
        info = dict(info, flight=self.flight, eval_seed=self.flight // self.items, is_success=False)
        if "metrics" in info:
            info["is_success"] = bool(info["metrics"]["success_evidence"])
            if self.records:
                self._record(info)
        return self._observation(obs), reward, terminated, truncated, info

    def _record(self, info: dict) -> None:
        qa = self.inner.qa
        rec = {"episode": info["episode"], "qa": qa["id"], "category": qa["category"], "question": qa["question"],
               "reference": qa["answer"], "seed": info["eval_seed"], "flight": info["flight"],
               # None: a reset without a seed (a vector env's autoreset: lerobot-eval does not count it)
               "reset_seed": self.reset_seed, **info["metrics"]}
        with open(self.records, "a") as f:            # one write a line: several workers may share the file
            f.write(json.dumps(rec) + "\n")

    def render(self):
        return self.inner.render()

    def close(self):
        self.inner.close()
        super().close()


def describe_space(space: spaces.Space) -> dict:
    """``space`` as plain values (``env.space_from`` builds it again)."""
    if isinstance(space, spaces.Dict):
        return {"type": "Dict", "spaces": {k: describe_space(v) for k, v in space.spaces.items()}}
    if isinstance(space, spaces.Box):
        return {"type": "Box", "low": space.low, "high": space.high, "shape": list(space.shape),
                "dtype": space.dtype.str}
    raise TypeError(f"no description for a {type(space).__name__} space")


def serve(inp, out) -> int:
    """Answer ``env.py``'s messages (init, reset, step, close) until the stream ends."""
    env = None
    try:
        while True:
            msg = receive(inp)
            if msg is None:
                return 0
            try:
                op = msg["op"]
                if op == "init":
                    env = LeRobotFGEQA(**msg["settings"])
                    reply = {"spec": {"observation_space": describe_space(env.observation_space),
                                      "action_space": describe_space(env.action_space),
                                      "fps": env.metadata["render_fps"], "max_episode_steps": env._max_episode_steps,
                                      "flights": env.flights, "items": env.items, "seeds": env.seeds}}
                elif op == "reset":
                    obs, info = env.reset(seed=msg["seed"], options=msg["options"])
                    reply = {"obs": obs, "info": info}
                elif op == "step":
                    obs, reward, terminated, truncated, info = env.step(msg["action"])
                    reply = {"obs": obs, "reward": reward, "terminated": terminated, "truncated": truncated,
                             "info": info}
                elif op == "close":
                    send(out, {})
                    return 0
                else:
                    raise RuntimeError(f"unknown message {op!r}")
            except Exception as e:       # the proxy raises it in lerobot's process
                reply = {"error": str(e) if isinstance(e, ValueError) else f"{type(e).__name__}: {e}",
                         "kind": "value" if isinstance(e, ValueError) else "runtime",
                         "traceback": traceback.format_exc()}
            send(out, reply)
    finally:
        if env is not None:
            env.close()


def main() -> int:
    # the protocol owns a copy of standard output; the simulator's own prints (pybullet writes to
    # file descriptor 1) go to standard error
    out = os.fdopen(os.dup(1), "wb")
    os.dup2(2, 1)
    sys.stdout = sys.stderr
    return serve(sys.stdin.buffer, out)


if __name__ == "__main__":
    sys.exit(main())
