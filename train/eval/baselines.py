"""The baselines of the evaluation, the checkpoint policy, and ``--policy`` parsing.

- ``random``: a random flight. Each chunk flies one command drawn uniformly inside the UAV limits
  (a random direction at a random speed up to the maximum, random yaw and gimbal rates), held for
  the chunk so the flight goes somewhere rather than jittering in place; each step stops with
  probability 1/50 (a mean flight of 5 s). Seeded per (seed, episode).
- ``stay``: never moves; answered from the initial view (the paper's "Initial" passive QA, here
  also scored on navigation, since its terminal pose is the initial one).
- ``expert``: replays the episode's recorded states (the generated trajectory): the upper bound.
- ``blind``: passive QA without an image, from the shared answerer (a VLM answers from language
  priors; the offline oracle says "unknown").
  Navigation metrics are not applicable (the paper's "--").
- a checkpoint folder of ``fgeqa train``: ``train.policy.Policy`` acts on the current view; a
  stage-2 checkpoint with its LMAdapter answers with its own language head. ``CKPT@execute=5``
  (fields of ``train.config.InferConfig``, ``@``-separated) changes how it is flown.
- ``module.path:ClassName``: any ``EvalPolicy`` subclass (constructed without arguments).
- ``ws://HOST:PORT``: a policy server speaking openpi's websocket protocol (``train.eval.remote``).

A ``--policy`` value may carry a label: ``pi0-small=runs/train-stage2``.
"""
from __future__ import annotations

import importlib
import math
from pathlib import Path

import numpy as np

from pipeline.geometry import Pose

from .rollout import CHUNK, EpisodeInfo, EvalPolicy

RANDOM_STOP_PROB = 1.0 / 50.0


class RandomPolicy(EvalPolicy):
    name = "random"
    needs_image = False

    def reset(self, episode: EpisodeInfo, question: str, seed: int = 0) -> None:
        self.rng = np.random.default_rng(seed)
        uav, fps = episode.uav, episode.fps
        self.step_m = uav.max_speed_mps / fps
        self.yaw = math.radians(uav.max_yaw_rate_dps) / fps
        self.gimbal = math.radians(uav.max_gimbal_rate_dps) / fps

    def act(self, observation: dict) -> dict:
        r = self.rng
        d = r.normal(size=3)
        d /= max(float(np.linalg.norm(d)), 1e-9)
        u = np.concatenate([d * r.uniform(0, self.step_m), [r.uniform(-self.yaw, self.yaw),
                                                            r.uniform(-self.gimbal, self.gimbal)]])
        stop = (r.random(CHUNK) < RANDOM_STOP_PROB).astype(np.float64)
        return {"commands": np.tile(u, (CHUNK, 1)), "stop": stop}


class StayPolicy(EvalPolicy):
    name = "stay"
    needs_image = False

    def act(self, observation: dict) -> dict:
        return {"commands": np.zeros((0, 5)), "stop": np.zeros(0)}


class BlindPolicy(StayPolicy):
    name = "blind"
    navigates = False
    blind = True


class ExpertPolicy(EvalPolicy):
    name = "expert"
    needs_image = False

    def reset(self, episode: EpisodeInfo, question: str, seed: int = 0) -> None:
        self.poses = [Pose.from_state(s) for s in episode.expert_states]

    def act(self, observation: dict) -> dict:
        k = observation["step"]
        nxt = self.poses[k + 1: k + 1 + CHUNK]
        stop = np.zeros(len(nxt))
        if k + 1 + CHUNK >= len(self.poses) and len(nxt):
            stop[-1] = 1.0
        return {"poses": nxt, "stop": stop}


class CheckpointPolicy(EvalPolicy):
    """A trained ScoutVLA checkpoint through ``train.policy.Policy``, flown as its ``infer``
    config says (``train.config.InferConfig``; ``overrides`` replace fields of it): the first
    ``execute`` commands of each chunk, or, with ``ensemble`` > 0, a re-plan every step whose
    command averages what the chunks still covering that step predicted for it."""

    def __init__(self, path: str | Path, device: str = "cpu", overrides: dict | None = None):
        import dataclasses
        from train.policy import Policy
        self.path = Path(path)
        self.policy = Policy.load(self.path, device=device)
        meta = self.policy.meta
        self.stage = int(meta.get("stage", 1))
        # Stage 1 trains no answers; a stage-2 model without its LMAdapter gives no calibrated ones.
        self.answers = self.stage == 2 and bool(self.policy.cfg.model.lm_adapter)
        self.name = self.path.name
        self.infer = dataclasses.replace(self.policy.cfg.infer, **(overrides or {}))

    def reset(self, episode: EpisodeInfo, question: str, seed: int = 0) -> None:
        self.initial_state = episode.start.state()
        self.target_state = getattr(episode, "target_state", None)
        self.chunks: list[tuple[int, np.ndarray, np.ndarray]] = []   # (step planned at, commands, stop)

    def act(self, observation: dict) -> dict:
        obs = {k: observation[k] for k in ("rgb", "initial_rgb", "state", "question")}
        obs["initial_state"] = observation.get("initial_state", self.initial_state)
        obs["target_state"] = observation.get("target_state", self.target_state)
        out = self.policy.act(obs, seed=observation["seed"], steps=self.infer.flow_steps,
                              noise_scale=self.infer.noise_scale)
        commands, stop = out["commands"], out["stop"]
        if self.infer.ensemble > 0:
            step = observation["step"]
            self.chunks = [c for c in self.chunks if step - c[0] < len(c[1])] + [(step, commands, stop)]
            w = np.array([math.exp(-self.infer.ensemble * (step - s)) for s, _, _ in self.chunks])
            commands = (np.stack([c[step - s] for s, c, _ in self.chunks]) * w[:, None]).sum(0, keepdims=True) / w.sum()
            stop = np.array([(np.array([p[step - s] for s, _, p in self.chunks]) * w).sum() / w.sum()])
        else:
            commands, stop = commands[: self.infer.execute], stop[: self.infer.execute]
        # the policy's own threshold, as a stop the loop cannot miss
        return {"commands": commands, "stop": (stop > self.infer.stop_threshold).astype(np.float64)}

    def answer(self, rgb: np.ndarray | None, question: str) -> str:
        return self.policy.answer(rgb, question)


