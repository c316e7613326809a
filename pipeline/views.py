"""Rendered views kept between stages: a JPEG on disk and its pose and evidence in the record."""
from __future__ import annotations

import dataclasses
import hashlib
import math
from pathlib import Path

import numpy as np

from .files import write_atomic
from .geometry import Pose
from .shards import decode_jpeg, encode_jpeg
from .world.evidence import PartEvidence, TargetEvidence


def pose_to_list(p: Pose) -> list[float]:
    return [round(float(v), 9) for v in (p.x, p.y, p.z, p.yaw, p.pitch)]


def pose_from_list(v) -> Pose:
    return Pose(*(float(x) for x in v))


def evidence_to_dict(e: TargetEvidence) -> dict:
    d = dataclasses.asdict(e)
    for k in ("completeness", "unoccluded", "visible_fraction", "distance"):
        d[k] = round(float(d[k]), 6)
    for p in d["parts"].values():
        for k in ("unoccluded", "angle_deg", "distance", "feature_px", "feature_px_plain", "in_frame"):
            p[k] = round(float(p[k]), 6) if math.isfinite(p[k]) else 180.0
    return d


def evidence_from_dict(d: dict) -> TargetEvidence:
    d = dict(d)
    parts = {n: PartEvidence(**p) for n, p in d.pop("parts").items()}
    return TargetEvidence(**d, parts=parts)


def save_view(path: Path, rgb: np.ndarray) -> str:
    """JPEG, atomically (the unit's record is written after all its files); returns a hash of
    the bytes written (what a reviewer of the view judged)."""
    data = encode_jpeg(rgb)
    write_atomic(path, data)
    return hashlib.sha256(data).hexdigest()[:16]


def load_view(path: Path) -> np.ndarray:
    return decode_jpeg(Path(path).read_bytes())


def view_record(view_id: str, pose: Pose, evidence: TargetEvidence, image: str, **extra) -> dict:
    return dict(id=view_id, pose=pose_to_list(pose), evidence=evidence_to_dict(evidence), image=image, **extra)


def annotator_view(ctx, stage: str, rec: dict, target):
    """An ``annotators.View`` from a stored view record of ``stage``."""
    from annotators import View
    rgb = load_view(ctx.folder.path(stage, rec["image"]))
    return View(rgb=rgb, pose=pose_from_list(rec["pose"]), camera=ctx.camera(), target=target,
                evidence=evidence_from_dict(rec["evidence"]), view_id=rec["id"])
