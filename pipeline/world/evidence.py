"""Evidence geometry: what a view of a target shows, decided in the view's pixels.

These are the facts the offline annotators and the metrics read. ``World.evidence`` fills them
from real renders (segmentation masks with and without occluders) and the evidence parts'
declared geometry.

**The pixel rule.** Every evidence part declares the size of the feature that answers it
(``EvidencePart.feature_m``): the glyph cap height of a text, the smallest of the items and the
gaps between them for counting, the width of a crack for a defect, the coloured patch for an
attribute, the moving part for a state, the person for an activity, the neighbour object for a
spatial question. Seen through the view's camera its size in pixels is

    feature_px = focal_px * feature_m * shrink / distance

where ``shrink`` is its foreshortening: for a feature along a direction (``feature_axis``: a
glyph's height is vertical) the sine of the angle between that direction and the line of sight,
for a feature lying on the part's face the cosine of the angle off the normal; and for a whole
object (``solid``: a person, a bin) feature_px is the extent of its projection in the view. A view makes a part

- *legible* (a reader of the image would make out the answer: what the terminal view must show)
  when ``feature_px >= PIXEL_RULES[category].legible_px``, the part is at least
  ``in_frame_legible`` inside the frame (with the links that belong to it, such as the rest of a
  person), at least its ``min_unoccluded`` share unoccluded (against a render of the part alone,
  so the target's own parts can hide it) and at most ``max_angle_deg`` off its normal;
- *answerable* (a reader could already make it out: what the initial view must not show) under
  the generous thresholds: the feature's size without foreshortening (an open hood rises toward a
  camera that sees the closed hood edge-on) at least ``answerable_px``, ``in_frame_answerable``,
  half the unoccluded share and ``ANSWERABLE_EXTRA_ANGLE_DEG`` more angle (or the category's
  ``answerable_angle_deg``: counted items are made out from nearly edge-on).

The rule is strict for "legible at the terminal view" and generous for "answerable from the
initial view", so the benchmark's premise holds for a reader of the pixels. The thresholds are
calibrated: text against an OCR engine (``bench/legibility.py``, ``docs/legibility_calibration.md``),
the other categories by looking at contact sheets of renders at graded sizes (``bench/legibility.py``
draws them). A part without a declared feature size (a user scene's part with only ``min_pixels``)
falls back to counting its visible pixels.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass(frozen=True)
class PixelRule:
    legible_px: float            # feature pixels a reader needs (terminal view, strict)
    answerable_px: float         # feature pixels from which a reader could make it out (generous)
    in_frame_legible: float = 0.97    # share of the part inside the frame, strict
    in_frame_answerable: float = 0.5  # and generous
    # the generous side's angle limit where it is wider than the part's own plus
    # ANSWERABLE_EXTRA_ANGLE_DEG: items that stand up from their face (tyres on a roof, crates on
    # a pier) are counted from any view that still sees that face
    answerable_angle_deg: float = 0.0


PIXEL_RULES: dict[str, PixelRule] = {
    # calibrated against RapidOCR on renders of every text part (bench/legibility.py): from 8 px of
    # cap height every bin reads >= 90% at 224 px (10 px at 448 px); from 4 px it is read now and then
    "Text Recognition": PixelRule(legible_px=9.0, answerable_px=4.0, in_frame_legible=0.99),
    # the others by looking at graded renders (bench/pixel_rule.py draws them: docs/pixel_rule_*.jpg)
    "Object Counting": PixelRule(legible_px=5.0, answerable_px=2.5, answerable_angle_deg=85.0),  # the smallest item or gap
    "Defect Detection": PixelRule(legible_px=1.0, answerable_px=0.4),     # a crack's stroke
    "Attribute Recognition": PixelRule(legible_px=8.0, answerable_px=3.0),  # the coloured patch
    "State Recognition": PixelRule(legible_px=24.0, answerable_px=10.0),  # the moving part
    "Activity Recognition": PixelRule(legible_px=40.0, answerable_px=20.0),  # the person
    "Spatial Reasoning": PixelRule(legible_px=20.0, answerable_px=10.0),  # the neighbour object
}
ANSWERABLE_EXTRA_ANGLE_DEG = 10.0
# A part with no declared feature size is answerable from a quarter of the pixels it needs to be legible.
FALLBACK_ANSWERABLE_SHARE = 0.25


def foreshortening(part, to_camera) -> float:
    """How much of the part's feature a view along ``to_camera`` (unit vector from the part to
    the camera) sees: 1 for a solid object, the sine of the angle between its ``feature_axis``
    and the line of sight, or the cosine of the angle off its normal (0 from behind)."""
    v = np.asarray(to_camera, dtype=np.float64)
    if part.solid:
        return 1.0
    if part.feature_axis is not None:
        return float(np.linalg.norm(np.cross(np.asarray(part.feature_axis, dtype=np.float64), v)))
    n = np.asarray(part.normal, dtype=np.float64)
    return max(0.0, float(np.dot(n / np.linalg.norm(n), v)))


def feature_pixels(feature_m: float, distance: float, focal_px: float) -> float:
    """A feature's size in pixels at ``distance``, before foreshortening."""
    return focal_px * feature_m / distance if distance > 0 else 0.0


