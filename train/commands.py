"""``fgeqa train`` (and, from the evaluation module when present, ``fgeqa eval``)."""
from __future__ import annotations

import argparse

TRAIN_HELP = """\
Train the compact ScoutVLA on a run's manifest, one stage per call.

  stage 1: everything trainable, flow-matching loss only; with --init (e.g. a simulation
           checkpoint on a real run, the paper's sim-to-real step) the action expert only
  stage 2: base frozen, 3 action batches (action expert only, knowledge insulation) for every
           language batch (rank-16 LoRA + LMAdapter at 2.5x lr, next-token loss on the short answer)

A config may state a whole stage-1 schedule as phases: (train/configs/reference.yaml): each phase
trains from the one before as --init does, into OUT/phases/<k>-<name>/; OUT gets the last one's.

Example:
  fgeqa train runs/default/manifest.json --stage 1 --config train/configs/reference.yaml --out runs/train-stage1
  fgeqa train runs/default/manifest.json --stage 2 --init runs/train-stage1 --out runs/train-stage2

OUT gets model.safetensors (EMA weights), config.json, tokenizer.json, loss.csv, loss.png and
checkpoints/step-N/ (with live weights and optimiser state for --resume). Under torchrun
(WORLD_SIZE set) the global batch is split across ranks (gloo on CPU, nccl on CUDA).
"""


def register(subparsers) -> None:
    p = subparsers.add_parser("train", help="train the compact ScoutVLA (stage 1 or 2) on a manifest",
                              description=TRAIN_HELP, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("manifest", help="run folder or its manifest.json")
    p.add_argument("--stage", type=int, choices=(1, 2), required=True)
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--init", help="checkpoint folder to start from (required for stage 2; with stage 1 it "
                   "fine-tunes the action expert only)")
    p.add_argument("--steps", type=int, help="optimiser steps (default: train.steps of the config; not with phases:)")
    p.add_argument("--device", default="cpu", help="cpu, cuda or cuda:N")
    p.add_argument("--config", help="YAML overriding config fields by section (model:, data:, train:)")
    p.add_argument("--resume", action="store_true", help="continue from OUT's latest checkpoint")
    p.add_argument("--no-lora", action="store_true", help="stage 2 ablation: language steps update the full backbone")
    p.add_argument("--no-ki", action="store_true", help="stage 2 ablation: no stop-gradient; action steps "
                   "also update the language parameters")
    p.add_argument("--no-lmadapter", action="store_true", help="ablation: language head without the LMAdapter")
    p.add_argument("--batch-size", type=int, help="global batch size")
    p.add_argument("--threads", type=int, help="torch CPU threads (default: train.threads, 0 = one per core)")
    p.add_argument("--seed", type=int, help="random seed")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=run_train)

    # --- evaluation: the eval helper's module adds `fgeqa eval` here when it exists ---------
    try:
        from train.eval.commands import register as register_eval
    except ModuleNotFoundError as e:
        if not (e.name or "").startswith("train.eval"):
            raise
    else:
        register_eval(subparsers)


def run_train(args) -> int:
    from pipeline.errors import UserError
    from .config import Config, load_config_file

    try:
        cfg = Config.from_dict(load_config_file(args.config), args.config) if args.config else Config()
    except ValueError as e:
        raise UserError(str(e)) from None
    if cfg.phases and args.steps is not None:
        raise UserError(f"--steps: {args.config} states each phase's steps (phases:); change them there")
    if cfg.phases and args.stage != 1:
        raise UserError(f"--stage: {args.config} states a stage-1 schedule (phases:); stage 2 takes a config without phases")
    changes = {"stage": args.stage}
    for field, value in (("steps", args.steps), ("batch_size", args.batch_size), ("threads", args.threads),
                         ("seed", args.seed)):
        if value is not None:
            if field != "seed" and value < (0 if field == "threads" else 1):
                raise UserError(f"--{field.replace('_', '-')}: must be positive, got {value}")
            changes[field] = value
    if args.no_lora:
        changes["lora"] = False
    if args.no_ki:
        changes["knowledge_insulation"] = False
    cfg = cfg.replace(train=changes)
    if args.no_lmadapter:
        cfg = cfg.replace(model={"lm_adapter": False})
    if args.stage == 2 and not args.init and not args.resume:
        raise UserError("--init: stage 2 needs a stage-1 checkpoint folder")
    if args.device.startswith("cuda"):
        import torch
        if not torch.cuda.is_available():
            raise UserError(f"--device: {args.device} requested but CUDA is not available")

    from .checkpoint import TrainError
    from .trainer import train
    try:
        last = train(args.manifest, args.out, cfg, init=args.init, resume=args.resume, device=args.device,
                     progress=not args.quiet)
    except TrainError as e:
        raise UserError(str(e)) from None
    import os
    if os.environ.get("RANK", "0") == "0":
        print(f"fgeqa train: stage {args.stage} done; last checkpoint {last}")
    return 0
