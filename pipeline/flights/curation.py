"""Curation without an oracle: QA and the counterfactual for real flights.

There is no scene ground truth behind a real frame, so the annotators that read pixels do the
work the oracle does for simulated targets:

- **QA**: the pilot's sheet (the flight's ``qa:``); for a flight without one, ``qa_generation:
  vlm`` asks the VLM backend (``annotators.vlm``, the same prompts as stage 5) on the terminal
  frame, and ``qa_generation: ocr`` makes a Text Recognition QA of the text the OCR reader
  (``annotators.ocr``) finds at the terminal frame's centre;
- **counterfactual** on the initial frame with the same kind of backend: ``vlm`` asks the VLM
  whether the initial frame already answers the question, ``ocr`` whether the reader already finds
  a Text Recognition answer in it; an answerable QA is dropped for the episode, as in stage 5.

A backend that fails (a VLM outage) fails the flight with the reason, so a rerun retries it.
The views handed to a backend are the stored JPEG views decoded (``pipeline.views.load_view``),
as the stages hand theirs.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .config import FlightsFile, FlightSpec
from .telemetry import FlightError


@dataclass(frozen=True)
class RealTarget:
    """What a pixel-reading backend knows of a real target: its category (the prompts name it)."""
    id: str
    category: str


class Curators:
    """The flights file's QA generator and counterfactual checker, built once per import."""

    def __init__(self, ff: FlightsFile, cache_path):
        self.ff = ff
        self.cache_path = cache_path
        self._built: dict = {}

    def _vlm(self, question: str):
        if question not in self._built:
            import annotators
            self._built[question] = annotators.build(question, self.ff.vlm, self.cache_path)
        return self._built[question]

    def close(self) -> None:
        for a in self._built.values():
            a.close()
        self._built.clear()

    @staticmethod
    def view(rgb: np.ndarray, pose, camera, flight: FlightSpec, view_id: str):
        from annotators import View
        return View(rgb=rgb, pose=pose, camera=camera, target=RealTarget(view_id.rsplit("/", 1)[0], flight.target.category),
                    evidence=None, view_id=view_id)

    def generate(self, flight: FlightSpec, terminal, uid: str, max_chars: int) -> tuple[list, str]:
        """The flight's QA and who made them."""
        from annotators.base import QA
        if flight.qa:
            return [QA(id=f"{uid}/c00/q{j}", category=q.category, question=q.question, answer=q.answer,
                       reasoning=q.reasoning or "the pilot's sheet", evidence="")
                    for j, q in enumerate(flight.qa)], "pilot"
        kind = self.ff.qa_generation
        if kind == "ocr":
            from annotators import ocr
            line = ocr.central_line(ocr.text_lines(ocr.read_text(terminal.rgb)), terminal.rgb.shape)
            text = line.text.strip() if line is not None else ""
            if not text or len(text) > max_chars:
                return [], "ocr"
            return [QA(id=f"{uid}/c00/ocr0", category="Text Recognition",
                       question=f"What does the text on the {flight.target.category} say?", answer=text,
                       reasoning="read by the OCR backend on the terminal frame", evidence="text")], "ocr"
        if kind == "vlm":
            res = self._vlm("qa_generation").generate([terminal])[0]
            if not isinstance(res, list):
                raise FlightError(f"{self.ff.path(flight.video)}: terminal frame: QA generation by "
                                  f"{res.source} failed ({res.reason})")
            return [q for q in res if len(q.answer) <= max_chars], self.ff.vlm.source
        return [], "none"

    def counterfactual(self, flight: FlightSpec, initial, qas: list) -> list[dict]:
        """Per QA: the verdict on whether the initial frame already answers it."""
        from ..stages.qa import _verdict
        kind = self.ff.counterfactual
        if kind == "none" or not qas:
            return [{"ok": False, "failed": False, "reason": "not checked (counterfactual: none)", "source": "none"}
                    for _ in qas]
        if kind == "vlm":
            verdicts = self._vlm("counterfactual").answerable([(initial, q) for q in qas])
            for v in verdicts:
                if v.failed:
                    raise FlightError(f"{self.ff.path(flight.video)}: initial frame: counterfactual by {v.source} "
                                      f"failed ({v.reason})")
            return [_verdict(v) for v in verdicts]
        from annotators import ocr
        readings = ocr.read_text(initial.rgb)
        read = " ".join(r.text for r in readings)[:200]
        out = []
        for q in qas:
            if q.category != "Text Recognition":
                out.append({"ok": False, "failed": False, "source": "ocr",
                            "reason": "the OCR backend judges Text Recognition only"})
                continue
            hit = bool(ocr.reads_answer(readings, q.answer))
            out.append({"ok": hit, "failed": False, "source": "ocr", "checks": {"reader": hit, "read": read},
                        "reason": "the answer is legible in the initial frame" if hit else "not legible in the initial frame"})
        return out
