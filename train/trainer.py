"""The two-stage training loop.

Stage 1: every parameter trainable, flow-matching loss only.
Stage 2: the base network frozen; a fixed schedule of ``action_per_language`` action batches then
one language batch. Each step kind has its own parameter set and its own AdamW, so a step can
only ever move its own parameters (no weight decay or stale moments touch the others):

=============  ==========================================  =====================================
step kind      updates                                     loss
=============  ==========================================  =====================================
action         action expert + its state/time/action        flow matching, reading the backbone's
               projections (+ the language set with         keys/values through ``detach()``
               ``--no-ki``: both objectives then share it)  (knowledge insulation; off with --no-ki)
language       backbone LoRA (the whole VLM with            next-token loss on the short answer
               ``--no-lora``) + LMAdapter at 2.5x the lr
=============  ==========================================  =====================================

Every random draw is keyed by (seed, step, rank): the data order (:class:`train.data.StepBatches`),
the question choice and the flow noise/time. So a resumed run needs only weights, EMA, optimiser
moments and the step, and reaches the same bytes as an uninterrupted run.

Checkpoints (``OUT/checkpoints/step-NNNNNN/``, written to a temporary folder and renamed):
``model.safetensors`` (the EMA weights, what :class:`train.policy.Policy` loads), ``config.json``,
``tokenizer.json``, ``live.safetensors`` (the live weights), ``optimizer.safetensors`` and
``trainer_state.json``. The last one is also copied to ``OUT/``.
"""
from __future__ import annotations

import csv
import json
import math
import os
import shutil
import time
from dataclasses import dataclass
from pathlib import Path

import torch
from safetensors.torch import load_file, save_file

from pipeline.files import read_format_json
from pipeline.manifest import load_manifest
from pipeline.spec import derive_seed

from .checkpoint import CKPT_FORMAT, TrainError, load_weights, read_checkpoint_meta
from .config import DATA_ENCODING, Config
from .data import (ActionDataset, FrameCache, LanguageDataset, StepBatches, action_inputs, attach_target_states,
                   detour_repeats, language_inputs, load_episodes, load_vqa, state_stats, target_subset)
from .lora import is_lora_param
from .model import ScoutVLA, is_action_param, is_adapter_param
from .tokenizer import TextTokenizer, manifest_texts, train_tokenizer

# ---- schedule -------------------------------------------------------------------------------
def lr_at(step: int, peak: float, warmup: int, total: int) -> float:
    """Linear warm-up then cosine decay to a tenth of the peak."""
    if step < warmup:
        return peak * (step + 1) / warmup
    prog = min(1.0, (step - warmup) / max(1, total - warmup))
    return peak * (0.1 + 0.9 * 0.5 * (1 + math.cos(math.pi * prog)))


def step_kind(stage: int, step: int, ratio: int) -> str:
    if stage == 1:
        return "all"
    return "language" if step % (ratio + 1) == ratio else "action"


def steps_of_kind_before(stage: int, step: int, ratio: int, kind: str) -> int:
    if stage == 1:
        return step
    lang = step // (ratio + 1)
    return lang if kind == "language" else step - lang


def step_generator(seed: int, step: int, rank: int) -> torch.Generator:
    return torch.Generator().manual_seed(derive_seed(seed, "step", step, rank))


# ---- parameter sets -------------------------------------------------------------------------
def param_sets(model: ScoutVLA, stage: int, lora: bool, ki: bool, lm_adapter: bool,
               action_only: bool = False) -> dict[str, dict]:
    """For each step kind: {group name: [param names]}; groups differ in learning-rate multiplier.
    ``action_only``: stage 1 from a checkpoint (sim-to-real) trains the action expert alone."""
    names = [n for n, _ in model.named_parameters()]
    if stage == 1:
        return {"all": {"base": [n for n in names if is_action_param(n)] if action_only else names}}
    action = [n for n in names if is_action_param(n)]
    adapter = [n for n in names if is_adapter_param(n)] if lm_adapter else []
    if lora:
        semantic = [n for n in names if is_lora_param(n)]
    else:  # the whole vision-language model: ViT, projector, embedding, backbone
        semantic = [n for n in names if not (is_action_param(n) or is_adapter_param(n) or is_lora_param(n))]
    sets = {"action": {"base": action}, "language": {"base": semantic, "adapter": adapter}}
    if not ki:
        sets["action"]["shared"] = semantic
    return sets


