"""Calibration of "legible": the OCR read rate of every text evidence texture against its glyph
cap height in pixels.

Each text part of the target library (built by ``build_target``, on its real quad, with the rest
of its target around it) is rendered by pybullet at 224 x 224 (and 448 x 448) with the
pipeline's camera (``pipeline.geometry.Camera``: 70 degree vertical field of view), JPEG-encoded
and decoded as the shards store frames, and read by ``annotators.ocr``. Every part is seen once
per bin of projected glyph cap height (3-4, ..., 18+ px; distance = cap height x focal x
cos(elevation) / px) and target seed, from up to 45 degrees to the side and up to 40 degrees
above the part's normal (a UAV looks down), with its whole text inside the frame. A view counts
as read when ``reads_answer`` accepts what the reader read anywhere in the frame.

The section reports the read rate per glyph-height bin, the smallest glyph height from which every
bin reads at least ``LEGIBLE_RATE`` ("legible") and the smallest bin reading at least
``MAKE_OUT_RATE`` ("a reader could make it out"), each text part's cap height in metres with the
head-on distance giving those glyph heights, a comparison of the reader's preprocessing options
on the 5-11 px views, and the reader's time per frame. The raw per-view table goes to
``docs/legibility_calibration.csv``, the binned table to ``docs/legibility_calibration.md``.
"""
from __future__ import annotations

import csv
import math
import time
from dataclasses import asdict, dataclass
from pathlib import Path

from bench import cpu_model

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
COMMAND = "python -m bench legibility"
DOCS_MD = ROOT / "docs" / "legibility_calibration.md"
DOCS_CSV = ROOT / "docs" / "legibility_calibration.csv"

BINS = ((3, 4), (4, 5), (5, 6), (6, 7), (7, 8), (8, 9), (9, 10), (10, 12), (12, 14), (14, 18), (18, math.inf))
LEGIBLE_RATE = 0.9      # "legible": every bin from this glyph height up reads at least this often
MAKE_OUT_RATE = 0.1     # "a reader could make it out": the smallest bin reading at least this often
PX_MAX = 24.0           # the open top bin is sampled up to this
MAX_AZIMUTH_DEG = 45.0
MAX_ELEVATION_DEG = 40.0
FIT = 0.95              # the text's projected width must stay within this share of the frame


@dataclass(frozen=True)
class Plan:
    """How many views: ``resolutions`` holds (image side, target seeds); each text part of each
    seed's target is seen once per glyph-height bin (so every bin holds parts x seeds views);
    ``preprocessing_views`` 224² views at 5-11 px are re-read with each alternative."""

    resolutions: tuple[tuple[int, tuple[int, ...]], ...] = ((224, (0, 1, 2)), (448, (3, 4)))
    preprocessing_views: int = 32
    categories: tuple[str, ...] = ()         # target categories with text parts (empty: all)
    bins: tuple[tuple[float, float], ...] = BINS
    px_max: float = PX_MAX
    max_azimuth_deg: float = MAX_AZIMUTH_DEG
    max_elevation_deg: float = MAX_ELEVATION_DEG


@dataclass(frozen=True)
class View:
    resolution: int
    category: str
    part: str
    style: str
    quad: tuple[float, float]        # width, height (m)
    cap_height: float                # m
    seed: int
    answer: str
    glyph_px: float
    azimuth_deg: float
    elevation_deg: float
    distance_m: float
    rgb: np.ndarray


def _ground():
    import trimesh

    from pipeline.world.scene import Body, Part
    return Body("ground", "ground", [Part("ground", trimesh.creation.box(
        (80, 80, 0.02), transform=trimesh.transformations.translation_matrix([0, 0, -0.01])), (0.45, 0.45, 0.42, 1))])


