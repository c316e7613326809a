"""A second, independent OCR engine on a run's text evidence: Tesseract (the ``tesseract`` command
from Debian's ``tesseract-ocr`` package), which the project itself never uses.

The same measure as ``bench/evidence.py``: for every episode with a Text Recognition QA, the
first and last frames as the shards store them; a frame reads the answer when Tesseract's text,
upper-cased with everything but letters and digits removed, contains the answer so normalised.
Tesseract wants glyphs some 20-30 px tall, so each frame is also read upscaled 3x (cubic), and
a frame counts as read when either reading holds the answer. Without the command it says so and
gives no section.
"""
from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
COMMAND = "python -m bench independent_ocr"


def _norm(text: str) -> str:
    return re.sub(r"[^A-Z0-9]", "", text.upper())


def tesseract(rgb, scale: int) -> str:
    import cv2
    img = cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR)
    if scale > 1:
        img = cv2.resize(img, None, fx=scale, fy=scale, interpolation=cv2.INTER_CUBIC)
    with tempfile.TemporaryDirectory() as tmp:
        p = os.path.join(tmp, "f.png")
        cv2.imwrite(p, img)
        out = subprocess.run(["tesseract", p, "stdout", "--psm", "11"], capture_output=True, text=True)
    return out.stdout


def reads(rgb, answer: str) -> bool:
    want = _norm(answer)
    return bool(want) and any(want in _norm(tesseract(rgb, s)) for s in (1, 3))


def measure(run: Path) -> dict:
    from pipeline.manifest import load_manifest, resolve
    from pipeline.shards import ShardReader
    m = load_manifest(run)
    counts, t0 = {}, time.perf_counter()
    readers = {}
    for ep in m["episodes"]:
        for qa in (q for q in ep.get("qa", []) if q["category"] == "Text Recognition"):
            if ep["shard"] not in readers:
                readers[ep["shard"]] = ShardReader(resolve(m, ep["shard"]))
            e = readers[ep["shard"]].episode(ep["id"])
            c = counts.setdefault(ep.get("target_category", "?"), {"qa": 0, "terminal": 0, "initial": 0})
            c["qa"] += 1
            c["terminal"] += reads(e.rgb(len(e) - 1), qa["answer"])
            c["initial"] += reads(e.rgb(0), qa["answer"])
    for r in readers.values():
        r.close()
    return {"counts": counts, "seconds": time.perf_counter() - t0}


def main(run: Path | None = None) -> str | None:
    run = Path(run or os.environ.get("FGEQA_BENCH_RUN") or ROOT / "runs" / "default")
    if not shutil.which("tesseract"):
        print("bench independent_ocr: no `tesseract` command (apt install tesseract-ocr)", file=sys.stderr)
        return None
    if not (run / "manifest.json").is_file():
        print(f"bench independent_ocr: no run at {run}", file=sys.stderr)
        return None
    from bench.legibility import cpu_model
    r = measure(run)
    c = r["counts"]
    n = sum(v["qa"] for v in c.values())
    term, init = sum(v["terminal"] for v in c.values()), sum(v["initial"] for v in c.values())
    version = subprocess.run(["tesseract", "--version"], capture_output=True, text=True).stdout.splitlines()[0]
    lines = ["## Text evidence read by an independent OCR engine", "",
             f"`{COMMAND}` on `{run.name}` ({version}, which the project does not use; {cpu_model()}, "
             f"{r['seconds']:.0f} s): each Text Recognition QA's episode, first and last frames as stored, read "
             "as is and upscaled 3x.", "",
             "| target | text QA | terminal frames read | initial frames read |", "| --- | ---: | ---: | ---: |"]
    for cat, v in sorted(c.items()):
        lines.append(f"| {cat} | {v['qa']} | {v['terminal']} ({100 * v['terminal'] / v['qa']:.0f}%) | "
                     f"{v['initial']} ({100 * v['initial'] / v['qa']:.0f}%) |")
    lines.append(f"| all | {n} | {term} ({100 * term / max(1, n):.0f}%) | {init} ({100 * init / max(1, n):.0f}%) |")
    return "\n".join(lines)


if __name__ == "__main__":
    sys.path[0] = str(ROOT)
    print(main(Path(sys.argv[1]) if len(sys.argv) > 1 else None))