class EMA:
    """Exponential moving average of all weights, kept apart from the live ones."""

    def __init__(self, model: torch.nn.Module, decay: float):
        self.decay = decay
        self.shadow = {n: p.detach().clone() for n, p in model.named_parameters()}

    @torch.no_grad()
    def update(self, model: torch.nn.Module) -> None:
        names, live = zip(*((n, p.detach()) for n, p in model.named_parameters()))
        torch._foreach_lerp_([self.shadow[n] for n in names], list(live), 1 - self.decay)


# ---- checkpoints ----------------------------------------------------------------------------
def _contiguous(d: dict) -> dict:
    return {k: v.detach().contiguous().cpu() for k, v in d.items()}


def save_optimizers(optims: dict[str, torch.optim.Optimizer], path: Path) -> dict:
    tensors, groups = {}, {}
    for kind, opt in optims.items():
        sd = opt.state_dict()
        for idx, st in sd["state"].items():
            for key, val in st.items():
                tensors[f"{kind}/{idx}/{key}"] = val if torch.is_tensor(val) else torch.tensor(val)
        groups[kind] = sd["param_groups"]
    save_file(_contiguous(tensors), str(path))
    return groups


def load_optimizers(optims: dict[str, torch.optim.Optimizer], path: Path, groups: dict) -> None:
    tensors = load_file(str(path))
    for kind, opt in optims.items():
        state: dict[int, dict] = {}
        for key, val in tensors.items():
            k, idx, name = key.split("/")
            if k == kind:
                state.setdefault(int(idx), {})[name] = val
        opt.load_state_dict({"state": state, "param_groups": groups[kind]})


def latest_checkpoint(out: Path) -> Path | None:
    steps = sorted((out / "checkpoints").glob("step-[0-9]*"))
    steps = [s for s in steps if (s / "trainer_state.json").is_file()]
    return steps[-1] if steps else None


def checkpoint_meta(cfg: Config, model: ScoutVLA, manifest: dict, stage: int, stats: dict) -> dict:
    return {"format": CKPT_FORMAT, "stage": stage, "config": cfg.to_dict(),
            "lora": list(model.lora) if model.lora else None,
            "manifest": {"name": manifest.get("name"), "spec_hash": manifest.get("spec_hash")},
            "stats": stats}


def normalization_stats(manifest: dict, episodes: list, frame: str) -> dict:
    """State and action statistics: the manifest's, the states' recomputed in the model's frame."""
    stats = {k: manifest["stats"][k] for k in ("observation.state", "action")}
    if frame != "world":
        stats["observation.state"] = state_stats(episodes, frame)
    return stats


def write_checkpoint(out: Path, step: int, model, ema: EMA, optims, meta: dict, tok_json: str,
                     state: dict, keep: int) -> Path:
    ck = out / "checkpoints"
    ck.mkdir(parents=True, exist_ok=True)
    final = ck / f"step-{step:06d}"
    tmp = ck / f".tmp-step-{step:06d}"
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir()
    save_file(_contiguous(ema.shadow), str(tmp / "model.safetensors"))
    save_file(_contiguous(dict(model.named_parameters())), str(tmp / "live.safetensors"))
    groups = save_optimizers(optims, tmp / "optimizer.safetensors")
    (tmp / "config.json").write_text(json.dumps(meta, indent=1))
    (tmp / "tokenizer.json").write_text(tok_json)
    (tmp / "trainer_state.json").write_text(json.dumps(dict(state, step=step, optimizer_groups=groups), indent=1))
    shutil.rmtree(final, ignore_errors=True)
    os.replace(tmp, final)
    for old in sorted(ck.glob("step-[0-9]*"))[:-keep]:
        shutil.rmtree(old, ignore_errors=True)
    return final


def export_final(ckpt: Path, out: Path) -> None:
    """Copy the inference files of a checkpoint to OUT/ (each written to a temp name first)."""
    for name in ("model.safetensors", "config.json", "tokenizer.json", "trainer_state.json"):
        tmp = out / f".{name}.tmp"
        shutil.copyfile(ckpt / name, tmp)
        os.replace(tmp, out / name)


# ---- distributed ----------------------------------------------------------------------------
def dist_setup(device: str) -> tuple[int, int]:
    world = int(os.environ.get("WORLD_SIZE", "1"))
    if world <= 1:
        return 0, 1
    import torch.distributed as dist
    if not dist.is_initialized():
        dist.init_process_group("nccl" if device.startswith("cuda") else "gloo")
    return dist.get_rank(), world