@dataclass
class PartEvidence:
    name: str
    category: str
    pixels: int            # visible (unoccluded) pixels of the part in this view
    unoccluded: float      # visible pixels / pixels of the part rendered alone (0..1)
    angle_deg: float       # angle between the part's normal and the direction to the camera
    distance: float        # metres from the camera to the part's centre
    legible: bool          # the strict pixel rule (module docstring)
    feature_px: float = 0.0    # the answering feature's size in pixels, foreshortened (the strict rule)
    feature_px_plain: float = 0.0   # ... not foreshortened (the generous rule)
    in_frame: float = 0.0      # share of the part (and the links it carries) inside the frame
    answerable: bool = False   # the generous pixel rule

    def __post_init__(self):
        self.answerable = bool(self.answerable or self.legible)   # what a reader makes out, it can make out


def part_evidence(part, camera, pixels: int, unoccluded: float, angle_deg: float, distance: float,
                  in_frame: float, shrink: float = 1.0, extent_px: float | None = None) -> PartEvidence:
    """The pixel rule (module docstring) for one evidence part seen in one view: ``shrink`` its
    feature's foreshortening, ``extent_px`` a solid part's projected extent."""
    rule = PIXEL_RULES.get(part.category)
    a_ok = angle_deg <= part.max_angle_deg
    a_near = angle_deg <= min(180.0 if part.max_angle_deg >= 90 else 89.0,
                              max(part.max_angle_deg + ANSWERABLE_EXTRA_ANGLE_DEG,
                                  rule.answerable_angle_deg if rule else 0.0))
    if part.feature_m > 0:
        if extent_px is not None:
            fpx = full = extent_px
        else:
            full = feature_pixels(part.feature_m, distance, camera.focal_px)
            fpx = full * max(0.0, shrink)
        legible = (fpx >= rule.legible_px and in_frame >= rule.in_frame_legible and a_ok
                   and unoccluded >= part.min_unoccluded)
        answerable = (full >= rule.answerable_px and in_frame >= rule.in_frame_answerable and a_near
                      and unoccluded >= 0.5 * part.min_unoccluded)
    else:
        need = part.min_pixels
        fpx = full = 0.0
        legible = pixels >= need and a_ok and unoccluded >= part.min_unoccluded
        answerable = pixels >= FALLBACK_ANSWERABLE_SHARE * need and a_near and unoccluded >= 0.5 * part.min_unoccluded
    return PartEvidence(name=part.name, category=part.category, pixels=int(pixels), unoccluded=float(unoccluded),
                        angle_deg=float(angle_deg), distance=float(distance), legible=bool(legible),
                        feature_px=float(fpx), feature_px_plain=float(full), in_frame=float(in_frame),
                        answerable=bool(answerable))


# The pixel rule in perturbed pixels (``survives``): around a part, what the camera saw must still
# follow the clean render (normalised cross-correlation: about 1 for a shift of level or a gain,
# falling as noise, blur or clipping replace the structure; 0.7 is a noise as strong as the
# structure itself) and keep a share of its contrast (fog and glare fade it toward a flat veil).
SURVIVE_MIN_NCC = 0.7
SURVIVE_MIN_CONTRAST = 0.25
SURVIVE_BORDER_PX = 3       # the part's surroundings count: a patch is told apart from its neighbours


def survives(clean: np.ndarray, seen: np.ndarray, mask: np.ndarray) -> bool:
    """Whether a part legible in the clean render (``mask``: its pixels) is still there in the
    perturbed ``seen``: its bounding box, grown by SURVIVE_BORDER_PX, compared channel by channel."""
    ys, xs = np.nonzero(mask)
    if len(ys) == 0:
        return False
    h, w = mask.shape
    b = SURVIVE_BORDER_PX
    y0, y1, x0, x1 = max(0, ys.min() - b), min(h, ys.max() + b + 1), max(0, xs.min() - b), min(w, xs.max() + b + 1)
    c = clean[y0:y1, x0:x1].astype(np.float32).ravel()
    p = seen[y0:y1, x0:x1].astype(np.float32).ravel()
    c -= c.mean()
    p -= p.mean()
    sc, sp = float(np.sqrt(np.mean(c * c))), float(np.sqrt(np.mean(p * p)))
    if sc < 1.0:            # nothing but one flat colour: only a change of that colour could hide it
        return True
    if sp < SURVIVE_MIN_CONTRAST * sc:
        return False
    return float(np.mean(c * p)) / (sc * sp) >= SURVIVE_MIN_NCC


@dataclass
class TargetEvidence:
    target_id: str
    in_frustum: bool       # the target's centre projects inside the image in front of the camera
    completeness: float    # share of the target's surface samples that project inside the frame
    unoccluded: float      # target pixels visible / target pixels with no occluders (0..1)
    visible_fraction: float  # completeness * unoccluded: the unoccluded share inside the frustum
    pixels: int            # visible target pixels
    distance: float        # metres from the camera to the target's centre
    parts: dict[str, PartEvidence] = field(default_factory=dict)

    def legible_parts(self) -> list[str]:
        return sorted(n for n, p in self.parts.items() if p.legible)

    def answerable_parts(self) -> list[str]:
        return sorted(n for n, p in self.parts.items() if p.answerable)
