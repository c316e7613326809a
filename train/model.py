"""Compact ScoutVLA: a PaliGemma-like backbone and a flow-matching action expert (pi0 layout).

Sequence per sample::

    prefix  = [image tokens of each slot] [question tokens]      backbone weights, bidirectional
    suffix  = [state token] [noisy action tokens x H]             action-expert weights
    answer  = [BOS] y_1 .. y_n                                    backbone weights, causal

Both experts share every layer's attention: each has its own norms, Q/K/V/O and MLP, and their
tokens attend jointly. Because the prefix never sees the suffix, joint attention factorises into
a prefix pass (whose keys/values are cached per layer) and a suffix pass that attends to the cache
and to itself -- which is also how inference reuses the prefix for all Euler steps. Knowledge
insulation is a ``detach()`` on the cached keys/values the action tokens read.
"""
from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import nn

from .config import MLP_ACTIVATIONS, ModelConfig
from .lora import add_lora

LORA_TARGETS = ("q", "k", "v", "o", "gate", "up", "down")


class RMSNorm(nn.Module):
    def __init__(self, dim: int, eps: float = 1e-6):
        super().__init__()
        self.eps = eps
        self.weight = nn.Parameter(torch.ones(dim))

    def forward(self, x):
        return F.rms_norm(x, (x.shape[-1],), self.weight, self.eps)


def rope_angles(pos: torch.Tensor, head_dim: int, base: float = 10_000.0):
    """(cos, sin) of the rotary embedding at positions pos (B, T), shaped to broadcast over heads;
    computed once per pass and shared by every layer's queries and keys."""
    half = head_dim // 2
    freq = base ** (-torch.arange(half, dtype=torch.float32, device=pos.device) / half)
    ang = pos[:, None, :, None].float() * freq
    cos, sin = ang.cos(), ang.sin()
    return torch.cat([cos, cos], -1), torch.cat([sin, sin], -1)


def rope(x: torch.Tensor, angles) -> torch.Tensor:
    """Rotary position embedding of x (B, heads, T, D) at ``rope_angles``: the halves (x1, x2)
    become (x1 cos - x2 sin, x2 cos + x1 sin), written as x cos + (-x2, x1) sin."""
    cos, sin = angles
    x1, x2 = x.chunk(2, -1)
    return x * cos + torch.cat([-x2, x1], -1) * sin


class Block(nn.Module):
    """One expert's weights for one layer; the attention itself is computed jointly by the caller."""

    def __init__(self, width: int, heads: int, head_dim: int, mlp_dim: int, activation: str):
        super().__init__()
        self.heads, self.head_dim = heads, head_dim
        self.approximate = MLP_ACTIVATIONS[activation]
        self.attn_norm = RMSNorm(width)
        self.q = nn.Linear(width, heads * head_dim, bias=False)
        self.k = nn.Linear(width, heads * head_dim, bias=False)
        self.v = nn.Linear(width, heads * head_dim, bias=False)
        self.o = nn.Linear(heads * head_dim, width, bias=False)
        self.mlp_norm = RMSNorm(width)
        self.gate = nn.Linear(width, mlp_dim, bias=False)
        self.up = nn.Linear(width, mlp_dim, bias=False)
        self.down = nn.Linear(mlp_dim, width, bias=False)

    def _split(self, t):
        B, T, _ = t.shape
        return t.view(B, T, self.heads, self.head_dim).transpose(1, 2)

    def _kv(self, h, angles):
        return rope(self._split(self.k(h)), angles), self._split(self.v(h))

    def qkv(self, x, angles):
        h = self.attn_norm(x)
        return (rope(self._split(self.q(h)), angles), *self._kv(h, angles))

    def kv(self, x, angles):
        """Keys and values only: what a layer whose output nobody reads still gives the others."""
        return self._kv(self.attn_norm(x), angles)

    def finish(self, x, attn):
        B, _, T, _ = attn.shape
        x = x + self.o(attn.transpose(1, 2).reshape(B, T, -1))
        h = self.mlp_norm(x)
        return x + self.down(F.gelu(self.gate(h), approximate=self.approximate) * self.up(h))


class Expert(nn.Module):
    def __init__(self, width, depth, heads, head_dim, mlp_dim, activation):
        super().__init__()
        self.blocks = nn.ModuleList(Block(width, heads, head_dim, mlp_dim, activation) for _ in range(depth))
        self.final_norm = RMSNorm(width)


