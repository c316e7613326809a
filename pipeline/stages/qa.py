"""QA data annotation with three-stage filtering.

For every selected endpoint, the QA generator proposes question / short answer / reasoning
triplets across the seven categories from the terminal view (the paper prompts Qwen3-VL; the
offline default is the scene oracle's templates). Then:

1. *self-consistency*: the verifier checks each triplet against the same terminal view;
2. *counterfactual*: each episode's **initial** view is asked the question; if it already answers
   it, the QA is dropped for that episode — refining the viewpoint must be necessary;
3. *human validation*: ``fgeqa review qa`` decisions (accept, reject, correct the answer); without
   one the automated verdicts stand (reviewer ``auto``).

Every filter's verdict is kept in the record, so a dataset's QA can be audited.
"""
from __future__ import annotations

from ..decisions import digest
from ..run_folder import ENDPOINTS, INITIAL_VIEWS, QA, TRAJECTORIES
from ..stage import ANNOTATOR_CODE, Stage
from ..views import annotator_view


def _count(d: dict, k: str, n: int = 1):
    d[k] = d.get(k, 0) + n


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
        return repr(who) + digest(ctx.decisions("qa"), unit.id + "/")

    def run_unit(self, ctx, unit, inputs):
        spec = ctx.spec
        target = ctx.target(unit)
        cands = inputs[ENDPOINTS]["candidates"]
        endpoints = {cands[i]["id"]: cands[i] for i in inputs[ENDPOINTS]["selected"]}
        dropped: dict[str, int] = {}
        failed = 0
        # -- generation on the terminal views -----------------------------------------------
        ids = sorted(endpoints)
        terminal = {cid: annotator_view(ctx, ENDPOINTS, endpoints[cid], target) for cid in ids}
        generated = ctx.annotator("qa_generation").generate([terminal[c] for c in ids]) if ids else []
        pool = []   # (endpoint id, QA, verdicts)
        for cid, res in zip(ids, generated):
            if not isinstance(res, list):
                failed += 1
                _count(dropped, "generation_failed")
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
                    n += 1
        # -- filter 1: self-consistency on the terminal view ----------------------------------
        verdicts = ctx.annotator("qa_verification").verify([(terminal[c], qa) for c, qa, _ in pool]) if pool else []
        survivors = []
        for (cid, qa, v), verdict in zip(pool, verdicts):
            v["self_consistency"] = {"ok": verdict.ok, "failed": verdict.failed, "reason": verdict.reason,
                                     "source": verdict.source}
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
            d = human.get(qa.id)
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
        for (eid, j), verdict in zip(where, cf):
            cid, qa, v, reviewer = validated[j]
            if verdict.failed:
                failed += 1
                _count(cf_dropped, "counterfactual_failed")
                continue
            if verdict.ok:
                _count(cf_dropped, "answerable_from_initial_view")
                continue
            per_episode[eid].append({"id": qa.id, "category": qa.category, "question": qa.question,
                                     "answer": qa.answer, "reasoning": qa.reasoning, "evidence": qa.evidence,
                                     "reviewer": reviewer,
                                     "filters": dict(v, counterfactual={"ok": verdict.ok, "reason": verdict.reason,
                                                                        "source": verdict.source})})
        for k, n in cf_dropped.items():
            _count(dropped, k, n)
        kept = sum(len(q) for q in per_episode.values())
        return {"qa": per_episode,
                "generated": [{"endpoint": cid, "id": qa.id, "category": qa.category, "question": qa.question,
                               "answer": qa.answer, "reasoning": qa.reasoning, "filters": v}
                              for cid, qa, v in pool],
                "summary": {"kept": kept, "dropped": dropped, "failed": failed}}
