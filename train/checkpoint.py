"""The checkpoint format, shared by training and inference.

A checkpoint folder holds ``config.json`` (format, stage, model config, LoRA layout, the
manifest's normalisation statistics), ``model.safetensors`` (EMA weights), ``tokenizer.json``
and, under ``checkpoints/step-N/`` of a training output, the live weights and optimiser state.
No pickle is ever loaded.
"""
from __future__ import annotations

from pathlib import Path

import torch
from safetensors.torch import load_file

from .config import Config
from .model import ScoutVLA

CKPT_FORMAT = "fgeqa-scoutvla/1"


class TrainError(Exception):
    """Bad input to the trainer or a checkpoint that cannot be read (names the file and field)."""


def read_checkpoint_meta(ckpt: Path) -> dict:
    from pipeline.files import read_format_json
    meta = read_format_json(Path(ckpt) / "config.json", CKPT_FORMAT, TrainError, "checkpoint config")
    model = meta.get("config", {}).get("model")
    if isinstance(model, dict):   # written before the field: the tanh form was the only one
        model.setdefault("mlp_activation", "gelu_tanh")
    return meta


def build_model(meta: dict) -> ScoutVLA:
    cfg = Config.from_dict(meta["config"])
    model = ScoutVLA(cfg.model)
    if meta.get("lora"):
        model.enable_lora(*meta["lora"])
    return model


def load_weights(model: torch.nn.Module, path: Path, strict: bool = True) -> list[str]:
    """Load safetensors weights into ``model``; every tensor must fit, and with ``strict`` every
    parameter must be given. Returns the names of parameters left as they were."""
    path = Path(path)
    if not path.is_file():
        raise TrainError(f"{path}: no such weights file")
    missing, unexpected = model.load_state_dict(load_file(str(path)), strict=False)
    if unexpected or (strict and missing):
        raise TrainError(f"{path}: weights do not fit the model (missing {missing[:3]}, unexpected {unexpected[:3]})")
    return missing