def allreduce_grads(params: list[torch.nn.Parameter], world: int) -> None:
    """Average gradients across ranks (DDP's reduction; done by hand because the trainable set
    changes from step to step, which DDP's fixed buckets do not allow)."""
    if world <= 1:
        return
    import torch.distributed as dist
    grads = [p.grad for p in params if p.grad is not None]
    if not grads:
        return
    flat = torch.cat([g.reshape(-1) for g in grads])
    dist.all_reduce(flat)
    flat /= world
    off = 0
    for g in grads:
        g.copy_(flat[off:off + g.numel()].view_as(g))
        off += g.numel()


# ---- the loop -------------------------------------------------------------------------------
def keep_freed_memory() -> None:
    """Let glibc's malloc keep the memory a step frees for the next step. Its defaults hand the
    step's large activations back to the kernel (mmap/munmap, and trimming the heap), so every step
    page-faults them in again, freshly zeroed; keeping them is about 6% of a CPU step, and changes
    no value computed. A no-op where the C library is not glibc."""
    import ctypes
    import ctypes.util
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
        mallopt = libc.mallopt
    except (OSError, AttributeError):
        return
    M_TRIM_THRESHOLD, M_TOP_PAD, M_MMAP_THRESHOLD = -1, -2, -3
    mallopt(M_MMAP_THRESHOLD, 32 << 20)   # glibc's largest: blocks up to 32 MB come from the heap
    mallopt(M_TRIM_THRESHOLD, 1 << 30)
    mallopt(M_TOP_PAD, 64 << 20)


@dataclass(frozen=True)
class Start:
    """Where a training begins: from nothing, from a checkpoint (``--init``) or from OUT's own last
    checkpoint (``--resume``), and the config that holds once that is decided."""
    cfg: Config
    tok: TextTokenizer
    init: Path | None = None            # --init's checkpoint (kept on resume: it decides the trainable set)
    init_meta: dict | None = None       # its config.json, when its weights are loaded (not on resume)
    resume_from: Path | None = None
    resume_meta: dict | None = None
    step: int = 0                       # the first step to take


def starting_point(out: Path, cfg: Config, manifest: dict, vqa: list, init, resume: bool) -> Start:
    """Set-up, part 1: the config, the tokenizer and the step a training starts from. A resumed
    run is its checkpoint's config; from ``--init`` the architecture and the data encoding (what
    the model's inputs mean) are the checkpoint's, the head switch and what this training draws
    (DataConfig's sampling fields) the user's."""
    init = Path(init) if init is not None else None
    resume_from = latest_checkpoint(out) if resume else None
    if resume and resume_from is None and (out / "checkpoints").exists():
        raise TrainError(f"{out}: --resume given but no complete checkpoint under checkpoints/")
    start = {}
    if resume_from is not None:
        meta = read_checkpoint_meta(resume_from)
        cfg = Config.from_dict(meta["config"])
        tok = TextTokenizer.load(resume_from / "tokenizer.json")
        state = json.loads((resume_from / "trainer_state.json").read_text())
        start = dict(resume_from=resume_from, resume_meta=meta, step=state["step"])
    elif init is not None:
        init_meta = read_checkpoint_meta(init)
        tok = TextTokenizer.load(init / "tokenizer.json")
        init_cfg = Config.from_dict(init_meta["config"])
        cfg = cfg.replace(model={**init_cfg.model.__dict__, "lm_adapter": cfg.model.lm_adapter},
                          data={k: getattr(init_cfg.data, k) for k in DATA_ENCODING})
        start = dict(init_meta=init_meta)
    else:
        tok = train_tokenizer(manifest_texts(manifest, vqa), cfg.model.vocab_size)
        cfg = cfg.replace(model={"vocab_size": tok.vocab_size})
    if cfg.train.stage == 2 and init is None and resume_from is None:
        raise TrainError("stage 2 needs --init CKPT (a stage-1 checkpoint folder)")
    if not cfg.train.steps:   # the stage's default length, recorded concretely in the checkpoint
        cfg = cfg.replace(train={"steps": cfg.train.stage1_steps if cfg.train.stage == 1 else cfg.train.stage2_steps})
    return Start(cfg=cfg, tok=tok, init=init, **start)