def attention_bias(mask: torch.Tensor) -> torch.Tensor:
    """mask (B, Tq, Tk) bool, True = may attend -> the additive (B, 1, Tq, Tk) bias that attention
    would otherwise build from it in every layer."""
    return torch.zeros(mask.shape, dtype=torch.float32, device=mask.device).masked_fill_(
        ~mask, float("-inf"))[:, None]


def attend(q, k, v, bias):
    """bias from :func:`attention_bias`."""
    return F.scaled_dot_product_attention(q, k, v, attn_mask=bias)


class ViT(nn.Module):
    """A small ViT shared by all image slots (the SigLIP stand-in)."""

    def __init__(self, cfg: ModelConfig):
        super().__init__()
        self.patch = nn.Conv2d(3, cfg.vit_width, cfg.patch_size, stride=cfg.patch_size)
        self.pos = nn.Parameter(torch.randn(1, cfg.patches_per_image, cfg.vit_width) * 0.02)
        layer = nn.TransformerEncoderLayer(cfg.vit_width, cfg.vit_heads, 4 * cfg.vit_width, dropout=0.0,
                                           activation="gelu", batch_first=True, norm_first=True)
        self.encoder = nn.TransformerEncoder(layer, cfg.vit_depth, enable_nested_tensor=False)
        self.norm = nn.LayerNorm(cfg.vit_width)

    def forward(self, images):  # (N, 3, S, S) in [-1, 1]
        x = self.patch(images).flatten(2).transpose(1, 2) + self.pos
        return self.norm(self.encoder(x))


class LMAdapter(nn.Module):
    """Residual MLP between the final norm and the tied embedding; starts as the identity."""

    def __init__(self, width: int, hidden: int):
        super().__init__()
        self.norm = RMSNorm(width)
        self.fc1 = nn.Linear(width, hidden)
        self.fc2 = nn.Linear(hidden, width)
        nn.init.zeros_(self.fc2.weight)
        nn.init.zeros_(self.fc2.bias)

    def forward(self, x):
        return x + self.fc2(F.gelu(self.fc1(self.norm(x))))


