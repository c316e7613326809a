"""Phase 1: sub-optimal initial views.

A start location stands where a macroscopic search would hand over: some distance from the
target, at altitude, in free air with open sky above it. The base yaw is the line of sight from the start to the target;
offsets of 0, +-15 and +-30 degrees give five poses per start, the gimbal pitched toward the
target. Every pose is rendered and its evidence (what it shows of the target) recorded.
"""
from __future__ import annotations

import math

import numpy as np

from ..geometry import Pose, wrap_angle
from ..run_folder import INITIAL_VIEWS
from ..spec import derive_seed
from ..stage import WORLD_CODE, Stage
from ..views import save_view, view_record
from ..world import WORLD_READS, sensor_draw, shot


OPEN_SKY_M = 25.0


def start_positions(world, target, spec, rng) -> list[np.ndarray]:
    """``per_target`` free positions, one per sector of bearings around the target."""
    s = spec.starts
    need = spec.uav.radius_m + s.min_clearance_m
    cx, cy, cz = target.centre
    base = rng.uniform(0, 2 * math.pi)
    starts = []
    for k in range(s.per_target):
        lo = base + 2 * math.pi * k / s.per_target
        for _ in range(s.attempts):
            a = lo + rng.uniform(0, 2 * math.pi / s.per_target)
            d = rng.uniform(*s.distance_m)
            p = np.array([cx + d * math.cos(a), cy + d * math.sin(a), rng.uniform(*s.altitude_m)])
            if max(abs(p[0]), abs(p[1])) > world.scene.extent - need:
                continue
            # open sky above: a flight can always climb out before crossing to the target
            if world.clearance(p) >= need and not world.segment_collides(p, p + [0.0, 0.0, OPEN_SKY_M]) \
                    and (not s.line_of_sight or sees(world, p, target)):
                starts.append(p)
                break
    return starts


SIGHT_RAY_M = 0.05     # the radius of a sight line: thinner than any occluder the scenes have


def sees(world, p, target) -> bool:
    """Whether a straight sight line from ``p`` reaches the target: to its centre or to the top of
    its extent, ending where its bounding sphere begins. A start without one shows nothing of the
    target, whichever way it looks, and the visibility filter drops all of its views."""
    centre = np.asarray(target.centre, float)
    for q in (centre, centre + [0.0, 0.0, 0.45 * float(target.size[2])]):
        d = float(np.linalg.norm(q - p))
        if d <= target.radius or not world.segment_collides(p, p + (q - p) * (1 - target.radius / d), SIGHT_RAY_M):
            return True
    return False


def start_rng(spec, unit_id: str) -> np.random.Generator:
    return np.random.default_rng(derive_seed(spec.seed, "starts", unit_id))


def view_poses(p: np.ndarray, target, spec) -> list[tuple[float, Pose]]:
    """The poses at one start: the line of sight turned by each yaw offset, the gimbal pitched
    toward the target within its range."""
    lo, hi = (math.radians(v) for v in spec.uav.gimbal_range_deg)
    los = Pose.looking_at(p, target.centre)
    return [(off, Pose(los.x, los.y, los.z, wrap_angle(los.yaw + math.radians(off)), min(max(los.pitch, lo), hi)))
            for off in spec.starts.yaw_offsets_deg]


class InitialViews(Stage):
    name = INITIAL_VIEWS
    title = "initial views"
    reads = WORLD_READS + ("starts", "camera", "uav.gimbal_range_deg")
    code = WORLD_CODE

    def run_unit(self, ctx, unit, inputs):
        spec = ctx.spec
        world = ctx.world(unit.plan)
        target = ctx.target(unit)
        camera = ctx.camera()
        starts = start_positions(world, target, spec, start_rng(spec, unit.id))
        views = []
        for i, p in enumerate(starts):
            for off, pose in view_poses(p, target, spec):
                vid = f"{unit.id}/s{i}/yaw{off:+03.0f}"
                frame = world.render(pose, camera, shot(spec, sensor_draw(spec, vid), vid, 0))
                ev = world.evidence(pose, camera, target.id, frame=frame)
                image = ctx.folder.unit_file(self.name, unit.id, f"s{i}_yaw{off:+03.0f}.jpg")
                save_view(ctx.folder.path(self.name, image), frame.rgb)
                views.append(view_record(vid, pose, ev, image, start=i, yaw_offset_deg=float(off)))
        missing = spec.starts.per_target - len(starts)
        return {"views": views,
                "summary": {"kept": len(views), "frames": len(views),
                            "dropped": {"no_free_start": missing} if missing else {}}}
