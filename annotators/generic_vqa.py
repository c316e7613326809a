"""Generic VQA from LLaVA-Instruct-150K: objective, single-turn, short-answer samples.

Input is the published JSON layout: a list of records ``{"id", "image", "conversations":
[{"from": "human"|"gpt", "value": ...}, ...]}`` with an ``<image>`` token in the first human
turn, and a local folder of the COCO images the records name.

The paper's three steps, as implemented here:

1. *Task filtering*, objective visual questions only. A question is kept when it starts like a
   factual question (``OBJECTIVE_START``: what / which / how many / is / are / does / where / who
   ...) and contains none of the open-ended markers of ``SUBJECTIVE`` (describe, explain, why,
   how would, what might, could, possible, reason, purpose, significance, imagine, ...).
2. *Format alignment*, single-turn pairs only: every human/gpt pair of a record becomes its own
   single-turn sample (a record must alternate human, gpt). A pair after the first is kept only
   when its question is self-contained, i.e. uses none of the pronouns of ``CONTEXT_WORDS``
   (it, they, this, these, ...) that would refer back to the dialogue it was cut from.
3. *Length constraint*: answers of at most 32 characters (after trimming whitespace).

Records that cannot be used are counted by reason: ``malformed_record``, ``missing_image``,
``not_objective``, ``context_dependent``, ``answer_too_long``, ``empty``; ``over_max_samples``
counts what passed the filters beyond ``max_samples``.
"""
from __future__ import annotations

import hashlib
import json
import re
from pathlib import Path

import cv2
import numpy as np

from pipeline.world.scene import MAX_ANSWER_CHARS

SOURCE = "llava_instruct_150k"

OBJECTIVE_START = re.compile(
    r"^(what|which|how many|how much|how old|is|are|was|were|does|do|did|can you see|can you spot|"
    r"where|who|whose|when|name|count|identify|read)\b", re.I)
SUBJECTIVE = re.compile(
    r"\b(describe|description|explain|discuss|elaborate|why|how would|how could|how might|how can|"
    r"how does|how do|how did|what might|what could|what would|what should|what can be|might|could|"
    r"would|should|possible|possibly|potential|likely|reason|reasons|purpose|significance|benefit|"
    r"benefits|advantage|advantages|challenge|challenges|imagine|suggest|implies|imply|infer|"
    r"inferred|opinion|think|feel|story|poem|what is happening|what is going on)\b",
    re.I)
CONTEXT_WORDS = re.compile(r"\b(it|its|they|them|their|this|that|these|those|he|she|him|her|his|hers|"
                           r"the same|such|there)\b", re.I)
# "there" only counts as context when it is a place reference, not "is there a ...":
_THERE_EXISTENTIAL = re.compile(r"\b(is|are|was|were) there\b", re.I)


def clean_question(text: str) -> str:
    return " ".join(text.replace("<image>", " ").split())


def is_objective(question: str) -> bool:
    return bool(OBJECTIVE_START.search(question)) and not SUBJECTIVE.search(question)


def is_self_contained(question: str) -> bool:
    return not CONTEXT_WORDS.search(_THERE_EXISTENTIAL.sub("", question))


def _pairs(record: dict) -> list[tuple[str, str]] | None:
    conv = record.get("conversations")
    if not isinstance(conv, list) or len(conv) < 2 or len(conv) % 2:
        return None
    out = []
    for h, g in zip(conv[0::2], conv[1::2]):
        if not (isinstance(h, dict) and isinstance(g, dict)) or h.get("from") != "human" or g.get("from") != "gpt":
            return None
        if not isinstance(h.get("value"), str) or not isinstance(g.get("value"), str):
            return None
        out.append((h["value"], g["value"]))
    return out


def select(records: list, image_dir: Path) -> tuple[list[dict], dict[str, int]]:
    """Samples ``{"id", "question", "answer", "source", "image_path"}`` and drop counts by reason."""
    dropped: dict[str, int] = {}

    def drop(reason: str, n: int = 1):
        dropped[reason] = dropped.get(reason, 0) + n

    keep = []
    for rec in records:
        pairs = _pairs(rec) if isinstance(rec, dict) else None
        if pairs is None or not isinstance(rec.get("image"), str) or "id" not in rec:
            drop("malformed_record")
            continue
        path = image_dir / rec["image"]
        if not path.is_file():
            drop("missing_image", len(pairs))
            continue
        for k, (q_raw, a_raw) in enumerate(pairs):
            q, a = clean_question(q_raw), a_raw.strip()
            if not q or not a:
                drop("empty")
            elif not is_objective(q):
                drop("not_objective")
            elif k > 0 and not is_self_contained(q):
                drop("context_dependent")
            elif len(a) > MAX_ANSWER_CHARS:
                drop("answer_too_long")
            else:
                keep.append({"id": f"{rec['id']}" if len(pairs) == 1 else f"{rec['id']}-t{k}",
                             "question": q, "answer": a, "source": SOURCE, "image_path": str(path)})
    return keep, dropped


def _jpeg(path: str) -> bytes:
    data = Path(path).read_bytes()
    if data[:3] == b"\xff\xd8\xff":
        return data
    img = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_COLOR)
    if img is None:
        raise ValueError(f"{path}: not an image")
    ok, buf = cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, 90])
    return buf.tobytes()


class _LazySamples:
    """The samples with their JPEG bytes read one at a time (80K COCO images do not fit in memory)."""

    def __init__(self, samples: list[dict]):
        self.samples = samples

    def __len__(self):
        return len(self.samples)

    def __iter__(self):
        for s in self.samples:
            yield dict(s, image=_jpeg(s["image_path"]))


def build_vqa_shard(json_path: str | Path, image_dir: str | Path, out_path: str | Path,
                    max_samples: int = 0) -> dict:
    """Filter a LLaVA-Instruct-style JSON and write a generic-VQA MCAP shard.

    Returns ``{"samples": n, "dropped": {reason: n}, "sha256": ..., "records": n}``. Samples keep
    the file's order; ``max_samples`` (0 = all) keeps the first that pass.
    """
    from pipeline.shards import write_vqa_shard

    json_path, image_dir, out_path = Path(json_path), Path(image_dir), Path(out_path)
    try:
        records = json.loads(json_path.read_text(encoding="utf-8"))
    except (OSError, ValueError) as e:
        raise ValueError(f"{json_path}: not a readable JSON file ({e})") from None
    if not isinstance(records, list):
        raise ValueError(f"{json_path}: expected a JSON list of records, got {type(records).__name__}")
    if not image_dir.is_dir():
        raise ValueError(f"{image_dir}: no such image folder")
    samples, dropped = select(records, image_dir)
    if max_samples and len(samples) > max_samples:
        dropped["over_max_samples"] = len(samples) - max_samples
        samples = samples[:max_samples]
    out_path.parent.mkdir(parents=True, exist_ok=True)
    write_vqa_shard(out_path, _LazySamples(samples))
    h = hashlib.sha256()
    with open(out_path, "rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            h.update(chunk)
    return {"samples": len(samples), "dropped": dict(sorted(dropped.items())), "sha256": h.hexdigest(),
            "records": len(records)}
