"""QA data annotation with three-stage filtering.

For every selected endpoint, the QA generator proposes question / short answer / reasoning
triplets across the seven categories from the terminal view (the paper prompts Qwen3-VL; the
offline default is the scene oracle's templates). Then:

1. *self-consistency*: the verifier checks each triplet against the same terminal view;
2. *counterfactual*: each episode's **initial** view is asked the question; if it already answers
   it, the QA is dropped for that episode — refining the viewpoint must be necessary;
3. *human validation*: ``fgeqa review qa`` decisions (accept, reject, correct the answer); without
   one the automated verdicts stand (reviewer ``auto``).

Every filter's verdict is kept in the record, so a dataset's QA can be audited; where a filter
has both a geometry verdict and a pixel reader's (the ``ocr`` backend for Text Recognition), both
are kept and the summary counts where they disagree. The summary also counts, per category, the
QA the counterfactual checked and those it found answerable from the initial view.
"""
from __future__ import annotations

from ..decisions import content_hash
from ..run_folder import ENDPOINTS, INITIAL_VIEWS, QA, TRAJECTORIES
from ..stage import ANNOTATOR_CODE, Stage
from ..views import annotator_view


def _count(d: dict, k: str, n: int = 1):
    d[k] = d.get(k, 0) + n


def _verdict(v) -> dict:
    """A filter's verdict as the record keeps it, with the separate checks behind it (the
    geometry's and a pixel reader's, where the annotator has both)."""
    out = {"ok": v.ok, "failed": v.failed, "reason": v.reason, "source": v.source}
    if v.checks:
        out["checks"] = dict(v.checks)
    return out


def _disagreement(counts: dict, name: str, v) -> None:
    if v.checks and "geometry" in v.checks and "reader" in v.checks and v.checks["geometry"] != v.checks["reader"]:
        _count(counts, name)


class QAAnnotation(Stage):
    name = QA
    title = "QA + filters"
    reads = ("qa",)
    code = ANNOTATOR_CODE
    inputs = (INITIAL_VIEWS, ENDPOINTS, TRAJECTORIES)
    reads_files = (INITIAL_VIEWS, ENDPOINTS)     # the initial and terminal views it asks about

    def extra_key(self, ctx, unit):
        a = ctx.spec.annotators
        who = [a.qa_generation.identity(), a.qa_verification.identity(), a.counterfactual.identity()]
        return repr(who) + ctx.decisions("qa").digest(unit.id)

    def run_unit(self, ctx, unit, inputs):
        target = ctx.target(unit)
        cands = inputs[ENDPOINTS]["candidates"]
        endpoints = {cands[i]["id"]: cands[i] for i in inputs[ENDPOINTS]["selected"]}
        terminal = {cid: annotator_view(ctx, ENDPOINTS, endpoints[cid], target) for cid in sorted(endpoints)}
        tally = _Tally()
        pool, content = _generate(ctx, terminal, tally)
        survivors = _self_consistency(ctx, terminal, pool, tally)
        validated = _human_validation(ctx, survivors, content, tally)
        per_episode, by_category = _counterfactual(ctx, inputs, target, validated, tally)
        return {"qa": per_episode,
                "generated": [{"endpoint": cid, "id": qa.id, "category": qa.category, "question": qa.question,
                               "answer": qa.answer, "reasoning": qa.reasoning, "filters": v,
                               "content": content[qa.id]}
                              for cid, qa, v in pool],
                "failures": tally.failures,
                "summary": {"kept": sum(len(q) for q in per_episode.values()), "dropped": tally.dropped,
                            "failed": tally.failed, "counterfactual": by_category,
                            "reader_disagreements": tally.disagree}}


class _Tally:
    """What a target's QA lost on the way, as its summary reports it."""

    def __init__(self):
        self.dropped: dict[str, int] = {}   # reason -> QA dropped
        self.failed = 0                     # annotator requests that failed after their retries
        self.failures: list[dict] = []      # the candidates whose generation request failed
        self.disagree: dict[str, int] = {}  # per filter: QA where the geometry and the pixel reader differ