def build_model(start: Start, world: int, device: str) -> ScoutVLA:
    """Set-up, part 2: the model, its weights from the seed, ``--init``'s checkpoint or OUT's last."""
    cfg, tc = start.cfg, start.cfg.train
    torch.manual_seed(tc.seed)
    model = ScoutVLA(cfg.model)
    if start.init_meta is not None:
        if start.init_meta.get("lora"):
            model.enable_lora(*start.init_meta["lora"])
        load_weights(model, start.init / "model.safetensors")
    if tc.stage == 2 and tc.lora:
        torch.manual_seed(tc.seed + 1)
        model.enable_lora(tc.lora_rank, tc.lora_alpha)
    if start.resume_from is not None:
        load_weights(model, start.resume_from / "live.safetensors")
    if world > 1:  # identical starting weights on every rank
        import torch.distributed as dist
        for p in model.parameters():
            dist.broadcast(p.data, 0)
    return model.to(device)


def build_optimizers(model: ScoutVLA, start: Start, device: str) -> tuple[dict[str, list], dict, EMA]:
    """Set-up, part 3: for each step kind its trainable parameters and its AdamW, and the EMA;
    a resumed run's moments and EMA are its checkpoint's."""
    cfg, tc = start.cfg, start.cfg.train
    sets = param_sets(model, tc.stage, tc.lora, tc.knowledge_insulation, cfg.model.lm_adapter,
                      action_only=tc.stage == 1 and start.init is not None and tc.init_trains == "action")
    params = dict(model.named_parameters())
    peak = peak_lr(tc)
    mult = {"base": 1.0, "shared": 1.0, "adapter": tc.lm_adapter_lr_mult}
    optims = {kind: torch.optim.AdamW(
        [{"params": [params[n] for n in names], "lr_mult": mult[g], "lr": peak * mult[g]}
         for g, names in groups.items() if names],
        lr=peak, betas=tuple(tc.betas), eps=tc.eps, weight_decay=tc.weight_decay, fused=True)
        for kind, groups in sets.items()}
    ema = EMA(model, tc.ema_decay)
    if start.resume_from is not None:
        state = json.loads((start.resume_from / "trainer_state.json").read_text())
        load_optimizers(optims, start.resume_from / "optimizer.safetensors", state["optimizer_groups"])
        ema.shadow = {k: v.to(device) for k, v in load_file(str(start.resume_from / "model.safetensors")).items()}
    trainable = {kind: [params[n] for names in groups.values() for n in names] for kind, groups in sets.items()}
    return trainable, optims, ema


def peak_lr(tc) -> float:
    return tc.lr if tc.stage == 1 else tc.stage2_lr


def build_data(manifest: dict, vqa: list, start: Start, model: ScoutVLA, rank: int, world: int,
               progress: bool) -> tuple[dict, dict, dict]:
    """Set-up, part 4: the episodes, the normalisation statistics (the checkpoint's when there is
    one), each step kind's dataset and its batches from ``start.step`` on, and the checkpoints'
    config.json."""
    cfg, tc, mc = start.cfg, start.cfg.train, start.cfg.model
    try:
        episodes = load_episodes(manifest, "train", progress=progress and rank == 0)
    except ValueError as e:
        raise TrainError(f"{manifest['_root']}/manifest.json: episodes: {e}") from None
    if cfg.data.target_share < 1:
        episodes = target_subset(episodes, cfg.data.target_share, tc.seed)
    if cfg.data.state_frame == "target":
        try:
            attach_target_states(manifest, episodes)
        except ValueError as e:
            raise TrainError(f"{manifest['_root']}/manifest.json: data.state_frame 'target': {e}") from None
    known = start.resume_meta if start.resume_meta is not None else start.init_meta
    stats = known["stats"] if known is not None else normalization_stats(manifest, episodes, cfg.data.state_frame)
    meta = checkpoint_meta(cfg, model, manifest, tc.stage, stats)
    frames = FrameCache(episodes, mc.image_size, progress=progress and rank == 0)
    datasets, samplers = {}, {}
    for i, kind in enumerate(["all"] if tc.stage == 1 else ["action", "language"]):
        if kind in ("all", "action"):
            keep = [j for j, e in enumerate(episodes) if cfg.data.perturbed or not e.meta.get("perturbed")]
            kept = [episodes[j] for j in keep]
            ds = ActionDataset(manifest, kept, start.tok.to_json(), mc.image_size,
                               mc.action_horizon, mc.max_question_tokens, cfg.data.normalization, tc.seed,
                               cfg.data.state_frame, frames.subset(keep), meta["stats"],
                               detour_repeats(kept, cfg.data.detour_repeat))
        else:
            ds = LanguageDataset(manifest, episodes, start.tok.to_json(), mc.image_size, mc.max_question_tokens,
                                 mc.max_answer_tokens, vqa, frames)
        datasets[kind] = ds
        meta.setdefault("samples", {})[kind] = len(ds)     # per step kind (language: QA views + generic VQA)
        ratio = tc.action_per_language
        samplers[kind] = iter(StepBatches(len(ds), tc.batch_size // world, tc.seed,
                                          steps_of_kind_before(tc.stage, start.step, ratio, kind),
                                          steps_of_kind_before(tc.stage, tc.steps, ratio, kind), rank, world, stream=i))
    return datasets, samplers, meta


