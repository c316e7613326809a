"""``fgeqa review endpoints``: target by target, a contact sheet of its candidate endpoint views.

Each candidate is numbered by its index (the ``NN`` of its id ``<unit>/cNN``) and captioned with
its pre-scores — visible fraction, occlusion, legible evidence parts — and the automated
reviewer's suggestion. The reviewer's keep/reject marks start from that suggestion; every toggle is
logged at once, and Enter logs the rest of the target as shown and moves on. A target is
*confirmed* by a reviewer when each of its candidates has a decision of theirs in force; the
screen opens at the first target the reviewer has not confirmed, with their earlier marks.

Numbers: a digit toggles at once when no longer number starts with it (with 8 candidates, every
digit); otherwise the screen waits for the next digit — ``1`` ``2`` toggles 12 — and takes ``1``
alone after a pause, on Enter or on space. The contact sheet is also saved as
``RUN/reviews/sheets/<unit>.png`` (the views at full resolution with the same captions).
"""
from __future__ import annotations

import functools
import math
from pathlib import Path

import cv2
import numpy as np

from pipeline.decisions import ReviewLog
from pipeline.files import write_atomic

from .items import STAGE3, RunData, Target
from .screen import Canvas, ReviewScreen

DIGIT_PAUSE_S = 0.9
CAPTION = 3          # caption lines under each view
GAP = 2              # columns between tiles
MIN_TILE_W = 20      # a caption needs this many columns


@functools.lru_cache(maxsize=256)
def load_rgb(path: str) -> np.ndarray:
    bgr = cv2.imread(path, cv2.IMREAD_COLOR)
    if bgr is None:
        from pipeline.errors import UserError
        raise UserError(f"{path}: missing or unreadable image")
    return cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)


def layout(n: int, width: int, height: int, aspect: float = 1.0) -> tuple[int, int, int, int]:
    """(per_page, columns, tile width, image rows) showing the most candidates at a usable size.
    ``aspect`` is image width / height."""
    for k in range(n, 0, -1):
        best = None
        for c in range(1, k + 1):
            r = math.ceil(k / c)
            tw = (width - (c - 1) * GAP) // c
            ir = height // r - CAPTION
            if tw < MIN_TILE_W or ir < 2:
                continue
            s = min(tw, 2 * ir * aspect)   # image width in cells
            if best is None or s > best[0]:
                best = (s, c, tw, ir)
        if best and (best[0] >= 16 or k == 1):
            return k, best[1], best[2], best[3]
    return 1, 1, max(MIN_TILE_W, width), max(2, height - CAPTION)


def pre_scores(c: dict, ascii_only: bool = False, width: int = 999) -> tuple[str, str]:
    """Two caption lines: visible fraction, occlusion, elevation/azimuth (dropped when narrow);
    then the legible evidence parts."""
    ev = c["evidence"]
    occ = c.get("occlusion", 1 - ev["unoccluded"])
    deg = "" if ascii_only else "°"
    line = f"vis {ev['visible_fraction']:.2f} occ {occ:.2f}"
    angles = f" {c.get('elevation_deg', 0):.0f}{deg}/{c.get('azimuth_deg', 0):.0f}{deg}"
    if len(line) + len(angles) <= width:
        line += angles
    leg = ", ".join(c.get("legible", [])) or ("-" if ascii_only else "—")
    return line, ("BLOCKED " if c.get("blocked") else "") + "legible: " + leg