def _generate(ctx, terminal: dict, tally: _Tally) -> tuple[list, dict]:
    """QA proposed on each endpoint's terminal view, those the spec does not ask for dropped.
    Returns the pool of (endpoint id, QA, verdicts) and each QA's content hash (what a reviewer
    judges: the QA as generated; a correction replaces the answer later)."""
    spec = ctx.spec
    ids = list(terminal)
    generated = ctx.annotator("qa_generation").generate([terminal[c] for c in ids]) if ids else []
    pool, content = [], {}
    for cid, res in zip(ids, generated):
        if not isinstance(res, list):   # that candidate fails; the target's other QA go on
            tally.failed += 1
            _count(tally.dropped, "generation_failed")
            tally.failures.append({"endpoint": cid, "step": "generation", "reason": res.reason, "source": res.source})
            continue
        n = 0
        for qa in res:
            if qa.category not in spec.qa.categories:
                _count(tally.dropped, "category_not_requested")
            elif len(qa.answer) > spec.qa.max_answer_chars or not qa.answer.strip():
                _count(tally.dropped, "answer_too_long")
            elif n >= spec.qa.max_per_endpoint:
                _count(tally.dropped, "over_max_per_endpoint")
            else:
                pool.append((cid, qa, {}))
                content[qa.id] = content_hash(qa.question, qa.answer)
                n += 1
    return pool, content


def _self_consistency(ctx, terminal: dict, pool: list, tally: _Tally) -> list:
    """Filter 1: the verifier checks each QA against the same terminal view."""
    verdicts = ctx.annotator("qa_verification").verify([(terminal[c], qa) for c, qa, _ in pool]) if pool else []
    survivors = []
    for (cid, qa, v), verdict in zip(pool, verdicts):
        v["self_consistency"] = _verdict(verdict)
        _disagreement(tally.disagree, "self_consistency", verdict)
        if verdict.failed:
            tally.failed += 1
            _count(tally.dropped, "verification_failed")
        elif not verdict.ok:
            _count(tally.dropped, "not_self_consistent")
        else:
            survivors.append((cid, qa, v))
    return survivors


def _human_validation(ctx, survivors: list, content: dict, tally: _Tally) -> list:
    """Filter 3 (per QA): a reviewer's decision, where there is one, accepts, rejects or corrects
    the answer; without one the automated verdicts stand (reviewer ``auto``)."""
    human = ctx.decisions("qa")
    validated = []
    for cid, qa, v in survivors:
        d = human.get(qa.id, content[qa.id])
        if d is None:
            v["human"] = {"decision": "auto"}
            reviewer = "auto"
        else:
            v["human"] = dict(d)
            reviewer = ",".join(d.get("reviewers", [])) or "human"
            if d["decision"] == "reject":
                _count(tally.dropped, "rejected_by_reviewer")
                continue
            if d["decision"] == "correct" and d.get("answer"):
                qa.answer = d["answer"]
        validated.append((cid, qa, v, reviewer))
    return validated


def _counterfactual(ctx, inputs, target, validated: list, tally: _Tally) -> tuple[dict, dict]:
    """Filter 2 (per episode): each episode's initial view is asked its endpoint's questions; one
    it already answers is dropped for that episode. Returns each episode's QA records and, per
    category, [QA checked, answerable from the initial view]."""
    starts = {r["id"]: r for r in inputs[INITIAL_VIEWS]["views"]}
    episodes = inputs[TRAJECTORIES]["episodes"]
    items, where, initial_views = [], [], {}
    for e in episodes:
        if e["start"] not in initial_views:
            initial_views[e["start"]] = annotator_view(ctx, INITIAL_VIEWS, starts[e["start"]], target)
        for j, (cid, qa, v, reviewer) in enumerate(validated):
            if cid == e["endpoint"]:
                items.append((initial_views[e["start"]], qa))
                where.append((e["id"], j))
    cf = ctx.annotator("counterfactual").answerable(items) if items else []
    per_episode: dict[str, list] = {e["id"]: [] for e in episodes}
    cf_dropped, by_category = {}, {}
    for (eid, j), verdict in zip(where, cf):
        cid, qa, v, reviewer = validated[j]
        if verdict.failed:
            tally.failed += 1
            _count(cf_dropped, "counterfactual_failed")
            continue
        _disagreement(tally.disagree, "counterfactual", verdict)
        checked = by_category.setdefault(qa.category, [0, 0])
        checked[0] += 1
        if verdict.ok:
            checked[1] += 1
            _count(cf_dropped, "answerable_from_initial_view")
            continue
        per_episode[eid].append({"id": qa.id, "category": qa.category, "question": qa.question,
                                 "answer": qa.answer, "reasoning": qa.reasoning, "evidence": qa.evidence,
                                 "reviewer": reviewer, "filters": dict(v, counterfactual=_verdict(verdict))})
    for k, n in cf_dropped.items():
        _count(tally.dropped, k, n)
    return per_episode, by_category
