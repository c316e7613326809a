"""Low-rank adapters (LoRA) injected into a module's linear layers by name.

A small equivalent of ``peft``'s LoRA that keeps the base layer's parameter names (``q.weight``
stays ``q.weight``; ``q.lora_A``/``q.lora_B`` are added), so a Stage-1 checkpoint loads into a
Stage-2 model unchanged and the per-step parameter masks are simple name tests.
"""
from __future__ import annotations

import math

import torch
from torch import nn


class LoRALinear(nn.Linear):
    """y = W x + (alpha / r) * B A x, with B zero-initialised so training starts at the base model."""

    def __init__(self, base: nn.Linear, rank: int, alpha: float):
        super().__init__(base.in_features, base.out_features, bias=base.bias is not None,
                         device=base.weight.device, dtype=base.weight.dtype)
        with torch.no_grad():
            self.weight.copy_(base.weight)
            if base.bias is not None:
                self.bias.copy_(base.bias)
        self.rank, self.scaling = rank, alpha / rank
        self.lora_A = nn.Parameter(torch.empty(rank, base.in_features))
        self.lora_B = nn.Parameter(torch.zeros(base.out_features, rank))
        nn.init.kaiming_uniform_(self.lora_A, a=math.sqrt(5))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return super().forward(x) + (x @ self.lora_A.t() @ self.lora_B.t()) * self.scaling


def add_lora(module: nn.Module, targets: tuple[str, ...], rank: int, alpha: float) -> list[str]:
    """Replace every ``nn.Linear`` whose own name is in ``targets`` with a :class:`LoRALinear`."""
    replaced = []
    for parent_name, parent in list(module.named_modules()):
        for name, child in list(parent.named_children()):
            if name in targets and type(child) is nn.Linear:
                setattr(parent, name, LoRALinear(child, rank, alpha))
                replaced.append(f"{parent_name}.{name}" if parent_name else name)
    return replaced


def is_lora_param(name: str) -> bool:
    return ".lora_A" in name or ".lora_B" in name
