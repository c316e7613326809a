"""Contact sheets: what the benchmark promises, shown in the pixels.

``fgeqa stats RUN --sheets DIR`` writes one PNG per question category, ``DIR/evidence_<category>.png``:
for sample episodes (spread over targets), each episode's first and last frames as the shards
store them side by side, the question and answer, and the pixel rule's verdict on both views
(the answering feature's size in pixels, unoccluded share, share in frame: legible at the
terminal view, not answerable at the initial one). A person looking at a sheet can check that
the answer is absent from the initial view and present in the terminal one.

The verdicts come from the run's stage records (the initial view's and the endpoint's evidence);
a run folder without them (a copied dataset) gets the frames and QA only.
"""
from __future__ import annotations

import io
import os
from pathlib import Path

import cv2
import numpy as np
from PIL import Image

from ..files import write_atomic
from ..run_folder import ENDPOINTS, INITIAL_VIEWS, RunFolder
from ..world.evidence import PIXEL_RULES
from . import ExportError

TILE = 224
TEXT_W = 470
FONT = cv2.FONT_HERSHEY_SIMPLEX


def _slug(category: str) -> str:
    return category.lower().replace(" ", "_")


def _view_evidence(folder: RunFolder, stage: str, unit: str, view_id: str, field: str) -> dict | None:
    rec = folder.record(stage, unit)
    if rec is None:
        return None
    return next((v["evidence"] for v in rec.get(field, []) if v["id"] == view_id), None)


def _verdict(ev: dict | None, part: str, category: str, where: str) -> tuple[str, bool | None]:
    """One line on a part in a view, and whether it is legible (terminal) / answerable (initial)."""
    if ev is None or part not in ev.get("parts", {}):
        return f"{where}: (no record of this view)", None
    p = ev["parts"][part]
    rule = PIXEL_RULES.get(category)
    if where == "terminal":
        ok, need, word, px = p["legible"], rule.legible_px if rule else 0, "legible", p.get("feature_px", 0)
    else:       # the generous rule: the feature's size not foreshortened
        ok, need, word = p.get("answerable", p["legible"]), rule.answerable_px if rule else 0, "answerable"
        px = p.get("feature_px_plain", p.get("feature_px", 0))
    size = f"{px:.1f} px (need {need:g})" if rule else f"{p['pixels']} px"
    return (f"{where}: {word if ok else 'not ' + word}; feature {size}, {p['unoccluded']:.0%} unoccluded, "
            f"{p.get('in_frame', 1):.0%} in frame, {p['angle_deg']:.0f} deg"), ok


def _text_block(lines: list[tuple[str, tuple]], width: int, height: int) -> np.ndarray:
    img = np.full((height, width, 3), 250, np.uint8)
    y = 18
    for text, colour in lines:
        words, line = text.split(), ""
        for w in words:
            trial = (line + " " + w).strip()
            if cv2.getTextSize(trial, FONT, 0.42, 1)[0][0] > width - 12 and line:
                cv2.putText(img, line, (6, y), FONT, 0.42, colour, 1, cv2.LINE_AA)
                y += 16
                line = w
            else:
                line = trial
        if line:
            cv2.putText(img, line, (6, y), FONT, 0.42, colour, 1, cv2.LINE_AA)
            y += 16
        y += 4
    return img


def _pick(items: list[tuple[dict, dict]], n: int) -> list[tuple[dict, dict]]:
    """``n`` items, one target after another (each target's first item first)."""
    firsts, rest, seen = [], [], set()
    for it in items:
        (rest if it[0]["target"] in seen else firsts).append(it)
        seen.add(it[0]["target"])
    return (firsts + rest)[:n]


def draw_sheets(run: str | os.PathLike, out_dir: str | os.PathLike, per_category: int = 6) -> list[Path]:
    """Write ``out_dir/evidence_<category>.png`` for every question category of the run."""
    from ..manifest import ManifestError, load_manifest, resolve
    from ..shards import ShardReader, decode_jpeg
    try:
        m = load_manifest(run)
    except ManifestError as e:
        raise ExportError(str(e)) from None
    folder = RunFolder(m["_root"])
    by_cat: dict[str, list] = {}
    for ep in sorted(m["episodes"], key=lambda e: e["id"]):
        for qa in ep.get("qa", []):
            by_cat.setdefault(qa["category"], []).append((ep, qa))
    out_dir = Path(out_dir)
    written = []
    readers: dict[str, ShardReader] = {}
    try:
        for cat in sorted(by_cat):
            rows = []
            for ep, qa in _pick(by_cat[cat], per_category):
                if ep["shard"] not in readers:
                    readers[ep["shard"]] = ShardReader(resolve(m, ep["shard"]))
                e = readers[ep["shard"]].episode(ep["id"])
                first, last = (decode_jpeg(e.frames[k]) if isinstance(e.frames[k], (bytes, bytearray))
                               else e.frames[k] for k in (0, -1))
                tiles = [cv2.resize(im, (TILE, TILE), interpolation=cv2.INTER_NEAREST) for im in (first, last)]
                part = qa.get("evidence", "")
                ini = _verdict(_view_evidence(folder, INITIAL_VIEWS, ep["target"], ep["start"], "views"),
                               part, cat, "initial")
                ter = _verdict(_view_evidence(folder, ENDPOINTS, ep["target"], ep["endpoint"], "candidates"),
                               part, cat, "terminal")
                green, red, grey = (20, 120, 20), (170, 20, 20), (90, 90, 90)
                lines = [(ep["id"], grey), ("Q: " + qa["question"], (0, 0, 0)), ("A: " + qa["answer"], (0, 0, 0)),
                         (ini[0], grey if ini[1] is None else (red if ini[1] else green)),
                         (ter[0], grey if ter[1] is None else (green if ter[1] else red))]
                panel = _text_block(lines, TEXT_W, TILE)
                for t in tiles:
                    cv2.rectangle(t, (0, 0), (TILE - 1, TILE - 1), (255, 255, 255), 1)
                cv2.putText(tiles[0], "first frame", (4, 14), FONT, 0.4, (255, 255, 255), 1, cv2.LINE_AA)
                cv2.putText(tiles[1], "last frame", (4, 14), FONT, 0.4, (255, 255, 255), 1, cv2.LINE_AA)
                rows.append(np.hstack([tiles[0], tiles[1], panel]))
            head = _text_block([(f"{cat}: {len(by_cat[cat])} QA in the run; initial view (left) and terminal "
                                 f"view (right) of {len(rows)} episodes", (0, 0, 0))], rows[0].shape[1], 28)
            sheet = np.vstack([head] + rows)
            path = out_dir / f"evidence_{_slug(cat)}.png"
            buf = io.BytesIO()    # a 256-colour PNG: a fifth of the bytes, and still plain to look at
            Image.fromarray(sheet).quantize(256, method=Image.Quantize.MEDIANCUT).save(buf, "PNG", optimize=True)
            write_atomic(path, buf.getvalue())
            written.append(path)
    finally:
        for r in readers.values():
            r.close()
    return written
