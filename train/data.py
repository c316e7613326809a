"""Datasets over a run's manifest: action samples (one per frame) and language samples.

Action sample (episode, frame k): current view, initial view (frame 0), state s_k, the action chunk
a_k..a_{k+H-1} padded at the episode's end with a mask, and one of the episode's questions.
Language sample: the episode's terminal view (last frame), a question and its short answer; plus
the generic-VQA shard's samples. States and actions are normalised with the manifest's statistics.

Order is a pure function of (seed, step): :class:`StepBatches` yields for each optimiser step the
keys ``epoch * n + index`` of its samples, so a resumed run reads exactly the batches an
uninterrupted run would, and the per-sample question choice is keyed by (seed, epoch, index).
"""
from __future__ import annotations

import numpy as np
import torch
from torch.utils.data import Dataset, Sampler

from pipeline.manifest import resolve
from pipeline.shards import ShardReader, decode_jpeg, read_vqa_shard
from pipeline.spec import derive_seed

import cv2

STD_FLOOR = 1e-3   # near-constant dims (e.g. cos of a yaw increment) would blow up otherwise


class Normalizer:
    """mean/std (pi0) or q01/q99 -> [-1, 1] (pi0.5) for one stats entry of the manifest."""

    def __init__(self, stats: dict, mode: str = "mean_std"):
        if mode not in ("mean_std", "quantile"):
            raise ValueError(f"normalization must be 'mean_std' or 'quantile', got {mode!r}")
        self.mode = mode
        if mode == "mean_std":
            self.shift = np.asarray(stats["mean"], np.float64)
            self.scale = np.maximum(np.asarray(stats["std"], np.float64), STD_FLOOR)
        else:
            lo, hi = np.asarray(stats["q01"], np.float64), np.asarray(stats["q99"], np.float64)
            self.shift = (lo + hi) / 2
            self.scale = np.maximum((hi - lo) / 2, STD_FLOOR)

    def __call__(self, x) -> np.ndarray:
        return ((np.asarray(x, np.float64) - self.shift) / self.scale).astype(np.float32)

    def inverse(self, x) -> np.ndarray:
        return np.asarray(x, np.float64) * self.scale + self.shift


def resize_image(rgb: np.ndarray, size: int) -> np.ndarray:
    """(H, W, 3) uint8 -> (3, size, size) uint8; the model scales to [-1, 1]."""
    if rgb.shape[0] != size or rgb.shape[1] != size:
        rgb = cv2.resize(rgb, (size, size), interpolation=cv2.INTER_AREA)
    return np.ascontiguousarray(rgb.transpose(2, 0, 1))


def _sample_rng(seed: int, key: int, n: int) -> np.random.Generator:
    epoch, index = divmod(int(key), n)
    return np.random.default_rng(derive_seed(seed, "sample", epoch, index))


def split_episodes(manifest: dict, split: str) -> list[dict]:
    return [e for e in manifest["episodes"] if e["split"] == split]


def load_episodes(manifest: dict, split: str, progress: bool = False) -> list:
    """Every episode of ``split`` read once, frames kept as JPEG bytes (about the shards' size in
    memory). Reading is sequential per shard; DataLoader workers share the bytes by fork, and
    decoding a frame is cheap next to a training step."""
    from tqdm import tqdm
    meta = split_episodes(manifest, split)
    if not meta:
        raise ValueError(f"manifest has no episodes in split {split!r}")
    out, readers = [], {}
    try:
        for ep in tqdm(meta, desc=f"reading {split} episodes", disable=not progress, leave=False):
            if ep["shard"] not in readers:
                readers[ep["shard"]] = ShardReader(resolve(manifest, ep["shard"]))
            e = readers[ep["shard"]].episode(ep["id"])
            e.meta = dict(e.meta, **ep)   # the manifest's view (split, kept QA) wins
            e.qa = ep.get("qa") or []
            out.append(e)
    finally:
        for r in readers.values():
            r.close()
    return out


class ActionDataset(Dataset):
    def __init__(self, manifest: dict, episodes: list, tokenizer_json: str, image_size: int,
                 horizon: int, max_question_tokens: int, normalization: str = "mean_std", seed: int = 0):
        """``episodes``: from :func:`load_episodes` (or a split name, to read them here)."""
        self.episodes = load_episodes(manifest, episodes) if isinstance(episodes, str) else episodes
        self.state_norm = Normalizer(manifest["stats"]["observation.state"], normalization)
        self.action_norm = Normalizer(manifest["stats"]["action"], normalization)
        self.states = [self.state_norm(e.states) for e in self.episodes]
        self.actions = [self.action_norm(e.actions) for e in self.episodes]
        self.index = np.array([(j, k) for j, s in enumerate(self.states) for k in range(len(s))], np.int64)
        self.tokenizer_json, self._tok = tokenizer_json, None
        self.image_size, self.horizon, self.max_q, self.seed = image_size, horizon, max_question_tokens, seed
        self._initial: dict[int, np.ndarray] = {}

    def __len__(self) -> int:
        return len(self.index)

    def __getstate__(self):
        d = dict(self.__dict__)
        d["_tok"], d["_initial"] = None, {}
        return d

    @property
    def tok(self):
        if self._tok is None:
            from .tokenizer import TextTokenizer
            self._tok = TextTokenizer.from_json(self.tokenizer_json)
        return self._tok

    def image(self, j: int, k: int) -> np.ndarray:
        return resize_image(self.episodes[j].rgb(k), self.image_size)

    def __getitem__(self, key: int) -> dict:
        j, k = self.index[int(key) % len(self.index)]
        acts = self.actions[j]
        if j not in self._initial:
            self._initial[j] = self.image(j, 0)
        n = len(acts)
        chunk = np.zeros((self.horizon, acts.shape[1]), np.float32)
        m = min(self.horizon, n - k)
        chunk[:m] = acts[k:k + m]
        mask = np.arange(self.horizon) < m
        qas = self.episodes[j].qa
        if qas:
            question = qas[int(_sample_rng(self.seed, key, len(self.index)).integers(len(qas)))]["question"]
        else:
            question = ""
        q_ids, q_mask = self.tok.question(question, self.max_q)
        return {"image": torch.from_numpy(self.image(j, k)), "initial": torch.from_numpy(self._initial[j]),
                "state": torch.from_numpy(self.states[j][k]), "actions": torch.from_numpy(chunk),
                "action_mask": torch.from_numpy(mask), "q_ids": torch.tensor(q_ids),
                "q_mask": torch.tensor(q_mask)}


