"""Reading text from pixels: a RapidOCR reader and the one rule for "does this reading say X".

The geometry oracle (``annotators.oracle``) knows what every evidence part says and decides
legibility from pixel counts and angles. This module is the check that the *pixels* say it: a
real OCR engine (RapidOCR: PP-OCRv4 detection and recognition as ONNX models shipped inside the
``rapidocr-onnxruntime`` wheel, run on the CPU with no network) reads a rendered frame, and
``reads_answer`` decides whether what it read contains a Text Recognition answer.

Frames are small (224 x 224, JPEG-decoded as the shards store them) and the evidence is small
in them. The engine's detector already resizes every frame to a 736 px shorter side; resizing
the frame before that (``ReaderConfig.upscale``, so the recogniser crops from a larger image)
was measured by ``bench/legibility.py`` on the same renders and reads no more (see
BENCHMARKS.md), so the default passes the frame as it is; the angle classifier is off (the
camera never rolls, so text is never upside down). Nothing here sees ground truth: the reader is
given only the frame.

One engine per process, built on first use with single-threaded onnxruntime sessions (the
results do not depend on thread scheduling and the cores stay free for other workers). Objects
holding a ``ReaderConfig`` (the annotators below) pickle without the engine, which a worker
process builds on its first read.
"""
from __future__ import annotations

import math
import re
import threading
from dataclasses import dataclass

import cv2
import numpy as np

from .base import QA, Answerer, CounterfactualChecker, QAVerifier, Verdict, View
from .oracle import UNKNOWN, OracleAnswerer, OracleCounterfactual, OracleQAVerifier, match_part

PACKAGE = "rapidocr-onnxruntime"
PACKAGE_VERSION = "1.4.4"


class OCRUnavailable(RuntimeError):
    """The OCR package is not installed (or its models cannot be loaded)."""


@dataclass(frozen=True)
class ReaderConfig:
    """How a frame is prepared for the engine and which readings are kept.

    ``upscale``: the frame is resized by this factor (``interpolation``) before detection, so
    the recogniser crops text from a larger image (x2 and x3 read no more on 224 renders than
    x1; ``bench/legibility.py`` measures it). ``pad``: a border (share of the longer side, edge
    colour) so that text filling the image, as on a bare texture, is still detected.
    ``det_side``: the detector input's shorter side (RapidOCR's default 736; a bare texture needs
    far less). ``min_confidence``, ``box_thresh``, ``unclip_ratio``: RapidOCR's recognition
    score cut, detection box score cut and box growth. ``use_angle_cls``: off, the camera has no
    roll, so text is never upside down and the 180-degree classifier can only flip correct
    readings. ``threads``: onnxruntime intra- and inter-op threads.
    """

    upscale: float = 1.0
    interpolation: str = "cubic"       # "linear" | "cubic" | "lanczos"
    pad: float = 0.0
    det_side: int = 736
    min_confidence: float = 0.5
    box_thresh: float = 0.5
    unclip_ratio: float = 1.6
    use_angle_cls: bool = False
    threads: int = 1

    def __post_init__(self):
        if not self.upscale >= 1.0:
            raise ValueError(f"upscale: must be at least 1, got {self.upscale}")
        if self.interpolation not in _INTERPOLATIONS:
            raise ValueError(f"interpolation: one of {', '.join(_INTERPOLATIONS)}, got {self.interpolation!r}")
        if not 0.0 <= self.pad <= 1.0:
            raise ValueError(f"pad: must be in [0, 1], got {self.pad}")
        if self.det_side < 32:
            raise ValueError(f"det_side: must be at least 32, got {self.det_side}")
        if not 0.0 <= self.min_confidence <= 1.0:
            raise ValueError(f"min_confidence: must be in [0, 1], got {self.min_confidence}")
        if self.threads < 1:
            raise ValueError(f"threads: must be at least 1, got {self.threads}")


_INTERPOLATIONS = {"linear": cv2.INTER_LINEAR, "cubic": cv2.INTER_CUBIC, "lanczos": cv2.INTER_LANCZOS4}


@dataclass(frozen=True)
class Reading:
    """One text line the engine read: its text, the recogniser's confidence and its box (four
    (x, y) corners, clockwise from top-left, in the input image's pixels)."""

    text: str
    confidence: float
    box: tuple[tuple[float, float], ...]

    @property
    def centre(self) -> tuple[float, float]:
        b = np.asarray(self.box, dtype=np.float64)
        return float(b[:, 0].mean()), float(b[:, 1].mean())

    @property
    def height(self) -> float:
        b = np.asarray(self.box, dtype=np.float64)
        return float(b[:, 1].max() - b[:, 1].min())