def save_sheet(data: RunData, target: Target, path: Path) -> Path:
    """The contact sheet as a PNG: views at full size, captions drawn under them."""
    imgs = [load_rgb(str(data.image_path(STAGE3, c["image"]))) for c in target.candidates]
    if not imgs:
        return path
    h, w = imgs[0].shape[:2]
    tw = max(w, 200)
    cols = min(len(imgs), max(1, int(math.ceil(math.sqrt(len(imgs) * 1.5)))))
    rows = math.ceil(len(imgs) / cols)
    cap = 46
    sheet = np.full((rows * (h + cap + 8) + 30, cols * (tw + 8) + 8, 3), 24, np.uint8)
    font = cv2.FONT_HERSHEY_SIMPLEX
    cv2.putText(sheet, f"{target.unit}: {len(imgs)} candidates (auto suggestion in green)", (8, 20), font, 0.5,
                (230, 230, 230), 1, cv2.LINE_AA)
    for i, (c, im) in enumerate(zip(target.candidates, imgs)):
        y0 = 30 + (i // cols) * (h + cap + 8)
        x0 = 8 + (i % cols) * (tw + 8)
        colour = (90, 220, 110) if c.get("auto") else (200, 60, 50)
        sheet[y0:y0 + h, x0:x0 + w] = im[:, :, :3]
        cv2.rectangle(sheet, (x0 - 2, y0 - 2), (x0 + w + 1, y0 + h + 1), colour, 2)
        l1, l2 = pre_scores(c, ascii_only=True)
        cv2.putText(sheet, f"[{c['index']}] auto {'accept' if c.get('auto') else 'reject'}", (x0, y0 + h + 14),
                    font, 0.42, colour, 1, cv2.LINE_AA)
        cv2.putText(sheet, l1, (x0, y0 + h + 28), font, 0.36, (220, 220, 220), 1, cv2.LINE_AA)
        cv2.putText(sheet, l2[:40], (x0, y0 + h + 41), font, 0.36, (220, 220, 220), 1, cv2.LINE_AA)
    ok, buf = cv2.imencode(".png", cv2.cvtColor(sheet, cv2.COLOR_RGB2BGR))
    write_atomic(path, buf.tobytes())
    return path


class EndpointScreen(ReviewScreen):
    kind = "endpoints"

    def __init__(self, data: RunData, log: ReviewLog, reviewer: str, mode: str):
        super().__init__(data, log, reviewer, mode)
        self.targets = [t for t in data.targets() if t.candidates]
        self.digits = ""
        self.page = 0

    # -- state ------------------------------------------------------------------------------
    def n_items(self) -> int:
        return len(self.targets)

    def item_title(self, i: int) -> str:
        t = self.targets[i]
        return f"target {i + 1}/{len(self.targets)} {t.unit} ({t.record.get('summary', {}).get('frames', len(t.candidates))} candidates)"

    def mine(self, cid: str) -> dict | None:
        return self.log.current(self.reviewer, cid)

    def item_done(self, i: int) -> bool:
        return all(self.mine(cid) is not None for cid in self.targets[i].ids)

    def keep(self, c: dict) -> bool:
        d = self.mine(c["id"])
        return bool(c.get("auto")) if d is None else d["decision"] == "accept"

    def goto_item(self, item_id: str) -> None:
        for i, t in enumerate(self.targets):
            if item_id in t.ids:
                self.pos = i
                self.page = 0

    # -- drawing --------------------------------------------------------------------------------
    def draw_body(self, cv: Canvas, top: int, height: int) -> None:
        t = self.targets[self.pos]
        sheet = self.data.folder.review_sheet(t.unit)
        rec = self.data.folder.record_path(STAGE3, t.unit)
        if not sheet.is_file() or sheet.stat().st_mtime_ns < rec.stat().st_mtime_ns:
            save_sheet(self.data, t, sheet)
        keep = [c["index"] for c in t.candidates if self.keep(c)]
        auto = [c["index"] for c in t.candidates if c.get("auto")]
        a = f" keep: {' '.join(map(str, keep)) or 'none'}"
        b = f"   auto suggests: {' '.join(map(str, auto)) or 'none'}"
        cv.text(top, 0, a, "ok" if keep else "bad")
        cv.text(top, len(a), b, "dim")
        cv.text(top, len(a) + len(b), f"   • = decided by you   sheet: {sheet.relative_to(self.data.run)}", "dim")
        area_top, area_h = top + 2, height - 2
        n = len(t.candidates)
        im0 = load_rgb(str(self.data.image_path(STAGE3, t.candidates[0]["image"])))
        per, cols, tw, ir = layout(n, cv.width, area_h, im0.shape[1] / im0.shape[0])
        pages = math.ceil(n / per)
        self._per = per
        self.page = min(self.page, pages - 1)
        if pages > 1:
            cv.text(top + 1, 0, f" page {self.page + 1}/{pages} ([ and ] turn pages; digits reach every candidate)", "warn")
        shown = t.candidates[self.page * per:(self.page + 1) * per]
        row_h = ir + CAPTION
        for k, c in enumerate(shown):
            r, col = divmod(k, cols)
            y, x = area_top + r * row_h, col * (tw + GAP)
            rgb = load_rgb(str(self.data.image_path(STAGE3, c["image"])))
            cv.image(y, x, rgb, tw, ir)
            kept = self.keep(c)
            mine = self.mine(c["id"]) is not None
            tag = f" {c['index']:>2} "
            cv.text(y + ir, x, tag, "okbg" if kept else "badbg")
            label = f"{'✓ keep' if kept else '✗ reject':<8}{'•' if mine else ' '}"
            cv.text(y + ir, x + len(tag) + 1, label, "ok" if kept else "bad", tw - len(tag) - 1)
            cv.text(y + ir, x + len(tag) + 11, f"auto {'✓' if c.get('auto') else '✗'}", "dim", tw - len(tag) - 11)
            l1, l2 = pre_scores(c, width=tw)
            cv.text(y + ir + 1, x, l1, "", tw)
            cv.text(y + ir + 2, x, l2, "bad" if c.get("blocked") else "", tw)

    def footer(self) -> str:
        buf = f"number: {self.digits}_ · " if self.digits else ""
        return (buf + "digits toggle · a accept suggested · r reject all · Enter confirm+next · u undo · "
                "n/p next/prev · s skip · ? help · q quit")

    def help_lines(self):
        n = max((len(t.candidates) for t in self.targets), default=0)
        return [
            ("0-9", f"toggle keep/reject of the numbered view (0..{max(0, n - 1)}); a digit that cannot start a "
                    f"longer number acts at once, otherwise type the next digit (1 2 = 12) or press Enter/space, "
                    f"or wait {DIGIT_PAUSE_S:.1f} s; Backspace/Esc edit the number"),
            ("a", "set every view to the automated suggestion (logged as your decisions)"),
            ("r", "reject every view of this target"),
            ("Enter", "confirm: views you have not touched are logged as shown; next target"),
            ("[ / ]", "previous / next page of views when they do not fit on one screen"),
            ("•", "after a view's label: you decided it (without •, the suggestion is shown)"),
        ]

    # -- keys -----------------------------------------------------------------------------------
    def key_timeout(self):
        return DIGIT_PAUSE_S if self.digits else None

    def on_timeout(self):
        if self.digits:
            self.commit_digits()

    def commit_digits(self):
        buf, self.digits = self.digits, ""
        t = self.targets[self.pos]
        i = int(buf)
        c = next((c for c in t.candidates if c["index"] == i), None)
        if c is None:
            self.message = f"no view {i} (0..{len(t.candidates) - 1})"
            return
        new = "reject" if self.keep(c) else "accept"
        self.log.decide(self.reviewer, [{"item": c["id"], "decision": new}])
        self.message = f"{c['id']}: {new}" + (" (blocked: too close to scene geometry to fly to)"
                                              if c.get("blocked") and new == "accept" else "")
        per = getattr(self, "_per", None)
        if per:
            self.page = t.candidates.index(c) // per

    def handle(self, key: str) -> bool:
        t = self.targets[self.pos]
        if key.isdigit() and len(key) == 1:
            self.digits += key
            top = max(c["index"] for c in t.candidates)
            if int(self.digits) * 10 > top or len(self.digits) >= len(str(top)):
                self.commit_digits()
            return True
        if self.digits:
            if key in ("enter", "space"):
                self.commit_digits()
                return True
            if key == "backspace":
                self.digits = self.digits[:-1]
                return True
            if key == "esc":
                self.digits = ""
                return True
            self.commit_digits()
        if key == "a":
            self.log.decide(self.reviewer, [{"item": c["id"], "decision": "accept" if c.get("auto") else "reject"}
                                            for c in t.candidates])
            self.message = "set to the suggestion; Enter for the next target"
            return True
        if key == "r":
            self.log.decide(self.reviewer, [{"item": c["id"], "decision": "reject"} for c in t.candidates])
            self.message = "all rejected; Enter for the next target"
            return True
        if key == "enter":
            rest = [{"item": c["id"], "decision": "accept" if self.keep(c) else "reject"}
                    for c in t.candidates if self.mine(c["id"]) is None]
            self.log.decide(self.reviewer, rest)
            self.page = 0
            self.advance()
            return True
        if key == "]":
            self.page += 1
            return True
        if key == "[":
            self.page = max(0, self.page - 1)
            return True
        r = self.common_key(key)
        if r is not None:
            if key in ("n", "p", "s", "right", "left", "pgup", "pgdn"):
                self.page = 0
            return r
        self.message = f"unknown key {key!r} — ? for help"
        return True
