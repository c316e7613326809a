"""Phase 3: optimal endpoint generation and expert review.

Candidate terminal views are sampled on an upper hemisphere centred on the target, its radius
scaled to the target's size, the camera aimed at the target centre. Each candidate is rendered and
pre-scored: how much of the target is hidden (occlusion), how much of it is in frame
(completeness), which evidence parts are legible. The paper's panel of UAV experts keeps only
clear, unoccluded, complete views; the automated reviewer (``auto``) accepts by the thresholds of
``spec.endpoints``, and a human decision from ``fgeqa review endpoints`` overrides it. Among the
accepted candidates up to ``max_per_target`` are flown to, chosen to expose distinct evidence.
"""
from __future__ import annotations

import hashlib
import json
import math

import numpy as np

from ..geometry import Pose
from ..run_folder import ENDPOINTS
from ..stage import WORLD_CODE, Stage, source_digest
from ..views import save_view, view_record
from ..world import WORLD_READS


def hemisphere(target, spec) -> list[tuple[float, float, np.ndarray]]:
    h = spec.hemisphere
    r = h.radius(target.radius)
    c = np.asarray(target.centre, dtype=np.float64)
    out = []
    for el in h.elevations_deg:
        for az in np.arange(0.0, 360.0, h.azimuth_step_deg):
            e, a = math.radians(el), math.radians(float(az))
            out.append((float(el), float(az), c + r * np.array([math.cos(e) * math.cos(a), math.cos(e) * math.sin(a), math.sin(e)])))
    return out


def is_blocked(world, pos, spec) -> bool:
    """A candidate too close to scene geometry for the UAV to hover at."""
    return bool(world.clearance(pos) < spec.uav.radius_m + 0.3)


def auto_accept(c: dict, spec) -> bool:
    ep = spec.endpoints
    ev = c["evidence"]
    return (not c["blocked"] and ev["unoccluded"] >= ep.min_unoccluded
            and ev["completeness"] >= ep.min_completeness and len(c["legible"]) >= ep.min_legible_parts)


def select(candidates: list[dict], k: int) -> list[int]:
    """Greedy: the accepted candidate adding the most new legible parts, then the clearest view."""
    chosen, covered = [], set()
    pool = [c for c in candidates if c["accepted"]]
    while pool and len(chosen) < k:
        best = max(pool, key=lambda c: (len(set(c["legible"]) - covered), len(c["legible"]),
                                        c["evidence"]["visible_fraction"], -c["index"]))
        chosen.append(best["index"])
        covered |= set(best["legible"])
        pool.remove(best)
    return chosen


class Endpoints(Stage):
    name = ENDPOINTS
    title = "endpoints + review"
    # what the renders depend on; the review thresholds (``endpoints``) only decide among them
    render_reads = WORLD_READS + ("camera", "hemisphere")
    reads = render_reads + ("endpoints",)
    code = WORLD_CODE
    reuses_record = True        # its renders, when only the review changed (``candidates``)

    def extra_key(self, ctx, unit):
        from ..decisions import digest
        return digest(ctx.decisions("endpoints"), unit.id + "/")

    def render_key(self, ctx, unit) -> str:
        blob = json.dumps([source_digest(self.code + (type(self).__module__,)),
                           ctx.spec.part_hash(*self.render_reads), unit.id])
        return hashlib.sha256(blob.encode()).hexdigest()

    def candidates(self, ctx, unit) -> list[dict]:
        """Rendered and pre-scored candidates (reused when only the review decisions or the
        review thresholds changed)."""
        rkey = self.render_key(ctx, unit)
        old = ctx.record(self.name, unit.id)
        if old and old.get("render_key") == rkey:
            return [{k: v for k, v in c.items() if k not in ("accepted", "reviewer", "auto")} for c in old["candidates"]]
        spec, world, target, camera = ctx.spec, ctx.world(unit.plan), ctx.target(unit), ctx.camera()
        out = []
        for i, (el, az, pos) in enumerate(hemisphere(target, spec)):
            pose = Pose.looking_at(pos, target.centre)
            blocked = is_blocked(world, pos, spec)
            frame = world.render(pose, camera)
            ev = world.evidence(pose, camera, target.id, frame=frame)
            cid = f"{unit.id}/c{i:02d}"
            image = ctx.folder.unit_file(self.name, unit.id, f"c{i:02d}.jpg")
            save_view(ctx.folder.path(self.name, image), frame.rgb)
            out.append(view_record(cid, pose, ev, image, index=i, elevation_deg=el, azimuth_deg=az, blocked=blocked,
                                   legible=ev.legible_parts(), occlusion=round(1.0 - float(ev.unoccluded), 6)))
        return out

    def run_unit(self, ctx, unit, inputs):
        cands = self.candidates(ctx, unit)
        human = ctx.decisions("endpoints")
        for c in cands:
            c["auto"] = auto_accept(c, ctx.spec)
            d = human.get(c["id"])
            if d is not None:
                c["accepted"] = d["decision"] == "accept"
                c["reviewer"] = ",".join(d.get("reviewers", [])) or "human"
            else:
                c["accepted"] = bool(c["auto"]) and not c["blocked"]
                c["reviewer"] = "auto"
        chosen = select(cands, ctx.spec.endpoints.max_per_target)
        dropped = {}
        for c in cands:
            if not c["accepted"]:
                why = "blocked" if c["blocked"] else ("rejected_by_reviewer" if c["reviewer"] != "auto" else "below_thresholds")
                dropped[why] = dropped.get(why, 0) + 1
        if not chosen:
            dropped["target_without_endpoint"] = 1
        return {"candidates": cands, "selected": chosen, "render_key": self.render_key(ctx, unit),
                "summary": {"kept": len(chosen), "frames": len(cands), "dropped": dropped}}
