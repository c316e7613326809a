"""Textures drawn with OpenCV and numpy: evidence text (plates, signs, ID panels), sign faces,
container markings, defect patches and tiled ground materials.

Evidence text is drawn by ``text_texture`` in one of ``TEXT_STYLES``: fixed glyph sizes as on
real plates and signs, the glyph cap height a declared share of the texture's height
(``TextStyle.glyph_share``; ``text_layout`` is the one place that lays text out), and each
texture with its quad's aspect ratio.

All textures are (H, W, 3) uint8 RGB with row 0 at the top of the image. They are deterministic:
ground materials depend only on their name (and an optional variant), everything else on the
arguments and the ``numpy.random.Generator`` passed in. Ground textures are cached (read-only)
because every scene of an environment reuses them.
"""
from __future__ import annotations

import functools
import zlib
from dataclasses import dataclass, replace

import cv2
import numpy as np

FONT = cv2.FONT_HERSHEY_SIMPLEX
FONT_BOLD = cv2.FONT_HERSHEY_DUPLEX


def rgb8(colour) -> tuple[int, int, int]:
    """A colour as 0..255 ints from floats in 0..1 (or ints already)."""
    c = [float(x) for x in colour[:3]]
    if max(c) <= 1.0:
        c = [x * 255.0 for x in c]
    return tuple(int(round(x)) for x in c)


def _put_centred(img: np.ndarray, text: str, box, colour, font=FONT_BOLD, thickness: int | None = None) -> None:
    """Draw ``text`` as large as fits in ``box`` = (x0, y0, x1, y1), centred."""
    x0, y0, x1, y1 = box
    w, h = x1 - x0, y1 - y0
    th = thickness or max(1, int(round(h / 14)))
    (tw, tht), base = cv2.getTextSize(text, font, 1.0, th)
    scale = min(w / max(tw, 1), h / max(tht + base, 1))
    (tw, tht), base = cv2.getTextSize(text, font, scale, th)
    org = (int(x0 + (w - tw) / 2), int(y0 + (h + tht) / 2 - base / 2))
    cv2.putText(img, text, org, font, scale, rgb8(colour), th, cv2.LINE_AA)


# ------------------------------------------------------------------------------------------------
# evidence text: fixed glyph sizes, as on real plates and signs

@dataclass(frozen=True)
class TextStyle:
    """The design of a text texture carrying a Text Recognition answer.

    Real plates and signs have one glyph size whatever they say, so a style fixes the glyph cap
    height (``cap_share`` of the texture's height) rather than fitting each text to the panel:
    how large the answer's glyphs are, and so from how far it can be read, never depends on the
    answer. A text too wide for the style is an error (the target vocabularies are checked by
    the tests). ``size`` is (width, height) in texels and must have its quad's aspect ratio, so
    glyphs are never stretched. ``text_box`` is where the text may go, as shares
    (x0, y0, x1, y1) of the texture; ``band`` a coloured strip over ``band_box`` (the EU band
    of a licence plate). The face is OpenCV's ``FONT_HERSHEY_DUPLEX``, which OpenCV 5 draws as a
    bold sans-serif (its weight is the font's; ``stroke`` x the cap height is the line thickness
    OpenCV 4's stroked Hershey font takes, so strokes stay bold there too).
    """

    size: tuple[int, int]
    cap_share: float
    fg: tuple = (0.05, 0.05, 0.05)
    bg: tuple = (0.95, 0.95, 0.95)
    border: tuple | None = (0.1, 0.1, 0.1)
    text_box: tuple[float, float, float, float] = (0.04, 0.0, 0.96, 1.0)
    band: tuple | None = None
    band_box: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)
    stroke: float = 1.0 / 7.0

    @property
    def cap_px(self) -> int:
        """Glyph cap height in texels (the height of an "H")."""
        return int(round(self.cap_share * self.size[1]))

    @property
    def glyph_share(self) -> float:
        """The drawn glyph cap height as a share of the texture's height. A part's cap height in
        metres is ``glyph_share`` x its quad's height (``glyph_cap_height``)."""
        return self.cap_px / self.size[1]

    def glyph_cap_height(self, quad_height_m: float) -> float:
        """Glyph cap height in metres on a quad ``quad_height_m`` tall."""
        return self.glyph_share * float(quad_height_m)


