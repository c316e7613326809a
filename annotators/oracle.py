"""The scene oracle: offline annotators that read the simulator's ground truth.

They answer the same questions as a VLM would, from ``View.evidence`` (segmentation-mask pixel
counts, viewing angles and legibility of each evidence part) and ``View.target`` (the scene's
declared evidence parts and answers). Every choice is deterministic: phrasing variants are picked
by hashing the view id, never from a global random state.

Visibility thresholds (on ``TargetEvidence.visible_fraction``, the unoccluded share of the
target inside the frustum, and ``pixels``, its visible pixel count):

- *fully visible*     ``visible_fraction >= FULLY_VISIBLE_FRACTION`` (0.85)
- *partially visible* ``visible_fraction > PARTIAL_MIN_FRACTION`` (0.05) and
  ``pixels >= PARTIAL_MIN_PIXELS`` (30)
- *invisible*         otherwise (dropped by stage 2)

A fully visible target also needs ``PARTIAL_MIN_PIXELS`` pixels: a complete target 200 m away
covering a handful of pixels is not "fully visible" to anyone.

QA templates read these optional keys of ``EvidencePart.facts`` (defaults in brackets):
``object`` [the target category], ``part`` [the part name], ``items`` (what is counted)
[the part], ``relation`` (spatial) [next to], ``subject`` (who acts) [person],
``property`` (attribute asked) [from the attribute name], ``question`` (a fixed phrasing that
replaces the templates).
"""
from __future__ import annotations

import hashlib
import re

from .answers import MAX_ANSWER_CHARS, same_answer, tokens
from .base import (QA, Answerer, CounterfactualChecker, QAGenerator, QAVerifier, Verdict, View,
                   VisibilityAnnotator)

FULLY_VISIBLE_FRACTION = 0.85
PARTIAL_MIN_FRACTION = 0.05
PARTIAL_MIN_PIXELS = 30

SOURCE = "oracle"
UNKNOWN = "unknown"

# Phrasings per category. Placeholders come from ``_slots``.
TEMPLATES: dict[str, tuple[str, ...]] = {
    "Object Counting": (
        "How many {items} are on the {object}?",
        "Count the {items} on the {object}. How many are there?",
        "What is the number of {items} on the {object}?",
        "How many {items} can be seen on the {object}?",
    ),
    "State Recognition": (
        "What state is the {part} of the {object} in?",
        "Is the {part} of the {object} open or closed?",
        "What is the current state of the {object}'s {part}?",
        "In what condition is the {part} of the {object} right now?",
    ),
    "Defect Detection": (
        "What defect is visible on the {part} of the {object}?",
        "What damage can be seen on the {object}'s {part}?",
        "Which defect does the {part} of the {object} show?",
        "What is wrong with the {part} of the {object}?",
    ),
    "Spatial Reasoning": (
        "What is {relation} the {object}?",
        "Which object is located {relation} the {object}?",
        "What can be found {relation} the {object}?",
        "Name the object {relation} the {object}.",
    ),
    "Attribute Recognition": (
        "What {property} is the {part} of the {object}?",
        "What is the {property} of the {object}'s {part}?",
        "Which {property} does the {part} of the {object} have?",
        "Describe the {property} of the {part} on the {object} in one word.",
    ),
    "Activity Recognition": (
        "What is the {subject} at the {object} doing?",
        "What activity is the {subject} by the {object} engaged in?",
        "What is the {subject} near the {object} busy with?",
        "Which activity does the {subject} at the {object} perform?",
    ),
    "Text Recognition": (
        "What does the {part} of the {object} read?",
        "What text is written on the {object}'s {part}?",
        "Read the characters on the {part} of the {object}.",
        "What is printed on the {part} of the {object}?",
    ),
}

