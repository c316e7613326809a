"""Phase 3: optimal endpoint generation and expert review.

Candidate terminal views are sampled on an upper hemisphere centred on the target, its radius
scaled to the target's size, the camera aimed at the target centre; and, because a licence plate's
glyphs need the camera within a metre or so, on a second ring around each evidence part
(``spec.evidence_ring``): around the part's normal, at the distance where its answering feature
reaches the pixel rule's legibility minimum with a margin, the camera aimed at the part. Each
candidate is collision-checked, rendered and pre-scored: how much of the target is hidden
(occlusion), how much of it is in frame (completeness), which evidence parts are legible. The
paper's panel of UAV experts keeps only clear, unoccluded, complete views; the automated reviewer
(``auto``) accepts by the thresholds of ``spec.endpoints`` (a close-up of a part need not hold
the whole target, only its centre in frame), and a human decision from ``fgeqa review
endpoints`` overrides it. Among the accepted candidates up to ``max_per_target`` are flown to,
chosen to expose distinct evidence.
"""
from __future__ import annotations

import hashlib
import json
import math

from dataclasses import dataclass

import numpy as np

from ..geometry import Pose
from ..run_folder import ENDPOINTS, INITIAL_VIEWS
from ..stage import WORLD_CODE, Stage, source_digest
from ..views import save_view, view_record
from ..world import WORLD_READS, sensor_draw, shot
from ..world.evidence import PIXEL_RULES, foreshortening


@dataclass(frozen=True)
class Candidate:
    ring: str                 # "hemisphere" | "evidence"
    part: str                 # the evidence part an evidence-ring view is for ("" on the hemisphere)
    elevation_deg: float
    azimuth_deg: float
    position: np.ndarray
    look_at: np.ndarray


def hemisphere(target, spec) -> list[Candidate]:
    h = spec.hemisphere
    r = h.radius(target.radius)
    c = np.asarray(target.centre, dtype=np.float64)
    out = []
    for el in h.elevations_deg:
        for az in np.arange(0.0, 360.0, h.azimuth_step_deg):
            e, a = math.radians(el), math.radians(float(az))
            pos = c + r * np.array([math.cos(e) * math.cos(a), math.cos(e) * math.sin(a), math.sin(e)])
            out.append(Candidate("hemisphere", "", float(el), float(az), pos, c))
    return out


def _direction(normal, azimuth_deg: float, elevation_deg: float) -> np.ndarray:
    """A viewing direction off a part's normal: turned about the vertical and raised above it;
    for a part facing up (a truck bed, a roof), tilted from the vertical toward an azimuth."""
    n = np.asarray(normal, dtype=np.float64)
    n = n / np.linalg.norm(n)
    horiz = np.array([n[0], n[1], 0.0])
    if np.linalg.norm(horiz) < 0.5:          # faces up: look down on it from around it
        tilt = math.radians(30.0 + elevation_deg)
        a = math.radians(azimuth_deg * 4.0)   # spread the views around the vertical
        return np.array([math.sin(tilt) * math.cos(a), math.sin(tilt) * math.sin(a), math.cos(tilt)])
    yaw = math.atan2(horiz[1], horiz[0]) + math.radians(azimuth_deg)
    el = math.radians(elevation_deg)
    return np.array([math.cos(yaw) * math.cos(el), math.sin(yaw) * math.cos(el), math.sin(el)])


