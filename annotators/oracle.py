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
[the part name], ``where`` (where they are) [on the OBJECT], ``relation`` (spatial) [next to],
``frame`` (whose left and right) [seen from the OBJECT's front], ``who`` (who acts) [the person
at the OBJECT], ``asks`` (the attribute asked, e.g. colour) [from the attribute name],
``question`` (a fixed phrasing that replaces the templates).
"""
from __future__ import annotations

import hashlib
import re

from pipeline.world.scene import MAX_ANSWER_CHARS
from .answers import same_answer, tokens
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
        "How many {items} are {where}?",
        "Count the {items} {where}. How many are there?",
        "What is the number of {items} {where}?",
        "How many {items} can be seen {where}?",
    ),
    "State Recognition": (
        "What state {is} {the_part} in?",
        "{Is} {the_part} {options}?",
        "What is the current state of {the_part}?",
        "In what position {is} {the_part} right now?",
    ),
    "Defect Detection": (
        "What defect is visible on {the_part}?",
        "What damage can be seen on {the_part}?",
        "Which defect {does} {the_part} show?",
        "What is wrong with {the_part}?",
    ),
    "Spatial Reasoning": (
        "{frame_cap}, what object is {relation} the {object}?",
        "{frame_cap}, which object stands {relation} the {object}?",
        "{frame_cap}, what can be found {relation} the {object}?",
        "{frame_cap}, name the object {relation} the {object}.",
    ),
    "Attribute Recognition": (
        "What {property} {is} {the_part}?",
        "What is the {property} of {the_part}?",
        "Which {property} {does} {the_part} have?",
        "Name the {property} of {the_part}.",
    ),
    "Activity Recognition": (
        "What is {who} doing?",
        "What activity is {who} engaged in?",
        "What is {who} busy with?",
        "Say in a word or two what {who} is doing.",
    ),
    "Text Recognition": (
        "What {does} {the_part} read?",
        "What text is written on {the_part}?",
        "Read the characters on {the_part}.",
        "What is printed on {the_part}?",
    ),
}

REASONING = {
    "Object Counting": "Counting the {items} {where} one by one gives {answer}.",
    "State Recognition": "{The_part} {is} clearly seen, and {it} {is} {answer}.",
    "Defect Detection": "A close look at {the_part} shows the defect: {answer}.",
    "Spatial Reasoning": "{frame_cap}, the object {relation} the {object} is {answer}.",
    "Attribute Recognition": "{The_part} {is} clearly {answer}.",
    "Activity Recognition": "{who_cap} can be seen {answer}.",
    "Text Recognition": "The characters on {the_part} read {answer}.",
}

# Two-way states: "Is the door closed or open?" (options in alphabetical order, so the phrasing
# never hints at the answer).
OPPOSITES = {"open": "closed", "raised": "lowered", "on": "off", "up": "down", "folded": "unfolded"}
OPPOSITES.update({v: k for k, v in list(OPPOSITES.items())})


def _stable_index(key: str, n: int) -> int:
    return int.from_bytes(hashlib.sha256(key.encode()).digest()[:8], "big") % n


def _human(name: str) -> str:
    return name.replace("_", " ").replace("-", " ").strip()


def _cap(text: str) -> str:
    return text[:1].upper() + text[1:]


def _slots(view_target, part) -> dict[str, str]:
    f = part.facts or {}
    obj = f.get("object", _human(view_target.category))
    attr = _human(part.attribute)
    prop = f.get("asks") or f.get("property") or \
        re.sub(r"\b(part|text|count|state|kind|type)\b", "", attr).strip() or "colour"
    relation = f.get("relation", "next to")
    frame = f.get("frame", f"seen from the {obj}'s front")
    who = f.get("who", f"the person at the {obj}")
    answer = part.answer.strip().lower()
    options = sorted((answer, OPPOSITES[answer])) if answer in OPPOSITES else ["open", "closed"]
    part_name = f.get("part", _human(part.name))
    head = re.split(r" (?:on|under|by|of|in|at|next|near|behind|above|below) ", part_name)[0]
    plural = head.endswith("s") and not head.endswith("ss")
    # a part described by where it is ("bag on the bench") names its object already
    if head != part_name and set(obj.split()) & set(part_name.split()):
        the_part = f"the {part_name}"
    else:
        the_part = f"the {part_name} of the {obj}"
    return {
        "object": obj,
        "part": part_name,
        "the_part": the_part,
        "The_part": _cap(the_part),
        "is": "are" if plural else "is",
        "Is": "Are" if plural else "Is",
        "does": "do" if plural else "does",
        "it": "they" if plural else "it",
        "items": f.get("items", _human(part.name)),
        "where": f.get("where", f"on the {obj}"),
        "relation": relation,
        "frame_cap": _cap(frame),
        "who": who,
        "who_cap": _cap(who),
        "property": prop,
        "options": f"{options[0]} or {options[1]}",
    }


def questions_for(target, part) -> list[str]:
    """Every phrasing the oracle could ask about ``part`` (used to match questions to parts)."""
    if part.facts and part.facts.get("question"):
        return [part.facts["question"]]
    s = _slots(target, part)
    return [t.format(**s) for t in TEMPLATES.get(part.category, ())]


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
        for k in ("part", "items", "where", "asks", "property", "who", "relation"):
            if p.facts and p.facts.get(k):
                words.update(tokens(str(p.facts[k])))
        hits = len(qwords & words)
        if hits > best_hits:
            best, best_hits = p, hits
    return best


def _legible(view: View, part_name: str) -> bool:
    """The strict pixel rule (``pipeline.world.evidence``): a reader makes the answer out."""
    pe = view.evidence.parts.get(part_name) if view.evidence is not None else None
    return bool(pe is not None and pe.legible)


def _answerable(view: View, part_name: str) -> bool:
    """The generous pixel rule: a reader could already make the answer out."""
    pe = view.evidence.parts.get(part_name) if view.evidence is not None else None
    return bool(pe is not None and pe.answerable)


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


def _judge_each(items: list[tuple[View, QA]], judge) -> list[Verdict]:
    """``judge(view, qa, part)`` for each item, ``part`` the evidence part the QA rests on (or
    None); a view without ground truth is a failure, never a yes or a no."""
    out = []
    for v, qa in items:
        if v.evidence is None:
            out.append(Verdict.failure("no ground-truth evidence for this view", SOURCE))
        else:
            out.append(judge(v, qa, match_part(v.target, qa.question, qa.evidence)))
    return out


class OracleQAVerifier(QAVerifier):
    """Verified iff the QA's evidence part is legible in the view and the answer is its truth."""

    def verify(self, items: list[tuple[View, QA]]) -> list[Verdict]:
        return _judge_each(items, self._one)

    @staticmethod
    def _one(v: View, qa: QA, part) -> Verdict:
        if part is None:
            return Verdict(ok=False, label="unverifiable", source=SOURCE,
                           reason="the question matches no evidence part of the target")
        if not _legible(v, part.name):
            return Verdict(ok=False, label="unverifiable", source=SOURCE,
                           reason=f"evidence part {part.name} is not legible in this view")
        if not same_answer(qa.answer, part.answer):
            return Verdict(ok=False, label="wrong answer", source=SOURCE,
                           reason=f"the view shows {part.answer!r}, not {qa.answer!r}")
        return Verdict(ok=True, label="verified", score=1.0, source=SOURCE,
                       reason=f"evidence part {part.name} is legible")