def optimiser_step(model: ScoutVLA, opt: torch.optim.Optimizer, trainable: list, ema: EMA, batch: dict,
                   kind: str, step: int, cfg: Config, rank: int, world: int, device: str) -> tuple[float, float, float]:
    """One optimiser step of ``kind``: only ``trainable`` take gradients, at the schedule's rate;
    the flow's noise and time are keyed by (seed, step, rank). Returns (loss, grad norm, lr)."""
    tc, mc = cfg.train, cfg.model
    for p in model.parameters():
        p.requires_grad_(False)
    for p in trainable:
        p.requires_grad_(True)
    lr = lr_at(step, peak_lr(tc), tc.warmup_steps, tc.steps)
    for g in opt.param_groups:
        g["lr"] = lr * g["lr_mult"]
    gen = step_generator(tc.seed, step, rank)
    if kind == "language":
        loss = model.language_loss(language_inputs(batch, mc.image_slots, device))
    else:
        ki = tc.stage == 2 and tc.knowledge_insulation
        loss = model.flow_loss(action_inputs(batch, mc.image_slots, device), gen, ki, tc.flow_samples)
    loss.backward()
    allreduce_grads(trainable, world)
    gnorm = torch.nn.utils.clip_grad_norm_(trainable, tc.clip_norm, foreach=True)
    opt.step()
    opt.zero_grad(set_to_none=True)
    ema.update(model)
    return float(loss.detach()), float(gnorm), lr


class LossLog:
    """``OUT/loss.csv``, written by rank 0: a row per ``log_every`` steps and the last. A resumed
    run first drops the rows it will write again."""
    HEADER = ["step", "kind", "loss", "lr", "grad_norm", "samples_per_s", "data_s"]

    def __init__(self, path: Path, start_step: int, active: bool):
        self.path, self.file = path, None
        if not active:
            return
        path.parent.mkdir(parents=True, exist_ok=True)
        _truncate_log(path, start_step)
        self.file = open(path, "a", newline="")
        self.writer = csv.writer(self.file)
        if self.file.tell() == 0:
            self.writer.writerow(self.HEADER)

    def write(self, step: int, kind: str, loss: float, lr: float, gnorm: float, sps: float, data_s: float) -> None:
        if self.file:
            self.writer.writerow([step, kind, f"{loss:.6f}", f"{lr:.3e}", f"{gnorm:.4f}", f"{sps:.1f}", f"{data_s:.4f}"])
            self.file.flush()

    def close(self) -> None:
        if self.file:
            self.file.close()