def evidence_ring(target, spec, camera, free=None) -> list[Candidate]:
    """Close-up candidates for every evidence part with a feature size (module docstring).
    ``free(position)``: whether the UAV may hover there; a blocked spot is backed off along its
    line of sight in ``backoff_steps`` until free, while the feature keeps ``backoff_margin``
    times its minimum (a spot still blocked there stays, and is reported blocked)."""
    ring = spec.evidence_ring
    if not ring.enabled:
        return []
    nearest = hover_distance(spec) + 0.1
    farthest = spec.hemisphere.radius(target.radius)
    centre = np.asarray(target.centre, dtype=np.float64)
    out = []
    for e in target.evidence:
        if e.feature_m <= 0:
            continue
        c = np.asarray(e.centre, dtype=np.float64)
        look = (c + centre) / 2 if e.with_target else c
        # both objects of a spatial question in frame: far enough for their separation
        fit = 1.3 * np.linalg.norm(c - centre) / (2 * math.tan(math.radians(camera.fov_deg) / 2)) if e.with_target else 0
        rule = PIXEL_RULES[e.category]
        for el in ring.elevations_deg:
            for az in ring.azimuths_deg:
                d_hat = _direction(e.normal, az, el)
                d = camera.focal_px * e.feature_m * foreshortening(e, d_hat) / (rule.legible_px * ring.margin)
                tries = [d]
                if free is not None and ring.backoff_steps > 0 and ring.margin > ring.backoff_margin:
                    tries += list(np.linspace(d, d * ring.margin / ring.backoff_margin, ring.backoff_steps + 1)[1:])
                spots = [look + float(np.clip(max(t, fit), nearest, farthest)) * d_hat for t in tries]
                pos = next((p for p in spots if free(p)), spots[0]) if free is not None else spots[0]
                out.append(Candidate("evidence", e.name, float(el), float(az), pos, look))
    return out


def candidates(target, spec, camera, free=None) -> list[Candidate]:
    """Every candidate endpoint of a target, in a fixed order: the hemisphere, then each part's
    ring (``free``: see ``evidence_ring``)."""
    return hemisphere(target, spec) + evidence_ring(target, spec, camera, free)


def hover_distance(spec) -> float:
    """How near any geometry an endpoint's centre may be: the UAV's radius and the endpoints'
    clearance (``endpoints.clearance_m``)."""
    return spec.uav.radius_m + spec.endpoints.clearance_m


def is_blocked(world, pos, spec) -> bool:
    """A candidate too close to scene geometry for the UAV to hover at."""
    return bool(world.clearance(pos) < hover_distance(spec))


def auto_accept(c: dict, spec) -> bool:
    ep = spec.endpoints
    ev = c["evidence"]
    if c["blocked"] or not ev["in_frustum"] or ev["unoccluded"] < ep.min_unoccluded \
            or len(c["legible"]) < ep.min_legible_parts:
        return False
    return c.get("ring", "hemisphere") != "hemisphere" or ev["completeness"] >= ep.min_completeness


def select(candidates: list[dict], k: int, hidden: dict[str, float] | None = None) -> list[int]:
    """Greedy: the accepted candidate whose new legible parts are worth the most, then the
    clearest view. A part is worth the share of the target's start views that cannot already
    answer it (``hidden``: a QA on a part the start shows is dropped by the counterfactual), and
    a part legible in few candidates counts before a common one (a licence plate is legible only
    from a metre away; a roof box from almost anywhere)."""
    pool = [c for c in candidates if c["accepted"]]
    seen_in = {}
    for c in pool:
        for p in c["legible"]:
            seen_in[p] = seen_in.get(p, 0) + 1
    worth = {p: (1.0 if hidden is None else hidden.get(p, 1.0)) for p in seen_in}
    chosen, covered = [], set()
    while pool and len(chosen) < k:
        def value(c):
            new = set(c["legible"]) - covered
            return (round(sum(worth[p] for p in new), 6), -min((seen_in[p] for p in new), default=0),
                    len(c["legible"]), c["evidence"]["visible_fraction"], -c["index"])
        best = max(pool, key=value)
        chosen.append(best["index"])
        covered |= set(best["legible"])
        pool.remove(best)
    return chosen


def hidden_from_starts(initial_views: list[dict]) -> dict[str, float]:
    """Per evidence part, the share of the target's start views in which it is not answerable
    (the generous pixel rule), from the stage-1 records."""
    if not initial_views:
        return {}
    parts = {p for v in initial_views for p in v["evidence"]["parts"]}
    return {p: sum(not v["evidence"]["parts"][p].get("answerable", v["evidence"]["parts"][p]["legible"])
                   for v in initial_views if p in v["evidence"]["parts"]) / len(initial_views) for p in parts}