class OracleCounterfactual(CounterfactualChecker):
    """Answerable from the initial view iff a reader could already make its evidence out there
    (the generous pixel rule: the benchmark must not ask what the start already shows)."""

    def answerable(self, items: list[tuple[View, QA]]) -> list[Verdict]:
        return _judge_each(items, self._one)

    @staticmethod
    def _one(v: View, qa: QA, part) -> Verdict:
        if part is None:
            return Verdict(ok=False, label="not answerable", source=SOURCE,
                           reason="the question matches no evidence part")
        pe = v.evidence.parts.get(part.name)
        seen = _answerable(v, part.name)
        size = f" ({pe.feature_px:.1f} px feature, {pe.unoccluded:.0%} unoccluded, {pe.in_frame:.0%} in frame)" if pe else ""
        return Verdict(ok=seen, label="answerable" if seen else "not answerable", source=SOURCE,
                       reason=f"evidence part {part.name} {'could' if seen else 'could not'} be made out "
                              f"in the initial view{size}")


class OracleAnswerer(Answerer):
    """The ground truth when the question's evidence part is legible in the view, else "unknown".

    It never guesses: blind (``view is None``), illegible and unsupported questions all get
    ``UNKNOWN``, which no judge scores as correct. A shared answerer that is right only where the
    view shows the evidence makes an evaluation measure what the trajectory exposed, not how well
    a guess matches the answer distribution (a question-only prior is what Table 3's no-image
    column of a policy's own head measures)."""

    def answer(self, items: list[tuple[View | None, str]]) -> list[str]:
        out = []
        for v, question in items:
            part = None if v is None or v.evidence is None else match_part(v.target, question)
            out.append(part.answer if part is not None and _legible(v, part.name) else UNKNOWN)
        return out
