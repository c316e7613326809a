"""``--env.type=fgeqa`` for ``lerobot-eval``, a lerobot plugin:
``--env.discover_packages_path=integrations.lerobot.config``.

lerobot 0.4.4 registers no plain hub environment type (``HubEnvConfig`` is a base class, and its
empty ``features`` would leave a policy loaded by ``make_policy`` without its action feature), so
this package registers one: an EnvHub config whose ``hub_path`` names the FG-EQA ``env.py``
(``fgeqa/FGEQA-v0``: the offline cache that ``integrations/lerobot/hub_cache.py`` fills) and
whose fields ``env.py``'s ``make_env`` reads (``--env.run``, ``--env.split``, ...; unset ones fall
back to the ``FGEQA_*`` environment variables). It imports lerobot: it runs in lerobot's Python
only, with the repository on ``PYTHONPATH``.
"""
from __future__ import annotations

from dataclasses import dataclass, field

from lerobot.configs.types import FeatureType, PolicyFeature
from lerobot.envs.configs import EnvConfig, HubEnvConfig

HUB_PATH = "fgeqa/FGEQA-v0"
ACTION_DIM = 7          # the export's action: dx, dy, dz, sin dyaw, cos dyaw, dgimbal_pitch, stop
STATE_DIM = 6           # observation.state: x, y, z, sin yaw, cos yaw, gimbal pitch


@EnvConfig.register_subclass("fgeqa")
@dataclass
class FGEQAEnvConfig(HubEnvConfig):
    hub_path: str | None = HUB_PATH
    fps: int = 10
    run: str | None = None           # FGEQA_RUN
    split: str | None = None         # FGEQA_SPLIT (test)
    seeds: int | None = None         # FGEQA_SEEDS (1)
    episodes: int | None = None      # FGEQA_EPISODES (0: all)
    qa: str | None = None            # FGEQA_QA (first)
    max_steps: int | None = None     # FGEQA_MAX_STEPS (0: three times the expert's frames)
    records: str | None = None       # FGEQA_RECORDS
    python: str | None = None        # FGEQA_PYTHON
    root: str | None = None          # FGEQA_ROOT
    features: dict[str, PolicyFeature] = field(default_factory=lambda: {
        "action": PolicyFeature(type=FeatureType.ACTION, shape=(ACTION_DIM,)),
        "agent_pos": PolicyFeature(type=FeatureType.STATE, shape=(STATE_DIM,))})
    features_map: dict[str, str] = field(default_factory=lambda: {
        "action": "action", "agent_pos": "observation.state"})
