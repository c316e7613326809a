"""The terminal: raw keys in, full-screen frames out.

``Terminal`` puts a TTY in cbreak mode (keys arrive one by one, unechoed; Ctrl-C still
interrupts), switches to the alternate screen and hides the cursor, and restores everything on
exit. Without a TTY (a pipe) it reads keys from stdin the same way and draws nothing fancy.
``Canvas`` places text and images by cell and renders one frame as a single write.
"""
from __future__ import annotations

import os
import re
import select
import shutil
import sys
import textwrap
import time

import numpy as np

from . import termimage

ANSI_RE = re.compile(r"\x1b\[[0-9;?]*[A-Za-z]|\x1b_G[^\x1b]*\x1b\\|\x1b\][^\x07]*\x07|\x1bP[^\x1b]*\x1b\\")

STYLES = {
    "": "", "bold": "\x1b[1m", "dim": "\x1b[2m", "rev": "\x1b[7m",
    "ok": "\x1b[1;38;2;90;220;110m", "bad": "\x1b[1;38;2;240;90;80m", "warn": "\x1b[1;38;2;240;200;80m",
    "okbg": "\x1b[1;38;2;0;0;0;48;2;90;220;110m", "badbg": "\x1b[1;38;2;255;255;255;48;2;200;60;50m",
    "cur": "\x1b[1;38;2;0;0;0;48;2;240;200;80m", "head": "\x1b[1;38;2;255;255;255;48;2;40;60;110m",
}


def strip_ansi(s: str) -> str:
    return ANSI_RE.sub("", s)


class Canvas:
    """A frame of ``width`` x ``height`` cells holding text segments and images."""

    def __init__(self, width: int, height: int, mode: str = "halfblock"):
        self.width, self.height, self.mode = width, height, mode
        self.rows: list[list[tuple[int, str, str]]] = [[] for _ in range(height)]
        self.images: list[tuple[int, int, np.ndarray, int, int]] = []

    def text(self, row: int, col: int, s: str, style: str = "", width: int | None = None) -> int:
        if not 0 <= row < self.height or col >= self.width:
            return 0
        room = self.width - col if width is None else min(width, self.width - col)
        s = s.replace("\n", " ")
        if len(s) > room:
            s = s[:max(0, room - 1)] + "…" if room > 0 else ""
        if s:
            self.rows[row].append((col, s, style))
        return len(s)

    def wrap(self, row: int, col: int, s: str, width: int, max_lines: int, style: str = "") -> int:
        """Word-wrapped text; returns the lines used."""
        lines = textwrap.wrap(s, max(8, width)) or [""]
        if len(lines) > max_lines:
            lines = lines[:max_lines]
            lines[-1] = lines[-1][:max(0, width - 1)] + "…"
        for i, ln in enumerate(lines):
            self.text(row + i, col, ln, style, width)
        return len(lines)

    def image(self, row: int, col: int, rgb: np.ndarray, cols: int, rows: int) -> tuple[int, int]:
        """``rgb`` fitted into cols x rows cells at (row, col); returns the cells used."""
        rows = min(rows, self.height - row)
        cols = min(cols, self.width - col)
        if rows <= 0 or cols <= 0:
            return 0, 0
        c, r = termimage.fit_cells(rgb.shape[0], rgb.shape[1], cols, rows)
        if self.mode in ("halfblock", "ascii"):
            lines = _cells(self.mode, rgb, c, r)
            for i, ln in enumerate(lines):
                self.rows[row + i].append((col, ln, "\0raw" + str(c)))
        else:
            self.images.append((row, col, rgb, c, r))
        return c, r

    def _line(self, segs, plain: bool) -> str:
        out, at = [], 0
        for col, s, style in sorted(segs, key=lambda t: t[0]):
            if col < at:
                continue   # overlapping: the earlier segment wins
            out.append(" " * (col - at))
            if style.startswith("\0raw"):
                out.append(strip_ansi(s) if plain else s)
                at = col + int(style[4:])
            else:
                out.append(s if plain or not style else STYLES.get(style, "") + s + termimage.RESET)
                at = col + len(s)
        return "".join(out)

    def render(self) -> str:
        """One frame of escapes: every row rewritten in place, then any pixel images."""
        out = ["\x1b[?25l\x1b[H"]
        if self.mode == "kitty":
            out.append(termimage.KITTY_CLEAR)
        for y, segs in enumerate(self.rows):
            out.append(f"\x1b[{y + 1};1H" + self._line(segs, False) + "\x1b[0m\x1b[K")
        for row, col, rgb, c, r in self.images:
            out.append(f"\x1b[{row + 1};{col + 1}H" + termimage.graphic(self.mode, rgb, c, r))
        return "".join(out)

    def plain(self) -> str:
        return "\n".join(self._line(segs, True).rstrip() for segs in self.rows).rstrip("\n") + "\n"


_CELLS: dict = {}


