"""Datasets over a run's manifest: action samples (one per frame) and language samples.

Action sample (episode, frame k): current view, initial view (frame 0), state s_k, the action chunk
a_k..a_{k+H-1} padded at the episode's end with a mask, and one of the episode's questions.
Language sample: the episode's terminal view (last frame), a question and its short answer; plus
the generic-VQA shard's samples. States are expressed in the model's state frame (the world's, the
episode's start pose's or its target's: :func:`episode_states`) and normalised, as are the actions, with the
statistics of the train split. Frames are decoded and resized once per run (:class:`FrameCache`),
so a step's batch is gathered by index.

Order is a pure function of (seed, step): :class:`StepBatches` yields for each optimiser step the
keys ``epoch * n + index`` of its samples, so a resumed run reads exactly the batches an
uninterrupted run would, and the per-sample question choice is keyed by (seed, epoch, index).
"""
from __future__ import annotations

import numpy as np
import torch

from pipeline.geometry import relative_state
from pipeline.manifest import resolve
from pipeline.shards import ShardReader, decode_jpeg, read_vqa_shard
from pipeline.spec import derive_seed
from pipeline.trajectory import VARIANTS

from .config import STATE_FRAMES

import cv2

STD_FLOOR = 1e-3   # near-constant dims (e.g. cos of a yaw increment) would blow up otherwise
DIRECT = VARIANTS[0].name   # the recorded flight's variant that goes straight at its endpoint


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
    memory; :class:`FrameCache` decodes them once). Reading is sequential per shard."""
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


def episode_states(episode, frame: str) -> np.ndarray:
    """An episode's recorded states in the model's state frame (``DataConfig.state_frame``): the
    world's, relative to the episode's start pose, or relative to its target's pose (which
    :func:`attach_target_states` puts in the episode's ``meta["target_state"]``)."""
    states = np.asarray(episode.states, np.float64)
    return in_frame(states, frame, states[0], episode.meta.get("target_state"), f"episode {episode.meta.get('id')!r}")


def in_frame(states, frame: str, initial_state, target_state, where: str) -> np.ndarray:
    """States (N, 6) in state frame ``frame``: as they are ("world"), or relative to the episode's
    initial state ("start") or to the target's pose ("target"); ``where`` names the source of a
    missing origin in the error."""
    if frame not in STATE_FRAMES:
        raise ValueError(f"state_frame must be one of {', '.join(STATE_FRAMES)}, got {frame!r}")
    if frame == "world":
        return np.asarray(states, np.float64)
    key = "initial_state" if frame == "start" else "target_state"
    origin = initial_state if frame == "start" else target_state
    if origin is None:
        raise ValueError(f"{where}: {key!r} is required by a model whose state frame is {frame!r}")
    origin = np.asarray(origin, np.float64)
    return np.stack([relative_state(s, origin) for s in np.asarray(states, np.float64)])


def attach_target_states(manifest: dict, episodes: list) -> None:
    """Put each episode's target pose (``pipeline.world.Scene.target_state``) in its meta, read
    from the run's scenes, for the ``target`` state frame."""
    from pipeline.spec import spec_from_manifest
    from pipeline.world import target_states
    try:
        poses = target_states(spec_from_manifest(manifest), [e.meta["scene"] for e in episodes])
    except KeyError as e:
        raise ValueError(f"scene {e.args[0]!r} is not one of the run's simulated scenes: the 'target' "
                         "state frame needs the target's pose, which only a simulated scene gives") from None
    for e in episodes:
        e.meta["target_state"] = poses[e.meta["target"]].tolist()


def state_stats(episodes: list, frame: str) -> dict:
    """Normalisation statistics of the states in ``frame``, as the manifest stores them."""
    x = np.concatenate([episode_states(e, frame)[int(e.meta.get("label_from", 0)):] for e in episodes])
    q = lambda p: np.quantile(x, p, axis=0).tolist()
    return {"mean": x.mean(0).tolist(), "std": x.std(0).tolist(), "min": x.min(0).tolist(),
            "max": x.max(0).tolist(), "q01": q(0.01), "q99": q(0.99)}


