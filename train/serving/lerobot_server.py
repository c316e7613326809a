"""A ``lerobot-train`` checkpoint behind the policy server: a separate entry point that imports lerobot.

Run it with a Python that has lerobot (lerobot 0.4 pins torch < 2.11, so a venv of its own), the
repository on its path::

    PYTHONPATH=. $FGEQA_LEROBOT_PYTHON -m train.serving.lerobot_server \\
        outputs/act/checkpoints/last/pretrained_model --port 8001

It loads the policy with its own saved pre- and post-processors (``policy_preprocessor.json`` and
``policy_postprocessor.json`` beside the weights: normalisation with the dataset's statistics,
batching, device) and maps the export's feature names (``pipeline.export.lerobot``) onto the
protocol's observation and action:

    protocol      LeRobot feature (fgeqa export lerobot)
    fpv           observation.images.fpv      (3, H, W) float in [0, 1] (lerobot's own
    initial       observation.images.initial   conversion, prepare_observation_for_inference)
    state         observation.state           (6,) float32
    prompt        task                        (the episode's question)
    actions       action                      (chunk, 7), the same encoding, unnormalised

Features the checkpoint was not trained on (a policy trained without the initial view, say) are
not sent to it. Each request asks the policy for its whole action chunk
(``predict_action_chunk``) and replies with it; the evaluation re-plans after the chunk, as it
does for the compact model. ``initial_state`` and ``seed`` have no LeRobot feature: torch's RNG
is seeded from ``seed`` before each chunk (ACT draws nothing at inference; diffusion policies
do). LeRobot policies have no answer head: the evaluation's shared answerer answers.

Only this module imports lerobot; it needs websockets and msgpack beside it, and from the
project only ``train.serving.protocol`` and ``train.serving.server`` (numpy, msgpack, websockets).
A dependency this Python lacks is named in one line at start-up (exit 2), before anything binds
or prints "serving".
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from .server import NEEDS, PolicyServer, Served, missing_dependency, serve_until_interrupted, setup_logging

FEATURES = {"fpv": "observation.images.fpv", "initial": "observation.images.initial", "state": "observation.state"}
OBSERVATION_KEYS = {"fpv": "rgb", "initial": "initial_rgb", "state": "state"}   # protocol -> read_observation's
ROBOT_TYPE = "fgeqa_uav"        # the export's robot_type (pipeline.export.lerobot.ExportConfig)
LEROBOT_NEEDS = NEEDS + ("torch", "lerobot", "lerobot.policies.factory", "lerobot.policies.utils")


class LeRobotServed(Served):
    answers = False

    def __init__(self, pretrained: str | Path, device: str = "cpu"):
        import torch
        from lerobot.configs.policies import PreTrainedConfig
        from lerobot.policies.factory import get_policy_class, make_pre_post_processors

        self.torch = torch
        path = str(pretrained)
        cfg = PreTrainedConfig.from_pretrained(path)
        cfg.device = device
        self.policy = get_policy_class(cfg.type).from_pretrained(path, config=cfg).to(device).eval()
        self.pre, self.post = make_pre_post_processors(
            policy_cfg=cfg, pretrained_path=path, preprocessor_overrides={"device_processor": {"device": device}})
        self.device = device
        self.inputs = {k: f for k, f in FEATURES.items() if f in cfg.input_features}
        missing = [f for f in cfg.input_features if f not in FEATURES.values()]
        if missing:
            raise ValueError(f"{path}: input feature(s) {missing} are not in an fgeqa export "
                             f"(it has {', '.join(FEATURES.values())})")
        where = Path(path).resolve()            # OUT/checkpoints/STEP/pretrained_model: named after OUT
        self.name = f"{cfg.type}:{where.parents[2].name if where.parent.parent.name == 'checkpoints' else where.parent.name}"
        self.horizon = int(getattr(cfg, "chunk_size", 0) or getattr(cfg, "horizon", 0) or 0) or None

    def reset(self, observation: dict) -> None:
        self.policy.reset()

    def act(self, observation: dict) -> np.ndarray:
        from lerobot.policies.utils import prepare_observation_for_inference
        torch = self.torch
        arrays = {feature: np.asarray(observation[OBSERVATION_KEYS[key]], np.float32 if key == "state" else np.uint8)
                  for key, feature in self.inputs.items()}
        # lerobot's own conversion: images (H, W, 3) uint8 -> (1, 3, H, W) float in [0, 1], a batch of one
        batch = prepare_observation_for_inference(arrays, torch.device(self.device), task=observation["question"],
                                                  robot_type=ROBOT_TYPE)
        torch.manual_seed(observation["seed"])
        with torch.inference_mode():
            chunk = self.post(self.policy.predict_action_chunk(self.pre(batch)))
        return chunk[0].detach().to("cpu", torch.float64).numpy()


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m train.serving.lerobot_server",
                                description="Serve a lerobot-train checkpoint (its pretrained_model/ folder) over "
                                            "openpi's websocket policy protocol, FG-EQA's keys (train/serving/protocol.py).")
    p.add_argument("pretrained", help="a lerobot-train checkpoint's pretrained_model/ folder")
    p.add_argument("--host", default="127.0.0.1", help="address to bind (default 127.0.0.1: loopback only)")
    p.add_argument("--port", type=int, default=8000, help="port (default 8000; 0 picks a free one)")
    p.add_argument("--api-key-env", metavar="VAR", help="require the API key held in environment variable VAR")
    p.add_argument("--device", default="cpu", help="torch device (default cpu)")
    p.add_argument("--quiet", action="store_true", help="log only warnings, not each request")
    args = p.parse_args(argv)
    import os
    missing = missing_dependency(LEROBOT_NEEDS)
    if missing:
        print(f"error: {missing}", file=sys.stderr)
        return 2
    setup_logging(args.quiet)
    key = os.environ.get(args.api_key_env) if args.api_key_env else None
    if args.api_key_env and not key:
        print(f"error: --api-key-env: environment variable {args.api_key_env} is not set or empty", file=sys.stderr)
        return 2
    if not (Path(args.pretrained) / "config.json").is_file():
        print(f"error: {args.pretrained}: no config.json (expected a lerobot-train pretrained_model/ folder)",
              file=sys.stderr)
        return 2
    try:
        served = LeRobotServed(args.pretrained, args.device)
    except (ValueError, ImportError) as e:
        print(f"error: {args.pretrained}: {e}" if isinstance(e, ImportError) else f"error: {e}", file=sys.stderr)
        return 2
    try:
        server = PolicyServer(served, args.host, args.port, api_key=key)
    except OSError as e:
        print(f"error: --host/--port: cannot listen on {args.host}:{args.port} ({e.strerror or e})", file=sys.stderr)
        return 2
    return serve_until_interrupted(server, served.name)


if __name__ == "__main__":
    sys.exit(main())