# (width, height) of each style has its quad's aspect ratio (the quads are in targets.py); the
# cap heights are what fits the widest text of each vocabulary in the text box
TEXT_STYLES: dict[str, TextStyle] = {
    # EU plate 0.52 x 0.11 m: 70 mm glyphs right of a 33 mm blue band ("WW8 88W" fits)
    "licence_plate": TextStyle((312, 66), 42 / 66, text_box=(0.08, 0.0, 0.988, 1.0),
                               band=(0.1, 0.2, 0.65), band_box=(0.012, 0.06, 0.075, 0.94)),
    # supplementary plate under a road sign, 0.6 x 0.2 m: 55 mm glyphs ("school zone" fits)
    "sign_plate": TextStyle((360, 120), 33 / 120, text_box=(0.03, 0.0, 0.97, 1.0)),
    # an excavator's machine number, 0.9 x 0.28 m, 150 mm glyphs
    "machine_id": TextStyle((270, 84), 45 / 84, bg=(0.95, 0.95, 0.9)),
    # the sign at a pier's end, 0.8 x 0.35 m, 80 mm glyphs ("boats only" fits)
    "pier_sign": TextStyle((320, 140), 32 / 140, fg=(0.1, 0.2, 0.5), bg=(0.96, 0.94, 0.85)),
    # a container number painted on a darker panel, 1.5 x 0.3 m, 120 mm glyphs, no frame
    "container_id": TextStyle((400, 80), 32 / 80, fg=(0.95, 0.95, 0.95), bg=(0.5, 0.1, 0.1), border=None,
                              text_box=(0.03, 0.0, 0.97, 1.0)),
    # a shack's painted shop sign, 1.0 x 0.35 m, 84 mm glyphs ("phone repair" fits)
    "shop_sign": TextStyle((320, 112), 27 / 112, fg=(0.7, 0.05, 0.05), bg=(0.95, 0.92, 0.8)),
    # a cabin's house number board, 0.45 x 0.3 m, 180 mm glyphs
    "house_number": TextStyle((135, 90), 54 / 90, fg=(0.95, 0.95, 0.95), bg=(0.1, 0.25, 0.55)),
}


@dataclass(frozen=True)
class TextLayout:
    """Where ``text_texture`` draws a text: OpenCV font scale and stroke thickness, baseline
    origin, and the cap height and ink width of the text in texels."""

    text: str
    scale: float
    thickness: int
    org: tuple[int, int]
    cap_px: int
    width_px: int


def _ink_columns(text: str, font: int, scale: float, thickness: int) -> tuple[int, int]:
    """First ink column (from the drawing origin) and ink width of ``text`` at ``scale``."""
    (w, h), base = cv2.getTextSize(text, font, scale, thickness)
    pad = 2 * thickness + 4
    img = np.zeros((h + base + 2 * pad, w + 2 * pad), np.uint8)
    cv2.putText(img, text, (pad, h + pad), font, scale, 255, thickness, cv2.LINE_AA)
    cols = np.nonzero((img >= 128).any(axis=0))[0]
    return (int(cols.min()) - pad, int(cols.max() - cols.min() + 1)) if cols.size else (0, 0)


def _ink_height(text: str, font: int, scale: float, thickness: int) -> int:
    """Rows of ``text``'s ink (coverage of at least half a texel) drawn at ``scale``."""
    (w, h), base = cv2.getTextSize(text, font, scale, thickness)
    img = np.zeros((h + base + 4 * thickness + 8, w + 4 * thickness + 8), np.uint8)
    cv2.putText(img, text, (2 * thickness + 4, h + 2 * thickness + 4), font, scale, 255, thickness, cv2.LINE_AA)
    rows = np.nonzero((img >= 128).any(axis=1))[0]
    return int(rows.max() - rows.min() + 1) if rows.size else 0