def render_views(plan: Plan) -> list[View]:
    """Every calibration view, rendered and JPEG round-tripped (deterministic: fixed seeds).

    One view per text part, target seed and glyph-height bin: the glyph height drawn uniformly in
    the bin (18-24 px for the open one), the angles uniformly; a draw whose text would overflow
    the frame (or put the camera nearer than 0.3 m) is drawn again, up to 30 times."""
    from pipeline.geometry import Camera
    from pipeline.shards import decode_jpeg, encode_jpeg
    from pipeline.world import textures as T
    from pipeline.world.legibility import TEXT_STYLE_OF, text_parts, viewing_pose
    from pipeline.world.scene import Scene
    from pipeline.world.simulator import World
    from pipeline.world.targets import build_target

    views = []
    for category in sorted({c for c, _ in TEXT_STYLE_OF if not plan.categories or c in plan.categories}):
        for res, seeds in plan.resolutions:
            cam = Camera(width=res, height=res)
            for seed in seeds:
                bodies, target = build_target(category, np.random.default_rng(seed), f"legibility/t{seed}",
                                              (0.0, 0.0, 0.0), 0.0)
                rng = np.random.default_rng([res, seed, sum(map(ord, category))])
                with World(Scene("legibility", "urban_block", seed, [_ground()] + bodies, [target])) as w:
                    for tp in text_parts(target, bodies):
                        st = T.TEXT_STYLES[tp.style]
                        ink_w = T.text_layout(st, tp.evidence.answer).width_px / st.size[0] * tp.quad_width
                        for lo, hi in plan.bins:
                            for _ in range(30):
                                px = float(rng.uniform(lo, min(hi, plan.px_max)))
                                az = float(rng.uniform(-plan.max_azimuth_deg, plan.max_azimuth_deg))
                                el = float(rng.uniform(0.0, plan.max_elevation_deg))
                                d = tp.cap_height * cam.focal_px * math.cos(math.radians(el)) / px
                                width_px = ink_w * math.cos(math.radians(az)) * cam.focal_px / d
                                if d >= 0.3 and width_px <= FIT * res:
                                    break
                            else:
                                continue          # no view of this bin fits the frame
                            pose = viewing_pose(tp.evidence.centre, tp.evidence.normal, d, az, el)
                            rgb = decode_jpeg(encode_jpeg(w.render(pose, cam).rgb))
                            views.append(View(res, category, tp.evidence.name, tp.style,
                                              (tp.quad_width, tp.quad_height), tp.cap_height, seed,
                                              tp.evidence.answer, px, az, el, d, rgb))
    return views


def _bin(px: float) -> tuple:
    return next(b for b in BINS if b[0] <= px < b[1])


def _label(b) -> str:
    return f"{b[0]}+" if math.isinf(b[1]) else f"{b[0]}-{b[1]}"


def rates(rows: list[tuple[float, bool]]) -> dict:
    """bin -> (views, read)."""
    out = {b: [0, 0] for b in BINS}
    for px, ok in rows:
        if px >= BINS[0][0]:
            c = out[_bin(px)]
            c[0] += 1
            c[1] += int(ok)
    return out


def thresholds(binned: dict) -> tuple[float | None, float | None]:
    """(legible, make-out) minimum glyph heights in px from a binned read rate."""
    filled = [(b, n, k) for b, (n, k) in binned.items() if n]
    legible = None
    for i, (b, _, _) in enumerate(filled):
        if all(k >= LEGIBLE_RATE * n for _, n, k in filled[i:]):
            legible = b[0]
            break
    make_out = next((b[0] for b, n, k in filled if k >= MAKE_OUT_RATE * n), None)
    return legible, make_out


