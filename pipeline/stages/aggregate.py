"""On-policy data aggregation: the planner's corrections from the states a policy visited (DAgger).

A policy flown closed loop drifts into states the recorded flights never visit; imitation of the
recorded flights alone never says what to do there. The spec's ``aggregate.states`` files
(``fgeqa eval --record-states``) hold the poses each flight actually flew. For a target, this
stage takes states from its flights (``AggregateSpec``): one every ``every_s`` seconds, and the
last free pose of a flight that collided, leaving out those the recorded flights already cover.
From each, stage 4's planner (``trajectories.fly``: the same path variants, margin and UAV
limits) flies to the episode's endpoint; where no variant keeps clear, the state backs off along
the flown path until one does; a correction keeps the planner's first ``horizon_s`` seconds. Each
correction becomes an episode: its first frame is the flight's
own start (the initial view the policy saw), then the correction, labelled from frame 1
(``label_from``); its QA are those kept for the episode the policy was flying. The episode's meta
says ``source: aggregated``, the round (the states file's place in the list) and the policy.
"""
from __future__ import annotations

import json
import math
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from ..files import sha256_file
from ..geometry import Pose, encode_action, wrap_angle
from ..run_folder import AGGREGATE, ENDPOINTS, QA, TRAJECTORIES
from ..shards import Episode, ShardReader, ShardWriter
from ..stage import WORLD_CODE, Stage
from ..views import pose_from_list
from ..visited import read_visited
from ..world import WORLD_READS
from .trajectories import fly, trajectory_hash

SOURCE = "aggregated"


def unit_flights(spec, unit_id: str) -> list[tuple[int, int, object]]:
    """(round, index in its file, flight) of every recorded flight about target ``unit_id``."""
    out = []
    for r, f in enumerate(spec.aggregate.states, start=1):
        for i, v in enumerate(read_visited(Path(spec.base_dir) / f)):
            if v.target == unit_id:
                out.append((r, i, v))
    return out


def candidate_states(flight, recorded: np.ndarray, end: np.ndarray, spec) -> list[tuple[tuple, int]]:
    """(priority, step) of the states of ``flight`` worth a correction: the last free pose of a
    collided flight first, then one every ``every_s`` seconds, farthest from ``recorded`` (the
    positions of the target's recorded flights) first; those within ``min_offset_m`` of them or of
    the endpoint ``end`` are left out."""
    a = spec.aggregate
    pos = flight.poses[:, :3]
    stride = max(1, int(round(a.every_s * spec.output.fps)))
    steps = list(range(0, len(pos) - 1, stride))
    out = []
    if flight.collided:
        out.append(((0, 0.0), len(pos) - 1))
    for k in steps:
        off = float(np.min(np.linalg.norm(recorded - pos[k], axis=1))) if len(recorded) else math.inf
        if off < a.min_offset_m or np.linalg.norm(pos[k] - end) < a.min_offset_m:
            continue
        out.append(((1, -off), k))
    return out


def correction(world, flight, k: int, end: Pose, target, spec):
    """The planner's flight from step ``k`` of ``flight`` to ``end``, backing off along the flown
    path (up to ``backoff_s``) while no route keeps clear: (the step it starts from, the flight),
    or None."""
    back = int(round(spec.aggregate.backoff_s * spec.output.fps))
    centre = np.asarray(target.centre, float)
    for j in range(k, max(-1, k - back - 1), -1):
        s = Pose(*(float(v) for v in flight.poses[j]))
        look = math.atan2(centre[1] - s.y, centre[0] - s.x)
        planned = fly(world, s, end, centre, spec, math.degrees(wrap_angle(s.yaw - look)))
        if planned is not None:
            return j, _first(planned, spec)
    return None


def _first(flight, spec):
    """The planned flight's first ``horizon_s`` seconds (its labels beyond are masked in training
    like an episode's end)."""
    n = int(round(spec.aggregate.horizon_s * spec.output.fps)) + 1
    if spec.aggregate.horizon_s <= 0 or n >= len(flight.poses):
        return flight
    return replace(flight, poses=flight.poses[:n], commands=flight.commands[:n], actions=flight.actions[:n])


def _recorded_positions(ctx, rec4: dict) -> np.ndarray:
    if not rec4.get("episodes"):
        return np.zeros((0, 3))
    with ShardReader(ctx.folder.path(TRAJECTORIES, rec4["mcap"])) as r:
        return np.concatenate([np.asarray(r.episode(e["id"], images=False).states)[:, :3] for e in rec4["episodes"]])


def _count(d: dict, k: str, n: int = 1) -> None:
    d[k] = d.get(k, 0) + n