def time_embedding(t: torch.Tensor, dim: int, min_period: float = 4e-3, max_period: float = 4.0):
    """sin/cos embedding of the flow time with periods log-spaced from min to max (pi0)."""
    frac = torch.linspace(0.0, 1.0, dim // 2, dtype=torch.float32, device=t.device)
    period = min_period * (max_period / min_period) ** frac
    ang = t[:, None].float() * (2 * math.pi / period)
    return torch.cat([ang.sin(), ang.cos()], -1)


def sample_time(batch: int, generator: torch.Generator, device="cpu") -> torch.Tensor:
    """t ~ Beta(1.5, 1) * 0.999 + 0.001 (inverse CDF: Beta(a, 1) = U^(1/a))."""
    u = torch.rand(batch, generator=generator)
    return (u.pow(1 / 1.5) * 0.999 + 0.001).to(device)


# Parameter groups, by name prefix: what each Stage-2 step kind may update.
ACTION_PREFIXES = ("action_expert.", "state_proj.", "action_in_proj.", "action_out_proj.",
                   "time_mlp_in.", "time_mlp_out.")
ADAPTER_PREFIXES = ("lm_adapter.",)


def is_action_param(name: str) -> bool:
    return name.startswith(ACTION_PREFIXES)


def is_adapter_param(name: str) -> bool:
    return name.startswith(ADAPTER_PREFIXES)


class ScoutVLA(nn.Module):
    def __init__(self, cfg: ModelConfig):
        super().__init__()
        self.cfg = cfg
        W, We = cfg.width, cfg.expert_width
        self.vit = ViT(cfg)
        self.img_proj = nn.Linear(cfg.vit_width, W)
        self.embed = nn.Embedding(cfg.vocab_size, W)
        self.backbone = Expert(W, cfg.depth, cfg.heads, cfg.head_dim, cfg.mlp_dim, cfg.mlp_activation)
        self.lm_adapter = LMAdapter(W, cfg.lm_adapter_dim)
        self.action_expert = Expert(We, cfg.depth, cfg.heads, cfg.head_dim, cfg.expert_mlp_dim,
                                    cfg.mlp_activation)
        self.state_proj = nn.Linear(cfg.state_dim, We)
        self.action_in_proj = nn.Linear(cfg.action_dim, We)
        self.time_mlp_in = nn.Linear(2 * We, We)
        self.time_mlp_out = nn.Linear(We, We)
        self.action_out_proj = nn.Linear(We, cfg.action_dim)
        self.lora: tuple[int, float] | None = None
        self.apply(self._init)
        nn.init.zeros_(self.lm_adapter.fc2.weight)

    @staticmethod
    def _init(m):
        if isinstance(m, (nn.Linear, nn.Embedding)):
            nn.init.normal_(m.weight, std=0.02)
            if getattr(m, "bias", None) is not None:
                nn.init.zeros_(m.bias)

    def enable_lora(self, rank: int, alpha: float) -> None:
        """Inject LoRA into the backbone's attention and MLP projections (idempotent)."""
        if self.lora is None:
            add_lora(self.backbone, LORA_TARGETS, rank, alpha)
            self.lora = (rank, float(alpha))

    # ---- prefix -----------------------------------------------------------------------------
    def embed_prefix(self, images, image_mask, q_ids, q_mask):
        """images (B, slots, 3, S, S) uint8 or float in [-1, 1]; returns tokens and validity.

        Slots masked out for the whole batch (the zero-filled slot) are dropped before the ViT, and
        the question padding after the batch's longest question: masked tokens are never attended
        and take no position, so the outputs are the same with less compute."""
        B, S = images.shape[:2]
        n_q = int(q_mask.sum(1).max())
        q_ids, q_mask = q_ids[:, :n_q], q_mask[:, :n_q]
        keep = [s for s in range(S) if bool(image_mask[:, s].any())]
        x = images[:, keep]
        if x.dtype == torch.uint8:
            x = x.float() / 127.5 - 1.0
        P = self.cfg.patches_per_image
        img = self.img_proj(self.vit(x.flatten(0, 1))).view(B, len(keep) * P, -1)
        img_valid = image_mask[:, keep].repeat_interleave(P, dim=1)
        return torch.cat([img, self.embed(q_ids)], 1), torch.cat([img_valid, q_mask], 1)

    def run_prefix(self, tokens, valid):
        """Bidirectional backbone pass; returns the per-layer (k, v) that the suffix and the answer
        attend to. The prefix's own output is read by nobody, so the last layer stops at its keys
        and values (its queries, attention and MLP would be dead work)."""
        pos = valid.long().cumsum(1) - 1
        angles = rope_angles(pos, self.cfg.head_dim)
        bias = attention_bias(valid[:, None, :].expand(-1, valid.shape[1], -1))
        x, cache = tokens, []
        *inner, last = self.backbone.blocks
        for blk in inner:
            q, k, v = blk.qkv(x, angles)
            x = blk.finish(x, attend(q, k, v, bias))
            cache.append((k, v))
        cache.append(last.kv(x, angles))
        return cache

    def prefix(self, batch):
        tokens, valid = self.embed_prefix(batch["images"], batch["image_mask"], batch["q_ids"], batch["q_mask"])
        return self.run_prefix(tokens, valid), valid

    # ---- a segment attending to a cached context (suffix or answer) ------------------------
    @staticmethod
    def run_segment(expert, x, pos, self_mask, cache, ctx_valid, detach_ctx=False):
        B, T = x.shape[:2]
        bias = attention_bias(torch.cat([ctx_valid[:, None, :].expand(B, T, -1), self_mask], -1))
        angles = rope_angles(pos, expert.blocks[0].head_dim)
        new = []
        for blk, (kc, vc) in zip(expert.blocks, cache):
            if detach_ctx:
                kc, vc = kc.detach(), vc.detach()
            q, k, v = blk.qkv(x, angles)
            x = blk.finish(x, attend(q, torch.cat([kc, k], 2), torch.cat([vc, v], 2), bias))
            new.append((k, v))
        return x, new

    # ---- action expert ------------------------------------------------------------------------
    def velocity(self, cache, ctx_valid, state, x_t, t, detach_ctx=False):
        """Predicted flow velocity for noisy chunk x_t (B, H, A) at time t (B,)."""
        B, H, _ = x_t.shape
        We = self.cfg.expert_width
        a = self.action_in_proj(x_t)
        te = time_embedding(t, We)[:, None].expand(B, H, We)
        a = self.time_mlp_out(F.silu(self.time_mlp_in(torch.cat([a, te], -1))))
        x = torch.cat([self.state_proj(state)[:, None], a], 1)
        T = H + 1
        pos = ctx_valid.long().sum(1, keepdim=True) + torch.arange(T, device=x.device)
        self_mask = torch.ones(T, T, dtype=torch.bool, device=x.device)
        self_mask[0, 1:] = False   # the state token sees the prefix and itself only
        h, _ = self.run_segment(self.action_expert, x, pos, self_mask[None].expand(B, T, T),
                                cache, ctx_valid, detach_ctx)
        return self.action_out_proj(self.action_expert.final_norm(h[:, 1:]))

    def flow_loss(self, batch, generator: torch.Generator, knowledge_insulation: bool, samples: int = 1):
        """Flow-matching loss; ``samples`` draws of (t, noise) per sample share its prefix pass (the
        expert is a small share of the compute, and the draws are most of the loss's variance)."""
        actions = batch["actions"]
        cache, valid = self.prefix(batch)
        state, mask = batch["state"], batch["action_mask"]
        if samples > 1:
            cache = [(k.repeat_interleave(samples, 0), v.repeat_interleave(samples, 0)) for k, v in cache]
            valid, state, mask, actions = (x.repeat_interleave(samples, 0) for x in (valid, state, mask, actions))
        B = actions.shape[0]
        t = sample_time(B, generator, actions.device)
        noise = torch.randn(actions.shape, generator=generator).to(actions.device)
        tt = t[:, None, None]
        x_t = tt * noise + (1 - tt) * actions
        v = self.velocity(cache, valid, state, x_t, t, detach_ctx=knowledge_insulation)
        per_step = (v - (noise - actions)).pow(2).mean(-1)
        m = mask.float()
        return (per_step * m).sum() / m.sum().clamp(min=1)

    @torch.no_grad()
    def sample_actions(self, batch, generator: torch.Generator, steps: int = 10, noise_scale: float = 1.0):
        """Euler integration from noise (t=1) to t=0 with dt=-1/steps; the prefix is computed once.
        ``noise_scale`` < 1 starts nearer the noise's mean (0: one deterministic chunk)."""
        cache, valid = self.prefix(batch)
        B = valid.shape[0]
        x = torch.randn((B, self.cfg.action_horizon, self.cfg.action_dim), generator=generator).to(valid.device)
        x = x * noise_scale
        dt = -1.0 / steps
        for i in range(steps):
            t = torch.full((B,), 1.0 + i * dt, device=x.device)
            x = x + dt * self.velocity(cache, valid, batch["state"], x, t)
        return x

    # ---- language head ------------------------------------------------------------------------
    def logits(self, h):
        h = self.backbone.final_norm(h)
        if self.cfg.lm_adapter:
            h = self.lm_adapter(h)
        return h @ self.embed.weight.t()

    def answer_logits(self, cache, ctx_valid, ids, pos, self_mask):
        h, new = self.run_segment(self.backbone, self.embed(ids), pos, self_mask, cache, ctx_valid)
        return self.logits(h), new

    def language_loss(self, batch):
        cache, valid = self.prefix(batch)
        ids, tgt, am = batch["answer_in"], batch["answer_target"], batch["answer_mask"]
        B, T = ids.shape
        pos = valid.long().sum(1, keepdim=True) + torch.arange(T, device=ids.device)
        causal = torch.tril(torch.ones(T, T, dtype=torch.bool, device=ids.device))
        self_mask = causal[None] & am[:, None, :]
        self_mask = self_mask | torch.eye(T, dtype=torch.bool, device=ids.device)[None]  # pads see themselves
        logits, _ = self.answer_logits(cache, valid, ids, pos, self_mask)
        return F.cross_entropy(logits[am], tgt[am])

    @torch.no_grad()
    def greedy(self, batch, bos_id: int, eos_id: int, max_tokens: int,
               banned: tuple[int, ...] = ()) -> list[list[int]]:
        """Greedy decoding (temperature 0); ``banned`` ids (pad, bos, separators) are never emitted."""
        cache, valid = self.prefix(batch)
        B = valid.shape[0]
        ids = torch.full((B, 1), bos_id, dtype=torch.long, device=valid.device)
        start = valid.long().sum(1, keepdim=True)
        out = [[] for _ in range(B)]
        done = torch.zeros(B, dtype=torch.bool)
        ctx_valid = valid
        for i in range(max_tokens):
            one = torch.ones(B, 1, 1, dtype=torch.bool, device=valid.device)
            logits, new = self.answer_logits(cache, ctx_valid, ids, start + i, one)
            last = logits[:, -1]
            if banned:
                last = last.index_fill(1, torch.tensor(banned, device=last.device), float("-inf"))
            nxt = last.argmax(-1)
            for b in range(B):
                if not done[b]:
                    if int(nxt[b]) == eos_id:
                        done[b] = True
                    else:
                        out[b].append(int(nxt[b]))
            if bool(done.all()):
                break
            cache = [(torch.cat([kc, k], 2), torch.cat([vc, v], 2)) for (kc, vc), (k, v) in zip(cache, new)]
            ctx_valid = torch.cat([ctx_valid, torch.ones(B, 1, dtype=torch.bool, device=valid.device)], 1)
            ids = nxt[:, None]
        return out
