"""Answer judges and the judge panel (QAS / QAC, as in OpenEQA and CityEQA).

The offline judge scores a candidate answer against the reference on the 1-5 scale after
``annotators.answers.normalise`` (case, articles, punctuation, number words, colour and unit
synonyms), holding to the examples of the VLM judge's prompt (``prompts/judge.txt``; a test
parses them from there):

====  =====================================================================================
5     the same normalised tokens: "Red." vs "red", "three" vs "3", "12 metres" vs "12 m", or the
      same once whitespace is ignored ("pier3" vs "pier 3": ``answers.compact``); in a number
      answer the words the question already names are dropped first, so for "How many crates
      ...?" "three crates" is "3"
1     empty or "unknown"-style candidate ("I cannot tell"), or a contradiction: the reference has
      a number or a colour that the candidate lacks while the candidate names a different one
      ("blue" vs "red")
4     the same tokens once near-synonyms are folded ("bin" vs "a trash can"), or token F1 >= 0.8,
      or every reference token present with precision >= 0.5 ("red car" for "red")
3     token F1 >= 0.5 ("K7X 3P" for "K7X 3PL", and "3PL K7X" too)
2     token F1 > 0
1     no shared token
====  =====================================================================================

Word order counts for *text answers*: when the question asks what something reads, says or has
written on it (``TEXT_CUES``), or the reference mixes letters and digits like a code ("EX 355",
"K7X 3PL"). Their tokens must match in order, and token F1 counts the tokens shared in order
(the longest common subsequence), so a plate read out of order ("3PL K7X" for "K7X 3PL") is a 3,
not the same text; a reading that only runs its words together or splits them differently
("SPAZASHOP", "KR6753" for "kr 6753": the same characters in the same order) is the same text, a
5, as an OCR engine reports a plate. Other answers match in any order ("door open" for "the open
door" is a 5).

A panel averages its judges (QAS is the mean over items of the per-item panel mean; an item is
correct for QAC when its panel mean exceeds 4). A judge that could not score an item returns 0;
the item is then *incomplete* (counted as ``panel_incomplete``) and its mean is that of the judges
that scored it, provided they are a majority of the panel (``panel_quorum``: 1 of 1, 2 of 2, 2 of
3, 3 of 4 ...). Without that quorum the item is *unscored*: it counts as score 1 and not correct
(``annotators.base.PanelScore``), so a single surviving judge of a larger panel never decides an
item alone and an item nobody could score never leaves the denominator. ``JudgePanel.agreement``
reports pairwise exact agreement, mean absolute difference and Krippendorff's alpha (interval
metric) when there is more than one judge.
"""
from __future__ import annotations

import itertools
from collections import Counter

from .answers import SYNONYMS, compact, tokens
from .base import Judge, PanelScore

COLOURS = {"red", "orange", "yellow", "green", "blue", "purple", "pink", "brown", "black",
           "white", "gray", "tan", "cyan", "magenta", "teal", "maroon", "olive", "beige"}
NON_ANSWERS = {"unknown", "unsure", "unclear", "none", "n/a", "na", "dont know", "i dont know",
               "cannot tell", "cant tell", "not sure", "not visible", "cannot see", "i cannot tell",
               "i cant tell", "im not sure", "i am not sure", "no idea", "i cannot see", "i cant see"}
# Near-synonyms: a different, looser word for the thing (a 4, not a 5: the judge prompt's "bin"
# for "a trash can"), as normalised token phrases -> the word they fold to. Spellings of the
# same word are ``answers.SYNONYMS`` instead (a 5).
NEAR_SYNONYMS = {
    ("trash", "can"): "bin", ("garbage", "can"): "bin", ("garbage", "bin"): "bin",
    ("rubbish", "bin"): "bin", ("litter", "bin"): "bin", ("waste", "bin"): "bin",
    ("trash", "bin"): "bin", ("dustbin",): "bin",
}
_NEAR_LONGEST = max(len(k) for k in NEAR_SYNONYMS)
# A question with one of these (normalised) words asks for text: its answer is compared in order.
TEXT_CUES = {"read", "reads", "say", "says", "written", "writing", "text", "spell", "spells", "printed",
             "painted", "inscription", "plate", "label", "code", "id"}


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


def _forms(word: str) -> set[str]:
    """A word and its singular guesses ("crates" -> crate, "boxes" -> box)."""
    out = {word}
    if word.endswith("s") and len(word) > 3:
        out.add(word[:-1])
        if word.endswith("es"):
            out.add(word[:-2])
    return out