class Aggregate(Stage):
    name = AGGREGATE
    title = "expert corrections"
    reads = WORLD_READS + ("camera", "uav", "trajectory", "output.fps", "aggregate")
    code = WORLD_CODE + ("pipeline.trajectory", "pipeline.shards", "pipeline.visited", "pipeline.stages.trajectories")
    inputs = (ENDPOINTS, TRAJECTORIES, QA)

    def extra_key(self, ctx, unit):
        # what the unit's flights were: a states file re-recorded by a changed policy reruns it
        return json.dumps([[r, i, f.digest()] for r, i, f in unit_flights(ctx.spec, unit.id)])

    def run_unit(self, ctx, unit, inputs):
        rec4, qa = inputs[TRAJECTORIES], inputs[QA]["qa"]
        base = {e["id"]: e for e in rec4["episodes"]}
        cands = {c["id"]: c for c in inputs[ENDPOINTS]["candidates"]}
        dropped: dict[str, int] = {}
        chosen = self._choose(ctx, unit, base, qa, cands, dropped)
        if not chosen:
            return {"episodes": [], "qa": {}, "mcap": None,
                    "summary": {"kept": 0, "frames": 0, "dropped": dropped, "rounds": {}}}
        return self._render(ctx, unit, base, qa, chosen, dropped)

    def _choose(self, ctx, unit, base: dict, qa: dict, cands: dict, dropped: dict) -> list:
        """(round, file index, flight, step flown from, planned flight) of each correction, a
        round at a time within its frame budget, in a deterministic order."""
        spec = ctx.spec
        flights = unit_flights(spec, unit.id)
        if not flights:
            return []
        world, target = ctx.world(unit.plan), ctx.target(unit)
        recorded = _recorded_positions(ctx, ctx.record(TRAJECTORIES, unit.id))
        budget = spec.aggregate.max_frames_share * sum(e["frames"] for e in base.values())
        chosen = []
        for r in sorted({r for r, _, _ in flights}):
            ranked = []
            for r_, i, f in flights:
                if r_ != r:
                    continue
                if f.episode not in base or not qa.get(f.episode):
                    _count(dropped, "episode_not_published")
                    continue
                end = pose_from_list(cands[base[f.episode]["endpoint"]]["pose"])
                ranked += [(prio, i, k, f, end) for prio, k in candidate_states(f, recorded, end.position, spec)]
            ranked.sort(key=lambda c: (c[0], c[1], c[2]))
            used, seen = 0, set()
            for _prio, i, k, f, end in ranked:
                at = tuple(np.round(f.poses[k], 2))
                if (f.episode, at) in seen:        # the same state flown again (another seed)
                    _count(dropped, "duplicate_state")
                    continue
                seen.add((f.episode, at))
                planned = correction(world, f, k, end, target, spec)
                if planned is None:
                    _count(dropped, "no_clear_route")
                    continue
                j, flight = planned
                frames = len(flight.poses) + (1 if j > 0 else 0)
                if used + frames > budget:
                    _count(dropped, "over_frame_budget")
                    continue
                used += frames
                chosen.append((r, i, f, j, flight))
        return chosen

    def _render(self, ctx, unit, base: dict, qa: dict, chosen: list, dropped: dict) -> dict:
        spec, camera = ctx.spec, ctx.camera()
        world, target = ctx.world(unit.plan), ctx.target(unit)
        rel = ctx.folder.unit_file(self.name, unit.id, suffix=".mcap")
        path = ctx.folder.path(self.name, rel)
        episodes, out_qa, rounds, frames, render_s = [], {}, {}, 0, 0.0
        with ShardWriter(path, camera, spec.output.fps) as w:
            for r, i, f, j, flight in chosen:
                b = base[f.episode]
                prefix = [Pose(*(float(v) for v in f.poses[0]))] if j > 0 else []
                poses = prefix + list(flight.poses)
                t0 = time.perf_counter()
                images = [world.render(p, camera).rgb for p in poses]
                render_s += time.perf_counter() - t0
                commands = np.concatenate([np.zeros((len(prefix), 5)), flight.commands])
                actions = np.concatenate([np.array([encode_action(np.zeros(5), 0.0)] * len(prefix)).reshape(-1, 7),
                                          flight.actions])
                eid = f"{f.episode}/r{r}-f{i:05d}-k{j:03d}"
                meta = {"id": eid, "scene": unit.plan.id, "environment": unit.plan.environment,
                        "target": unit.id, "target_category": target.category, "start": b["start"],
                        "yaw_offset_deg": b["yaw_offset_deg"], "endpoint": b["endpoint"],
                        "perturbed": False, "perturbed_at": -1, "variant": flight.variant.name,
                        "path_length_m": round(flight.path_length(), 6),
                        "source": SOURCE, "round": r, "policy": f.policy, "base_episode": f.episode,
                        "flight_seed": f.seed, "flight_start": f.start, "flight_end": f.end,
                        "visited_step": j, "label_from": len(prefix)}
                states = np.array([p.state() for p in poses])
                w.write_episode(Episode(meta=meta, frames=images, states=states, commands=commands, actions=actions))
                episodes.append(dict(meta, frames=len(images),
                                     trajectory_sha256=trajectory_hash(states, commands, actions)))
                out_qa[eid] = qa[f.episode]
                _count(rounds, str(r))
                frames += len(images)
        return {"episodes": episodes, "qa": out_qa, "mcap": rel, "sha256": sha256_file(path),
                "timing": {"render_s": render_s},
                "summary": {"kept": len(episodes), "frames": frames, "dropped": dropped, "rounds": rounds}}