@functools.lru_cache(maxsize=64)
def _scale_for_cap(font: int, cap_px: int, thickness: int) -> float:
    """The font scale at which an "H" is ``cap_px`` texels tall, measured by drawing it (the cap
    height is linear in the scale; how the stroke adds to it depends on the OpenCV version)."""
    h1, h2 = _ink_height("H", font, 10.0, thickness), _ink_height("H", font, 20.0, thickness)
    a = (h2 - h1) / 10.0
    scale = (cap_px - (h1 - 10.0 * a)) / a
    for _ in range(8):     # settle the rounding of the rasteriser to the exact texel count
        got = _ink_height("H", font, scale, thickness)
        if got == cap_px:
            break
        scale *= cap_px / got if got else 1.1
    return float(scale)


def text_layout(style: TextStyle, text: str, font: int = FONT_BOLD) -> TextLayout:
    """The one home of evidence-text geometry: glyphs ``style.cap_px`` texels tall (an "H",
    measured on the drawn ink), the text's ink centred in the style's ``text_box``. Raises
    ValueError when ``text`` is too wide for the style."""
    w, h = style.size
    cap = style.cap_px
    th = max(1, int(round(cap * style.stroke)))
    scale = _scale_for_cap(font, cap, th)
    text = text.upper()
    left, ink_w = _ink_columns(text, font, scale, th)
    x0, y0, x1, y1 = (v * s for v, s in zip(style.text_box, (w, h, w, h)))
    if ink_w > x1 - x0:
        raise ValueError(f"text {text!r} is {ink_w} texels wide at a {cap}-texel cap height; the style's text box "
                         f"is {int(x1 - x0)} texels ({w} x {h} texture)")
    # the ink of an "H" spans the rows org_y - cap .. org_y - 1: centre it on the box
    org = (int(round(x0 + (x1 - x0 - ink_w) / 2 - left)), int(round((y0 + y1 + cap) / 2)))
    return TextLayout(text=text, scale=scale, thickness=th, org=org, cap_px=cap, width_px=ink_w)


