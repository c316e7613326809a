"""``fgeqa review qa``: the human validation round of the QA filters.

One QA at a time: the initial views of the episodes flying to its endpoint beside the terminal
view, then the question, the short answer, the reasoning and every automatic filter's verdict
(self-consistency on the terminal view; counterfactual per episode on its initial view). ``a``
accepts, ``r`` rejects with a reason picked by number, ``c`` corrects the answer (typed, at most
32 characters, Enter saves). A decision moves to the next QA; the screen opens at the first QA the
reviewer has not decided.
"""
from __future__ import annotations

from pipeline.decisions import QA_REASONS

from .endpoints import load_rgb
from .items import STAGE1, STAGE3
from .screen import Canvas, ItemReviewScreen

TEXT_ROWS = 11


class QAScreen(ItemReviewScreen):
    kind = "qa"
    noun = "QA"

    def __init__(self, data, log, reviewer, mode, include_all: bool = False):
        super().__init__(data, log, reviewer, mode, data.qa_items(include_all=include_all))
        self.input = None     # None | "reason" | "correct"
        self.typed = ""
        self.max_chars = data.max_answer_chars

    # -- drawing --------------------------------------------------------------------------------
    def draw_body(self, cv: Canvas, top: int, height: int):
        it = self.items[self.pos]
        qa = it["qa"]
        views = []   # (rgb, caption, verdict, style)
        for e in it["episodes"][:3]:
            v = e["start_view"]
            if v is None:
                continue
            rgb = load_rgb(str(self.data.image_path(STAGE1, v["image"])))
            verdict = ("counterfactual ✓ needs refinement" if e["kept"] else "✗ answerable here: dropped")
            views.append((rgb, f"initial {v['id'].split('/', 2)[-1]}", verdict, "ok" if e["kept"] else "bad"))
        c = it["candidate"]
        if c is not None:
            rgb = load_rgb(str(self.data.image_path(STAGE3, c["image"])))
            sc = qa.get("filters", {}).get("self_consistency", {})
            views.append((rgb, f"terminal {c['id'].split('/')[-1]} (endpoint)",
                          f"self-consistency {'✓' if sc.get('ok') else '✗'}", "ok" if sc.get("ok") else "bad"))
        img_rows = max(3, height - TEXT_ROWS - 2)
        n = max(1, len(views))
        tw = (cv.width - 2 * (n - 1)) // n
        used = 0
        for k, (rgb, cap, verdict, style) in enumerate(views):
            x = k * (tw + 2)
            _, r = cv.image(top, x, rgb, tw, img_rows)
            used = max(used, r)
            cv.text(top + r, x, cap, "bold", tw)
            cv.text(top + r + 1, x, verdict, style, tw)
        y = top + used + 3
        w = cv.width - 2
        cv.text(y, 1, f"{qa.get('category', '')}", "bold")
        y += 1
        y += cv.wrap(y, 1, f"Q: {qa['question']}", w, 2, "bold")
        cv.text(y, 1, f"A: {qa['answer']}", "ok")
        y += 1
        y += cv.wrap(y, 1, f"reasoning: {qa.get('reasoning', '')}", w, 2, "dim")
        f = qa.get("filters", {})
        sc = f.get("self_consistency", {})
        kept = sum(e["kept"] for e in it["episodes"])
        cv.text(y, 1, f"filters: self-consistency {'✓' if sc.get('ok') else '✗'} ({sc.get('source', '?')}: "
                      f"{sc.get('reason', '')}) · counterfactual: kept in {kept}/{len(it['episodes'])} episodes", "", w)
        y += 1
        d = self.in_force(it["id"])
        force = "automatic verdicts (no reviewer decision in force)" if d is None else (
            f"{d['decision']}" + (f" → {d['answer']!r}" if d.get("answer") else "")
            + (f" ({d['reason']})" if d.get("reason") else "") + f" by {', '.join(d['reviewers'])}")
        cv.text(y, 1, f"in force: {force}", "", w)
        y += 1
        mine = self.log.current(self.reviewer, it["id"])
        cv.text(y, 1, "your decision: " + ("none yet" if mine is None else mine["decision"]
                + (f" → {mine.get('answer')!r}" if mine.get("answer") else "")
                + (f" ({mine.get('reason')})" if mine.get("reason") else "")),
                "warn" if mine is None else "bold", w)
        y += 1
        if self.input == "reason":
            opts = "  ".join(f"{i + 1} {r}" for i, r in enumerate(QA_REASONS))
            cv.text(y, 1, f"reject because: {opts}   (Esc cancels)", "cur", w)
        elif self.input == "correct":
            cv.text(y, 1, f"corrected answer (≤{self.max_chars} chars): {self.typed}_   (Enter saves, Esc cancels)", "cur", w)

    def footer(self):
        return "a accept · r reject… · c correct the answer · u undo · n/p next/prev · s skip · ? help · q quit"

    def help_lines(self):
        return [("a", "accept the QA as it is"),
                ("r", "reject it; then a number picks the reason: " + ", ".join(
                    f"{i + 1} {r}" for i, r in enumerate(QA_REASONS))),
                ("c", f"correct the short answer: type it (at most {self.max_chars} characters), Enter saves"),
                ("views", "initial views (one per episode) must NOT answer the question; the terminal view must")]

    # -- keys -----------------------------------------------------------------------------------
    def handle(self, key: str) -> bool:
        it = self.items[self.pos]
        if self.input == "reason":
            if self.pick_reason(key, QA_REASONS, "reject"):
                self.input = None
            return True
        if self.input == "correct":
            if key == "enter":
                ans = self.typed.strip()
                self.input = None
                if ans:
                    self.log.decide(self.reviewer, [{"item": it["id"], "decision": "correct", "answer": ans}])
                    self.message = f"corrected: {ans!r}"
                    self.advance()
            elif key == "esc":
                self.input = None
            elif key == "backspace":
                self.typed = self.typed[:-1]
            elif key == "space":
                self.typed = (self.typed + " ")[:self.max_chars]
            elif len(key) == 1 and key.isprintable():
                if len(self.typed) >= self.max_chars:
                    self.message = f"at most {self.max_chars} characters"
                else:
                    self.typed += key
            return True
        if key == "a":
            self.log.decide(self.reviewer, [{"item": it["id"], "decision": "accept"}])
            self.message = "accepted"
            self.advance()
            return True
        if key == "r":
            self.input = "reason"
            return True
        if key == "c":
            self.input, self.typed = "correct", ""
            return True
        return self.other_key(key)