def _cells(mode: str, rgb: np.ndarray, c: int, r: int) -> list[str]:
    """Half-block (or ASCII) lines of an image, cached: redrawing a screen re-sends the same views."""
    key = (mode, id(rgb), rgb.shape, c, r)
    hit = _CELLS.get(key)
    if hit is not None and hit[0] is rgb:
        return hit[1]
    lines = termimage.halfblock(rgb, c, r) if mode == "halfblock" else termimage.ascii_art(rgb, c, r)
    if len(_CELLS) > 512:
        _CELLS.clear()
    _CELLS[key] = (rgb, lines)
    return lines


KEYS = {"\r": "enter", "\n": "enter", "\x7f": "backspace", "\x08": "backspace", "\t": "tab", " ": "space",
        "\x1b[C": "right", "\x1b[D": "left", "\x1b[A": "up", "\x1b[B": "down",
        "\x1b[5~": "pgup", "\x1b[6~": "pgdn", "\x1b[H": "home", "\x1b[F": "end", "\x1b": "esc", "\x04": "eof"}


class Terminal:
    """Keyboard and screen. ``size`` follows window changes (read on every frame)."""

    def __init__(self, stdin=None, stdout=None, size: tuple[int, int] | None = None):
        self.stdin = stdin or sys.stdin
        self.stdout = stdout or sys.stdout
        self.fd = self.stdin.fileno()
        self.tty = os.isatty(self.fd)
        self._saved = None
        self._buf = ""
        self._size = size

    def __enter__(self):
        if self.tty:
            import termios
            import tty
            self._saved = termios.tcgetattr(self.fd)
            tty.setcbreak(self.fd)
        self.write("\x1b[?1049h\x1b[?25l\x1b[2J")
        return self

    def __exit__(self, *exc):
        self.write("\x1b[0m\x1b[?25h\x1b[?1049l")
        if self._saved is not None:
            import termios
            termios.tcsetattr(self.fd, termios.TCSADRAIN, self._saved)
        return False

    def size(self) -> tuple[int, int]:
        if self._size:
            return self._size
        try:
            s = os.get_terminal_size(self.stdout.fileno())
            return s.columns, s.lines
        except OSError:
            s = shutil.get_terminal_size((100, 32))
            return s.columns, s.lines

    def write(self, s: str) -> None:
        self.stdout.write(s)
        self.stdout.flush()

    def draw(self, canvas: Canvas) -> None:
        self.write(canvas.render())

    def read_key(self, timeout: float | None = None) -> str | None:
        """The next key ('a', 'enter', 'left', ...), None on timeout, 'eof' when input ended."""
        if not self._buf:
            deadline = None if timeout is None else time.monotonic() + timeout
            size0 = self.size()
            while True:
                step = 0.25 if deadline is None else max(0.0, min(0.25, deadline - time.monotonic()))
                r, _, _ = select.select([self.fd], [], [], step)
                if r:
                    break
                if self.tty and self.size() != size0:
                    return "resize"    # the window changed: redraw at the new size
                if deadline is not None and time.monotonic() >= deadline:
                    return None
            data = os.read(self.fd, 256)
            if not data:
                return "eof"
            self._buf += data.decode("utf-8", "replace")
        b = self._buf
        if b.startswith("\x1b[") or b.startswith("\x1bO"):
            m = re.match(r"\x1b[\[O][0-9;]*[~A-Za-z]", b)
            if m:
                seq = m.group(0).replace("\x1bO", "\x1b[")
                self._buf = b[m.end():]
                return KEYS.get(seq, "unknown")
        ch, self._buf = b[0], b[1:]
        return KEYS.get(ch, ch)


HELP_COMMON = [
    ("u", "undo your last decision (the whole keypress; repeat to go further back)"),
    ("n / →", "next item without deciding"), ("p / ←", "previous item"),
    ("s", "skip: jump to the next item you have not decided"),
    ("?", "this help (any key closes it)"), ("q", "quit — every decision is already saved"),
]


