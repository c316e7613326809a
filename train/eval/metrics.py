"""The paper's metrics (appendix "Evaluation Protocol", Metrics Definition).

Over the N evaluation items of one seed, with d_i = 1 when the target's centroid lies inside the
terminal view's frustum (``TargetEvidence.in_frustum`` at the terminal pose), s_i in [1, 5] the
judge panel's mean score, c_i = [s_i > 4], delta_i the terminal distance from the UAV to the
target centroid (m) and l_i the path length flown (m):

    TDR = 100/N sum d_i      DT = 1/N sum delta_i      ATL = 1/N sum l_i
    QAS = 1/N sum s_i        QAC = 100/N sum c_i       SSR = 100/N sum d_i c_i

and, next to the paper's SSR, the *evidence-grounded* SSR, ``ssr_evidence = 100/N sum d_i e_i c_i``
with e_i = 1 when the question's evidence part is legible in the terminal view by the pixel rule
(``pipeline.world.evidence``): a success that the terminal view's pixels support, not one that
the question alone, or a guess, made right.

Each is computed per seed; tables report mean +- std over seeds (sample std, ddof=1; 0 with one
seed). Beside them: the collision rate (% of items whose flight ended in a collision; a collided
flight's terminal view is its last free pose and is scored like any other, as the paper's
definitions say nothing of collisions), ``ssr_no_collision`` (SSR counting a collided flight as a
failure), ``de`` (the mean terminal distance to the episode's recorded endpoint, m: how near the
flight came to where the expert ended), and QAC/QAS per question category pooled over seeds.

s_i is the item's score as ``annotators.base.PanelScore.value`` gives it: an item its judge panel
could not score (fewer judges than the panel's quorum scored it, ``annotators.judges``) counts as
s_i = 1 and c_i = 0, in QAS, QAC and SSR alike; it never leaves the denominator. ``unscored``
counts those items and ``panel_incomplete`` the items on which some judge failed (scored or not),
per seed and, in ``aggregate``, summed over seeds.
"""
from __future__ import annotations

import math

NAV = ("tdr", "dt", "atl")
QA = ("qas", "qac")
ALL = ("ssr", "ssr_evidence", "tdr", "dt", "atl", "qas", "qac", "collision_rate", "ssr_no_collision", "de")
COUNTS = ("unscored", "panel_incomplete")   # item counts, summed over seeds


def evidence_success(r: dict) -> bool:
    """d_i e_i c_i of one item (its record as ``evaluate`` writes it): the term ``ssr_evidence``
    counts, and what the LeRobot environment reports as ``is_success``."""
    return bool(r["detected"] and r["evidence_legible"] and r["correct"])


def summarize(records: list[dict], navigates: bool = True) -> dict:
    """The metrics of one seed's items (``records``: the per-item dicts of ``evaluate``, whose
    ``score`` is the item's s_i, 1 when ``scored`` is false)."""
    n = len(records)
    if n == 0:
        return {"n": 0}
    out = {"n": n, "unscored": sum(not r["scored"] for r in records),
           "panel_incomplete": sum(bool(r["panel_incomplete"]) for r in records)}
    out["qas"] = sum(r["score"] for r in records) / n
    out["qac"] = 100.0 * sum(r["correct"] for r in records) / n
    if navigates:
        out["tdr"] = 100.0 * sum(r["detected"] for r in records) / n
        out["dt"] = sum(r["distance_m"] for r in records) / n
        out["atl"] = sum(r["path_length_m"] for r in records) / n
        out["de"] = sum(r["endpoint_distance_m"] for r in records) / n
        out["ssr"] = 100.0 * sum(r["detected"] and r["correct"] for r in records) / n
        out["ssr_evidence"] = 100.0 * sum(evidence_success(r) for r in records) / n
        out["collision_rate"] = 100.0 * sum(r["collided"] for r in records) / n
        out["ssr_no_collision"] = 100.0 * sum(r["detected"] and r["correct"] and not r["collided"]
                                              for r in records) / n
    else:
        for k in ("tdr", "dt", "atl", "de", "ssr", "ssr_evidence", "collision_rate", "ssr_no_collision"):
            out[k] = None
    return out


def mean_std(values: list) -> dict | None:
    vals = [v for v in values if v is not None]
    if not vals:
        return None
    m = sum(vals) / len(vals)
    sd = math.sqrt(sum((v - m) ** 2 for v in vals) / (len(vals) - 1)) if len(vals) > 1 else 0.0
    return {"mean": m, "std": sd}


def aggregate(per_seed: list[dict]) -> dict:
    """mean +- std over seeds of each metric (None where not applicable); COUNTS summed."""
    out = {k: mean_std([s.get(k) for s in per_seed]) for k in ALL}
    out.update({k: sum(s.get(k, 0) for s in per_seed) for k in COUNTS})
    return out


def per_category(records: list[dict]) -> dict:
    """QAC / QAS / SSR per question category, pooled over every seed's items."""
    cats: dict[str, list[dict]] = {}
    for r in records:
        cats.setdefault(r["category"], []).append(r)
    out = {}
    for cat in sorted(cats):
        rs = cats[cat]
        out[cat] = {"n": len(rs),
                    "qac": 100.0 * sum(r["correct"] for r in rs) / len(rs),
                    "qas": sum(r["score"] for r in rs) / len(rs),
                    "ssr": 100.0 * sum(r["detected"] and r["correct"] for r in rs) / len(rs),
                    "ssr_evidence": 100.0 * sum(evidence_success(r) for r in rs) / len(rs),
                    "evidence_legible": 100.0 * sum(r["evidence_legible"] for r in rs) / len(rs),
                    "unscored": sum(not r["scored"] for r in rs)}
    return out


def answer_summary(scores) -> dict:
    """QAS / QAC of a list of ``PanelScore`` (unscored items count 1), with the counts of
    unscored and panel-incomplete items (``annotators.judges.summarize_scores``)."""
    from annotators.judges import summarize_scores
    return summarize_scores(scores)