REASONING = {
    "Object Counting": "Counting the {items} on the {object} one by one gives {answer}.",
    "State Recognition": "The {part} of the {object} is clearly seen, and it is {answer}.",
    "Defect Detection": "Looking closely at the {part} of the {object} reveals {answer}.",
    "Spatial Reasoning": "{relation_cap} the {object} there is {answer}.",
    "Attribute Recognition": "The {part} of the {object} is clearly {answer}.",
    "Activity Recognition": "The {subject} at the {object} is seen {answer}.",
    "Text Recognition": "The characters on the {part} of the {object} read {answer}.",
}

# Language priors for answering without evidence (blind, or the evidence is not legible): the
# answer a reader would guess from the question's form alone. Never derived from the scene.
PRIORS = (
    (re.compile(r"\bhow many\b|\bnumber of\b|\bcount\b"), "2"),
    (re.compile(r"\bcolou?r\b"), "white"),
    (re.compile(r"\bopen or closed\b"), "closed"),
    (re.compile(r"^(is|are|does|do|can|was|were|has|have)\b"), "no"),
)


def _stable_index(key: str, n: int) -> int:
    return int.from_bytes(hashlib.sha256(key.encode()).digest()[:8], "big") % n


def _human(name: str) -> str:
    return name.replace("_", " ").replace("-", " ").strip()


def _slots(view_target, part) -> dict[str, str]:
    f = part.facts or {}
    attr = _human(part.attribute)
    prop = f.get("property") or re.sub(r"\b(text|count|state|kind|type)\b", "", attr).strip() or "colour"
    relation = f.get("relation", "next to")
    return {
        "object": f.get("object", _human(view_target.category)),
        "part": f.get("part", _human(part.name)),
        "items": f.get("items", _human(part.name)),
        "relation": relation,
        "relation_cap": relation[:1].upper() + relation[1:],
        "subject": f.get("subject", "person"),
        "property": prop,
    }


def questions_for(target, part) -> list[str]:
    """Every phrasing the oracle could ask about ``part`` (used to match questions to parts)."""
    if part.facts and part.facts.get("question"):
        return [part.facts["question"]]
    s = _slots(target, part)
    return [t.format(**s) for t in TEMPLATES.get(part.category, ())]


def prior_answer(question: str) -> str:
    q = question.strip().lower()
    for pattern, answer in PRIORS:
        if pattern.search(q):
            return answer
    return UNKNOWN


def match_part(target, question: str, qa_evidence: str = ""):
    """The evidence part of ``target`` a question is about, or None.

    By the QA's evidence name when given, else the exact oracle phrasing, else the part whose
    names and facts share the most words with the question.
    """
    parts = {p.name: p for p in target.evidence}
    if qa_evidence and qa_evidence in parts:
        return parts[qa_evidence]
    norm = " ".join(tokens(question))
    for p in target.evidence:
        if any(" ".join(tokens(q)) == norm for q in questions_for(target, p)):
            return p
    qwords = set(tokens(question))
    best, best_hits = None, 0
    for p in target.evidence:
        words = set(tokens(_human(p.name)) + tokens(_human(p.attribute)))
        for k in ("part", "items", "property", "subject"):
            if p.facts and p.facts.get(k):
                words.update(tokens(str(p.facts[k])))
        hits = len(qwords & words)
        if hits > best_hits:
            best, best_hits = p, hits
    return best


def _legible(view: View, part_name: str) -> bool:
    pe = view.evidence.parts.get(part_name) if view.evidence is not None else None
    return bool(pe is not None and pe.legible)


class OracleVisibility(VisibilityAnnotator):
    def classify(self, views: list[View]) -> list[Verdict]:
        out = []
        for v in views:
            ev = v.evidence
            if ev is None:
                out.append(Verdict.failure("no ground-truth evidence for this view", SOURCE))
                continue
            frac, px = float(ev.visible_fraction), int(ev.pixels)
            if frac >= FULLY_VISIBLE_FRACTION and px >= PARTIAL_MIN_PIXELS:
                label = "fully"
            elif frac > PARTIAL_MIN_FRACTION and px >= PARTIAL_MIN_PIXELS:
                label = "partially"
            else:
                label = "invisible"
            out.append(Verdict(ok=label != "invisible", label=label, score=frac, source=SOURCE,
                               reason=f"visible fraction {frac:.2f}, {px} px"))
        return out