# ------------------------------------------------------------------------------------------------
# the engine

def available() -> str:
    """"" when the OCR package and its runtime can be imported here, else why not (cheap: it
    finds the modules without loading the models)."""
    import importlib.util
    for mod in ("rapidocr_onnxruntime", "onnxruntime", "pyclipper", "shapely"):
        if importlib.util.find_spec(mod) is None:
            return (f"the OCR reader needs the package {PACKAGE} (pip install --no-deps {PACKAGE}=={PACKAGE_VERSION}: `make venv` does it); "
                    f"module {mod} is not installed")
    return ""


def identity(cfg: ReaderConfig | None = None) -> dict:
    """What can change a reading (for provenance keys): the engine's version and the reader's
    settings."""
    from dataclasses import asdict
    from importlib import metadata
    try:
        version = metadata.version(PACKAGE)
    except metadata.PackageNotFoundError:
        version = "not installed"
    return {"backend": "ocr", "engine": f"{PACKAGE} {version}", "reader": asdict(cfg or ReaderConfig())}


_ENGINES: dict[tuple, tuple[object, threading.Lock]] = {}
_LOCK = threading.Lock()


def _engine(cfg: ReaderConfig):
    """The process's RapidOCR engine for ``cfg``'s engine settings, built on first use, with the
    lock its calls take (a call sets the engine's thresholds before it runs)."""
    key = (cfg.det_side, cfg.threads)
    eng = _ENGINES.get(key)
    if eng is not None:
        return eng
    with _LOCK:
        if key not in _ENGINES:
            try:
                from rapidocr_onnxruntime import RapidOCR
            except ImportError as e:   # ImportError covers a missing onnxruntime/pyclipper too
                raise OCRUnavailable(
                    f"annotators.ocr: the OCR reader needs the package {PACKAGE} "
                    f"(pip install --no-deps {PACKAGE}=={PACKAGE_VERSION}: `make venv` does it); importing it failed: {e}") from e
            try:
                engine = RapidOCR(intra_op_num_threads=cfg.threads, inter_op_num_threads=cfg.threads,
                                  det_limit_side_len=cfg.det_side, det_limit_type="min", print_verbose=False)
            except Exception as e:   # a damaged install: its ONNX models cannot be loaded
                raise OCRUnavailable(f"annotators.ocr: the {PACKAGE} engine could not be built "
                                     f"(reinstall {PACKAGE}=={PACKAGE_VERSION}): {e}") from e
            _ENGINES[key] = (engine, threading.Lock())
    return _ENGINES[key]


def prepare(rgb: np.ndarray, cfg: ReaderConfig) -> tuple[np.ndarray, float, int]:
    """The engine's input for an RGB frame: padded, upscaled, BGR. Returns it with the scale
    and the padding (in input pixels) to map boxes back."""
    img = np.ascontiguousarray(rgb[..., :3], dtype=np.uint8)
    pad = int(round(cfg.pad * max(img.shape[:2])))
    if pad:
        img = cv2.copyMakeBorder(img, pad, pad, pad, pad, cv2.BORDER_REPLICATE)
    if cfg.upscale != 1.0:
        img = cv2.resize(img, None, fx=cfg.upscale, fy=cfg.upscale, interpolation=_INTERPOLATIONS[cfg.interpolation])
    return cv2.cvtColor(img, cv2.COLOR_RGB2BGR), cfg.upscale, pad


def read_text(rgb: np.ndarray, cfg: ReaderConfig | None = None) -> list[Reading]:
    """Every text line the engine reads in ``rgb`` ((H, W, 3) uint8, RGB), in reading order
    (``reading_order``), boxes in ``rgb``'s pixels."""
    cfg = cfg or ReaderConfig()
    if rgb.ndim != 3 or rgb.shape[2] < 3 or rgb.dtype != np.uint8:
        raise ValueError(f"read_text: expected an (H, W, 3) uint8 RGB image, got {rgb.shape} {rgb.dtype}")
    img, scale, pad = prepare(rgb, cfg)
    engine, lock = _engine(cfg)
    with lock:
        result, _ = engine(img, use_cls=cfg.use_angle_cls, text_score=cfg.min_confidence,
                           box_thresh=cfg.box_thresh, unclip_ratio=cfg.unclip_ratio)
    out = []
    for box, text, conf in result or ():
        b = np.asarray(box, dtype=np.float64) / scale - pad
        out.append(Reading(text=str(text), confidence=float(conf),
                           box=tuple((float(x), float(y)) for x, y in b)))
    return reading_order(out)


