"""The annotator interface: one small class per question the pipeline asks about a view.

Every method takes a list so that a backend can batch or parallelise (the VLM backend runs a
bounded thread pool; the oracle simply loops). Results come back in the order of the inputs.

A backend that cannot answer one unit (a timeout, a malformed reply, a view without ground truth
for the oracle) returns ``Verdict(failed=True, reason=...)`` for it: the stage records the
failure, it never treats it as a yes or a no.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from pipeline.geometry import Camera, Pose
from pipeline.world.evidence import TargetEvidence
from pipeline.world.scene import Target

VISIBILITY_LABELS = ("fully", "partially", "invisible")


@dataclass
class View:
    """One rendered view of a target, with the ground truth the oracle reads."""

    rgb: np.ndarray                  # (H, W, 3) uint8 render
    pose: Pose
    camera: Camera
    target: Target                   # category and evidence parts (with their answers)
    evidence: TargetEvidence | None  # what this view shows; the oracle reads it, a VLM ignores it
    view_id: str                     # stable id, e.g. "urban_block-000/t0/start2/yaw+15"


@dataclass
class QA:
    """A question about a target with its short answer (at most 32 characters) and reasoning."""

    id: str
    category: str                    # one of pipeline.world.scene.CATEGORIES
    question: str
    answer: str
    reasoning: str
    evidence: str = ""               # the evidence part it rests on ("" if unknown, e.g. VLM-made)


@dataclass
class Verdict:
    """An annotator's answer to a yes/no question about one unit."""

    ok: bool                         # visible? verified? answerable from the initial view?
    label: str = ""                  # e.g. "fully" | "partially" | "invisible"; an answer text
    score: float = 0.0
    reason: str = ""
    source: str = ""                 # "oracle" | "vlm:<model>" | "ocr" | ...
    failed: bool = False             # could not answer: recorded by the unit, never accepted
    # the separate verdicts behind a combined one, e.g. the OCR backend's
    # {"geometry": bool, "reader": bool, "read": "<text it read>"}; empty for single-judge backends
    checks: dict = field(default_factory=dict)

    @staticmethod
    def failure(reason: str, source: str) -> "Verdict":
        return Verdict(ok=False, reason=reason, source=source, failed=True)


@dataclass
class PanelScore:
    """A judge panel's score of one answer: the mean of the judges that answered (QAS)."""

    mean: float                      # 0.0 when no judge could score it
    scores: list[int] = field(default_factory=list)   # one per judge; 0 = that judge failed
    failed: list[str] = field(default_factory=list)   # reasons of the judges that failed

    @property
    def correct(self) -> bool:
        """QAC counts an answer as correct when the panel mean exceeds 4."""
        return self.mean > 4.0


class VisibilityAnnotator:
    """Stage 2: is the target fully, partially or not visible in each initial view?

    ``label`` is one of VISIBILITY_LABELS; ``ok`` is ``label != "invisible"``.
    """

    def classify(self, views: list[View]) -> list[Verdict]:
        raise NotImplementedError


class QAGenerator:
    """Stage 5: QA pairs supported by each terminal view, across the seven categories."""

    def generate(self, views: list[View]) -> list[list[QA] | Verdict]:
        raise NotImplementedError


class QAVerifier:
    """Stage 5, filter 1: self-consistency of a QA on its terminal view (``ok`` = verified)."""

    def verify(self, items: list[tuple[View, QA]]) -> list[Verdict]:
        raise NotImplementedError


class CounterfactualChecker:
    """Stage 5, filter 2: ``ok=True`` means the INITIAL view already answers it (drop it)."""

    def answerable(self, items: list[tuple[View, QA]]) -> list[Verdict]:
        raise NotImplementedError


class Answerer:
    """Answers a question from a view (``None`` = blind, from language priors only)."""

    def answer(self, items: list[tuple[View | None, str]]) -> list[str]:
        raise NotImplementedError


class Judge:
    """Scores ``(question, reference, candidate)`` from 1 (unrelated) to 5 (same meaning).

    A judge that could not score an item returns 0 for it (the panel leaves it out of the mean).
    """

    name: str = "judge"

    def score(self, items: list[tuple[str, str, str]]) -> list[int]:
        raise NotImplementedError
