"""A Gymnasium environment over a run's split: ``gymnasium.make("fgeqa/FGEQA-v0", run=RUN, split=...)``.

Importing this module registers ``fgeqa/FGEQA-v0`` (Gymnasium 1.x loads no plugins by itself):
``import train.eval.gym_env`` first, or name the module in the id, which makes Gymnasium import it:
``gymnasium.make("train.eval.gym_env:fgeqa/FGEQA-v0", run=..., split=...)``.
It is the evaluation's closed loop (``rollout.Flight``), stepped by the caller: the same limits,
collision check, stop rule and step cap as ``fgeqa eval``, the same episodes (``evaluate.select_items``:
each episode of the split with its first kept QA, or every QA with ``qa="all"``) and the same
terminal-view measure (``evaluate.flight_record``).

- ``reset(seed=None, options=None)``: ``options={"item": i}`` picks the i-th item of the split (in
  ``fgeqa eval``'s order), else one is drawn with the env's RNG (seeded by ``seed``);
  ``options["eval_seed"] = k`` seeds the flight as ``fgeqa eval``'s seed k (default 0). The
  observation is the episode's initial one.
- Observation (a ``Dict``): ``fpv`` and ``initial`` ((H, W, 3) uint8 at the dataset's size, the
  current view through the training frames' JPEG round trip, and the episode's first frame),
  ``state`` and ``initial_state`` ((6,) float64 s_t and s_0), ``prompt`` (the question) — the keys
  of the policy protocol (``train.serving.protocol``).
- Action: one step in the dataset's action encoding, (7,) float64 ``[dx, dy, dz, sin dyaw, cos
  dyaw, dgimbal_pitch, stop]`` (decoded with ``pipeline.geometry.decode_action``); the command is
  flown within the spec's UAV limits (translation scaled to the speed limit, yaw and gimbal rates
  and the gimbal range clipped), so the ``Box`` bounds are the per-step limits and anything
  beyond them is clipped, not refused.
- Reward: 1.0 on the step that ends the episode with a stop (stop > 0.85) whose terminal view
  makes the question's evidence legible by the pixel rule (``evidence_legible``); 0.0 otherwise.
  A collision or the step cap earns nothing.
- ``terminated``: the episode ended by a stop or a collision; ``truncated``: by the step cap
  (``max_steps``; 0, the default, is ``fgeqa eval``'s: three times the expert's frame count).
- ``info``: ``item``, ``episode``, ``qa``, ``question``, ``step`` and ``flight_seed``; at the end also
  ``metrics``, the flight's record as ``fgeqa eval``'s metrics.json writes it (end, collided,
  steps, path length, terminal pose, detected, distance, visible fraction, legible parts,
  evidence_legible). ``env.unwrapped.episode`` is the item's ``EpisodeInfo`` (what an
  ``EvalPolicy.reset`` takes; it holds the expert's trajectory, which a fair policy never reads).
- ``answer=True``: at the end the run's shared answerer (``spec.annotators.answerer``) answers the
  question from the terminal view and its judge panel scores the answer, as ``fgeqa eval`` does for
  a policy without an answer head; ``info["metrics"]`` then also holds ``answer``, ``score``,
  ``correct``, ``scored``, ``success`` (detected and correct: SSR's term) and
  ``success_evidence`` (detected, evidence legible and correct: evidence SSR's,
  ``metrics.evidence_success``). The LeRobot environment (``integrations/lerobot``) reports
  ``success_evidence`` as ``is_success``.

``fly_through(env, policy, item, seed)`` flies an ``EvalPolicy`` through the environment (its
chunks in the action encoding, ``train.serving.protocol.chunk_actions``), re-planning after each chunk as the
evaluation does; the tests check it gives ``fgeqa eval``'s numbers.
"""
from __future__ import annotations

import string

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from pipeline.geometry import decode_action
from train.serving.protocol import chunk_actions

from .evaluate import EvalConfig, _target_index, collided_with, episode_info, flight_record, flight_seed, select_items, terminal_view
from .rollout import Flight, chunk_seed

ENV_ID = "fgeqa/FGEQA-v0"

PROMPT_CHARS = 512
REWARD = "1.0 at a stop whose terminal view makes the question's evidence legible by the pixel rule, else 0.0"


