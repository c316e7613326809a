"""The compact model (or any ``EvalPolicy``) behind the policy server: what ``fgeqa serve`` runs.

The server hands the policy the observation dict the closed loop builds in process
(``train.eval.rollout.Flight.observation``: rgb, initial_rgb, state, initial_state, question,
step, seed), so a checkpoint flown over the websocket gives the same chunks, bit for bit, as the
same checkpoint flown in process. What does not travel is the episode's ``EpisodeInfo`` (it holds
the expert's trajectory, which a fair policy never reads): ``reset`` gets ``None`` for it.
"""
from __future__ import annotations

import numpy as np

from .server import Served


class EvalPolicyServed(Served):
    def __init__(self, policy, horizon: int | None = None):
        self.policy = policy
        self.name, self.answers, self.horizon = policy.name, bool(policy.answers), horizon

    def reset(self, question: str, seed: int) -> None:
        self.policy.reset(None, question, seed)

    def act(self, observation: dict) -> np.ndarray:
        chunk = self.policy.act(observation)
        if "actions" in chunk:
            return np.asarray(chunk["actions"], np.float64)
        from pipeline.geometry import encode_action
        commands = np.asarray(chunk["commands"], np.float64).reshape(-1, 5)
        stop = np.asarray(chunk.get("stop", np.zeros(len(commands))), np.float64).reshape(-1)
        return np.stack([encode_action(c, s) for c, s in zip(commands, stop)]) if len(commands) else np.zeros((0, 7))

    def answer(self, rgb, question: str) -> str:
        return self.policy.answer(rgb, question)


def checkpoint_served(path, device: str = "cpu") -> EvalPolicyServed:
    """A ``fgeqa train`` output folder as ``fgeqa eval`` would fly it (``CheckpointPolicy``)."""
    from train.eval.baselines import CheckpointPolicy
    policy = CheckpointPolicy(path, device)
    return EvalPolicyServed(policy, horizon=policy.policy.cfg.model.action_horizon)