class LanguageDataset(Dataset):
    """(terminal view, question, short answer) from the split's QA, plus the generic VQA."""

    def __init__(self, manifest: dict, episodes: list, tokenizer_json: str, image_size: int,
                 max_question_tokens: int, max_answer_tokens: int, vqa_samples: list[dict] | None = None):
        episodes = load_episodes(manifest, episodes) if isinstance(episodes, str) else episodes
        self.items = []   # (terminal-view index or -1, vqa index or -1, question, answer)
        self.terminal = []   # JPEG bytes of each episode's last frame
        for ep in episodes:
            for qa in ep.qa:
                self.items.append((len(self.terminal), -1, qa["question"], qa["answer"]))
            self.terminal.append(ep.frames[-1])
        self.vqa_images = []
        for s in vqa_samples or []:
            self.items.append((-1, len(self.vqa_images), s["question"], s["answer"]))
            self.vqa_images.append(s["image"])
        if not self.items:
            raise ValueError("manifest has no QA or generic VQA samples for this split")
        self.tokenizer_json, self._tok = tokenizer_json, None
        self.image_size, self.max_q, self.max_a = image_size, max_question_tokens, max_answer_tokens

    def __len__(self) -> int:
        return len(self.items)

    def __getstate__(self):
        d = dict(self.__dict__)
        d["_tok"] = None
        return d

    tok = ActionDataset.tok

    def __getitem__(self, key: int) -> dict:
        j, v, question, answer = self.items[int(key) % len(self.items)]
        rgb = decode_jpeg(self.terminal[j] if j >= 0 else self.vqa_images[v])
        q_ids, q_mask = self.tok.question(question, self.max_q)
        a_in, a_tgt, a_mask = self.tok.answer(answer, self.max_a)
        return {"image": torch.from_numpy(resize_image(rgb, self.image_size)),
                "q_ids": torch.tensor(q_ids), "q_mask": torch.tensor(q_mask),
                "answer_in": torch.tensor(a_in), "answer_target": torch.tensor(a_tgt),
                "answer_mask": torch.tensor(a_mask)}


def load_vqa(manifest: dict) -> list[dict]:
    g = manifest.get("generic_vqa")
    return read_vqa_shard(resolve(manifest, g["path"])) if g else []


class StepBatches(Sampler):
    """Batches of sample keys for steps ``start..stop-1``; this rank's share of each global batch.

    The sample stream is the concatenation of per-epoch permutations seeded by (seed, stream,
    epoch); step ``b`` takes positions ``b*world*B .. (b+1)*world*B`` of it."""

    def __init__(self, n: int, batch_size: int, seed: int, start: int, stop: int,
                 rank: int = 0, world: int = 1, stream: int = 0):
        self.n, self.B, self.seed, self.start, self.stop = n, batch_size, seed, start, stop
        self.rank, self.world, self.stream = rank, world, stream
        self._perms: dict[int, np.ndarray] = {}

    def __len__(self) -> int:
        return max(0, self.stop - self.start)

    def key(self, p: int) -> int:
        epoch, pos = divmod(p, self.n)
        if epoch not in self._perms:
            self._perms = {epoch: np.random.default_rng(derive_seed(self.seed, "order", self.stream, epoch)).permutation(self.n)}
        return epoch * self.n + int(self._perms[epoch][pos])

    def __iter__(self):
        for b in range(self.start, self.stop):
            base = (b * self.world + self.rank) * self.B
            yield [self.key(base + j) for j in range(self.B)]


def action_inputs(b: dict, slots: int, device="cpu") -> dict:
    """Collated action samples -> model inputs: slots [current, initial, zero-filled...]."""
    img = torch.stack([b["image"], b["initial"]], 1)
    B = img.shape[0]
    if slots > 2:
        img = torch.cat([img, img.new_zeros((B, slots - 2) + img.shape[2:])], 1)
    mask = torch.zeros(B, slots, dtype=torch.bool)
    mask[:, :2] = True
    out = {"images": img[:, :slots], "image_mask": mask}
    for k in ("state", "actions", "action_mask", "q_ids", "q_mask"):
        if k in b:
            out[k] = b[k]
    return {k: v.to(device) for k, v in out.items()}


def language_inputs(b: dict, slots: int, device="cpu") -> dict:
    """Collated language samples -> model inputs: the view in slot 0, the other slots zero-filled."""
    img = b["image"][:, None]
    B = img.shape[0]
    img = torch.cat([img, img.new_zeros((B, slots - 1) + img.shape[2:])], 1)
    mask = torch.zeros(B, slots, dtype=torch.bool)
    mask[:, 0] = True
    out = {"images": img, "image_mask": mask}
    for k in ("q_ids", "q_mask", "answer_in", "answer_target", "answer_mask"):
        if k in b:
            out[k] = b[k]
    return {k: v.to(device) for k, v in out.items()}
