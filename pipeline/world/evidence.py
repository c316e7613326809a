"""Evidence geometry: what a view of a target shows, decided in the view's pixels.

These are the facts the offline annotators and the metrics read. ``World.evidence`` fills them
from real renders (segmentation masks with and without occluders) and the evidence parts'
declared geometry.

**The pixel rule.** Every evidence part declares the size of the feature that answers it
(``EvidencePart.feature_m``): the glyph cap height of a text, the smallest of the items and the
gaps between them for counting, the width of a crack for a defect, the coloured patch for an
attribute, the moving part for a state, the person's height for an activity, the neighbour object
for a spatial question. Seen through the view's camera its size in pixels is

    feature_px = focal_px * feature_m * cos(angle off the part's normal) / distance

(the foreshortened extent at the part's distance). A view makes a part

- *legible* (a reader of the image would make out the answer: what the terminal view must show)
  when ``feature_px >= PIXEL_RULES[category].legible_px``, the part is at least
  ``in_frame_legible`` inside the frame (with the links that belong to it, such as the rest of a
  person), at least its ``min_unoccluded`` share unoccluded (against a render of the part alone,
  so the target's own parts can hide it) and at most ``max_angle_deg`` off its normal;
- *answerable* (a reader could already make it out: what the initial view must not show) under
  the generous thresholds: the feature's size without foreshortening (an open hood rises toward a
  camera that sees the closed hood edge-on) at least ``answerable_px``, ``in_frame_answerable``,
  half the unoccluded share and ``ANSWERABLE_EXTRA_ANGLE_DEG`` more angle.

The rule is strict for "legible at the terminal view" and generous for "answerable from the
initial view", so the benchmark's premise holds for a reader of the pixels. The thresholds are
calibrated: text against an OCR engine (``bench/legibility.py``, ``docs/legibility_calibration.md``),
the other categories by looking at contact sheets of renders at graded sizes (``bench/legibility.py``
draws them). A part without a declared feature size (a user scene's part with only ``min_pixels``)
falls back to counting its visible pixels.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field


@dataclass(frozen=True)
class PixelRule:
    legible_px: float            # feature pixels a reader needs (terminal view, strict)
    answerable_px: float         # feature pixels from which a reader could make it out (generous)
    in_frame_legible: float = 0.97    # share of the part inside the frame, strict
    in_frame_answerable: float = 0.5  # and generous


PIXEL_RULES: dict[str, PixelRule] = {
    "Text Recognition": PixelRule(legible_px=9.0, answerable_px=4.0, in_frame_legible=0.99),
    "Object Counting": PixelRule(legible_px=5.0, answerable_px=2.5),
    "Defect Detection": PixelRule(legible_px=1.6, answerable_px=0.8),
    "Attribute Recognition": PixelRule(legible_px=8.0, answerable_px=3.0),
    "State Recognition": PixelRule(legible_px=24.0, answerable_px=10.0),
    "Activity Recognition": PixelRule(legible_px=64.0, answerable_px=24.0),
    "Spatial Reasoning": PixelRule(legible_px=16.0, answerable_px=8.0),
}
ANSWERABLE_EXTRA_ANGLE_DEG = 10.0
# A part with no declared feature size is answerable from a quarter of the pixels it needs to be legible.
FALLBACK_ANSWERABLE_SHARE = 0.25


def feature_pixels(feature_m: float, distance: float, focal_px: float, angle_deg: float | None = None) -> float:
    """The feature's size in pixels, foreshortened by ``angle_deg`` off the normal when given (0
    when seen edge-on or from behind)."""
    if distance <= 0 or (angle_deg is not None and not math.isfinite(angle_deg)):
        return 0.0
    shrink = 1.0 if angle_deg is None else math.cos(math.radians(min(angle_deg, 90.0)))
    return max(0.0, focal_px * feature_m * shrink / distance)


@dataclass
class PartEvidence:
    name: str
    category: str
    pixels: int            # visible (unoccluded) pixels of the part in this view
    unoccluded: float      # visible pixels / pixels of the part rendered alone (0..1)
    angle_deg: float       # angle between the part's normal and the direction to the camera
    distance: float        # metres from the camera to the part's centre
    legible: bool          # the strict pixel rule (module docstring)
    feature_px: float = 0.0    # the answering feature's size in pixels
    in_frame: float = 0.0      # share of the part (and the links it carries) inside the frame
    answerable: bool = False   # the generous pixel rule


def part_evidence(part, camera, pixels: int, unoccluded: float, angle_deg: float, distance: float,
                  in_frame: float) -> PartEvidence:
    """The pixel rule (module docstring) for one evidence part seen in one view."""
    a_ok = angle_deg <= part.max_angle_deg
    a_near = angle_deg <= min(89.0, part.max_angle_deg + ANSWERABLE_EXTRA_ANGLE_DEG)
    if part.feature_m > 0:
        rule = PIXEL_RULES[part.category]
        fpx = feature_pixels(part.feature_m, distance, camera.focal_px, angle_deg)
        legible = (fpx >= rule.legible_px and in_frame >= rule.in_frame_legible and a_ok
                   and unoccluded >= part.min_unoccluded)
        answerable = (feature_pixels(part.feature_m, distance, camera.focal_px) >= rule.answerable_px
                      and in_frame >= rule.in_frame_answerable and a_near and unoccluded >= 0.5 * part.min_unoccluded)
    else:
        need = part.min_pixels
        fpx = 0.0
        legible = pixels >= need and a_ok and unoccluded >= part.min_unoccluded
        answerable = pixels >= FALLBACK_ANSWERABLE_SHARE * need and a_near and unoccluded >= 0.5 * part.min_unoccluded
    return PartEvidence(name=part.name, category=part.category, pixels=int(pixels), unoccluded=float(unoccluded),
                        angle_deg=float(angle_deg), distance=float(distance), legible=bool(legible),
                        feature_px=float(fpx), in_frame=float(in_frame), answerable=bool(legible or answerable))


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
