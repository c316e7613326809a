"""Phases 3-4 of trajectory generation: rendering and recovery perturbation.

From every valid initial view to every selected endpoint, a kinematic flight at 10 Hz keeps the
camera on the target (``pipeline.trajectory``). Each 10 Hz segment is checked as the capsule the
UAV's sphere sweeps; a trajectory that touches scene geometry, or comes nearer to it than the
spec's margin (``trajectory.clearance_m``), is re-tried along the other path variants of
``pipeline.variants.VARIANTS`` (arcing higher, the other way round), each with the spec's
altitude profile (``trajectory.altitude``) and look-ahead (``trajectory.look_ahead_deg``), then
discarded and counted. A deterministic share (``perturbation.share``, 30%) of a target's
episodes, picked by hashing their ids, get a mid-flight jolt and recover. States ``s_t``, commands
``u_t`` and model actions ``a~_t`` (with ``sigma_stop``, see ``pipeline.trajectory``) are
recorded per frame, and every frame is rendered into the unit's episode MCAP.
"""
from __future__ import annotations

import hashlib
import time

import numpy as np

from ..files import sha256_file
from ..geometry import Pose
from ..run_folder import ENDPOINTS, INITIAL_VIEWS, TRAJECTORIES, VISIBILITY
from ..shards import Episode, ShardWriter
from ..spec import derive_seed
from ..stage import WORLD_CODE, Stage
from ..trajectory import fly_through, perturb_flight, plan_flight
from ..variants import variants
from ..views import pose_from_list
from ..wind import gusts_for
from ..world import WORLD_READS, scene_weather, sensor_draw, shot

PERTURB_TRIES = 3
SENSOR_DRAWS = 3      # camera draws tried before an episode whose terminal evidence they destroy is dropped


def trajectory_hash(*arrays) -> str:
    """What a reviewer of an episode judged: its states, commands and actions."""
    h = hashlib.sha256()
    for a in arrays:
        h.update(np.ascontiguousarray(a, dtype=np.float64).tobytes())
    return h.hexdigest()[:16]


def perturbed_ids(episode_ids: list[str], share: float, seed: int, unit_id: str) -> set[str]:
    """Stratified per target: floor or ceil of ``share * n``, the ids with the lowest hashes."""
    if not episode_ids:
        return set()
    phase = derive_seed(seed, "perturb-phase", unit_id) / 2 ** 63
    n = int(np.floor(share * len(episode_ids) + phase))
    ranked = sorted(episode_ids, key=lambda e: derive_seed(seed, "perturb-rank", e))
    return set(ranked[:n])


def keeps_clear(world, points: np.ndarray, spec) -> bool:
    """Whether the sphere swept along ``points`` touches nothing, keeping ``trajectory.clearance_m``
    beyond the UAV's radius until the last ``clearance_taper_m`` before the final point, over which
    the margin shrinks linearly to none."""
    t = spec.trajectory
    if t.clearance_m <= 0:
        return world.first_collision(points) is None
    # one query a segment: a sphere that misses with the margin misses without it
    to_end = np.linalg.norm(points - points[-1], axis=1)
    margin = t.clearance_m * np.minimum(1.0, np.minimum(to_end[:-1], to_end[1:]) / t.clearance_taper_m)
    return not any(world.segment_collides(a, b, spec.uav.radius_m + m)
                   for a, b, m in zip(points[:-1], points[1:], margin))


def in_wind(spec, episode_id: str):
    """What the spec's wind makes of a planned flight of episode ``episode_id``
    (``trajectory.fly_through`` with the episode's gusts, the same for every variant tried), or
    None in still air."""
    if not spec.uav.wind.enabled:
        return None
    seed = derive_seed(spec.seed, "wind", episode_id)
    return lambda f: fly_through(f, gusts_for(spec.uav.wind, seed, spec.output.fps))


def fly(world, start: Pose, end: Pose, centre, spec, yaw_offset_deg: float, tried=None, wind=None):
    """The flight of the first path variant that keeps clear of everything (``keeps_clear``), or
    None (discarded); the variants are ``tried`` in order, by default the spec's. With ``wind``
    (``in_wind``) the flight is the one flown, and that is what must keep clear."""
    t = spec.trajectory
    for variant in tried or variants(t.altitude, t.first, t.look_ahead_deg):
        f = plan_flight(start, end, centre, spec.uav, spec.output.fps, variant=variant,
                        yaw_offset=np.radians(yaw_offset_deg))
        if wind is not None:
            f = wind(f)
        if keeps_clear(world, f.positions, spec):
            return f
    return None


def perturb(world, flight, end: Pose, centre, spec, episode_id: str, wind=None):
    """The flight jolted mid-way and recovered, seeded by the episode; None when every try
    collides (the episode is then kept unperturbed)."""
    rng = np.random.default_rng(derive_seed(spec.seed, "perturb", episode_id))
    for _ in range(PERTURB_TRIES):
        p = perturb_flight(flight, end, centre, spec.uav, spec.perturbation, rng, spec.output.fps)
        if wind is not None:
            p = wind(p)
        if keeps_clear(world, p.positions, spec):
            return p
    return None


def camera_frames(world, poses, camera, spec, episode_id: str, attempt: int = 0):
    """Episode ``episode_id``'s frames at ``poses`` through its ``attempt``-th camera draw
    (``camera.sensor``; None when off): (the draw, the rendered frames)."""
    draw = sensor_draw(spec, episode_id, attempt)
    return draw, [world.render(p, camera, shot(spec, draw, episode_id, k, poses[k - 1] if k else None))
                  for k, p in enumerate(poses)]


