"""Every texture carrying a Text Recognition answer reads back as that answer, to a real OCR
engine, and keeps real-world glyph sizes on an unstretched quad.

The textures come from the target library itself (``build_target`` over several seeds), so
what is checked is what the renderer draws. They are read at their native resolution; the
rendered views are checked in ``test_annotators_ocr.py`` and calibrated by
``bench/legibility.py``.
"""
from __future__ import annotations

import numpy as np
import pytest

from annotators.ocr import ReaderConfig, read_text, reads_answer
from pipeline.world import textures as T
from pipeline.world.legibility import TEXT_STYLE_OF, text_parts
from pipeline.world.targets import (DIGITS, LETTERS, PIER_SIGNS, SHOP_SIGNS, SIGN_PLATES,
                                    build_target)

pytest.importorskip("rapidocr_onnxruntime")

# a texture fills its own image: a margin lets the detector see the text's edges; its glyphs are
# 27-54 texels tall, so a small detector input is enough (and quick)
NATIVE = ReaderConfig(pad=0.1, det_side=192)
TEXT_CATEGORIES = sorted({c for c, _ in TEXT_STYLE_OF})
SEEDS = range(6)


def _library_text(category: str, seed: int):
    """(evidence part, its texture) of each Text Recognition part of a library target."""
    bodies, target = build_target(category, np.random.default_rng(seed), f"tex/t{seed}", (1.0, -2.0, 0.0), 0.9)
    by_id = {b.id: b for b in bodies}
    for ev in target.evidence:
        if ev.category == "Text Recognition":
            yield ev, next(p for p in by_id[ev.body_id].parts if p.name == ev.link).texture


def _text_textures(category: str, seed: int):
    """(text part with its glyph geometry, its texture) of each text part of a library target."""
    bodies, target = build_target(category, np.random.default_rng(seed), f"tex/t{seed}", (1.0, -2.0, 0.0), 0.9)
    textures = dict((ev.name, tex) for ev, tex in _library_text(category, seed))
    for tp in text_parts(target, bodies):
        yield tp, textures[tp.evidence.name]


def test_every_text_part_of_the_library_has_a_style():
    seen = set()
    for category in TEXT_CATEGORIES:
        for tp, tex in _text_textures(category, 0):
            seen.add((category, tp.evidence.name))
            assert tex.shape == (T.TEXT_STYLES[tp.style].size[1], T.TEXT_STYLES[tp.style].size[0], 3)
    assert seen == set(TEXT_STYLE_OF)
    # styles are told apart by their texture size (a style's texture is its own)
    sizes = [s.size for s in T.TEXT_STYLES.values()]
    assert len(set(sizes)) == len(sizes)


@pytest.mark.parametrize("category", TEXT_CATEGORIES)
def test_texture_reads_back_as_its_answer(category):
    misread = []
    for seed in SEEDS:
        for ev, tex in _library_text(category, seed):
            readings = read_text(tex, NATIVE)
            if not reads_answer(readings, ev.answer):
                misread.append((seed, ev.answer, [r.text for r in readings]))
    assert not misread, f"{category}: textures not read as their answer: {misread}"


def test_plates_are_drawn_once():
    # main drew a licence plate's characters twice, offset ("HN4 76U" read "HNN4 7K6U")
    rng = np.random.default_rng(7)
    codes = ["HN4 76U"] + ["".join(rng.choice(list(LETTERS), 2)) + rng.choice(list(DIGITS)) + " "
                           + "".join(rng.choice(list(DIGITS), 2)) + rng.choice(list(LETTERS)) for _ in range(5)]
    for code in codes:
        lines = read_text(T.licence_plate(code), NATIVE)
        assert [r.text.replace(" ", "") for r in lines] == [code.replace(" ", "")], (code, lines)


@pytest.mark.parametrize("category", TEXT_CATEGORIES)
def test_glyphs_keep_their_declared_height_and_are_not_stretched(category):
    for tp, tex in _text_textures(category, 1):
        st = tp.texture_style
        # the texture's aspect ratio is its quad's: glyphs are not stretched
        assert st.size[0] / st.size[1] == pytest.approx(tp.quad_width / tp.quad_height, rel=0.01)
        # an "H" drawn in the style is exactly cap_px texels tall, as glyph_share declares
        h = T.text_texture(st, "H", border=None, band=None)
        bg, fg = np.array(T.rgb8(st.bg), float), np.array(T.rgb8(st.fg), float)
        ink = np.abs(h.astype(float) - bg).sum(axis=2) >= 0.5 * np.abs(fg - bg).sum()
        rows = np.nonzero(ink.any(axis=1))[0]
        assert rows.max() - rows.min() + 1 == st.cap_px
        assert tp.cap_height == pytest.approx(st.glyph_share * tp.quad_height)
        assert st.glyph_share == st.cap_px / st.size[1]


def test_real_world_sizes():
    sizes = {}
    for category in TEXT_CATEGORIES:
        for tp, _ in _text_textures(category, 0):
            sizes[(category, tp.evidence.name)] = (tp.quad_width, tp.quad_height, tp.cap_height)
    for key in (("car", "rear_plate"), ("truck", "rear_plate")):   # EU plate: 520 x 110 mm, 70-80 mm glyphs
        w, h, cap = sizes[key]
        assert (w, h) == pytest.approx((0.52, 0.11)) and 0.068 <= cap <= 0.08
    w, h, cap = sizes[("road_sign", "plate_text")]                 # supplementary plate, 600 x 200 mm
    assert (w, h) == pytest.approx((0.6, 0.2)) and 0.04 <= cap <= 0.06
    for (w, h, cap) in sizes.values():
        assert 0.04 <= cap <= 0.2 and cap < h


@pytest.mark.parametrize("style,vocabulary", [
    ("sign_plate", SIGN_PLATES), ("pier_sign", PIER_SIGNS), ("shop_sign", SHOP_SIGNS),
    ("licence_plate", ["WW8 88W", "WW 8888", "MM8 88M"]), ("machine_id", ["EX 888"]),
    ("container_id", ["WWWU 888888", "MMMU 888888"]), ("house_number", [str(n) for n in range(2, 60)])])
def test_every_answer_of_a_vocabulary_fits_its_style(style, vocabulary):
    st = T.TEXT_STYLES[style]
    x0, x1 = st.text_box[0] * st.size[0], st.text_box[2] * st.size[0]
    for text in vocabulary:
        lay = T.text_layout(st, text)
        assert lay.cap_px == st.cap_px and lay.width_px <= x1 - x0
    with pytest.raises(ValueError, match="too wide|texels wide"):
        T.text_layout(st, "W" * 40)
