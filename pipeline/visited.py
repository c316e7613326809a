"""Visited states: the poses a policy actually flew, as ``fgeqa eval --record-states FILE`` writes them.

The file is the one thing the evaluation (``train.eval``) and the pipeline's expert corrections
(``pipeline.stages.aggregate``) share, so the pipeline never imports the trainer. One JSON
document::

    {"format": "fgeqa-visited/1", "run": NAME, "spec_hash": ..., "split": "train",
     "policies": {LABEL: SOURCE, ...},
     "flights": [{"policy": LABEL, "episode": ID, "target": UNIT, "endpoint": ENDPOINT_ID, "qa": QA_ID,
                  "seed": 0, "start": "recorded" | "fresh", "end": "stop" | "collision" | "step_cap",
                  "poses": [[x, y, z, yaw, pitch], ...], "chunk_starts": [0, 10, ...],
                  "blocked": [x, y, z, yaw, pitch] | null, "collided_with": "tree" | ""}, ...]}

``poses`` run from the flight's first pose (the recorded start, or a fresh one) to its last free
pose; ``chunk_starts`` are the steps at which the policy re-planned; after a collision
``blocked`` is the pose the colliding command was flying to and ``collided_with`` what it hit.
"""
from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .files import write_json_atomic

FORMAT = "fgeqa-visited/1"
STARTS = ("recorded", "fresh")
ENDS = ("stop", "collision", "step_cap")


class VisitedError(ValueError):
    """A states file that cannot be used: the message names the file and the field."""


@dataclass(frozen=True)
class VisitedFlight:
    policy: str
    episode: str
    target: str
    endpoint: str
    qa: str
    seed: int
    start: str
    end: str
    poses: np.ndarray            # (N, 5) x, y, z, yaw, pitch
    chunk_starts: tuple[int, ...]
    blocked: tuple[float, ...] | None
    collided_with: str

    @property
    def collided(self) -> bool:
        return self.end == "collision"

    def digest(self) -> str:
        """What a correction of this flight depends on (its label and its poses)."""
        h = hashlib.sha256(json.dumps([self.policy, self.episode, self.endpoint, self.seed, self.start,
                                       self.end, list(self.chunk_starts), self.blocked]).encode())
        h.update(np.ascontiguousarray(self.poses, np.float64).tobytes())
        return h.hexdigest()[:16]


def _pose(p) -> list[float]:
    return [round(float(v), 6) for v in p]


def flight_entry(policy: str, episode: dict, qa: dict, seed: int, start: str, rollout, hit: str) -> dict:
    """One flight of ``fgeqa eval`` (a ``train.eval.rollout.Rollout``) as the file holds it."""
    b = rollout.blocked
    return {"policy": policy, "episode": episode["id"], "target": episode["target"],
            "endpoint": episode.get("endpoint", ""), "qa": qa["id"], "seed": int(seed), "start": start,
            "end": rollout.end, "poses": [_pose((p.x, p.y, p.z, p.yaw, p.pitch)) for p in rollout.poses],
            "chunk_starts": [int(c) for c in rollout.chunk_starts],
            "blocked": _pose((b.x, b.y, b.z, b.yaw, b.pitch)) if (rollout.collided and b is not None) else None,
            "collided_with": hit}


def write_visited(path: str | Path, manifest: dict, split: str, policies: dict[str, str], flights: list[dict]) -> Path:
    """The states file, written through a temporary name (flights in the evaluation's item order)."""
    doc = {"format": FORMAT, "run": manifest.get("name", ""), "spec_hash": manifest.get("spec_hash", ""),
           "split": split, "policies": dict(sorted(policies.items())), "flights": flights}
    write_json_atomic(path, doc)
    return Path(path)


_cache: dict[tuple, list[VisitedFlight]] = {}


def read_visited(path: str | Path) -> list[VisitedFlight]:
    """Every flight of a states file, checked; cached per process by the file's size and mtime."""
    p = Path(path)
    try:
        st = p.stat()
    except FileNotFoundError:
        raise VisitedError(f"{p}: no such states file (write one with fgeqa eval --record-states)") from None
    key = (str(p.resolve()), st.st_size, st.st_mtime_ns)
    if key not in _cache:
        _cache.clear()
        _cache[key] = _parse(p)
    return _cache[key]


def _parse(p: Path) -> list[VisitedFlight]:
    try:
        doc = json.loads(p.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        raise VisitedError(f"{p}: not a JSON states file ({e})") from None
    if not isinstance(doc, dict) or doc.get("format") != FORMAT:
        raise VisitedError(f"{p}: field 'format': expected {FORMAT!r}, got "
                           f"{doc.get('format') if isinstance(doc, dict) else type(doc).__name__!r}")
    flights = doc.get("flights")
    if not isinstance(flights, list):
        raise VisitedError(f"{p}: field 'flights': expected a list")
    out = []
    for i, f in enumerate(flights):
        where = f"{p}: flights[{i}]"
        try:
            poses = np.asarray(f["poses"], np.float64)
            blocked = f.get("blocked")
            v = VisitedFlight(policy=str(f["policy"]), episode=str(f["episode"]), target=str(f["target"]),
                              endpoint=str(f["endpoint"]), qa=str(f["qa"]), seed=int(f["seed"]),
                              start=str(f["start"]), end=str(f["end"]), poses=poses,
                              chunk_starts=tuple(int(c) for c in f.get("chunk_starts", [])),
                              blocked=tuple(float(x) for x in blocked) if blocked is not None else None,
                              collided_with=str(f.get("collided_with", "")))
        except KeyError as e:
            raise VisitedError(f"{where}: field {e.args[0]!r} is missing") from None
        except (TypeError, ValueError) as e:
            raise VisitedError(f"{where}: {e}") from None
        if poses.ndim != 2 or poses.shape[1] != 5 or len(poses) < 1:
            raise VisitedError(f"{where}.poses: expected a list of [x, y, z, yaw, pitch], got shape {poses.shape}")
        if not np.all(np.isfinite(poses)):
            raise VisitedError(f"{where}.poses: holds a value that is not finite")
        if v.start not in STARTS:
            raise VisitedError(f"{where}.start: must be one of {', '.join(STARTS)}, got {v.start!r}")
        if v.end not in ENDS:
            raise VisitedError(f"{where}.end: must be one of {', '.join(ENDS)}, got {v.end!r}")
        out.append(v)
    return out