class FGEQAEnv(gym.Env):
    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}

    def __init__(self, run, split: str = "test", qa: str = "first", episodes: int = 0, max_steps: int = 0,
                 render_mode: str | None = None, answer: bool = False):
        from pipeline.manifest import load_manifest
        from pipeline.spec import spec_from_manifest

        from .errors import EvalError
        self.cfg = EvalConfig(split=split, seeds=1, max_steps=max_steps, episodes=episodes, qa=qa)
        self.manifest = load_manifest(run)
        self.run_spec = spec_from_manifest(self.manifest)
        self.items = select_items(self.manifest, self.cfg)
        if not self.items:
            raise EvalError(f"{run}: no episodes with QA in split {split!r}")
        self.camera = self.run_spec.camera.camera()
        self.fps = float(self.manifest.get("fps", self.run_spec.output.fps))
        self.render_mode = render_mode
        h, w = self.camera.height, self.camera.width
        image = spaces.Box(0, 255, (h, w, 3), np.uint8)
        state = spaces.Box(-np.inf, np.inf, (6,), np.float64)
        self.observation_space = spaces.Dict({"fpv": image, "initial": image, "state": state, "initial_state": state,
                                              "prompt": spaces.Text(PROMPT_CHARS, charset=self._charset())})
        uav = self.run_spec.uav
        s = uav.max_speed_mps / self.fps
        yaw, g = np.radians(uav.max_yaw_rate_dps) / self.fps, np.radians(uav.max_gimbal_rate_dps) / self.fps
        self.action_space = spaces.Box(np.array([-s, -s, -s, -np.sin(yaw), np.cos(yaw), -g, 0.0]),
                                       np.array([s, s, s, np.sin(yaw), 1.0, g, 1.0]), dtype=np.float64)
        self._plans = {p.id: p for p in self.run_spec.scene_plans()}
        self._world = self._scene_id = self._scene = None
        self._readers: dict = {}
        self.flight: Flight | None = None
        self._answerer = self._panel = None
        if answer:
            import annotators
            from pathlib import Path
            cache = Path(self.manifest["_root"]) / "cache" / "vlm.sqlite"
            self._answerer = annotators.build("answerer", self.run_spec.annotators.answerer, cache)
            self._panel = annotators.build_panel(self.run_spec.annotators.judges, cache)

    def _charset(self) -> str:
        chars = set(string.printable)
        for _, qa in self.items:
            chars.update(qa["question"])
        return "".join(sorted(chars))

    # -- the episode ------------------------------------------------------------------------------

    def _open(self, ep: dict):
        from pipeline.manifest import resolve
        from pipeline.shards import ShardReader
        from pipeline.world import build_scene, open_world

        from .errors import EvalError
        if ep["scene"] != self._scene_id:
            self._close_world()
            plan = self._plans.get(ep["scene"])
            if plan is None:
                raise EvalError(f"manifest.json: scene {ep['scene']!r} is not in the run's spec")
            self._scene = build_scene(plan, self.run_spec)
            self._ctx = open_world(self._scene, self.run_spec)
            self._world, self._scene_id = self._ctx.__enter__(), ep["scene"]
        k = _target_index(ep)
        if k >= len(self._scene.targets):
            raise EvalError(f"manifest.json: episode {ep['id']}: target {ep['target']!r} not in the scene")
        if ep["shard"] not in self._readers:
            self._readers[ep["shard"]] = ShardReader(resolve(self.manifest, ep["shard"]))
        return self._scene.targets[k], self._readers[ep["shard"]].episode(ep["id"])

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        options = options or {}
        i = int(options["item"]) if "item" in options else int(self.np_random.integers(len(self.items)))
        if not 0 <= i < len(self.items):
            raise ValueError(f"options['item']: {i} is not in [0, {len(self.items)})")
        ep, qa = self.items[i]
        self.target, episode = self._open(ep)
        self.episode = episode_info(ep, episode, self._scene, self.target, self.camera, self.run_spec, self.fps)
        self.item, self.qa, self.eval_seed = i, qa, int(options.get("eval_seed", 0))
        fseed = flight_seed(self.eval_seed, ep, qa)
        max_steps = self.cfg.max_steps or 3 * self.episode.expert_frames
        self.flight = Flight(self.episode, qa["question"], self._world, episode.rgb(0), fseed, max_steps)
        self._base_info = {"item": i, "episode": ep["id"], "qa": qa["id"], "question": qa["question"],
                           "flight_seed": fseed}
        return self._observation(), dict(self._base_info, step=0)

    def _observation(self) -> dict:
        o = self.flight.observation(image=True)
        self._view = o["rgb"]
        # fresh arrays each call: a caller may keep and modify what it was given
        return {"fpv": np.array(o["rgb"]), "initial": np.array(o["initial_rgb"]), "state": np.array(o["state"]),
                "initial_state": np.array(o["initial_state"]), "prompt": o["question"][:PROMPT_CHARS]}

    def step(self, action):
        if self.flight is None:
            raise RuntimeError("step() before reset()")
        if self.flight.done:
            raise RuntimeError("step() after the episode ended: call reset()")
        command, stop = decode_action(np.asarray(action, dtype=np.float64).reshape(7))
        done = self.flight.step(command, stop)
        info = dict(self._base_info, step=self.flight.rollout.steps)
        reward, terminated, truncated = 0.0, False, False
        if done:
            ro = self.flight.rollout
            _, rgb, ev = terminal_view(self._world, ro.terminal, self.camera, self.target.id)
            info["metrics"] = flight_record(ro, ev, self.qa, self.episode,
                                            collided_with(self._world, self._scene, ro, self.target))
            if self._answerer is not None:
                info["metrics"].update(self._judge(rgb, ev, info["metrics"]))
            terminated, truncated = ro.end in ("stop", "collision"), ro.end == "step_cap"
            reward = 1.0 if ro.end == "stop" and info["metrics"]["evidence_legible"] else 0.0
        return self._observation(), reward, terminated, truncated, info

    def _judge(self, rgb, ev, record: dict) -> dict:
        """The shared answerer's answer from the terminal view, scored by the judge panel."""
        from annotators.base import View

        from .metrics import evidence_success
        q = self.qa["question"]
        view = View(rgb=rgb, pose=self.flight.rollout.terminal, camera=self.camera, target=self.target,
                    evidence=ev, view_id=f"{self.episode.id}/gym/seed{self.eval_seed}")
        answer = self._answerer.answer([(view, q)])[0]
        ps = self._panel.score([(q, self.qa["answer"], answer)])[0]
        out = {"answer": answer, "score": round(float(ps.value), 4), "correct": bool(ps.correct),
               "scored": ps.scored}
        out["success"] = bool(record["detected"] and out["correct"])
        out["success_evidence"] = evidence_success(dict(record, **out))
        return out

    def render(self):
        return None if self.flight is None else self._view

    # -- closing ----------------------------------------------------------------------------------

    def _close_world(self) -> None:
        if self._world is not None:
            self._ctx.__exit__(None, None, None)
            self._world = self._scene_id = self._scene = None

    def close(self) -> None:
        self._close_world()
        for r in self._readers.values():
            r.close()
        self._readers.clear()
        for a in (self._answerer, self._panel):
            if a is not None:
                a.close()
        self._answerer = self._panel = None
        super().close()


def fly_through(env: gym.Env, policy, item: int, seed: int = 0) -> dict:
    """Fly ``EvalPolicy`` ``policy`` (one that returns commands, not poses) on item ``item`` through
    ``env`` as ``fgeqa eval``'s seed ``seed`` flies it; the flight's record (``info["metrics"]``)."""
    obs, info = env.reset(options={"item": item, "eval_seed": seed})
    policy.reset(env.unwrapped.episode, info["question"], info["flight_seed"])
    chunks = 0
    while True:
        chunk = policy.act({"rgb": obs["fpv"], "initial_rgb": obs["initial"], "state": obs["state"],
                            "initial_state": obs["initial_state"], "question": info["question"],
                            "step": info["step"], "seed": chunk_seed(info["flight_seed"], chunks)})
        chunks += 1
        actions = chunk_actions(chunk)
        if not len(actions):
            raise ValueError(f"{policy.name}: an empty chunk; a step of the environment needs an action")
        for a in actions:
            obs, _, terminated, truncated, info = env.step(a)
            if terminated or truncated:
                return info["metrics"]


def register() -> None:
    if ENV_ID not in gym.registry:
        gym.register(id=ENV_ID, entry_point=FGEQAEnv)


register()