def checkpoint_value(label: str, ckpt, overrides: dict | None = None) -> str:
    """The ``--policy`` value ``LABEL=CKPT@key=value...`` that ``infer_overrides`` reads back."""
    return f"{label}={ckpt}" + "".join(f"@{k}={v}" for k, v in (overrides or {}).items())


def infer_overrides(text: str, where: str) -> dict:
    """``key=value@key=value`` after a checkpoint's ``@``: fields of ``train.config.InferConfig``."""
    import dataclasses
    from train.config import InferConfig
    types = {f.name: type(getattr(InferConfig(), f.name)) for f in dataclasses.fields(InferConfig)}
    out = {}
    for part in filter(None, text.split("@")):
        key, _, value = part.partition("=")
        if key not in types or not value:
            raise PolicyLoadError(f"--policy {where!r}: '{part}' is not FIELD=VALUE with FIELD one of {', '.join(types)}")
        try:
            out[key] = types[key](value)
        except ValueError:
            raise PolicyLoadError(f"--policy {where!r}: {key} must be a {types[key].__name__}, got {value!r}") from None
    return out


BASELINES = {"random": RandomPolicy, "stay": StayPolicy, "expert": ExpertPolicy, "blind": BlindPolicy}


class PolicyLoadError(ValueError):
    pass


def policy_values(values: list[str]) -> list[str]:
    """The policies of repeated ``--policy`` options, each of which may be a comma list."""
    return [t.strip() for v in values for t in v.split(",") if t.strip()]


def split_policy(text: str) -> tuple[str, str]:
    """``[LABEL=]POLICY`` as (label, policy); the label is "" when none is given."""
    label, _, spec = text.partition("=") if "=" in text else ("", "", text)
    return label.strip(), spec.strip()


def load_policy(text: str, device: str = "cpu") -> EvalPolicy:
    """A policy from a ``--policy`` value: [LABEL=]random|stay|expert|blind|CKPT_DIR|module:Class|ws://HOST:PORT."""
    label, spec = split_policy(text)
    if not spec:
        raise PolicyLoadError(f"--policy {text!r}: empty policy")
    if spec in BASELINES:
        policy = BASELINES[spec]()
    elif Path(spec.partition("@")[0]).is_dir():
        from train.checkpoint import TrainError
        path, _, options = spec.partition("@")
        overrides = infer_overrides(options, text)
        try:
            policy = CheckpointPolicy(path, device, overrides)
        except (TrainError, ValueError) as e:
            raise PolicyLoadError(f"--policy {text!r}: {e}") from None
    elif spec.startswith(("ws://", "wss://")):
        from train.serving.client import PolicyServerError

        from .remote import RemotePolicy
        try:
            policy = RemotePolicy(spec)
        except PolicyServerError as e:
            raise PolicyLoadError(f"--policy {text!r}: {e}") from None
    elif ":" in spec:
        mod_name, _, cls_name = spec.partition(":")
        try:
            mod = importlib.import_module(mod_name)
        except ImportError as e:
            raise PolicyLoadError(f"--policy {text!r}: cannot import module {mod_name!r} ({e})") from None
        cls = getattr(mod, cls_name, None)
        if not (isinstance(cls, type) and issubclass(cls, EvalPolicy)):
            raise PolicyLoadError(f"--policy {text!r}: {mod_name}.{cls_name} is not an EvalPolicy subclass")
        policy = cls()
        if policy.name == EvalPolicy.name:
            policy.name = cls_name
    else:
        raise PolicyLoadError(f"--policy {text!r}: not a baseline ({', '.join(BASELINES)}), a checkpoint "
                              "folder, module.path:ClassName or ws://HOST:PORT")
    if label:
        policy.name = label
    policy.source = (text, device)      # how a worker process loads it again
    return policy
