"""Inter-reviewer agreement: Fleiss' kappa over the decisions in force in a review log.

Fleiss' kappa needs every item rated by the same number of raters ``n``. Items reviewed by
different numbers of reviewers are grouped by that number; the kappa is computed over the largest
group with ``n >= 2`` (ties: the larger ``n``), and the report says which ``n`` and how many items.
Categories are the decisions (a QA correction is ``correct`` whatever the answer).
"""
from __future__ import annotations

from collections import Counter
from dataclasses import dataclass


def fleiss_kappa(table: list[list[int]]) -> float | None:
    """Fleiss' kappa of an items x categories count table (each row sums to the same n >= 2).
    None when undefined (every rating in one category, so chance agreement is 1)."""
    if not table:
        return None
    n = sum(table[0])
    if n < 2 or any(sum(r) != n for r in table):
        raise ValueError("every item needs the same number (>= 2) of ratings")
    N = len(table)
    k = len(table[0])
    p_j = [sum(r[j] for r in table) / (N * n) for j in range(k)]
    P_i = [(sum(c * c for c in r) - n) / (n * (n - 1)) for r in table]
    P_bar = sum(P_i) / N
    P_e = sum(p * p for p in p_j)
    if abs(1.0 - P_e) < 1e-12:
        return None
    return (P_bar - P_e) / (1.0 - P_e)


@dataclass
class Agreement:
    kappa: float | None
    raters: int          # n, the number of reviewers per item in the group used
    items: int           # items in that group
    multi_rated: int     # items rated by >= 2 reviewers in all
    categories: tuple

    def describe(self) -> str:
        if self.items == 0:
            return "agreement: no item reviewed by 2 or more reviewers yet"
        k = "undefined (every rating in one category)" if self.kappa is None else f"{self.kappa:.3f}"
        extra = "" if self.items == self.multi_rated else f" of {self.multi_rated} multi-reviewed"
        return f"Fleiss' kappa {k} over {self.items} items{extra} rated by {self.raters} reviewers each"


def agreement(by_item: dict[str, dict[str, dict]], categories: tuple) -> Agreement:
    """``by_item``: {item: {reviewer: entry in force}} (``log.Replay.by_item``)."""
    groups: dict[int, list[str]] = {}
    for item, votes in by_item.items():
        if len(votes) >= 2:
            groups.setdefault(len(votes), []).append(item)
    multi = sum(len(v) for v in groups.values())
    if not groups:
        return Agreement(None, 0, 0, 0, categories)
    n, items = max(groups.items(), key=lambda kv: (len(kv[1]), kv[0]))
    table = []
    for item in sorted(items):
        c = Counter(e["decision"] for e in by_item[item].values())
        table.append([c.get(cat, 0) for cat in categories])
    return Agreement(fleiss_kappa(table), n, len(items), multi, categories)