class ReviewScreen:
    """The loop shared by the three screens: draw, read a key, handle it."""

    kind = ""
    title = ""

    def __init__(self, data, log, reviewer: str, mode: str):
        self.data, self.log, self.reviewer, self.mode = data, log, reviewer, mode
        self.message = ""
        self.show_help = False
        self.pos = 0

    # subclasses: draw_body(canvas, top, height), handle(key) -> bool (False = quit),
    # help_lines() -> [(key, what)], n_items(), item_done(i) -> bool, item_title(i)

    def frame(self, width: int, height: int) -> Canvas:
        cv = Canvas(width, height, self.mode)
        seq = self.log.replay.seq
        if getattr(self, "_done", (None,))[0] != seq:
            self._done = (seq, sum(self.item_done(i) for i in range(self.n_items())))
        done = self._done[1]
        head = (f" fgeqa review {self.kind} · {self.data.run.name} · reviewer {self.reviewer} · "
                f"{self.item_title(self.pos)} · done {done}/{self.n_items()} ")
        cv.text(0, 0, head.ljust(width), "head")
        if self.show_help:
            self.draw_help(cv)
        else:
            self.draw_body(cv, 1, height - 3)
        cv.text(height - 2, 0, self.footer(), "dim")
        if self.message:
            cv.text(height - 1, 0, self.message, "warn")
        return cv

    def draw_help(self, cv: Canvas) -> None:
        cv.text(2, 2, f"Keys — review {self.kind}", "bold")
        row = 4
        for key, what in [*self.help_lines(), *HELP_COMMON]:
            cv.text(row, 4, f"{key:<12}", "bold")
            row += max(1, cv.wrap(row, 17, what, cv.width - 20, 3))
        cv.text(row + 1, 4, "Decisions are appended to " + str(self.log.path) + " as you make them.", "dim")

    def next_undone(self, start: int) -> int | None:
        n = self.n_items()
        for k in range(n):
            i = (start + k) % n
            if not self.item_done(i):
                return i
        return None

    def first_undone(self) -> int:
        i = self.next_undone(0)
        return 0 if i is None else i

    def common_key(self, key: str) -> bool | None:
        """Keys every screen shares; None when the key is not one of them."""
        n = self.n_items()
        if key in ("q", "eof"):
            return False
        if key == "?":
            self.show_help = True
            return True
        if key in ("n", "right", "pgdn"):
            self.pos = min(n - 1, self.pos + 1)
            return True
        if key in ("p", "left", "pgup"):
            self.pos = max(0, self.pos - 1)
            return True
        if key == "s":
            nxt = self.next_undone((self.pos + 1) % n)
            if nxt is None:
                self.message = "nothing left undecided"
            else:
                self.pos = nxt
            return True
        if key == "u":
            items = self.log.undo(self.reviewer)
            if not items:
                self.message = "nothing to undo"
            else:
                self.message = f"undone: {', '.join(items[:4])}" + (" …" if len(items) > 4 else "")
                self.goto_item(items[0])
            return True
        return None

    def advance(self) -> None:
        """After a decision: the next item, or stay on the last with a note."""
        if self.pos + 1 < self.n_items():
            self.pos += 1
        else:
            left = sum(not self.item_done(i) for i in range(self.n_items()))
            note = "all done — q to quit" if not left else f"last item; {left} still undecided (s jumps to them)"
            self.message = f"{self.message} · {note}" if self.message else note

    def goto_item(self, item_id: str) -> None:
        pass

    def run(self, term: Terminal) -> int:
        self.pos = self.first_undone()
        while True:
            w, h = term.size()
            term.draw(self.frame(max(40, w), max(12, h)))
            key = term.read_key(self.key_timeout())
            if key is None:
                self.on_timeout()
                continue
            if key == "resize":
                continue
            if self.show_help:
                self.show_help = False
                continue
            self.message = ""
            if self.handle(key) is False:
                return 0

    def key_timeout(self) -> float | None:
        return None

    def on_timeout(self) -> None:
        pass


class ItemReviewScreen(ReviewScreen):
    """A screen over a flat list of items (QA pairs, episodes), one decision per item."""

    noun = "item"

    def __init__(self, data, log, reviewer: str, mode: str, items: list[dict]):
        super().__init__(data, log, reviewer, mode)
        self.items = items
        self._quorum = None

    def n_items(self):
        return len(self.items)

    def item_title(self, i):
        return f"{self.noun} {i + 1}/{len(self.items)} {self.items[i]['id']}" if self.items else f"no {self.kind}"

    def item_done(self, i):
        return self.log.current(self.reviewer, self.items[i]["id"]) is not None

    def goto_item(self, item_id):
        for i, it in enumerate(self.items):
            if it["id"] == item_id:
                self.pos = i

    def pick_reason(self, key: str, reasons, decision: str) -> bool:
        """While a reason list is shown: a digit logs ``decision`` with that reason and goes on,
        Esc/q cancels. True when the list is done with (the caller leaves its reason mode)."""
        it = self.items[self.pos]
        if key.isdigit() and 1 <= int(key) <= len(reasons):
            reason = reasons[int(key) - 1]
            self.log.decide(self.reviewer, [{"item": it["id"], "decision": decision, "reason": reason}])
            self.message = f"{'rejected' if decision == 'reject' else decision} ({reason})"
            self.advance()
            return True
        if key in ("esc", "q"):
            return True
        self.message = f"pick a reason 1-{len(reasons)}, or Esc"
        return False

    def other_key(self, key: str) -> bool:
        """Enter goes on; the keys every screen shares; anything else is reported, not fatal."""
        if key == "enter":
            self.advance()
            return True
        r = self.common_key(key)
        if r is None:
            self.message = f"unknown key {key!r} — ? for help"
            return True
        return r

    def in_force(self, item: str) -> dict | None:
        """The decision in force now (this session's view of the log: its start plus our own decisions)."""
        from pipeline.decisions import decide_item, load_quorum
        if self._quorum is None:
            self._quorum = load_quorum(self.data.run, self.kind)
        votes = self.log.votes(item)
        return decide_item(self.kind, votes, self._quorum) if votes else None