class FrameCache:
    """Every frame of the loaded episodes decoded and resized once, as one (N, 3, S, S) uint8
    array: a training step then gathers its images by index instead of decoding JPEGs."""

    def __init__(self, episodes: list, size: int, progress: bool = False):
        from tqdm import tqdm
        counts = np.array([len(e.frames) for e in episodes], np.int64)
        self.offsets = np.concatenate([[0], np.cumsum(counts)[:-1]]).astype(np.int64)
        self.images = np.empty((int(counts.sum()), 3, size, size), np.uint8)
        i = 0
        for e in tqdm(episodes, desc=f"decoding frames at {size}px", disable=not progress, leave=False):
            for k in range(len(e.frames)):
                self.images[i] = resize_image(e.rgb(k), size)
                i += 1

    def subset(self, keep: list[int]) -> "FrameCache":
        """The same frames for episodes ``keep`` (indices into the episodes it was built from)."""
        if keep == list(range(len(self.offsets))):
            return self
        out = FrameCache.__new__(FrameCache)
        out.images, out.offsets = self.images, self.offsets[keep]
        return out

    def gather(self, js: np.ndarray, ks: np.ndarray) -> np.ndarray:
        return self.images[self.offsets[js] + ks]


class _Questions:
    """Tokenized questions, each text once."""

    def __init__(self, tokenizer_json: str, max_len: int):
        from .tokenizer import TextTokenizer
        self.tok, self.max_len, self._ids = TextTokenizer.from_json(tokenizer_json), max_len, {}

    def __call__(self, texts: list[str]) -> tuple[torch.Tensor, torch.Tensor]:
        for t in texts:
            if t not in self._ids:
                self._ids[t] = self.tok.question(t, self.max_len)
        return (torch.tensor([self._ids[t][0] for t in texts]), torch.tensor([self._ids[t][1] for t in texts]))


def target_subset(episodes: list, share: float, seed: int) -> list:
    """The episodes of ``share`` of their targets: targets ordered by a hash of (seed, target id),
    so a smaller share's targets are always among a larger share's."""
    targets = sorted({e.meta["target"] for e in episodes}, key=lambda t: derive_seed(seed, "target_share", t))
    keep = set(targets[:max(1, round(share * len(targets)))])
    return [e for e in episodes if e.meta["target"] in keep]


def detour_repeats(episodes: list, repeat: int) -> list[int]:
    """``DataConfig.detour_repeat`` per episode: ``repeat`` for a recorded flight that is not the
    direct path (the first of ``pipeline.trajectory.VARIANTS``), 1 for the rest."""
    return [repeat if e.meta.get("variant", DIRECT) != DIRECT else 1 for e in episodes]


