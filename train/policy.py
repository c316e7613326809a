"""Inference API used by evaluation: load a checkpoint's EMA weights, act and answer.

``Policy.act`` integrates the flow from noise (t=1) to actions (t=0) in 10 Euler steps; the prefix
(images + question) goes through the backbone once and its per-layer keys/values are reused by
every step, so only the state and action tokens are recomputed. ``Policy.answer`` decodes greedily
(temperature 0) with the same cache, growing it by one token per step.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from pipeline.geometry import decode_action
from pipeline.world.scene import MAX_ANSWER_CHARS

from .checkpoint import build_model, load_weights, read_checkpoint_meta
from .config import Config
from .data import Normalizer, action_inputs, in_frame, language_inputs, resize_image
from .tokenizer import TextTokenizer


class Policy:
    def __init__(self, model, tokenizer: TextTokenizer, meta: dict, device: str = "cpu"):
        self.model = model.to(device).eval()
        self.tok = tokenizer
        self.meta = meta
        self.device = device
        self.cfg = Config.from_dict(meta["config"])
        norm = self.cfg.data.normalization
        self.state_norm = Normalizer(meta["stats"]["observation.state"], norm)
        self.action_norm = Normalizer(meta["stats"]["action"], norm)

    @staticmethod
    def load(ckpt_dir: str | Path, device: str = "cpu", weights: str = "model.safetensors") -> "Policy":
        """``ckpt_dir`` is a training output folder or one of its ``checkpoints/step-N`` folders."""
        ckpt = Path(ckpt_dir)
        meta = read_checkpoint_meta(ckpt)
        model = build_model(meta)
        load_weights(model, ckpt / weights)
        return Policy(model, TextTokenizer.load(ckpt / "tokenizer.json"), meta, device)

    def _image(self, rgb) -> torch.Tensor:
        rgb = np.asarray(rgb)
        if rgb.ndim != 3 or rgb.shape[2] != 3 or rgb.dtype != np.uint8:
            raise ValueError(f"expected an (H, W, 3) uint8 image, got {rgb.shape} {rgb.dtype}")
        return torch.from_numpy(resize_image(rgb, self.cfg.model.image_size))[None]

    def _question(self, text: str):
        ids, mask = self.tok.question(text, self.cfg.model.max_question_tokens)
        return torch.tensor([ids]), torch.tensor([mask])

    @torch.no_grad()
    def act(self, observation: dict, seed: int = 0, steps: int = 10, noise_scale: float = 1.0) -> dict:
        """observation: rgb (H, W, 3) uint8 current view, initial_rgb (first view of the episode),
        state (6,), initial_state (6,) (the episode's first state; needed by a model whose state
        frame is the start's), target_state (6,) (the target's pose, ``Scene.target_state``; needed
        by a model whose state frame is the target's), question (str). ``noise_scale`` scales the
        flow's starting noise (1: a draw from Gaussian noise, seeded by ``seed``; the closed loop passes
        its checkpoint's ``InferConfig.noise_scale``, 0 by default). Returns the next chunk: actions (H, 7) in the
        manifest's units, commands (H, 5) body-frame 5-DoF commands and stop (H,) scores in [0, 1]."""
        q_ids, q_mask = self._question(observation["question"])
        state = np.asarray(observation["state"], np.float64)
        state = in_frame(state[None], self.cfg.data.state_frame, observation.get("initial_state"),
                         observation.get("target_state"), "observation")[0]
        state = torch.from_numpy(self.state_norm(state))[None]
        b = {"image": self._image(observation["rgb"]), "initial": self._image(observation["initial_rgb"]),
             "state": state, "q_ids": q_ids, "q_mask": q_mask}
        gen = torch.Generator().manual_seed(int(seed))
        x = self.model.sample_actions(action_inputs(b, self.cfg.model.image_slots, self.device), gen, steps, noise_scale)
        actions = self.action_norm.inverse(x[0].cpu().numpy())
        decoded = [decode_action(a) for a in actions]
        return {"actions": actions, "commands": np.stack([c for c, _ in decoded]),
                "stop": np.array([s for _, s in decoded])}

    @torch.no_grad()
    def answer(self, rgb, question: str, max_tokens: int = MAX_ANSWER_CHARS) -> str:
        """Greedy short answer about the view ``rgb`` (the other image slots zero-filled). With
        ``rgb=None`` the view is a uniform mid-grey image: the model always saw an image in
        training, so a blank one (not a masked slot) is the in-distribution way to ask what the
        question alone makes it answer."""
        q_ids, q_mask = self._question(question)
        S = self.cfg.model.image_size
        image = self._image(rgb) if rgb is not None else torch.full((1, 3, S, S), 128, dtype=torch.uint8)
        b = {"image": image, "q_ids": q_ids, "q_mask": q_mask}
        ids = self.model.greedy(language_inputs(b, self.cfg.model.image_slots, self.device),
                                self.tok.bos_id, self.tok.eos_id, max_tokens,
                                banned=(self.tok.pad_id, self.tok.unk_id, self.tok.bos_id, self.tok.sep_id))[0]
        return self.tok.decode(ids)[:MAX_ANSWER_CHARS]