def render_episode(world, flight, camera, spec, episode_id: str, target_id: str, end: dict):
    """The episode's frames through its camera (drawn per episode, ``camera.sensor``), and the
    draw's record; (None, record) when every draw destroys the terminal view's evidence: none of
    the endpoint's legible parts is left legible in the pixels the camera saw."""
    poses = flight.poses
    for attempt in range(SENSOR_DRAWS):
        draw, frames = camera_frames(world, poses, camera, spec, episode_id, attempt)
        last = frames[-1]
        if last.clean is None or not end.get("legible"):
            break
        ev = world.evidence(poses[-1], camera, target_id, frame=last)
        if any(ev.parts[n].legible for n in end["legible"] if n in ev.parts):
            break
    else:
        return None, {"draws": SENSOR_DRAWS}
    return [f.rgb for f in frames], ({} if draw is None else {"sensor": dict(draw.record(), attempt=attempt)})


class Trajectories(Stage):
    name = TRAJECTORIES
    title = "trajectories"
    reads = WORLD_READS + ("camera", "uav", "trajectory", "perturbation", "output.fps")
    code = WORLD_CODE + ("pipeline.trajectory", "pipeline.shards", "pipeline.wind")
    inputs = (INITIAL_VIEWS, VISIBILITY, ENDPOINTS)

    def fingerprint(self, stage, rec):
        # only which views survived the visibility filter matters here, not who judged them
        if stage == VISIBILITY:
            return repr(sorted(v["id"] for v in rec["views"] if v["kept"]))
        if stage == ENDPOINTS:
            return repr([(rec["candidates"][i]["id"], rec["candidates"][i]["pose"]) for i in rec["selected"]])
        return rec["key"]

    def run_unit(self, ctx, unit, inputs):
        spec = ctx.spec
        fps = spec.output.fps
        target = ctx.target(unit)
        starts = {v["id"]: v for v in inputs[INITIAL_VIEWS]["views"]}
        kept = [v for v in inputs[VISIBILITY]["views"] if v["kept"]]
        cands = inputs[ENDPOINTS]["candidates"]
        ends = [cands[i] for i in inputs[ENDPOINTS]["selected"]]
        plans = [(starts[v["id"]], e, f"{v['id']}/e{e['index']:02d}") for v in kept for e in ends]
        chosen = perturbed_ids([p[2] for p in plans], spec.perturbation.share, spec.seed, unit.id)
        world = ctx.world(unit.plan) if plans else None
        camera = ctx.camera()
        dropped, episodes, flights = {}, [], []
        for start, end, eid in plans:
            s, e = pose_from_list(start["pose"]), pose_from_list(end["pose"])
            wind = in_wind(spec, eid)
            flight = fly(world, s, e, target.centre, spec, start["yaw_offset_deg"], wind=wind)
            if flight is None:
                _count(dropped, "collision")
                continue
            if eid in chosen:
                p = perturb(world, flight, e, target.centre, spec, eid, wind=wind)
                if p is None:
                    _count(dropped, "perturbation_collides_kept_unperturbed")
                else:
                    flight = p
            flights.append((start, end, eid, flight))
        conditions = self.conditions(ctx, unit)
        render_s, frames = 0.0, 0
        rel = ctx.folder.unit_file(self.name, unit.id, suffix=".mcap")
        path = ctx.folder.path(self.name, rel)
        with ShardWriter(path, camera, fps) as w:
            for start, end, eid, flight in flights:
                t0 = time.perf_counter()
                images, drawn = render_episode(world, flight, camera, spec, eid, target.id, end)
                render_s += time.perf_counter() - t0
                if images is None:
                    _count(dropped, "perturbation_destroys_evidence")
                    continue
                meta = {"id": eid, "scene": unit.plan.id, "environment": unit.plan.environment,
                        "target": unit.id, "target_category": target.category, "start": start["id"],
                        "yaw_offset_deg": start["yaw_offset_deg"], "endpoint": end["id"],
                        "perturbed": flight.perturbed_at >= 0, "perturbed_at": flight.perturbed_at,
                        "variant": flight.variant.name, "path_length_m": round(flight.path_length(), 6),
                        **conditions, **drawn, **self.wind_record(spec, eid, fps)}
                states = np.array([p.state() for p in flight.poses])
                w.write_episode(Episode(meta=meta, frames=images, states=states,
                                        commands=flight.commands, actions=flight.actions))
                episodes.append(dict(meta, frames=len(images),
                                     trajectory_sha256=trajectory_hash(states, flight.commands, flight.actions)))
                frames += len(images)
        return {"episodes": episodes, "mcap": rel, "sha256": sha256_file(path),
                "timing": {"render_s": render_s},
                "summary": {"kept": len(episodes), "frames": frames, "dropped": dropped,
                            "perturbed": sum(e["perturbed"] for e in episodes)}}

    @staticmethod
    def conditions(ctx, unit) -> dict:
        """The scene's drawn weather, for the episodes' metadata (nothing when the spec keeps the
        scene's own)."""
        weather = scene_weather(unit.plan, ctx.spec)
        return {} if weather is None else {"weather": weather.record()}

    @staticmethod
    def wind_record(spec, episode_id: str, fps: float) -> dict:
        gusts = gusts_for(spec.uav.wind, derive_seed(spec.seed, "wind", episode_id), fps)
        return {} if gusts is None else {"wind": gusts.record()}


def _count(d: dict, k: str) -> None:
    d[k] = d.get(k, 0) + 1
