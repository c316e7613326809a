"""A policy behind a websocket policy server: ``fgeqa eval RUN --policy NAME=ws://HOST:PORT``.

Each re-plan of the closed loop (``rollout.fly``) is one request, the observation of
``train.serving.protocol``; the reply's (H, 7) action chunk is decoded into commands and stop
scores and flown exactly as an in-process policy's chunk. A server whose metadata says
``"answers": true`` is asked for its answer about the terminal view in a second request;
otherwise the run's shared answerer answers. The API key, when the server wants one, comes from
``$FGEQA_POLICY_API_KEY`` (sent as openpi's client sends it: ``Authorization: Api-Key KEY``).

A reply with a NaN or infinite action is refused (naming the server and the step), never flown.
A server that answered and then went away (stopped, killed) ends the evaluation with "lost the
server after N of M flights", not with the "cannot connect" of a server that was never there.
"""
from __future__ import annotations

import os

from train.serving import protocol
from train.serving.client import PolicyClient, PolicyServerError, PolicyServerLost

from .errors import EvalError
from .rollout import EvalPolicy

API_KEY_ENV = "FGEQA_POLICY_API_KEY"


class RemotePolicyError(EvalError):
    pass


class RemotePolicy(EvalPolicy):
    needs_image = True

    def __init__(self, url: str, api_key: str | None = None, **client_options):
        self.url = url
        self.client = PolicyClient(url, api_key if api_key is not None else os.environ.get(API_KEY_ENV) or None,
                                   **client_options)
        meta = self.client.metadata
        self.answers = bool(meta.get("answers", False))
        self.name = str(meta.get("policy") or url)
        self.flights_started = 0
        self.flights_planned: int | None = None

    def plan_flights(self, flights: int) -> None:
        self.flights_planned = flights

    def reset(self, episode, question: str, seed: int = 0) -> None:
        self.flights_started += 1

    def _failed(self, e: PolicyServerError, during: str) -> RemotePolicyError:
        if isinstance(e, PolicyServerLost):
            done = max(0, self.flights_started - 1) if during == "flight" else self.flights_started
            of = f" of {self.flights_planned}" if self.flights_planned else ""
            return RemotePolicyError(f"--policy: lost the server {self.client.server} after {done}{of} flights "
                                     f"(during the {during} that followed): {e}")
        return RemotePolicyError(f"--policy: {e}")

    def act(self, observation: dict) -> dict:
        try:
            actions = self.client.act(observation)
        except PolicyServerError as e:
            raise self._failed(e, "flight") from None
        commands, stop = protocol.decode_chunk(actions)
        return {"actions": actions, "commands": commands, "stop": stop}

    def answer(self, rgb, question: str) -> str:
        try:
            return self.client.answer(rgb, question)
        except PolicyServerError as e:
            raise self._failed(e, "answer request") from None