class Endpoints(Stage):
    name = ENDPOINTS
    title = "endpoints + review"
    # what the renders depend on; the review thresholds (``endpoints``) only decide among them
    render_reads = WORLD_READS + ("camera", "hemisphere", "evidence_ring", "uav.radius_m", "endpoints.clearance_m")
    reads = render_reads + ("endpoints",)
    code = WORLD_CODE
    inputs = (INITIAL_VIEWS,)     # the start views: what they already show is not worth flying to
    reuses_record = True        # its renders, when only the review changed (``candidates``)

    def extra_key(self, ctx, unit):
        return ctx.decisions("endpoints").digest(unit.id)

    def render_key(self, ctx, unit) -> str:
        blob = json.dumps([source_digest(self.code + (type(self).__module__,)),
                           ctx.spec.part_hash(*self.render_reads), unit.id])
        return hashlib.sha256(blob.encode()).hexdigest()

    def content_key(self, ctx, unit) -> str:
        return self.render_key(ctx, unit)

    def candidates(self, ctx, unit) -> list[dict]:
        """Rendered and pre-scored candidates (reused when only the review decisions or the
        review thresholds changed)."""
        rkey = self.render_key(ctx, unit)
        old = ctx.record(self.name, unit.id)
        if old and old.get("render_key") == rkey:
            return [{k: v for k, v in c.items() if k not in ("accepted", "reviewer", "auto")} for c in old["candidates"]]
        spec, world, target, camera = ctx.spec, ctx.world(unit.plan), ctx.target(unit), ctx.camera()
        out = []
        for i, cand in enumerate(candidates(target, spec, camera, lambda p: not is_blocked(world, p, spec))):
            pos, el, az = cand.position, cand.elevation_deg, cand.azimuth_deg
            pose = Pose.looking_at(pos, cand.look_at)
            blocked = is_blocked(world, pos, spec)
            cid = f"{unit.id}/c{i:02d}"
            frame = world.render(pose, camera, shot(spec, sensor_draw(spec, cid), cid, 0))
            ev = world.evidence(pose, camera, target.id, frame=frame)
            image = ctx.folder.unit_file(self.name, unit.id, f"c{i:02d}.jpg")
            render = save_view(ctx.folder.path(self.name, image), frame.rgb)
            out.append(view_record(cid, pose, ev, image, index=i, elevation_deg=el, azimuth_deg=az, blocked=blocked,
                                   legible=ev.legible_parts(), occlusion=round(1.0 - float(ev.unoccluded), 6),
                                   render_sha256=render, ring=cand.ring, part=cand.part))
        return out

    def run_unit(self, ctx, unit, inputs):
        cands = self.candidates(ctx, unit)
        human = ctx.decisions("endpoints")
        for c in cands:
            c["auto"] = auto_accept(c, ctx.spec)
            d = human.get(c["id"], c["render_sha256"])
            if d is not None:
                c["accepted"] = d["decision"] == "accept"
                c["reviewer"] = ",".join(d.get("reviewers", [])) or "human"
            else:
                c["accepted"] = bool(c["auto"]) and not c["blocked"]
                c["reviewer"] = "auto"
        starts = inputs[INITIAL_VIEWS]["views"] if inputs.get(INITIAL_VIEWS) else []
        chosen = select(cands, ctx.spec.endpoints.max_per_target, hidden_from_starts(starts))
        dropped = {}
        for c in cands:
            if not c["accepted"]:
                why = "blocked" if c["blocked"] else ("rejected_by_reviewer" if c["reviewer"] != "auto" else "below_thresholds")
                dropped[why] = dropped.get(why, 0) + 1
        if not chosen:
            dropped["target_without_endpoint"] = 1
        return {"candidates": cands, "selected": chosen, "render_key": self.render_key(ctx, unit),
                "summary": {"kept": len(chosen), "frames": len(cands), "dropped": dropped}}