def reading_order(readings: list[Reading]) -> list[Reading]:
    """Rows top to bottom (boxes whose vertical extents overlap by at least half the smaller
    height share a row), left to right within a row."""
    def span(r):
        ys = [p[1] for p in r.box]
        return min(ys), max(ys)

    rows: list[list[Reading]] = []
    for r in sorted(readings, key=lambda r: span(r)[0]):
        lo, hi = span(r)
        for row in rows:
            rlo, rhi = span(row[0])
            if min(hi, rhi) - max(lo, rlo) >= 0.5 * min(hi - lo, rhi - rlo):
                row.append(r)
                break
        else:
            rows.append([r])
    return [r for row in rows for r in sorted(row, key=lambda r: r.centre[0])]


# ------------------------------------------------------------------------------------------------
# the matching rule

def tokens(text: str) -> list[str]:
    """Upper-cased alphanumeric runs of ``text``: "ex-355, A" -> ["EX", "355", "A"]."""
    return re.findall(r"[0-9A-Z]+", text.upper())


SHORT_ANSWER = 4   # answers with fewer characters must be whole words of the reading


def reads_answer(readings, answer: str) -> bool:
    """Whether a reading says ``answer``: the one matching rule of the OCR backend.

    ``readings`` is a list of ``Reading`` (put in reading order and joined) or a string. Case,
    spaces and punctuation are ignored, and the answer's characters must appear in the reading in
    order and contiguously: "HN476U" and "HN4 76U" both say "hn4 76u", "RMGU 4222" does not say
    "rmgu 422238". A long answer may be glued to marks the reader took for characters ("ICH6879"
    says "ch 6879": the plate's blue band read as an I), but an answer shorter than
    ``SHORT_ANSWER`` characters must be a run of whole words ("50" does not say "5", which every
    other number would). No wrong character is accepted: no edit distance, no look-alike
    substitution (the plates' alphabet has no I, O or Q to confuse with digits).
    """
    text = readings if isinstance(readings, str) else " ".join(r.text for r in reading_order(list(readings)))
    want = "".join(tokens(answer))
    if not want:
        return False
    toks = tokens(text)
    if len(want) >= SHORT_ANSWER:
        return want in "".join(toks)
    for i in range(len(toks)):
        run = ""
        for t in toks[i:]:
            run += t
            if run == want:
                return True
            if not want.startswith(run):
                break
    return False


# ------------------------------------------------------------------------------------------------
# lines, and the line an answerer reports

def text_lines(readings: list[Reading]) -> list[Reading]:
    """Boxes merged into lines: on one row (``reading_order``) and at most ``1.5 x`` the row's
    height apart horizontally ("EX" and "355" of one plate are one line). A line's confidence is
    the mean of its boxes', its box the union of theirs."""
    lines: list[list[Reading]] = []
    for r in reading_order(readings):
        if lines:
            last = lines[-1][-1]
            lb, rb = np.asarray(last.box), np.asarray(r.box)
            overlap = min(lb[:, 1].max(), rb[:, 1].max()) - max(lb[:, 1].min(), rb[:, 1].min())
            h = min(last.height, r.height)
            gap = rb[:, 0].min() - lb[:, 0].max()
            if overlap >= 0.5 * h and -0.5 * h <= gap <= 1.5 * max(last.height, r.height):
                lines[-1].append(r)
                continue
        lines.append([r])
    out = []
    for group in lines:
        pts = np.concatenate([np.asarray(g.box) for g in group])
        x0, y0 = pts.min(axis=0)
        x1, y1 = pts.max(axis=0)
        out.append(Reading(text=" ".join(g.text for g in group),
                           confidence=float(np.mean([g.confidence for g in group])),
                           box=((float(x0), float(y0)), (float(x1), float(y0)), (float(x1), float(y1)),
                                (float(x0), float(y1)))))
    return out


def central_line(readings: list[Reading], image_shape) -> Reading | None:
    """The line an answerer reports: the one nearest the image centre (where the camera aims),
    the more confident of two equally near. ``None`` when nothing was read."""
    lines = text_lines(readings)
    if not lines:
        return None
    cy, cx = image_shape[0] / 2.0, image_shape[1] / 2.0
    return min(lines, key=lambda r: (round(math.hypot(r.centre[0] - cx, r.centre[1] - cy), 1), -r.confidence))


