"""A small synthetic run folder (shards + manifest) for tests of the readers of runs
(exporter, trainer) that should not wait for the renderer. Frames are drawn, not rendered."""
from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np

from pipeline.geometry import Camera, Pose, command_between, encode_action
from pipeline.manifest import FORMAT
from pipeline.shards import Episode, ShardWriter, write_vqa_shard, encode_jpeg
from pipeline.world.scene import CATEGORIES


def _frame(k: int, n: int, colour) -> np.ndarray:
    img = np.full((224, 224, 3), 90, np.uint8)
    r = 10 + int(80 * k / max(1, n - 1))
    cv2.circle(img, (112, 112), r, colour, -1)
    cv2.putText(img, f"{k}", (5, 20), cv2.FONT_HERSHEY_SIMPLEX, 0.6, (255, 255, 255), 1)
    return img


def make_run(root: Path, n_episodes: int = 6, frames: int = 24, episodes_per_shard: int = 4, seed: int = 0) -> Path:
    root = Path(root)
    (root / "shards").mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(seed)
    cam = Camera()
    episodes, shards = [], []
    all_states, all_actions = [], []
    for s0 in range(0, n_episodes, episodes_per_shard):
        rel = f"shards/shard-{s0 // episodes_per_shard:05d}.mcap"
        nfr = 0
        ids = []
        with ShardWriter(root / rel, cam) as w:
            for e in range(s0, min(n_episodes, s0 + episodes_per_shard)):
                n = frames + (e % 3)
                start = np.array([rng.uniform(-15, 15), rng.uniform(-15, 15), rng.uniform(4, 8)])
                end = np.array([rng.uniform(-3, 3), rng.uniform(-3, 3), 3.0])
                poses = [Pose.looking_at(start + (end - start) * k / (n - 1), (0, 0, 0.5)) for k in range(n)]
                states = np.stack([p.state() for p in poses])
                cmds = np.stack([command_between(poses[k], poses[min(k + 1, n - 1)]) for k in range(n)])
                stop = [1.0 if k >= n - 3 else 0.0 for k in range(n)]
                acts = np.stack([encode_action(c, st) for c, st in zip(cmds, stop)])
                cat = CATEGORIES[e % len(CATEGORIES)]
                qa = [{"id": f"ep{e:03d}/q0", "category": cat, "question": f"What is shown on item {e}?",
                       "answer": ["red", "3", "open", "abc123"][e % 4], "reasoning": "seen up close",
                       "evidence": "part", "reviewer": "auto"}]
                meta = {"id": f"ep{e:03d}", "scene": f"urban_block-{e % 2:03d}", "environment": "urban_block",
                        "target": f"urban_block-{e % 2:03d}/t0", "target_category": "car"}
                colour = tuple(int(c) for c in rng.integers(0, 255, 3))
                w.write_episode(Episode(meta=meta, frames=[encode_jpeg(_frame(k, n, colour)) for k in range(n)],
                                        states=states, commands=cmds, actions=acts, qa=qa))
                d = np.linalg.norm(np.diff(states[:, :3], axis=0), axis=1).sum()
                episodes.append(dict(meta, shard=rel, split=["train", "train", "val", "test"][e % 4], frames=n,
                                     fps=10.0, perturbed=bool(e % 3 == 0), yaw_offset_deg=[0, 15, -15, 30, -30][e % 5],
                                     start=f"s{e}", path_length_m=float(d), endpoint=f"e{e}", endpoint_reviewer="auto",
                                     qa=qa))
                all_states.append(states); all_actions.append(acts)
                nfr += n
                ids.append(e)
        import hashlib
        data = (root / rel).read_bytes()
        shards.append({"path": rel, "sha256": hashlib.sha256(data).hexdigest(), "bytes": len(data),
                       "episodes": len(ids), "frames": nfr})
    vqa = []
    for i in range(5):
        img = np.zeros((64, 64, 3), np.uint8); img[:] = [(255, 0, 0), (0, 255, 0), (0, 0, 255), (255, 255, 0), (0, 255, 255)][i]
        vqa.append({"id": f"v{i}", "question": "What colour is the image?", "answer": ["red", "green", "blue", "yellow", "cyan"][i],
                    "source": "synthetic", "image": encode_jpeg(img)})
    write_vqa_shard(root / "shards/generic_vqa.mcap", vqa)

    def stats(x):
        x = np.concatenate(x)
        return {"mean": x.mean(0).tolist(), "std": (x.std(0) + 1e-6).tolist(), "min": x.min(0).tolist(),
                "max": x.max(0).tolist(), "q01": np.quantile(x, 0.01, 0).tolist(), "q99": np.quantile(x, 0.99, 0).tolist()}
    manifest = {"format": FORMAT, "name": "synthetic", "spec": {}, "spec_hash": "0" * 64,
                "camera": {"width": cam.width, "height": cam.height, "fov_deg": cam.fov_deg}, "fps": 10.0,
                "shards": shards, "episodes": episodes,
                "generic_vqa": {"path": "shards/generic_vqa.mcap", "sha256": "", "samples": len(vqa), "dropped": {}},
                "stages": {}, "stats": {"observation.state": stats(all_states), "action": stats(all_actions)}}
    (root / "manifest.json").write_text(json.dumps(manifest, indent=1))
    return root / "manifest.json"
