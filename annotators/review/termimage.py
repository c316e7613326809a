"""Images in a terminal.

The default everywhere is truecolor half-blocks: each character cell shows two pixels stacked,
the upper as the foreground colour of ``▀`` and the lower as its background (24-bit SGR
``38;2;r;g;b`` / ``48;2;r;g;b``), which every modern terminal and pseudo-terminal renders. Where
the terminal says it can show real pixels, the image is sent instead with

- the kitty graphics protocol (``KITTY_WINDOW_ID`` set, ``TERM=xterm-kitty``, or
  ``TERM_PROGRAM=ghostty``),
- the iTerm2 inline-image protocol (``TERM_PROGRAM=iTerm.app``/``WezTerm``, ``LC_TERMINAL=iTerm2``),
- sixel (``TERM`` starting with ``foot``, ``mlterm`` or ``yaft``, or containing ``sixel``);

inside tmux or screen half-blocks are used (their passthrough is rarely configured). ``FGEQA_IMAGES``
(``halfblock``, ``kitty``, ``iterm``, ``sixel``, ``ascii``) or ``--images`` overrides the choice;
``ascii`` (a luminance ramp, no escapes) is what ``--plain`` prints.
"""
from __future__ import annotations

import base64
import os

import cv2
import numpy as np

MODES = ("halfblock", "kitty", "iterm", "sixel", "ascii")
HALF = "\u2580"   # ▀ upper half block
RESET = "\x1b[0m"
RAMP = " .:-=+*#%@"
CELL_PX = (10, 20)   # assumed cell size in pixels (w, h) when the terminal does not say


def detect(env: dict | None = None) -> str:
    env = os.environ if env is None else env
    forced = env.get("FGEQA_IMAGES", "").strip().lower()
    if forced in MODES:
        return forced
    term = env.get("TERM", "").lower()
    prog = env.get("TERM_PROGRAM", "")
    if term in ("", "dumb"):
        return "ascii"
    if env.get("TMUX") or term.startswith(("screen", "tmux")):
        return "halfblock"
    if env.get("KITTY_WINDOW_ID") or term == "xterm-kitty" or prog.lower() == "ghostty":
        return "kitty"
    if prog in ("iTerm.app", "WezTerm") or env.get("LC_TERMINAL") == "iTerm2":
        return "iterm"
    if term.startswith(("foot", "mlterm", "yaft")) or "sixel" in term:
        return "sixel"
    return "halfblock"


def fit_cells(h: int, w: int, cols: int, rows: int) -> tuple[int, int]:
    """The largest (cols, rows) box of half-block cells keeping an h x w image's aspect."""
    cols, rows = max(1, cols), max(1, rows)
    # a cell is one pixel wide and two pixels tall in half-block space
    scale = min(cols / w, 2 * rows / h)
    c = max(1, min(cols, int(round(w * scale))))
    r = max(1, min(rows, int(round(h * scale / 2))))
    return c, r


def resize(rgb: np.ndarray, width: int, height: int) -> np.ndarray:
    if rgb.shape[1] == width and rgb.shape[0] == height:
        return rgb
    interp = cv2.INTER_AREA if width < rgb.shape[1] else cv2.INTER_LINEAR
    return cv2.resize(np.ascontiguousarray(rgb), (width, height), interpolation=interp)


def halfblock(rgb: np.ndarray, cols: int, rows: int) -> list[str]:
    """``rows`` strings of ``cols`` cells showing the image (already sized by ``fit_cells``)."""
    px = resize(rgb[..., :3], cols, 2 * rows).astype(np.int32)
    top, bot = px[0::2], px[1::2]
    lines = []
    for y in range(rows):
        t, b = top[y].tolist(), bot[y].tolist()
        parts, prev = [], None
        for x in range(cols):
            cur = (t[x][0], t[x][1], t[x][2], b[x][0], b[x][1], b[x][2])
            if cur != prev:
                parts.append("\x1b[38;2;%d;%d;%d;48;2;%d;%d;%dm" % cur)
                prev = cur
            parts.append(HALF)
        parts.append(RESET)
        lines.append("".join(parts))
    return lines


