"""Phase 2: the visibility filter.

Each initial view is classified *fully visible*, *partially visible* or *fully invisible* by the
visibility annotator (the paper uses Qwen3-VL; the offline default is the scene oracle's visible
fraction, thresholds in ``annotators.oracle``). Invisible views are dropped, and so is a view
the annotator failed on — recorded with its reason, never accepted silently.
"""
from __future__ import annotations

from ..run_folder import INITIAL_VIEWS, VISIBILITY
from ..stage import ANNOTATOR_CODE, Stage
from ..views import annotator_view


class VisibilityFilter(Stage):
    name = VISIBILITY
    title = "visibility filter"
    reads = ("visibility",)
    code = ANNOTATOR_CODE
    inputs = (INITIAL_VIEWS,)
    reads_files = (INITIAL_VIEWS,)

    def extra_key(self, ctx, unit):
        # what can change an answer, not where or how fast the model is reached
        return repr(ctx.spec.annotators.visibility.identity())

    def run_unit(self, ctx, unit, inputs):
        records = inputs[INITIAL_VIEWS]["views"]
        target = ctx.target(unit)
        views = [annotator_view(ctx, INITIAL_VIEWS, r, target) for r in records]
        verdicts = ctx.annotator("visibility").classify(views) if views else []
        out, dropped = [], {}
        for r, v in zip(records, verdicts):
            keep = not v.failed and v.label in ctx.spec.visibility.keep
            reason = "annotator_failed" if v.failed else ("" if keep else v.label or "invisible")
            if reason:
                dropped[reason] = dropped.get(reason, 0) + 1
            out.append({"id": r["id"], "label": v.label, "kept": keep, "source": v.source,
                        "reason": v.reason, "failed": v.failed, "score": round(float(v.score), 6)})
        kept = sum(o["kept"] for o in out)
        return {"views": out, "summary": {"kept": kept, "dropped": dropped,
                                          "failed": sum(o["failed"] for o in out)}}
