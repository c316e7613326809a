"""``fgeqa/FGEQA-v0`` registered with Gymnasium, without importing the environment itself.

The package's ``gymnasium.envs`` entry point calls ``register`` when Gymnasium is imported, so
``gymnasium.make("fgeqa/FGEQA-v0", run=..., split=...)`` works in any process where the toolkit
is installed; importing ``train.eval.gym_env`` registers it too.
"""
from __future__ import annotations

ENV_ID = "fgeqa/FGEQA-v0"


def register() -> None:
    from gymnasium.envs.registration import register as gym_register
    from gymnasium.envs.registration import registry
    if ENV_ID not in registry:
        gym_register(id=ENV_ID, entry_point="train.eval.gym_env:FGEQAEnv")