def train(manifest_path: str | Path, out: str | Path, cfg: Config, init: str | Path | None = None,
          resume: bool = False, device: str = "cpu", progress: bool = True,
          stop_after: int | None = None) -> Path:
    """Train one stage into ``out``; returns the folder of the last checkpoint. A config with
    ``phases`` trains them one after the other (:func:`train_phases`).

    ``stop_after`` ends the process's work early (after that many steps of this call) without
    changing the schedule -- the test of resumption uses it like a kill."""
    out = Path(out)
    if cfg.phases or (resume and (out / PHASES_FILE).is_file()):
        return train_phases(manifest_path, out, cfg, init, resume, device, progress, stop_after)
    rank, world = dist_setup(device)
    keep_freed_memory()
    if cfg.train.threads:
        torch.set_num_threads(cfg.train.threads)
    try:
        manifest = load_manifest(manifest_path)
    except Exception as e:
        raise TrainError(str(e)) from None
    vqa = load_vqa(manifest)
    start = starting_point(out, cfg, manifest, vqa, init, resume)
    cfg, tc = start.cfg, start.cfg.train
    model = build_model(start, world, device)
    trainable, optims, ema = build_optimizers(model, start, device)
    if tc.batch_size % world:
        raise TrainError(f"train.batch_size {tc.batch_size} is not divisible by WORLD_SIZE {world}")
    datasets, samplers, meta = build_data(manifest, vqa, start, model, rank, world, progress)
    log = LossLog(out / "loss.csv", start.step, rank == 0)

    from tqdm import tqdm
    bar = tqdm(range(start.step, tc.steps), initial=start.step, total=tc.steps, disable=not progress or rank != 0,
               desc=f"stage {tc.stage}", dynamic_ncols=True)
    last, done_here, t_last = start.resume_from, 0, time.perf_counter()
    model.train()
    for step in bar:
        kind = step_kind(tc.stage, step, tc.action_per_language)
        t0 = time.perf_counter()
        batch = datasets[kind].batch(next(samplers[kind]))
        data_s = time.perf_counter() - t0
        loss, gnorm, lr = optimiser_step(model, optims[kind], trainable[kind], ema, batch, kind, step, cfg,
                                         rank, world, device)
        now = time.perf_counter()
        sps, t_last = tc.batch_size / max(now - t_last, 1e-9), now
        if step % tc.log_every == 0 or step == tc.steps - 1:
            log.write(step, kind, loss, lr, gnorm, sps, data_s)
        bar.set_postfix(kind=kind[:4], loss=f"{loss:.4f}", refresh=False)
        if rank == 0 and ((step + 1) % tc.save_every == 0 or step + 1 == tc.steps):
            last = write_checkpoint(out, step + 1, model, ema, optims, meta, start.tok.to_json(),
                                    {"stage": tc.stage, "seed": tc.seed, "world": world}, tc.keep_checkpoints)
        done_here += 1
        if stop_after is not None and done_here >= stop_after:
            break
    bar.close()
    log.close()
    finish(out, last, model, tc, rank, world)
    return last


def finish(out: Path, last: Path | None, model: ScoutVLA, tc, rank: int, world: int) -> None:
    """After the last step: the ranks agree, and a finished training's inference files and loss
    plot are in OUT/."""
    if world > 1:
        _check_ranks_agree(model)
    if rank == 0 and last is not None and last.name == f"step-{tc.steps:06d}":
        export_final(last, out)
        try:
            plot_losses(out / "loss.csv", out / "loss.png", tc.stage)
        except Exception as e:  # the plot is a convenience; the CSV is the record
            print(f"fgeqa train: could not plot losses ({e})")


# ---- a phased schedule ----------------------------------------------------------------------
PHASES_FILE = "phases.json"
PHASES_FORMAT = "fgeqa-phases/1"


def phase_dir(out: Path, i: int, cfg: Config) -> Path:
    return out / "phases" / f"{i + 1}-{cfg.phases[i].name}"


def train_phases(manifest_path, out: Path, cfg: Config, init, resume: bool, device: str, progress: bool,
                 stop_after: int | None) -> Path:
    """Train a stage-1 schedule's phases (``Config.phases``), each a training of its own into
    ``OUT/phases/<k>-<name>/``, the first from nothing (or ``init``) and each next one from the
    last checkpoint of the one before, as ``--init`` trains: so one call gives the bytes of the
    chain of calls. ``OUT/phases.json`` records the schedule; ``--resume`` reads it, skips the
    phases that finished and resumes the one that did not. The last phase's inference files, and
    every phase's losses (``loss.csv``, steps counted across phases), end in OUT/."""
    record = out / PHASES_FILE
    if resume and record.is_file():
        saved = read_format_json(record, PHASES_FORMAT, TrainError, "phased schedule")
        cfg, init = Config.from_dict(saved["config"], str(record)), saved["init"]
    elif resume and latest_checkpoint(out) is not None:
        raise TrainError(f"{out}: --resume: the config has phases, but OUT holds a one-phase training "
                         f"(checkpoints/, no {PHASES_FILE})")
    if cfg.train.stage != 1:
        raise TrainError("phases: a phased schedule is stage 1's; stage 2 trains one phase")
    rank, _ = dist_setup(device)
    if rank == 0 and not (resume and record.is_file()):
        (out / "phases").mkdir(parents=True, exist_ok=True)
        _write_json(record, {"format": PHASES_FORMAT, "config": cfg.to_dict(),
                             "init": str(init) if init is not None else None})
    left = stop_after
    for i in range(len(cfg.phases)):
        pcfg, pout = cfg.phase_config(i), phase_dir(out, i, cfg)
        final = pout / "checkpoints" / f"step-{pcfg.train.steps:06d}"
        if not (resume and (final / "trainer_state.json").is_file()):
            begun = latest_checkpoint(pout) if resume else None
            todo = pcfg.train.steps - (json.loads((begun / "trainer_state.json").read_text())["step"] if begun else 0)
            last = train(manifest_path, pout, pcfg, init=init, resume=begun is not None, device=device,
                         progress=progress, stop_after=left)
            if left is not None:
                left -= todo
                if left < 0 or (left == 0 and i + 1 < len(cfg.phases)):   # stopped early, as by a kill
                    return last
        init = final   # what the next phase starts from; written before the ranks last agreed
    if rank == 0:
        export_final(final, out)
        _join_losses(out, cfg)
    return final