def main(plan: Plan | None = None, docs: bool = True) -> str:
    """The section; with ``docs`` also the tables under ``docs/``."""
    from annotators.ocr import PACKAGE, ReaderConfig, identity, read_text, reads_answer
    from pipeline.geometry import Camera

    plan = plan or Plan()
    sides = [r for r, _ in plan.resolutions]
    t0 = time.perf_counter()
    views = render_views(plan)
    t_render = time.perf_counter() - t0
    reader = ReaderConfig()
    read_text(views[0].rgb, reader)                       # the engine's one-off start-up, not timed
    results, texts, seconds = [], [], []
    for v in views:
        t = time.perf_counter()
        readings = read_text(v.rgb, reader)
        seconds.append(time.perf_counter() - t)
        results.append(reads_answer(readings, v.answer))
        texts.append(" | ".join(r.text for r in readings))

    # preprocessing alternatives, on the same 224 views around the thresholds
    near = [i for i, v in enumerate(views) if v.resolution == 224 and 5 <= v.glyph_px < 11][:plan.preprocessing_views]
    pre = {"none (the default)": (sum(results[i] for i in near), float(np.mean([seconds[i] for i in near] or [0.0])))}
    for name, cfg in (("upscale x2, cubic", ReaderConfig(upscale=2.0)), ("upscale x3, cubic", ReaderConfig(upscale=3.0))):
        t = time.perf_counter()
        k = sum(reads_answer(read_text(views[i].rgb, cfg), views[i].answer) for i in near)
        pre[name] = (k, (time.perf_counter() - t) / max(len(near), 1))

    # tables
    by_res = {r: rates([(v.glyph_px, ok) for v, ok in zip(views, results) if v.resolution == r]) for r in sides}
    thr = {r: thresholds(by_res[r]) for r in sides}
    lines = ["| cap height (px) | " + " | ".join(f"{r}²: views | read | rate" for r in sides) + " |",
             "| --- |" + " --- | --- | --- |" * len(sides)]
    for b in BINS:
        cells = []
        for r in sides:
            n, k = by_res[r][b]
            cells.append(f"{n} | {k} | {k / n:.0%}" if n else "0 | 0 | –")
        lines.append(f"| {_label(b)} | " + " | ".join(cells) + " |")
    table = "\n".join(lines)

    cams = {r: Camera(width=r, height=r) for r in sides}
    part_rows = ["| text part | style | quad (m) | cap height (m) | "
                 + " | ".join(f"{r}²: legible within (m) | made out within (m)" for r in sides) + " |",
                 "| --- | --- | --- | --- |" + " --- | --- |" * len(sides)]
    seen = set()
    for v in views:
        if (v.category, v.part) in seen:
            continue
        seen.add((v.category, v.part))
        cells = []
        for r in sides:
            for px in thr[r]:
                cells.append(f"{v.cap_height * cams[r].focal_px / px:.1f}" if px else "–")
        part_rows.append(f"| {v.category} {v.part} | {v.style} | {v.quad[0]:.2f} x {v.quad[1]:.2f} | "
                         f"{v.cap_height:.3f} | " + " | ".join(cells) + " |")
    parts_table = "\n".join(part_rows)

    pre_rows = ["| preprocessing | read | s / frame |", "| --- | --- | --- |"]
    pre_rows += [f"| {name} | {k} / {len(near)} ({k / max(len(near), 1):.0%}) | {s:.2f} |" for name, (k, s) in pre.items()]

    recs = []
    for r in sides:
        leg, mk = thr[r]
        recs.append(f"- **{r}²**: legible (every bin from here up reads ≥ {LEGIBLE_RATE:.0%}) from a cap height of "
                    f"**{leg if leg is not None else 'none measured'} px**; a reader makes it out "
                    f"(≥ {MAKE_OUT_RATE:.0%}) from **{mk if mk is not None else 'none measured'} px**.")
    speed = ", ".join(f"{np.mean([s for s, v in zip(seconds, views) if v.resolution == r]):.2f} s per {r}² frame"
                      for r in sides)
    ident = identity(reader)
    body = f"""## Legibility: glyph pixels against OCR read rate

`{COMMAND}` on {cpu_model()} (reader single-threaded), {len(views)} views rendered in {t_render:.0f} s;
reader `{ident['engine']}` with {', '.join(f'{k}={v}' for k, v in asdict(reader).items())}.

Each text evidence texture of the target library on its real quad, rendered by pybullet with the
pipeline's camera (70° vertical field of view; focal {', '.join(f'{cams[r].focal_px:.0f} px at {r}²' for r in sides)}), JPEG round-tripped as in the shards: every part once
per glyph-height bin and target seed ({', '.join(f'{len(s)} seeds at {r}²' for r, s in plan.resolutions)}), up to
{MAX_AZIMUTH_DEG:.0f}° to the side and {MAX_ELEVATION_DEG:.0f}° above the part's normal, the whole text
inside the frame; the glyph height is
cap height × focal / distance × cos(elevation). A view is read when the reader's text contains the
answer (`annotators.ocr.reads_answer`).

{table}

{chr(10).join(recs)}

Cap heights (`textures.TEXT_STYLES[style].glyph_share` × quad height) and the head-on distances at
which they reach those glyph heights:

{parts_table}

Preprocessing, on the first {len(near)} 224² views with 5–11 px glyphs (the same frames for each):

{chr(10).join(pre_rows)}

Reader time: {speed} (single-threaded onnxruntime; the {PACKAGE} detector resizes every frame to a
{reader.det_side} px shorter side, so 224² and 448² cost about the same). Raw views:
`docs/legibility_calibration.csv`.
"""
    if not docs:
        return body
    DOCS_MD.parent.mkdir(parents=True, exist_ok=True)
    DOCS_MD.write_text("# Legibility calibration\n\nGenerated by `" + COMMAND + "` (see BENCHMARKS.md for the "
                       "full section).\n\n" + table + "\n\n" + "\n".join(recs) + "\n\n" + parts_table + "\n")
    with open(DOCS_CSV, "w", newline="") as fh:
        wr = csv.writer(fh)
        wr.writerow(["resolution", "category", "part", "style", "seed", "answer", "glyph_px", "azimuth_deg",
                     "elevation_deg", "distance_m", "read", "reader_text"])
        for v, ok, text in zip(views, results, texts):
            wr.writerow([v.resolution, v.category, v.part, v.style, v.seed, v.answer, f"{v.glyph_px:.2f}",
                         f"{v.azimuth_deg:.1f}", f"{v.elevation_deg:.1f}", f"{v.distance_m:.3f}", int(ok), text])
    return body


if __name__ == "__main__":
    print(main())
