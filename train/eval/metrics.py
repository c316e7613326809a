"""The paper's metrics (appendix "Evaluation Protocol", Metrics Definition).

Over the N evaluation items of one seed, with d_i = 1 when the target's centroid lies inside the
terminal view's frustum (``TargetEvidence.in_frustum`` at the terminal pose), s_i in [1, 5] the
judge panel's mean score, c_i = [s_i > 4], delta_i the terminal distance from the UAV to the
target centroid (m) and l_i the path length flown (m):

    TDR = 100/N sum d_i      DT = 1/N sum delta_i      ATL = 1/N sum l_i
    QAS = 1/N sum s_i        QAC = 100/N sum c_i       SSR = 100/N sum d_i c_i

Each is computed per seed; tables report mean +- std over seeds (sample std, ddof=1; 0 with one
seed). Beside them: the collision rate (% of items whose flight ended in a collision; a collided
flight's terminal view is its last free pose and is scored like any other, as the paper's
definitions say nothing of collisions), ``ssr_no_collision`` (SSR counting a collided flight as a
failure), and QAC/QAS per question category pooled over seeds.

An item the panel could not score (every judge failed; mean 0) is left out of QAS and QAC and
counts as not correct for SSR; ``unscored`` says how many.
"""
from __future__ import annotations

import math

NAV = ("tdr", "dt", "atl")
QA = ("qas", "qac")
ALL = ("ssr", "tdr", "dt", "atl", "qas", "qac", "collision_rate", "ssr_no_collision")


def summarize(records: list[dict], navigates: bool = True) -> dict:
    """The metrics of one seed's items (``records``: the per-item dicts of ``evaluate``)."""
    n = len(records)
    if n == 0:
        return {"n": 0}
    scored = [r for r in records if r["score"] > 0]
    out = {"n": n, "unscored": n - len(scored)}
    out["qas"] = sum(r["score"] for r in scored) / len(scored) if scored else None
    out["qac"] = 100.0 * sum(r["correct"] for r in scored) / len(scored) if scored else None
    if navigates:
        out["tdr"] = 100.0 * sum(r["detected"] for r in records) / n
        out["dt"] = sum(r["distance_m"] for r in records) / n
        out["atl"] = sum(r["path_length_m"] for r in records) / n
        out["ssr"] = 100.0 * sum(r["detected"] and r["correct"] for r in records) / n
        out["collision_rate"] = 100.0 * sum(r["collided"] for r in records) / n
        out["ssr_no_collision"] = 100.0 * sum(r["detected"] and r["correct"] and not r["collided"]
                                              for r in records) / n
    else:
        for k in ("tdr", "dt", "atl", "ssr", "collision_rate", "ssr_no_collision"):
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
    """mean +- std over seeds of each metric (None where not applicable)."""
    return {k: mean_std([s.get(k) for s in per_seed]) for k in ALL}


def per_category(records: list[dict]) -> dict:
    """QAC / QAS / SSR per question category, pooled over every seed's items."""
    cats: dict[str, list[dict]] = {}
    for r in records:
        cats.setdefault(r["category"], []).append(r)
    out = {}
    for cat in sorted(cats):
        rs = cats[cat]
        scored = [r for r in rs if r["score"] > 0]
        out[cat] = {"n": len(rs),
                    "qac": 100.0 * sum(r["correct"] for r in scored) / len(scored) if scored else None,
                    "qas": sum(r["score"] for r in scored) / len(scored) if scored else None,
                    "ssr": 100.0 * sum(r["detected"] and r["correct"] for r in rs) / len(rs)}
    return out


def answer_summary(scores: list[float]) -> dict:
    """QAS / QAC of a list of panel means (0 = unscored, left out)."""
    s = [x for x in scores if x > 0]
    if not s:
        return {"qas": None, "qac": None, "items": 0, "unscored": len(scores)}
    return {"qas": sum(s) / len(s), "qac": 100.0 * sum(x > 4.0 for x in s) / len(s), "items": len(s),
            "unscored": len(scores) - len(s)}