def _write_json(path: Path, obj: dict) -> None:
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(obj, indent=1))
    os.replace(tmp, path)


def _join_losses(out: Path, cfg: Config) -> None:
    """OUT/loss.csv: every phase's rows, named by phase, their steps counted from the schedule's start."""
    rows, offset = [], 0
    for i, phase in enumerate(cfg.phases):
        for r in csv.DictReader((phase_dir(out, i, cfg) / "loss.csv").open()):
            rows.append({**r, "step": str(int(r["step"]) + offset), "phase": phase.name})
        offset += phase.train.steps
    tmp = out / ".loss.csv.tmp"
    with tmp.open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=LossLog.HEADER + ["phase"])
        w.writeheader()
        w.writerows(rows)
    os.replace(tmp, out / "loss.csv")
    try:
        plot_losses(out / "loss.csv", out / "loss.png", 1)
    except Exception as e:  # the plot is a convenience; the CSV is the record
        print(f"fgeqa train: could not plot losses ({e})")


def _check_ranks_agree(model) -> None:
    """Data parallelism must leave every rank with the same weights; fail loudly otherwise."""
    import torch.distributed as dist
    sums = torch.stack([p.detach().double().sum() for p in model.parameters()]).cpu()
    gathered = [torch.zeros_like(sums) for _ in range(dist.get_world_size())]
    dist.all_gather(gathered, sums)
    if any(not torch.equal(g, sums) for g in gathered):
        raise RuntimeError("data-parallel ranks ended with different weights")


def _truncate_log(path: Path, start_step: int) -> None:
    """On resume, drop log rows the resumed run will write again."""
    if not path.exists():
        return
    rows = list(csv.reader(path.open()))
    if start_step == 0:
        path.unlink()
        return
    keep = [rows[0]] + [r for r in rows[1:] if r and int(r[0]) < start_step]
    tmp = path.with_name(path.name + ".tmp")
    with tmp.open("w", newline="") as f:
        csv.writer(f).writerows(keep)
    os.replace(tmp, path)


def plot_losses(csv_path: Path, png_path: Path, stage: int) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np
    rows = list(csv.DictReader(Path(csv_path).open()))
    kinds = sorted({r["kind"] for r in rows})
    fig, axes = plt.subplots(1, len(kinds), figsize=(5 * len(kinds), 3.5), squeeze=False)
    titles = {"all": "flow-matching loss", "action": "action steps (flow matching)",
              "language": "language steps (next-token)"}
    for ax, kind in zip(axes[0], kinds):
        xs = np.array([int(r["step"]) for r in rows if r["kind"] == kind])
        ys = np.array([float(r["loss"]) for r in rows if r["kind"] == kind])
        ax.plot(xs, ys, alpha=0.3, lw=0.8)
        w = max(1, len(ys) // 30)
        if len(ys) >= w:
            ax.plot(xs[w - 1:], np.convolve(ys, np.ones(w) / w, mode="valid"), lw=1.8)
        ax.set_title(f"stage {stage}: {titles.get(kind, kind)}")
        ax.set_xlabel("step")
        ax.set_yscale("log")
        ax.grid(alpha=0.3)
    fig.tight_layout()
    tmp = png_path.with_name(png_path.name + ".tmp.png")
    fig.savefig(tmp, dpi=110)
    plt.close(fig)
    os.replace(tmp, png_path)
