"""Closed-loop evaluation: policies fly the test episodes in the simulator; the paper's metrics.

``fgeqa eval RUN --policy ...`` (``train.eval.commands``). The pieces, named after the paper:

- ``rollout``: the receding-horizon loop and ``EvalPolicy``, the plug-in base class;
- ``baselines``: random, stay, expert, blind, checkpoints, and ``--policy`` parsing;
- ``evaluate``: items x policies x seeds, terminal views, the shared answerer and the judges;
- ``metrics``: TDR, DT, ATL, QAS, QAC, SSR (mean +- std over seeds), collisions, categories;
- ``report``: metrics.json, Tables 1 and 3 in Markdown, trajectory plots, a rollout GIF;
- ``remote``: a policy behind a websocket policy server (``--policy NAME=ws://HOST:PORT``);
- ``gym_env``: the closed loop as a Gymnasium environment, ``fgeqa/FGEQA-v0``.
"""
from .rollout import EpisodeInfo, EvalPolicy, Rollout

__all__ = ["EvalPolicy", "EpisodeInfo", "Rollout"]