# ------------------------------------------------------------------------------------------------
# the annotators: the reader decides Text Recognition together with the geometry oracle

TEXT = "Text Recognition"
SOURCE = "ocr"


class _ReaderBacked:
    """Holds the reader settings and an oracle; the engine itself lives in this module (one per
    process, built on first use), so instances pickle to process pools as plain settings."""

    def __init__(self, cfg: ReaderConfig | None = None):
        self.reader = cfg or ReaderConfig()

    def _with_text(self, items, geometry: list[Verdict], combine) -> list[Verdict]:
        """The geometry's verdicts, with each Text Recognition one combined with the reader's
        (``combine(geometry verdict, qa, read, text)``); each distinct view is read once."""
        cache: dict = {}
        out = []
        for (v, qa), g in zip(items, geometry):
            if qa.category != TEXT or g.failed:
                out.append(g)
                continue
            (readings,) = self._read([v], cache)
            out.append(combine(g, qa, reads_answer(readings, qa.answer), " ".join(r.text for r in readings)))
        return out

    def _read(self, views, cache: dict) -> list[Reading]:
        """Readings of each distinct view once per call (several QAs share a terminal view)."""
        out = []
        for v in views:
            key = id(v)
            if key not in cache:
                cache[key] = read_text(v.rgb, self.reader)
            out.append(cache[key])
        return out


def _with_reader(geo: Verdict, ok: bool, label: str, read: bool, text: str, reason: str) -> Verdict:
    return Verdict(ok=ok, label=label, score=1.0 if ok else 0.0, source=SOURCE,
                   reason=reason, checks={"geometry": bool(geo.ok), "reader": bool(read), "read": text})


class OCRQAVerifier(_ReaderBacked, QAVerifier):
    """Self-consistency on the terminal view. Text Recognition: verified only when the geometry
    oracle verifies it AND the reader reads the answer in the view's pixels. Other categories:
    the oracle's verdict."""

    def verify(self, items: list[tuple[View, QA]]) -> list[Verdict]:
        def combine(g: Verdict, qa: QA, read: bool, text: str) -> Verdict:
            ok = g.ok and read
            if ok:
                label, reason = "verified", f"{g.reason}; the reader reads {text!r}"
            elif g.ok:
                label, reason = "not read", (f"the geometry verifies it but the reader reads {text!r}, "
                                             f"not {qa.answer!r}" if text else
                                             "the geometry verifies it but the reader reads no text")
            else:
                label, reason = g.label, f"{g.reason}; the reader reads {text!r}"
            return _with_reader(g, ok, label, read, text, reason)
        return self._with_text(items, OracleQAVerifier().verify(items), combine)


class OCRCounterfactual(_ReaderBacked, CounterfactualChecker):
    """The counterfactual on the initial view (``ok`` = already answerable there: drop it).
    Text Recognition: answerable when the geometry oracle says so OR the reader reads the
    answer in the view. Other categories: the oracle's verdict."""

    def answerable(self, items: list[tuple[View, QA]]) -> list[Verdict]:
        def combine(g: Verdict, qa: QA, read: bool, text: str) -> Verdict:
            ok = g.ok or read
            who = " and ".join(w for w, yes in (("the geometry", g.ok), ("the reader", read)) if yes)
            reason = (f"{who} find(s) it answerable in the initial view" if ok else
                      f"{g.reason}; the reader reads {text!r}" if text else f"{g.reason}; the reader reads no text")
            return _with_reader(g, ok, "answerable" if ok else "not answerable", read, text, reason)
        return self._with_text(items, OracleCounterfactual().answerable(items), combine)


class OCRAnswerer(_ReaderBacked, Answerer):
    """The shared answerer. A Text Recognition question (the category of the evidence part the
    question is about) is answered with the line the reader reads nearest the image centre, or
    "unknown" when it reads none; other questions get the oracle's answer; blind gets "unknown"."""

    def answer(self, items: list[tuple[View | None, str]]) -> list[str]:
        oracle = OracleAnswerer().answer(items)
        out = []
        for (v, question), o in zip(items, oracle):
            part = None if v is None else match_part(v.target, question)
            if v is None or part is None or part.category != TEXT:
                out.append(o if v is not None else UNKNOWN)
                continue
            line = central_line(read_text(v.rgb, self.reader), v.rgb.shape)
            out.append(line.text.lower() if line is not None else UNKNOWN)
        return out
