"""Answer judges and the judge panel (QAS / QAC, as in OpenEQA and CityEQA).

The offline judge scores a candidate answer against the reference on the 1-5 scale after
``annotators.answers.normalise`` (case, articles, punctuation, number words, colour and unit
synonyms):

====  =====================================================================================
5     same normalised tokens (any order): "Red." vs "red", "three" vs "3", "12 metres" vs "12 m"
1     empty or "unknown"-style candidate, or a contradiction: the reference has a number or a
      colour that the candidate lacks while the candidate names a different one ("blue" vs "red")
4     token F1 >= 0.8, or every reference token present with precision >= 0.5 ("red car" for "red")
3     token F1 >= 0.5
2     token F1 > 0
1     no shared token
====  =====================================================================================

A panel averages its judges (QAS is the mean over items of the per-item panel mean; an item is
correct for QAC when its panel mean exceeds 4). A judge that could not score an item returns 0
and is left out of that item's mean. ``JudgePanel.agreement`` reports pairwise exact agreement,
mean absolute difference and Krippendorff's alpha (interval metric) when there is more than one
judge.
"""
from __future__ import annotations

import itertools
from collections import Counter

from .answers import SYNONYMS, tokens
from .base import Judge, PanelScore

COLOURS = {"red", "orange", "yellow", "green", "blue", "purple", "pink", "brown", "black",
           "white", "gray", "tan", "cyan", "magenta", "teal", "maroon", "olive", "beige"}
NON_ANSWERS = {"unknown", "unsure", "unclear", "none", "n/a", "na", "dont know", "i dont know",
               "cannot tell", "cant tell", "not sure", "not visible", "cannot see"}


def _is_number(t: str) -> bool:
    try:
        float(t)
        return True
    except ValueError:
        return False


def _key(tok: list[str]) -> dict[str, set[str]]:
    return {"number": {t for t in tok if _is_number(t)},
            "colour": {t for t in tok if t in COLOURS or SYNONYMS.get(t) in COLOURS}}


def _contradicts(ref: list[str], cand: list[str]) -> bool:
    kr, kc = _key(ref), _key(cand)
    return any(kr[k] and kc[k] and not (kr[k] & kc[k]) for k in ("number", "colour"))


def contradicts(reference: str, candidate: str) -> bool:
    """The candidate names a different number or colour than the reference ("blue" vs "red")."""
    return _contradicts(tokens(reference), tokens(candidate))


def offline_score(reference: str, candidate: str) -> int:
    """The offline judge's 1-5 score (see the module docstring for the mapping)."""
    ref, cand = tokens(reference), tokens(candidate)
    if not cand or " ".join(cand).replace("'", "") in NON_ANSWERS:
        return 1
    if sorted(ref) == sorted(cand):
        return 5
    if _contradicts(ref, cand):
        return 1
    common = sum((Counter(ref) & Counter(cand)).values())
    if common == 0:
        return 1
    precision, recall = common / len(cand), common / len(ref)
    f1 = 2 * precision * recall / (precision + recall)
    if f1 >= 0.8 or (recall == 1.0 and precision >= 0.5):
        return 4
    if f1 >= 0.5:
        return 3
    return 2


class OfflineJudge(Judge):
    name = "offline"

    def score(self, items: list[tuple[str, str, str]]) -> list[int]:
        return [offline_score(ref, cand) for _q, ref, cand in items]


class JudgePanel:
    """N judges; ``score`` gives each item's mean (QAS) and the judges' integer scores."""

    def __init__(self, judges: list[Judge]):
        if not judges:
            raise ValueError("judges: at least one judge is required")
        self.judges = judges

    def score(self, items: list[tuple[str, str, str]]) -> list[PanelScore]:
        per_judge = [j.score(items) for j in self.judges]
        out = []
        for i in range(len(items)):
            scores = [int(s[i]) for s in per_judge]
            valid = [s for s in scores if 1 <= s <= 5]
            failed = [f"{j.name}: no score" for j, s in zip(self.judges, scores) if not 1 <= s <= 5]
            out.append(PanelScore(mean=sum(valid) / len(valid) if valid else 0.0, scores=scores,
                                  failed=failed))
        return out

    @staticmethod
    def summary(scores: list[PanelScore]) -> dict:
        """QAS (mean of item means, 1-5) and QAC (% of items with mean > 4) over scored items."""
        scored = [s for s in scores if s.mean > 0]
        if not scored:
            return {"qas": 0.0, "qac": 0.0, "items": 0, "unscored": len(scores)}
        return {"qas": sum(s.mean for s in scored) / len(scored),
                "qac": 100.0 * sum(s.correct for s in scored) / len(scored),
                "items": len(scored), "unscored": len(scores) - len(scored)}

    def agreement(self, scores: list[PanelScore]) -> dict | None:
        """Inter-judge agreement over items every judge scored; None with a single judge."""
        if len(self.judges) < 2:
            return None
        rows = [s.scores for s in scores if all(1 <= x <= 5 for x in s.scores)]
        pairs = list(itertools.combinations(range(len(self.judges)), 2))
        exact = {}
        mad = {}
        for a, b in pairs:
            key = f"{self.judges[a].name}~{self.judges[b].name}"
            exact[key] = sum(r[a] == r[b] for r in rows) / len(rows) if rows else 0.0
            mad[key] = sum(abs(r[a] - r[b]) for r in rows) / len(rows) if rows else 0.0
        return {"items": len(rows), "pairwise_exact": exact, "pairwise_mean_abs_diff": mad,
                "krippendorff_alpha_interval": krippendorff_alpha_interval(rows)}


def krippendorff_alpha_interval(rows: list[list[int]]) -> float | None:
    """Krippendorff's alpha with the interval metric, complete data (every judge scored every item).

    alpha = 1 - D_o / D_e with D_o the mean squared difference within items and D_e across all
    pairable values. None when undefined (fewer than two items, or no variation at all).
    """
    if len(rows) < 2 or len(rows[0]) < 2:
        return None
    m = len(rows[0])
    values = [v for r in rows for v in r]
    n = len(values)
    d_o = sum(_pair_sq(r) for r in rows) / (n * (m - 1))
    d_e = _pair_sq(values) / (n * (n - 1))
    if d_e == 0:
        return None
    return 1.0 - d_o / d_e


def _pair_sq(xs: list[int]) -> float:
    """Sum of (a - b)^2 over ordered pairs of distinct positions, in O(n)."""
    return 2.0 * len(xs) * sum(x * x for x in xs) - 2.0 * sum(xs) ** 2
