"""Phase 3's candidates and selection: the evidence ring frames each part at its legible size,
and the selection flies to what the start views do not already show."""
from __future__ import annotations

import numpy as np
import pytest

from pipeline.geometry import Camera, Pose
from pipeline.spec import EndpointSpec, Spec
from pipeline.stages.endpoints import candidates, hover_distance, hidden_from_starts, select
from pipeline.world.evidence import PIXEL_RULES, foreshortening
from pipeline.world.targets import TARGET_LIBRARY, build_target


@pytest.mark.parametrize("clearance", [0.3, 0.6])
@pytest.mark.parametrize("category", sorted(TARGET_LIBRARY))
def test_the_evidence_ring_frames_each_part_at_its_legible_size(category, clearance):
    """Each part at its legible size, never nearer than the UAV's radius and the endpoints' clearance allow."""
    spec, cam = Spec(endpoints=EndpointSpec(clearance_m=clearance)), Camera()
    _, t = build_target(category, np.random.default_rng(5), "s/t0", (0, 0, 0), 0.3)
    cands = candidates(t, spec, cam)
    hemi = [c for c in cands if c.ring == "hemisphere"]
    assert len(hemi) == len(spec.hemisphere.elevations_deg) * round(360 / spec.hemisphere.azimuth_step_deg)
    ring = spec.evidence_ring
    nearest = hover_distance(spec) + 0.1
    for e in t.evidence:
        mine = [c for c in cands if c.part == e.name]
        assert len(mine) == len(ring.azimuths_deg) * len(ring.elevations_deg)
        for c in mine:
            d = float(np.linalg.norm(c.position - c.look_at))
            assert nearest - 1e-9 <= d <= spec.hemisphere.radius(t.radius) + 1e-9
            if not e.with_target:
                assert np.allclose(c.look_at, e.centre)
                # unless clamped, the feature spans the legibility minimum times the margin
                px = cam.focal_px * e.feature_m * foreshortening(e, (c.position - c.look_at) / d) / d
                if nearest + 1e-6 < d < spec.hemisphere.radius(t.radius) - 1e-6:
                    assert px == pytest.approx(PIXEL_RULES[e.category].legible_px * ring.margin, rel=1e-6)
            pose = Pose.looking_at(c.position, c.look_at)
            assert spec.uav.gimbal_range_deg[0] <= np.degrees(pose.pitch) <= spec.uav.gimbal_range_deg[1]


def _cand(i, legible, accepted=True):
    return {"index": i, "legible": legible, "accepted": accepted, "evidence": {"visible_fraction": 0.5}}


def test_selection_flies_to_what_the_starts_do_not_show():
    cands = [_cand(0, ["roof_box", "hood"]), _cand(1, ["rear_plate"]), _cand(2, ["hood"]), _cand(3, ["roof_box"]),
             _cand(4, ["rear_plate", "roof_box"], accepted=False)]
    # with no start views every new part counts the same: the view with most parts first
    assert select(cands, 1) == [0]
    # the roof box shows from every start view: worth nothing; the plate is rare and hidden
    starts = [{"evidence": {"parts": {"roof_box": {"answerable": True, "legible": False},
                                      "hood": {"answerable": False, "legible": False},
                                      "rear_plate": {"answerable": False, "legible": False}}}}] * 3
    hidden = hidden_from_starts(starts)
    assert hidden == {"roof_box": 0.0, "hood": 1.0, "rear_plate": 1.0}
    assert select(cands, 2, hidden) == [1, 0]        # plate (rare) before hood; never the rejected view
    assert select(cands, 5, hidden) == [1, 0, 2, 3]