def text_texture(style: TextStyle | str, text: str, **colours) -> np.ndarray:
    """The texture of an evidence text in ``style`` (a ``TextStyle`` or a ``TEXT_STYLES`` name);
    ``colours`` (fg, bg, border, band) override the style's."""
    st = TEXT_STYLES[style] if isinstance(style, str) else style
    if colours:
        st = replace(st, **colours)
    w, h = st.size
    img = np.empty((h, w, 3), np.uint8)
    img[:] = rgb8(st.bg)
    if st.border is not None:
        t = max(2, h // 33)
        cv2.rectangle(img, (t // 2, t // 2), (w - 1 - t // 2, h - 1 - t // 2), rgb8(st.border), t)
    if st.band is not None:
        bx0, by0, bx1, by1 = (int(round(v * s)) for v, s in zip(st.band_box, (w, h, w, h)))
        img[by0:by1, bx0:bx1] = rgb8(st.band)
    lay = text_layout(st, text)
    cv2.putText(img, lay.text, lay.org, FONT_BOLD, lay.scale, rgb8(st.fg), lay.thickness, cv2.LINE_AA)
    return img


def licence_plate(text: str) -> np.ndarray:
    """An EU-style plate: white, a blue band at the left, black characters drawn once."""
    return text_texture("licence_plate", text)


def sign_face(shape: str, text: str, size: int = 128) -> np.ndarray:
    """A road-sign face: ``shape`` in {"stop", "speed", "warning", "info"} with its text."""
    img = np.empty((size, size, 3), np.uint8)
    red, white, black, blue, yellow = (0.8, 0.08, 0.08), (0.97, 0.97, 0.97), (0.05, 0.05, 0.05), (0.1, 0.25, 0.7), (0.98, 0.82, 0.1)
    c = size // 2
    img[:] = rgb8((0.6, 0.6, 0.62))   # the metal blank outside the painted shape
    if shape == "stop":
        pts = np.array([[c + 0.48 * size * np.cos(a), c + 0.48 * size * np.sin(a)]
                        for a in np.pi / 8 + np.arange(8) * np.pi / 4], np.int32)
        cv2.fillConvexPoly(img, pts, rgb8(white), cv2.LINE_AA)
        cv2.fillConvexPoly(img, ((pts - c) * 0.9 + c).astype(np.int32), rgb8(red), cv2.LINE_AA)
        _put_centred(img, text.upper(), (int(0.16 * size), int(0.3 * size), int(0.84 * size), int(0.7 * size)), white)
    elif shape == "speed":
        cv2.circle(img, (c, c), int(0.48 * size), rgb8(red), -1, cv2.LINE_AA)
        cv2.circle(img, (c, c), int(0.38 * size), rgb8(white), -1, cv2.LINE_AA)
        _put_centred(img, text.upper(), (int(0.25 * size), int(0.3 * size), int(0.75 * size), int(0.7 * size)), black)
    elif shape == "warning":
        pts = np.array([[c, int(0.06 * size)], [int(0.97 * size), int(0.9 * size)], [int(0.03 * size), int(0.9 * size)]], np.int32)
        cv2.fillConvexPoly(img, pts, rgb8(red), cv2.LINE_AA)
        cv2.fillConvexPoly(img, ((pts - (c, int(0.62 * size))) * 0.75 + (c, int(0.62 * size))).astype(np.int32), rgb8(yellow), cv2.LINE_AA)
        _put_centred(img, text.upper(), (int(0.3 * size), int(0.5 * size), int(0.7 * size), int(0.8 * size)), black)
    else:
        img[:] = rgb8(blue)
        cv2.rectangle(img, (4, 4), (size - 5, size - 5), rgb8(white), max(2, size // 32))
        _put_centred(img, text.upper(), (int(0.1 * size), int(0.3 * size), int(0.9 * size), int(0.7 * size)), white)
    return img


def corrugated(base, size=(128, 128), period: int = 8, vertical: bool = True, rust: float = 0.0,
               rng: np.random.Generator | None = None) -> np.ndarray:
    """Corrugated metal (container walls, shack roofs): shaded ribs, optional rust streaks."""
    w, h = size
    x = np.arange(w if vertical else h)
    shade = 0.82 + 0.18 * np.cos(2 * np.pi * x / period)
    b = np.asarray(rgb8(base), np.float32)
    img = (shade[None, :, None] if vertical else shade[:, None, None]) * b[None, None, :]
    img = np.broadcast_to(img, (h, w, 3)).copy()
    if rust > 0 and rng is not None:
        for _ in range(int(6 * rust) + 1):
            cx, cy = int(rng.integers(0, w)), int(rng.integers(0, h))
            r = int(rng.integers(4, max(5, w // 8)))
            mask = np.zeros((h, w), np.uint8)
            cv2.ellipse(mask, (cx, cy), (r, int(r * 1.8)), 0, 0, 360, 255, -1)
            mask = cv2.GaussianBlur(mask, (0, 0), r / 3).astype(np.float32)[..., None] / 255.0
            img = img * (1 - 0.7 * mask) + 0.7 * mask * np.array([150, 75, 30], np.float32)
    return np.clip(img, 0, 255).astype(np.uint8)


@functools.lru_cache(maxsize=128)
def weathered_sheet(colour: tuple, variant: int, rust: float = 0.6, period: int = 8) -> np.ndarray:
    """A cached rusty corrugated sheet (shack walls and roofs share a few variants)."""
    out = corrugated(colour, (64, 64), period, rust=rust, rng=_material_rng(f"sheet{colour}", variant))
    out.setflags(write=False)
    return out


DEFECT_TEXELS = 128
DEFECT_DETAIL = max(2, DEFECT_TEXELS // 40) / DEFECT_TEXELS   # a crack's stroke, as a share of the patch


def defect_patch(kind: str, base, rng: np.random.Generator, size: int = DEFECT_TEXELS) -> np.ndarray:
    """A surface of colour ``base`` with one defect: ``crack`` (dark branching fissure),
    ``rust`` (orange-brown blotches) or ``rot`` (dark, soft stains on wood)."""
    b = np.asarray(rgb8(base), np.float32)
    noise = rng.normal(0.0, 6.0, (size, size, 1)).astype(np.float32)
    img = np.clip(b[None, None, :] + noise, 0, 255)
    if kind == "crack":
        img = img.astype(np.uint8)
        p = np.array([rng.uniform(0.15, 0.3) * size, rng.uniform(0.2, 0.8) * size])
        heading = rng.uniform(-0.5, 0.5)
        for _ in range(14):
            q = p + size * 0.055 * np.array([np.cos(heading), np.sin(heading)])
            cv2.line(img, tuple(int(v) for v in p), tuple(int(v) for v in q), (25, 20, 18), max(2, size // 40), cv2.LINE_AA)
            if rng.random() < 0.3:   # a branch
                r = q + size * 0.12 * np.array([np.cos(heading + 1.0), np.sin(heading + 1.0)])
                cv2.line(img, tuple(int(v) for v in q), tuple(int(v) for v in r), (40, 32, 28), max(1, size // 64), cv2.LINE_AA)
            p = q
            heading += rng.uniform(-0.7, 0.7)
        return img
    colour = np.array([160, 78, 28] if kind == "rust" else [55, 45, 30], np.float32)
    mask = np.zeros((size, size), np.uint8)
    for _ in range(7):
        c = (int(rng.uniform(0.25, 0.75) * size), int(rng.uniform(0.25, 0.75) * size))
        ax = (int(rng.uniform(0.08, 0.22) * size), int(rng.uniform(0.08, 0.22) * size))
        cv2.ellipse(mask, c, ax, float(rng.uniform(0, 180)), 0, 360, 255, -1)
    m = cv2.GaussianBlur(mask, (0, 0), size / 40).astype(np.float32)[..., None] / 255.0
    speck = rng.uniform(0.75, 1.15, (size, size, 1)).astype(np.float32)
    img = img * (1 - m) + m * colour * speck
    return np.clip(img, 0, 255).astype(np.uint8)


def wrap_blur(img: np.ndarray, sigma: float) -> np.ndarray:
    """Gaussian blur that wraps around the edges, so the result still tiles seamlessly."""
    pad = int(3 * sigma) + 1
    big = np.pad(img, ((pad, pad), (pad, pad)) + ((0, 0),) * (img.ndim - 2), mode="wrap")
    return cv2.GaussianBlur(big, (0, 0), sigma)[pad:-pad, pad:-pad]


def _material_rng(name: str, variant: int) -> np.random.Generator:
    return np.random.default_rng(zlib.crc32(f"{name}:{variant}".encode()))


MATERIALS = ("asphalt", "concrete", "brick", "grass", "sand", "snow", "water", "wood", "dirt",
             "gravel", "roof_tiles", "plaster", "leaves", "pine")


@functools.lru_cache(maxsize=64)
def material(name: str, variant: int = 0, size: int = 128) -> np.ndarray:
    """A tileable material texture by name (see ``MATERIALS``). The array is read-only."""
    rng = _material_rng(name, variant)
    s = size

    def noisy(base, sigma, blur=0.0):
        n = rng.normal(0.0, sigma, (s, s)).astype(np.float32)
        if blur:
            n = wrap_blur(n, blur) * (1 + blur)
        return np.clip(np.asarray(base, np.float32)[None, None, :] + n[..., None], 0, 255)

    if name == "asphalt":
        img = noisy((72, 72, 76), 14)
    elif name == "concrete":
        img = noisy((165, 162, 155), 8, 1.5)
        img[:, :2] *= 0.75
        img[:2, :] *= 0.75
    elif name == "brick":
        img = np.empty((s, s, 3), np.float32)
        img[:] = (190, 185, 175)   # mortar
        rows, cols = 8, 4
        bh, bw = s // rows, s // cols
        for r in range(rows):
            off = (bw // 2) * (r % 2)
            for k in range(-1, cols + 1):
                x0 = k * bw + off
                tone = rng.uniform(0.8, 1.1)
                cv2.rectangle(img, (x0 + 2, r * bh + 2), (x0 + bw - 2, r * bh + bh - 2),
                              (150 * tone, 62 * tone, 45 * tone), -1)
        img += rng.normal(0, 6, (s, s, 1)).astype(np.float32)
    elif name == "grass":
        img = noisy((70, 125, 50), 18, 0.8)
    elif name == "leaves":
        img = noisy((45, 100, 40), 25, 1.2)
    elif name == "pine":
        img = noisy((30, 75, 45), 15, 1.0)
    elif name == "sand":
        img = noisy((218, 198, 150), 9, 0.6)
    elif name == "snow":
        img = noisy((238, 242, 248), 5, 2.0)
    elif name == "water":
        img = noisy((45, 95, 140), 6, 3.0)
        y = np.arange(s)
        img *= (0.93 + 0.07 * np.sin(2 * np.pi * y / (s / 4)))[:, None, None]
    elif name == "wood":
        img = np.empty((s, s, 3), np.float32)
        x = np.arange(s)[None, :]
        y = np.arange(s)[:, None]
        grain = 0.85 + 0.15 * np.sin(2 * np.pi * (x / 16.0 + 0.3 * np.sin(2 * np.pi * y / s)))
        img[:] = np.array([140, 100, 62], np.float32)[None, None, :] * grain[..., None]
        for k in range(0, s, s // 4):          # plank seams
            img[:, k:k + 2] *= 0.55
        img += rng.normal(0, 5, (s, s, 1)).astype(np.float32)
    elif name == "dirt":
        img = noisy((128, 100, 70), 16, 1.5)
    elif name == "gravel":
        img = noisy((140, 135, 125), 30, 0.5)
    elif name == "roof_tiles":
        img = np.empty((s, s, 3), np.float32)
        y = np.arange(s)
        band = 0.7 + 0.3 * ((y % (s // 8)) / (s // 8))
        img[:] = np.array([155, 70, 50], np.float32)[None, None, :] * band[:, None, None]
        img += rng.normal(0, 5, (s, s, 1)).astype(np.float32)
    elif name == "plaster":
        img = noisy((225, 218, 200), 6, 2.0)
    else:
        raise KeyError(f"unknown material {name!r}; known: {', '.join(MATERIALS)}")
    out = np.clip(img, 0, 255).astype(np.uint8)
    out.setflags(write=False)
    return out


def facade(wall, window=(0.25, 0.32, 0.4), floors: int = 1, cols: int = 2, size: int = 128,
           door: bool = False) -> np.ndarray:
    """A building wall texture covering ``floors`` x ``cols`` window bays (tile it per bay block)."""
    img = np.empty((size, size, 3), np.uint8)
    img[:] = rgb8(wall)
    bh, bw = size // floors, size // cols
    for f in range(floors):
        for c in range(cols):
            x0, y0 = c * bw + bw // 4, f * bh + bh // 4
            if door and f == floors - 1 and c == 0:
                cv2.rectangle(img, (x0, y0), (x0 + bw // 2, (f + 1) * bh - 1), (90, 60, 40), -1)
                continue
            cv2.rectangle(img, (x0, y0), (x0 + bw // 2, y0 + bh // 2), rgb8(window), -1)
            cv2.rectangle(img, (x0, y0), (x0 + bw // 2, y0 + bh // 2), (235, 235, 235), max(1, size // 64))
    return img
