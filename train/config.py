"""Typed configs for the compact ScoutVLA trainer (frozen dataclasses, openpi style).

Every size is a field, so the same code runs the CPU-sized default and larger models; a YAML file
given with ``--config`` overrides fields by section (``model:``, ``data:``, ``train:``, ``infer:``)
and may state a whole stage-1 schedule as ``phases:`` (:class:`Phase`).
"""
from __future__ import annotations

import dataclasses
import re
from dataclasses import dataclass, field
from pathlib import Path


# model.mlp_activation -> torch's GELU ``approximate`` argument
MLP_ACTIVATIONS = {"gelu": "none", "gelu_tanh": "tanh"}


@dataclass(frozen=True)
class ModelConfig:
    # Vision: one small ViT patchifies every image slot.
    image_size: int = 96
    patch_size: int = 16
    vit_width: int = 128
    vit_depth: int = 2
    vit_heads: int = 4
    image_slots: int = 3            # current view, initial view, zero-filled slot (as the paper)
    # Multimodal backbone (the PaliGemma stand-in).
    width: int = 160
    depth: int = 4
    heads: int = 4
    head_dim: int = 32              # shared by both experts: they attend jointly
    mlp_dim: int = 480
    # The gated MLPs' activation: "gelu" (exact, as the ViT's; its CPU kernels take about half the
    # tanh form's time) or "gelu_tanh" (pi0's), which checkpoints from before this field used.
    mlp_activation: str = "gelu"
    vocab_size: int = 512
    # Action expert: own weights, narrower, same depth/heads/head_dim as the backbone.
    expert_width: int = 96
    expert_mlp_dim: int = 288
    action_horizon: int = 10
    action_dim: int = 7
    state_dim: int = 6
    # Language head: final norm -> LMAdapter (residual MLP) -> tied embedding.
    lm_adapter: bool = True
    lm_adapter_dim: int = 320
    max_question_tokens: int = 24
    max_answer_tokens: int = 12

    def __post_init__(self):
        if self.mlp_activation not in MLP_ACTIVATIONS:
            raise ValueError(f"model.mlp_activation must be one of {sorted(MLP_ACTIVATIONS)}, "
                             f"not {self.mlp_activation!r}")

    @property
    def patches_per_image(self) -> int:
        return (self.image_size // self.patch_size) ** 2


STATE_FRAMES = ("world", "start", "target")


@dataclass(frozen=True)
class DataConfig:
    normalization: str = "mean_std"   # "mean_std" (pi0) or "quantile" (q01/q99 -> [-1, 1], pi0.5)
    state_frame: str = "world"        # "world"; "start": relative to the episode's start pose;
                                      # "target": relative to the target's pose (privileged: the
                                      # policy is told where the target is and how it is turned)
    val_split: str = "val"
    perturbed: bool = True            # action samples include the perturbed (recovery) episodes
    target_share: float = 1.0         # train on this share of the train split's targets (the
                                      # learning curve's sizes), chosen by train.data.target_subset
    detour_repeat: int = 1            # action samples of a flight that is not the direct path (an
                                      # arc, the long way round, the lift path) are drawn this many
                                      # times an epoch: the route choices are the rare flights

    def __post_init__(self):
        if not 0 < self.target_share <= 1:
            raise ValueError(f"field 'target_share' must be in (0, 1], got {self.target_share}")
        if self.detour_repeat < 1:
            raise ValueError(f"field 'detour_repeat' must be at least 1, got {self.detour_repeat}")
        if self.state_frame not in STATE_FRAMES:
            raise ValueError(f"field 'state_frame' must be one of {', '.join(STATE_FRAMES)}, got {self.state_frame!r}")


# DataConfig fields that say what a model's inputs and outputs mean: a model trained on from a
# checkpoint (``--init``) keeps the checkpoint's; the other fields choose the samples drawn.
DATA_ENCODING = ("normalization", "state_frame")


@dataclass(frozen=True)
class TrainConfig:
    stage: int = 1
    steps: int = 0                   # 0 = the stage's default below
    stage1_steps: int = 1200         # ~2.4 epochs of a 16k-frame train split at batch 32
    stage2_steps: int = 3000         # 750 language steps: fewer leave the answer head babbling
    batch_size: int = 32
    lr: float = 1e-3                 # peak; language-step semantic params use this in stage 2
    stage2_lr: float = 5e-4
    lm_adapter_lr_mult: float = 2.5
    warmup_steps: int = 50
    weight_decay: float = 1e-4
    betas: tuple = (0.9, 0.95)
    eps: float = 1e-8
    clip_norm: float = 1.0
    ema_decay: float = 0.99
    action_per_language: int = 3    # stage 2: 3 action batches then 1 language batch
    flow_samples: int = 1            # (t, noise) draws per sample on action steps, sharing its prefix
    lora: bool = True
    lora_rank: int = 16
    lora_alpha: float = 16.0
    knowledge_insulation: bool = True
    init_trains: str = "action"      # stage 1 from --init: "action" (the action expert alone, as
                                     # sim-to-real fine-tuning does) or "all" (train on, everything)
    seed: int = 0
    save_every: int = 100
    keep_checkpoints: int = 2
    log_every: int = 1
    threads: int = 0                 # torch intra-op threads (0 = one per core); batches are
                                     # gathered from the frame cache in the same process

    def __post_init__(self):
        if self.init_trains not in ("action", "all"):
            raise ValueError(f"field 'init_trains' must be 'action' or 'all', got {self.init_trains!r}")


@dataclass(frozen=True)
class InferConfig:
    """How the closed loop uses the model (stored with the checkpoint; ``fgeqa eval`` may override
    a field per policy: ``--policy NAME=CKPT@execute=5``)."""
    execute: int = 10                # commands of each chunk flown before re-planning (1..horizon)
    ensemble: float = 0.0            # > 0: re-plan every step and average the overlapping chunks'
                                     # commands for it, older ones weighted exp(-ensemble * age)
    flow_steps: int = 10             # Euler steps of the flow from noise to actions
    stop_threshold: float = 0.85     # the policy stops once its stop score exceeds this
    noise_scale: float = 0.0         # the flow's starting noise is scaled by this: 0 flies the chunk
                                     # the flow carries the noise's mean to, the same every time
                                     # (README: more evidence, fewer collisions than 1, from noise)

    def __post_init__(self):
        if self.execute < 1 or self.flow_steps < 1 or self.ensemble < 0 or self.noise_scale < 0:
            raise ValueError("fields 'execute' and 'flow_steps' must be at least 1, 'ensemble' and "
                             "'noise_scale' not negative")


# What a phase of a schedule may set: its length and rates, and which samples it draws. The
# architecture, the data encoding and the run's own fields (seed, batch, threads, stage 2's) are
# the recipe's, the same in every phase.
PHASE_FIELDS = {"train": ("steps", "lr", "warmup_steps", "weight_decay", "ema_decay", "init_trains",
                          "flow_samples", "save_every", "keep_checkpoints"),
                "data": ("perturbed", "target_share", "detour_repeat")}


@dataclass(frozen=True)
class Phase:
    """One phase of a stage-1 schedule (``phases:``, a list of ``{name: N, steps: S, ...}`` with
    any of ``PHASE_FIELDS`` on top of the recipe's ``train:`` and ``data:``). The first trains
    from nothing (or ``--init``); each next one from the one before, exactly as ``--init`` does:
    that checkpoint's EMA weights, tokenizer, statistics and data encoding; fresh AdamW moments,
    EMA and step count, so its own warm-up and cosine decay. ``train`` and ``data`` are the whole
    sections the phase trains with."""
    name: str
    train: TrainConfig
    data: DataConfig

    def to_dict(self) -> dict:
        return {"name": self.name, **{k: getattr(self.train, k) for k in PHASE_FIELDS["train"]},
                **{k: getattr(self.data, k) for k in PHASE_FIELDS["data"]}}


@dataclass(frozen=True)
class Config:
    model: ModelConfig = field(default_factory=ModelConfig)
    data: DataConfig = field(default_factory=DataConfig)
    train: TrainConfig = field(default_factory=TrainConfig)
    infer: InferConfig = field(default_factory=InferConfig)
    phases: tuple[Phase, ...] = ()

    def to_dict(self) -> dict:
        d = {name: dataclasses.asdict(getattr(self, name)) for name in SECTIONS}
        if self.phases:
            d["phases"] = [p.to_dict() for p in self.phases]
        return d

    @staticmethod
    def from_dict(d: dict, where: str = "config") -> "Config":
        parts = {}
        for name, cls in SECTIONS.items():
            parts[name] = _build(cls, d.get(name) or {}, f"{where}: {name}")
        unknown = set(d) - set(SECTIONS) - {"phases"}
        if unknown:
            raise ValueError(f"{where}: unknown section(s) {sorted(unknown)}")
        cfg = Config(**parts)
        if "phases" in d:
            cfg = dataclasses.replace(cfg, phases=_phases(cfg, d["phases"], f"{where}: phases"))
        return cfg

    def replace(self, **sections) -> "Config":
        """These fields changed, in every phase too (``train={"seed": 1}`` reseeds the whole schedule)."""
        out = self
        for name, changes in sections.items():
            out = dataclasses.replace(out, **{name: dataclasses.replace(getattr(out, name), **changes)})
            if name in ("train", "data") and out.phases:
                out = dataclasses.replace(out, phases=tuple(
                    dataclasses.replace(p, **{name: dataclasses.replace(getattr(p, name), **changes)})
                    for p in out.phases))
        return out

    def phase_config(self, i: int) -> "Config":
        """The config phase ``i`` trains with: a plain one-phase config."""
        p = self.phases[i]
        return dataclasses.replace(self, train=p.train, data=p.data, phases=())


SECTIONS = {"model": ModelConfig, "data": DataConfig, "train": TrainConfig, "infer": InferConfig}


def _phases(cfg: Config, items, where: str) -> tuple[Phase, ...]:
    if not isinstance(items, list) or not items:
        raise ValueError(f"{where}: must be a list of phases, each {{name: ..., steps: ..., ...}}")
    section_of = {k: sec for sec, keys in PHASE_FIELDS.items() for k in keys}
    phases = []
    for i, item in enumerate(items, 1):
        at = f"{where}[{i}]"
        if not isinstance(item, dict):
            raise ValueError(f"{at}: must be a mapping of fields, got {item!r}")
        name = item.get("name")
        if not isinstance(name, str) or not re.fullmatch(r"[A-Za-z0-9][A-Za-z0-9_.-]*", name):
            raise ValueError(f"{at}: field 'name' must be a name of letters, digits, '-', '_' or '.', got {name!r}")
        if name in (p.name for p in phases):
            raise ValueError(f"{at}: field 'name': a phase before is named {name!r} too")
        at = f"{where}[{i}] ({name})"
        if "steps" not in item:
            raise ValueError(f"{at}: field 'steps' is missing (each phase states its length)")
        values = {"train": {}, "data": {}}
        for k, v in item.items():
            if k == "name":
                continue
            if k not in section_of:
                raise ValueError(f"{at}: field '{k}' is not one a phase sets (those are "
                                 f"{', '.join(k for keys in PHASE_FIELDS.values() for k in keys)}; "
                                 f"the rest is the recipe's, under train: or data:)")
            values[section_of[k]][k] = v
        typed = {sec: {k: getattr(_build(SECTIONS[sec], vals, at), k) for k in vals} for sec, vals in values.items()}
        if typed["train"]["steps"] < 1:
            raise ValueError(f"{at}: field 'steps' must be at least 1, got {typed['train']['steps']}")
        try:
            phases.append(Phase(name, dataclasses.replace(cfg.train, **typed["train"]),
                                dataclasses.replace(cfg.data, **typed["data"])))
        except ValueError as e:
            raise ValueError(f"{at}: {e}") from None
    return tuple(phases)


def _build(cls, values: dict, where: str):
    names = {f.name: f for f in dataclasses.fields(cls)}
    for k, v in values.items():
        if k not in names:
            raise ValueError(f"{where}: unknown field '{k}'")
    kw = {}
    for k, v in values.items():
        default = getattr(cls(), k)
        if isinstance(default, tuple):
            v = tuple(v)
        elif isinstance(default, bool):
            if not isinstance(v, bool):
                raise ValueError(f"{where}: field '{k}' must be true or false, got {v!r}")
        elif isinstance(default, (int, float)) and not isinstance(v, (int, float)):
            raise ValueError(f"{where}: field '{k}' must be a number, got {v!r}")
        elif isinstance(default, int) and isinstance(v, float) and not v.is_integer():
            raise ValueError(f"{where}: field '{k}' must be an integer, got {v!r}")
        kw[k] = type(default)(v) if isinstance(default, (int, float)) and not isinstance(default, bool) else v
    try:
        return cls(**kw)
    except ValueError as e:
        raise ValueError(f"{where}: {e}") from None


def load_config_file(path: str | Path) -> dict:
    """A config YAML (``extends: other.yaml`` begins from another: ``pipeline.spec.read_layered_yaml``)."""
    from pipeline.spec import read_layered_yaml
    return read_layered_yaml(Path(path), ValueError, "config")


def tiny_config(**train) -> Config:
    """A seconds-scale model for tests and smoke checks (same code, small sizes)."""
    return Config(model=ModelConfig(image_size=32, patch_size=8, vit_width=32, vit_depth=1, vit_heads=2,
                                    width=48, depth=2, heads=2, head_dim=16, mlp_dim=96, vocab_size=300,
                                    expert_width=32, expert_mlp_dim=64, lm_adapter_dim=64),
                  train=TrainConfig(**{"steps": 40, "batch_size": 8, "warmup_steps": 5, "save_every": 10,
                                       "threads": 1, **train}),
                  infer=InferConfig(noise_scale=1.0))   # from noise, so that tests see each seed reach the flow
