"""Evidence geometry: what a view of a target shows.

These are the facts the offline annotators and the metrics read. ``World.evidence`` fills them
from real renders (segmentation masks with and without occluders) and the evidence parts'
declared normals.
"""
from __future__ import annotations

from dataclasses import dataclass, field


@dataclass
class PartEvidence:
    name: str
    category: str
    pixels: int            # visible (unoccluded) pixels of the part in this view
    unoccluded: float      # visible pixels / pixels it would cover with no occluders (0..1)
    angle_deg: float       # angle between the part's normal and the direction to the camera
    distance: float        # metres from the camera to the part's centre
    legible: bool          # pixels >= pixels_needed(camera), angle <= max_angle, unoccluded >= min_unoccluded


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
