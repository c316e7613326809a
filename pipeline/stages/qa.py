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
        spec = ctx.spec
        target = ctx.target(unit)
        cands = inputs[ENDPOINTS]["candidates"]
        endpoints = {cands[i]["id"]: cands[i] for i in inputs[ENDPOINTS]["selected"]}
        dropped: dict[str, int] = {}
        failed = 0
        failures = []   # candidates whose generation request still failed after its retries
        # -- generation on the terminal views -----------------------------------------------
        ids = sorted(endpoints)
        terminal = {cid: annotator_view(ctx, ENDPOINTS, endpoints[cid], target) for cid in ids}
        generated = ctx.annotator("qa_generation").generate([terminal[c] for c in ids]) if ids else []
        pool = []   # (endpoint id, QA, verdicts)
        disagree: dict[str, int] = {}   # per filter: QA where the geometry and the pixel reader differ
        content: dict[str, str] = {}
        for cid, res in zip(ids, generated):
            if not isinstance(res, list):   # that candidate fails; the target's other QA go on
                failed += 1
                _count(dropped, "generation_failed")
                failures.append({"endpoint": cid, "step": "generation", "reason": res.reason, "source": res.source})
                continue
            n = 0
            for qa in res:
                if qa.category not in spec.qa.categories:
                    _count(dropped, "category_not_requested")
                elif len(qa.answer) > spec.qa.max_answer_chars or not qa.answer.strip():
                    _count(dropped, "answer_too_long")
                elif n >= spec.qa.max_per_endpoint:
                    _count(dropped, "over_max_per_endpoint")
                else:
                    pool.append((cid, qa, {}))
                    # what a reviewer judges: the QA as generated (a correction replaces the answer later)
                    content[qa.id] = content_hash(qa.question, qa.answer)
                    n += 1
        # -- filter 1: self-consistency on the terminal view ----------------------------------
        verdicts = ctx.annotator("qa_verification").verify([(terminal[c], qa) for c, qa, _ in pool]) if pool else []
        survivors = []
        for (cid, qa, v), verdict in zip(pool, verdicts):
            v["self_consistency"] = _verdict(verdict)
            _disagreement(disagree, "self_consistency", verdict)
            if verdict.failed:
                failed += 1
                _count(dropped, "verification_failed")
            elif not verdict.ok:
                _count(dropped, "not_self_consistent")
            else:
                survivors.append((cid, qa, v))
        # -- filter 3 (per QA): human validation ------------------------------------------------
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
                    _count(dropped, "rejected_by_reviewer")
                    continue
                if d["decision"] == "correct" and d.get("answer"):
                    qa.answer = d["answer"]
            validated.append((cid, qa, v, reviewer))
        # -- filter 2 (per episode): counterfactual on the initial view ---------------------------
        starts = {r["id"]: r for r in inputs[INITIAL_VIEWS]["views"]}
        episodes = inputs[TRAJECTORIES]["episodes"]
        items, where = [], []
        initial_views = {}
        for e in episodes:
            if e["start"] not in initial_views:
                initial_views[e["start"]] = annotator_view(ctx, INITIAL_VIEWS, starts[e["start"]], target)
            for j, (cid, qa, v, reviewer) in enumerate(validated):
                if cid == e["endpoint"]:
                    items.append((initial_views[e["start"]], qa))
                    where.append((e["id"], j))
        cf = ctx.annotator("counterfactual").answerable(items) if items else []
        per_episode: dict[str, list] = {e["id"]: [] for e in episodes}
        cf_dropped = {}
        by_category: dict[str, list[int]] = {}   # category -> [checked, answerable from the initial view]
        for (eid, j), verdict in zip(where, cf):
            cid, qa, v, reviewer = validated[j]
            if verdict.failed:
                failed += 1
                _count(cf_dropped, "counterfactual_failed")
                continue
            _disagreement(disagree, "counterfactual", verdict)
            tally = by_category.setdefault(qa.category, [0, 0])
            tally[0] += 1
            if verdict.ok:
                tally[1] += 1
                _count(cf_dropped, "answerable_from_initial_view")
                continue
            per_episode[eid].append({"id": qa.id, "category": qa.category, "question": qa.question,
                                     "answer": qa.answer, "reasoning": qa.reasoning, "evidence": qa.evidence,
                                     "reviewer": reviewer,
                                     "filters": dict(v, counterfactual=_verdict(verdict))})
        for k, n in cf_dropped.items():
            _count(dropped, k, n)
        kept = sum(len(q) for q in per_episode.values())
        return {"qa": per_episode,
                "generated": [{"endpoint": cid, "id": qa.id, "category": qa.category, "question": qa.question,
                               "answer": qa.answer, "reasoning": qa.reasoning, "filters": v,
                               "content": content[qa.id]}
                              for cid, qa, v in pool],
                "failures": failures,
                "summary": {"kept": kept, "dropped": dropped, "failed": failed,
                            "counterfactual": by_category, "reader_disagreements": disagree}}
