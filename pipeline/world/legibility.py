"""How large a text evidence part's glyphs are, in metres and in a view's pixels.

A Text Recognition answer is legible to a reader when its glyphs are tall enough in the frame
(DESIGN.md, "Truth in pixels"). Every text part of the target library carries a texture drawn
in one of ``textures.TEXT_STYLES``; its glyph cap height in metres is the style's
``glyph_share`` times the height of the part's quad. Seen from ``distance`` metres along a
direction ``elevation`` above (or below) the part's normal, the cap height covers
``cap_m * focal_px / distance * cos(elevation)`` pixels (the vertical extent of a vertical
stroke foreshortens with the vertical viewing angle; a horizontal angle narrows the text but
leaves its height).

``TEXT_STYLE_OF`` says which style each text part of the library is drawn in; the test suite
checks it against the textures ``targets.py`` actually builds.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..geometry import Pose
from . import textures as T
from .scene import Body, EvidencePart, Target

# (target category, evidence part name) -> the TEXT_STYLES entry its texture is drawn in
TEXT_STYLE_OF: dict[tuple[str, str], str] = {
    ("car", "rear_plate"): "licence_plate",
    ("truck", "rear_plate"): "licence_plate",
    ("road_sign", "plate_text"): "sign_plate",
    ("excavator", "id_plate"): "machine_id",
    ("wooden_pier", "sign"): "pier_sign",
    ("shipping_container", "id_panel"): "container_id",
    ("shack", "sign"): "shop_sign",
    ("cabin", "number"): "house_number",
}


@dataclass(frozen=True)
class TextPart:
    """A target's text evidence part with its glyph geometry."""

    evidence: EvidencePart
    style: str                       # key of textures.TEXT_STYLES
    quad_width: float                # metres
    quad_height: float               # metres
    cap_height: float                # glyph cap height, metres

    @property
    def texture_style(self) -> T.TextStyle:
        return T.TEXT_STYLES[self.style]


def _quad_extent(body: Body, link: str, normal) -> tuple[float, float]:
    """(width, height) of the flat part ``link`` of ``body``: its extent across the normal,
    horizontally, and along z (every text quad of the library stands upright)."""
    part = next(p for p in body.parts if p.name == link)
    v = np.asarray(part.mesh.vertices, dtype=np.float64)
    n = np.asarray(normal, dtype=np.float64)
    c, s = math.cos(-body.yaw), math.sin(-body.yaw)      # the world normal in the body frame
    n = np.array([c * n[0] - s * n[1], s * n[0] + c * n[1], n[2]])
    across = np.cross([0.0, 0.0, 1.0], n)
    across /= np.linalg.norm(across)
    return float(np.ptp(v @ across)), float(np.ptp(v[:, 2]))


def text_parts(target: Target, bodies: list[Body]) -> list[TextPart]:
    """The Text Recognition parts of ``target`` (built by ``targets.build_target`` with
    ``bodies``) with their glyph cap heights in metres."""
    by_id = {b.id: b for b in bodies}
    out = []
    for ev in target.evidence:
        if ev.category != "Text Recognition":
            continue
        key = (target.category, ev.name)
        if key not in TEXT_STYLE_OF:
            raise KeyError(f"text part {ev.name!r} of a {target.category}: no text style declared in "
                           f"pipeline.world.legibility.TEXT_STYLE_OF")
        w, h = _quad_extent(by_id[ev.body_id], ev.link, ev.normal)
        style = TEXT_STYLE_OF[key]
        out.append(TextPart(ev, style, w, h, T.TEXT_STYLES[style].glyph_cap_height(h)))
    return out


def glyph_pixels(cap_height_m: float, distance: float, focal_px: float, elevation_deg: float = 0.0) -> float:
    """Projected glyph cap height in pixels from ``distance`` metres, ``elevation_deg`` off the
    part's normal vertically (a horizontal angle leaves the height)."""
    return float(cap_height_m) * float(focal_px) / float(distance) * math.cos(math.radians(elevation_deg))


def viewing_pose(centre, normal, distance: float, azimuth_deg: float = 0.0, elevation_deg: float = 0.0) -> Pose:
    """A camera ``distance`` metres from ``centre``, aimed at it, ``azimuth_deg`` about the
    vertical and ``elevation_deg`` above the part's (horizontal) ``normal``."""
    n = np.asarray(normal, dtype=np.float64)
    yaw = math.atan2(n[1], n[0]) + math.radians(azimuth_deg)
    el = math.radians(elevation_deg)
    d = np.array([math.cos(yaw) * math.cos(el), math.sin(yaw) * math.cos(el), math.sin(el)])
    return Pose.looking_at(np.asarray(centre, dtype=np.float64) + distance * d, centre)