class ActionDataset:
    """Action samples, one per frame; ``batch(keys)`` assembles a step's samples at once."""

    def __init__(self, manifest: dict, episodes, tokenizer_json: str, image_size: int,
                 horizon: int, max_question_tokens: int, normalization: str = "mean_std", seed: int = 0,
                 state_frame: str = "world", frames: FrameCache | None = None, stats: dict | None = None,
                 repeats=None):
        """``episodes``: from :func:`load_episodes` (or a split name, to read them here); ``frames``
        their :class:`FrameCache` at ``image_size`` (built here when not given); ``stats`` the
        normalisation statistics (``observation.state`` in ``state_frame``, and ``action``) the model
        is trained and flown with: its checkpoint's, which are not the manifest's when it was
        initialised from a model trained on another run (default: the manifest's); ``repeats``
        how many samples an epoch each episode's frames give (default one each;
        :func:`detour_repeats`)."""
        self.episodes = load_episodes(manifest, episodes) if isinstance(episodes, str) else episodes
        self.frames = frames if frames is not None else FrameCache(self.episodes, image_size)
        stats = stats or manifest["stats"]
        self.state_norm = Normalizer(stats["observation.state"], normalization)
        self.action_norm = Normalizer(stats["action"], normalization)
        states = [self.state_norm(episode_states(e, state_frame)) for e in self.episodes]
        actions = [self.action_norm(e.actions) for e in self.episodes]
        self.lengths = np.array([len(a) for a in actions], np.int64)
        reps = [1] * len(self.lengths) if repeats is None else [int(r) for r in repeats]
        # an expert correction's frames before ``label_from`` (the flight's start) carry no label
        first = [int(e.meta.get("label_from", 0)) for e in self.episodes]
        self.index = np.array([(j, k) for j, n in enumerate(self.lengths) for _ in range(reps[j])
                               for k in range(first[j], n)], np.int64)
        self.states = np.concatenate(states).astype(np.float32)
        self.offsets = np.concatenate([[0], np.cumsum(self.lengths)[:-1]]).astype(np.int64)
        # each episode's actions followed by ``horizon`` zero rows, so a chunk is one slice
        self.act_offsets = np.concatenate([[0], np.cumsum(self.lengths + horizon)[:-1]]).astype(np.int64)
        self.actions = np.concatenate([np.concatenate([a, np.zeros((horizon, a.shape[1]), np.float32)])
                                       for a in actions]).astype(np.float32)
        self.questions = _Questions(tokenizer_json, max_question_tokens)
        self.horizon, self.seed = horizon, seed

    def __len__(self) -> int:
        return len(self.index)

    def __getitem__(self, key: int) -> dict:
        return {k: v[0] for k, v in self.batch([key]).items()}

    def batch(self, keys) -> dict:
        keys = np.asarray(keys, np.int64)
        js, ks = self.index[keys % len(self.index)].T
        steps = np.arange(self.horizon)
        texts = []
        for key, j in zip(keys, js):
            qas = self.episodes[j].qa
            texts.append(qas[int(_sample_rng(self.seed, key, len(self.index)).integers(len(qas)))]["question"]
                         if qas else "")
        q_ids, q_mask = self.questions(texts)
        return {"image": torch.from_numpy(self.frames.gather(js, ks)),
                "initial": torch.from_numpy(self.frames.gather(js, np.zeros_like(ks))),
                "state": torch.from_numpy(self.states[self.offsets[js] + ks]),
                "actions": torch.from_numpy(self.actions[(self.act_offsets[js] + ks)[:, None] + steps]),
                "action_mask": torch.from_numpy(ks[:, None] + steps < self.lengths[js][:, None]),
                "q_ids": q_ids, "q_mask": q_mask}


class LanguageDataset:
    """(terminal view, question, short answer) from the split's QA, plus the generic VQA."""

    def __init__(self, manifest: dict, episodes, tokenizer_json: str, image_size: int,
                 max_question_tokens: int, max_answer_tokens: int, vqa_samples: list[dict] | None = None,
                 frames: FrameCache | None = None):
        episodes = load_episodes(manifest, episodes) if isinstance(episodes, str) else episodes
        frames = frames if frames is not None else FrameCache(episodes, image_size)
        self.items = []   # (image index, question, answer)
        images = []
        for j, ep in enumerate(episodes):
            for qa in ep.qa:
                self.items.append((len(images), qa["question"], qa["answer"]))
            images.append(frames.gather(np.array([j]), np.array([len(ep.frames) - 1]))[0])
        for s in vqa_samples or []:
            self.items.append((len(images), s["question"], s["answer"]))
            images.append(resize_image(decode_jpeg(s["image"]), image_size))
        if not self.items:
            raise ValueError("manifest has no QA or generic VQA samples for this split")
        self.images = np.stack(images)
        self.questions = _Questions(tokenizer_json, max_question_tokens)
        self.max_a = max_answer_tokens

    def __len__(self) -> int:
        return len(self.items)

    def __getitem__(self, key: int) -> dict:
        return {k: v[0] for k, v in self.batch([key]).items()}

    def batch(self, keys) -> dict:
        items = [self.items[int(k) % len(self.items)] for k in keys]
        q_ids, q_mask = self.questions([q for _, q, _ in items])
        answers = [self.questions.tok.answer(a, self.max_a) for _, _, a in items]
        return {"image": torch.from_numpy(self.images[[i for i, _, _ in items]]),
                "q_ids": q_ids, "q_mask": q_mask,
                "answer_in": torch.tensor([a[0] for a in answers]),
                "answer_target": torch.tensor([a[1] for a in answers]),
                "answer_mask": torch.tensor([a[2] for a in answers])}


def load_vqa(manifest: dict) -> list[dict]:
    g = manifest.get("generic_vqa")
    return read_vqa_shard(resolve(manifest, g["path"])) if g else []


class StepBatches:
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