def ascii_art(rgb: np.ndarray, cols: int, rows: int) -> list[str]:
    px = resize(rgb[..., :3], cols, 2 * rows).astype(np.float32)
    lum = (0.299 * px[..., 0] + 0.587 * px[..., 1] + 0.114 * px[..., 2]) / 255.0
    lum = 0.5 * (lum[0::2] + lum[1::2])
    idx = np.clip((lum * (len(RAMP) - 1) + 0.5).astype(int), 0, len(RAMP) - 1)
    return ["".join(RAMP[i] for i in row) for row in idx]


def png_bytes(rgb: np.ndarray) -> bytes:
    ok, buf = cv2.imencode(".png", cv2.cvtColor(np.ascontiguousarray(rgb[..., :3]), cv2.COLOR_RGB2BGR))
    if not ok:
        raise ValueError("PNG encoding failed")
    return buf.tobytes()


def kitty(rgb: np.ndarray, cols: int, rows: int) -> str:
    """Kitty graphics protocol: a PNG, transmitted and shown over cols x rows cells, in chunks."""
    data = base64.standard_b64encode(png_bytes(rgb)).decode()
    chunks = [data[i:i + 4096] for i in range(0, len(data), 4096)] or [""]
    out = []
    for i, ch in enumerate(chunks):
        more = 1 if i < len(chunks) - 1 else 0
        head = f"a=T,f=100,c={cols},r={rows},C=1,q=2,m={more}" if i == 0 else f"m={more}"
        out.append(f"\x1b_G{head};{ch}\x1b\\")
    return "".join(out)


KITTY_CLEAR = "\x1b_Ga=d,q=2\x1b\\"


def iterm(rgb: np.ndarray, cols: int, rows: int) -> str:
    b = png_bytes(rgb)
    data = base64.standard_b64encode(b).decode()
    return (f"\x1b]1337;File=inline=1;size={len(b)};width={cols};height={rows};"
            f"preserveAspectRatio=1:{data}\x07")


def sixel(rgb: np.ndarray, cols: int, rows: int, cell_px: tuple[int, int] = CELL_PX) -> str:
    """DEC sixel, the image scaled to the cells' pixels and quantised to a 6x6x6 colour cube."""
    w, h = cols * cell_px[0], rows * cell_px[1]
    px = resize(rgb[..., :3], w, h).astype(np.int32)
    q = (px * 5 + 127) // 255                      # 0..5 per channel
    idx = q[..., 0] * 36 + q[..., 1] * 6 + q[..., 2]
    out = ['\x1bPq"1;1;%d;%d' % (w, h)]
    for c in np.unique(idx).tolist():
        r, g, b = c // 36, (c // 6) % 6, c % 6
        out.append("#%d;2;%d;%d;%d" % (c, r * 20, g * 20, b * 20))
    for y0 in range(0, h, 6):
        band = idx[y0:y0 + 6]
        if band.shape[0] < 6:
            band = np.vstack([band, np.full((6 - band.shape[0], w), -1)])
        weights = (1 << np.arange(6))[:, None]
        first = True
        for c in np.unique(band[band >= 0]).tolist():
            bits = ((band == c) * weights).sum(0)
            if not first:
                out.append("$")
            first = False
            out.append("#%d" % c)
            out.append(_rle(bits))
        out.append("-")
    out.append("\x1b\\")
    return "".join(out)


def _rle(bits: np.ndarray) -> str:
    chars = [chr(63 + int(v)) for v in bits.tolist()]
    out, i = [], 0
    while i < len(chars):
        j = i
        while j < len(chars) and chars[j] == chars[i]:
            j += 1
        n = j - i
        out.append(f"!{n}{chars[i]}" if n > 3 else chars[i] * n)
        i = j
    return "".join(out)


def graphic(mode: str, rgb: np.ndarray, cols: int, rows: int) -> str:
    """The escape payload showing ``rgb`` over cols x rows cells from the cursor (pixel modes)."""
    if mode == "kitty":
        return kitty(rgb, cols, rows)
    if mode == "iterm":
        return iterm(rgb, cols, rows)
    if mode == "sixel":
        return sixel(rgb, cols, rows)
    raise ValueError(mode)