def _drop_restated(tok: list[str], question: list[str]) -> list[str]:
    """In a number answer, the words the question already names ("3 crates" for "How many crates
    ...?" is "3"); any other answer is left as it is."""
    if not any(_is_number(t) for t in tok):
        return tok
    named = set().union(*(_forms(w) for w in question)) if question else set()
    return [t for t in tok if _is_number(t) or not (_forms(t) & named)]


def _fold_near(tok: list[str]) -> list[str]:
    out, i = [], 0
    while i < len(tok):
        for n in range(min(_NEAR_LONGEST, len(tok) - i), 0, -1):
            word = NEAR_SYNONYMS.get(tuple(tok[i:i + n]))
            if word is not None:
                out.append(word)
                i += n
                break
        else:
            out.append(tok[i])
            i += 1
    return out


def is_text_answer(question: list[str], reference: list[str]) -> bool:
    """Whether word order counts (normalised tokens): the question asks for text, or the
    reference mixes letters and digits like a code ("ex 355")."""
    chars = "".join(reference)
    return bool(TEXT_CUES & set(question)) or (any(c.isdigit() for c in chars) and any(c.isalpha() for c in chars))


def _common_in_order(a: list[str], b: list[str]) -> int:
    """Length of the longest common subsequence of two token lists."""
    prev = [0] * (len(b) + 1)
    for x in a:
        cur = [0]
        for j, y in enumerate(b):
            cur.append(prev[j] + 1 if x == y else max(prev[j + 1], cur[j]))
        prev = cur
    return prev[-1]


def offline_score(reference: str, candidate: str, question: str = "") -> int:
    """The offline judge's 1-5 score (see the module docstring for the mapping)."""
    q = tokens(question)
    ref, cand = _drop_restated(tokens(reference), q), _drop_restated(tokens(candidate), q)
    if not cand or " ".join(cand).replace("'", "") in NON_ANSWERS:
        return 1
    ordered = is_text_answer(q, ref)
    same = (lambda a, b: a == b) if ordered else (lambda a, b: sorted(a) == sorted(b))
    if same(ref, cand) or compact(ref) == compact(cand):
        return 5      # words run together or split ("spazashop", "pier3") are the same answer
    if _contradicts(ref, cand):
        return 1
    ref, cand = _fold_near(ref), _fold_near(cand)
    if same(ref, cand):
        return 4
    common = _common_in_order(ref, cand) if ordered else sum((Counter(ref) & Counter(cand)).values())
    if common == 0:
        return 1
    precision, recall = common / len(cand), common / len(ref)
    f1 = 2 * precision * recall / (precision + recall)
    if f1 >= 0.8 or (recall == 1.0 and precision >= 0.5):
        return 4
    if f1 >= 0.5:
        return 3
    return 2


def panel_quorum(judges: int) -> int:
    """How many of a panel's judges must score an item for it to be scored: a majority."""
    return judges // 2 + 1


def summarize_scores(scores: list[PanelScore]) -> dict:
    """QAS (mean of the items' scores, 1-5) and QAC (% of items with a panel mean above 4) over
    every item, an unscored one counting 1 and not correct; with the counts of ``unscored`` and
    ``panel_incomplete`` items. QAS and QAC are None when there are no items."""
    n = len(scores)
    return {"qas": sum(s.value for s in scores) / n if n else None,
            "qac": 100.0 * sum(s.correct for s in scores) / n if n else None,
            "items": n, "unscored": sum(not s.scored for s in scores),
            "panel_incomplete": sum(s.incomplete for s in scores)}


class OfflineJudge(Judge):
    name = "offline"

    def score(self, items: list[tuple[str, str, str]]) -> list[int]:
        return [offline_score(ref, cand, q) for q, ref, cand in items]


class JudgePanel:
    """N judges; ``score`` gives each item's mean (QAS) and the judges' integer scores."""

    def __init__(self, judges: list[Judge]):
        if not judges:
            raise ValueError("judges: at least one judge is required")
        self.judges = judges

    def score(self, items: list[tuple[str, str, str]]) -> list[PanelScore]:
        per_judge = [j.score(items) for j in self.judges]
        quorum = panel_quorum(len(self.judges))
        out = []
        for i in range(len(items)):
            scores = [int(s[i]) for s in per_judge]
            valid = [s for s in scores if 1 <= s <= 5]
            failed = [f"{j.name}: no score" for j, s in zip(self.judges, scores) if not 1 <= s <= 5]
            out.append(PanelScore(mean=sum(valid) / len(valid) if len(valid) >= quorum else 0.0,
                                  scores=scores, failed=failed))
        return out

    @staticmethod
    def summary(scores: list[PanelScore]) -> dict:
        """``summarize_scores``: QAS and QAC over every item, unscored ones counting 1."""
        return summarize_scores(scores)

    def close(self) -> None:
        for j in self.judges:
            j.close()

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