class OracleQAGenerator(QAGenerator):
    """One QA per evidence part legible in the terminal view, phrased per its category."""

    def generate(self, views: list[View]) -> list[list[QA] | Verdict]:
        out: list[list[QA] | Verdict] = []
        for v in views:
            if v.evidence is None:
                out.append(Verdict.failure("no ground-truth evidence for this view", SOURCE))
                continue
            qas = []
            for part in v.target.evidence:
                if not _legible(v, part.name) or not part.answer or len(part.answer) > MAX_ANSWER_CHARS:
                    continue
                phrasings = questions_for(v.target, part)
                if not phrasings:
                    continue
                question = phrasings[_stable_index(f"{v.view_id}|{part.name}", len(phrasings))]
                s = _slots(v.target, part)
                pe = v.evidence.parts[part.name]
                reasoning = (REASONING[part.category].format(answer=part.answer, **s)
                             + f" (seen from {pe.distance:.1f} m, {pe.angle_deg:.0f} deg off its face,"
                               f" {pe.pixels} px unoccluded)")
                qas.append(QA(id=f"{v.view_id}#{part.name}", category=part.category,
                              question=question, answer=part.answer, reasoning=reasoning,
                              evidence=part.name))
            out.append(qas)
        return out


class OracleQAVerifier(QAVerifier):
    """Verified iff the QA's evidence part is legible in the view and the answer is its truth."""

    def verify(self, items: list[tuple[View, QA]]) -> list[Verdict]:
        out = []
        for v, qa in items:
            if v.evidence is None:
                out.append(Verdict.failure("no ground-truth evidence for this view", SOURCE))
                continue
            part = match_part(v.target, qa.question, qa.evidence)
            if part is None:
                out.append(Verdict(ok=False, label="unverifiable", source=SOURCE,
                                   reason="the question matches no evidence part of the target"))
            elif not _legible(v, part.name):
                out.append(Verdict(ok=False, label="unverifiable", source=SOURCE,
                                   reason=f"evidence part {part.name} is not legible in this view"))
            elif not same_answer(qa.answer, part.answer):
                out.append(Verdict(ok=False, label="wrong answer", source=SOURCE,
                                   reason=f"the view shows {part.answer!r}, not {qa.answer!r}"))
            else:
                out.append(Verdict(ok=True, label="verified", score=1.0, source=SOURCE,
                                   reason=f"evidence part {part.name} is legible"))
        return out


class OracleCounterfactual(CounterfactualChecker):
    """Answerable from the initial view iff its evidence part is already legible there."""

    def answerable(self, items: list[tuple[View, QA]]) -> list[Verdict]:
        out = []
        for v, qa in items:
            if v.evidence is None:
                out.append(Verdict.failure("no ground-truth evidence for this view", SOURCE))
                continue
            part = match_part(v.target, qa.question, qa.evidence)
            legible = part is not None and _legible(v, part.name)
            out.append(Verdict(ok=legible, label="answerable" if legible else "not answerable",
                               source=SOURCE,
                               reason=(f"evidence part {part.name} is "
                                       f"{'legible' if legible else 'not legible'} in the initial view")
                               if part is not None else "the question matches no evidence part"))
        return out


class OracleAnswerer(Answerer):
    """The ground truth when the question's evidence part is legible in the view, else a prior.

    Blind (``view is None``) and unsupported questions get the same language prior
    (``prior_answer``), which never looks at the scene.
    """

    def answer(self, items: list[tuple[View | None, str]]) -> list[str]:
        out = []
        for v, question in items:
            if v is None or v.evidence is None:
                out.append(prior_answer(question))
                continue
            part = match_part(v.target, question)
            if part is not None and _legible(v, part.name):
                out.append(part.answer)
            else:
                out.append(prior_answer(question))
        return out
