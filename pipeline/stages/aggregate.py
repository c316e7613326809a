"""On-policy data aggregation: the planner's corrections from the states a policy visited (DAgger).

A policy flown closed loop drifts into states the recorded flights never visit; imitation of the
recorded flights alone never says what to do there. The spec's ``aggregate.states`` files
(``fgeqa eval --record-states``) hold the poses each flight actually flew. For a target, this
stage takes states from its flights (``AggregateSpec``): one every ``every_s`` seconds, more
over a flight's last ``final_s`` seconds (where it stopped, or should have), and the last free
pose of a flight that collided, leaving out those the recorded flights already cover. From each,
stage 4's planner (``trajectories.fly``: the same path variants, margin and UAV limits) flies to
the episode's endpoint; where no variant keeps clear, the state backs off along the flown path
until one does. A correction of a flight's last seconds flies on to the endpoint and its stop;
the others keep the planner's first ``horizon_s`` seconds. Each
correction becomes an episode: its first frame is the flight's
own start (the initial view the policy saw), then the correction, labelled from frame 1
(``label_from``); its QA are those kept for the episode the policy was flying. The episode's meta
says ``source: aggregated``, the round (the states file's place in the list) and the policy.
"""
from __future__ import annotations

import hashlib
import json
import math
import time
from dataclasses import fields, replace
from pathlib import Path

import numpy as np

from ..files import sha256_file
from ..geometry import Pose, command_between, encode_action, wrap_angle
from ..run_folder import AGGREGATE, ENDPOINTS, QA, TRAJECTORIES
from ..shards import Episode, ShardReader, ShardWriter
from ..spec import AggregateSpec
from ..stage import CODE_VERSION, WORLD_CODE, Stage, source_digest
from ..views import pose_from_list
from ..visited import read_visited
from ..world import WORLD_READS
from .trajectories import Trajectories, camera_frames, fly, in_wind, trajectory_hash

SOURCE = "aggregated"


def unit_flights(spec, unit_id: str) -> list[tuple[int, int, object]]:
    """(round, index in its file, flight) of every recorded flight about target ``unit_id``."""
    out = []
    for r, f in enumerate(spec.aggregate.states, start=1):
        for i, v in enumerate(read_visited(Path(spec.base_dir) / f)):
            if v.target == unit_id:
                out.append((r, i, v))
    return out


def candidate_states(flight, recorded: np.ndarray, end: np.ndarray, spec) -> list[tuple[tuple, int, bool]]:
    """(priority, step, to the stop) of the states of ``flight`` worth a correction: the last free
    pose of a collided flight first, then one every ``final_every_s`` over its last ``final_s``
    seconds, then one every ``every_s`` seconds; within a class the farthest from ``recorded``
    (the positions of the target's recorded flights) first; those within ``min_offset_m`` of them
    or of the endpoint ``end`` are left out. The first two classes are corrected to the stop."""
    a = spec.aggregate
    pos = flight.poses[:, :3]
    last = len(pos) - 1
    final = set(a.final_steps(last, spec.output.fps))
    steps = sorted(final | set(range(0, last, max(1, int(round(a.every_s * spec.output.fps))))))
    out = []
    if flight.collided:
        out.append(((0, 0.0), last, True))
    for k in steps:
        if flight.collided and k == last:
            continue
        off = float(np.min(np.linalg.norm(recorded - pos[k], axis=1))) if len(recorded) else math.inf
        if off < a.min_offset_m or np.linalg.norm(pos[k] - end) < a.min_offset_m:
            continue
        out.append(((1 if k in final else 2, -off), k, k in final))
    return out


def correction(world, flight, k: int, end: Pose, target, spec, wind=None, to_stop: bool = False):
    """The planner's flight from step ``k`` of ``flight`` to ``end`` (to its stop, or its first
    ``horizon_s`` seconds), backing off along the flown path (up to ``backoff_s``) while no route
    keeps clear; with ``retrace``, the correction still starts at ``k`` and flies the path back to
    where the route starts. (the step it starts from, the flight, the steps retraced), or None."""
    a = spec.aggregate
    back = int(round(a.backoff_s * spec.output.fps))
    centre = np.asarray(target.centre, float)
    for j in range(k, max(-1, k - back - 1), -1):
        s = pose_from_list(flight.poses[j])
        look = math.atan2(centre[1] - s.y, centre[0] - s.x)
        planned = fly(world, s, end, centre, spec, math.degrees(wrap_angle(s.yaw - look)), wind=wind)
        if planned is None:
            continue
        start = j
        if a.retrace and j < k:
            planned, start = _retraced(flight, k, j, planned), k
        return start, (planned if to_stop else _first(planned, spec)), start - j
    return None


def _retraced(visited, k: int, j: int, planned):
    """``planned`` (from step ``j``) after the flown path retraced from step ``k`` back to ``j``:
    the way the policy came, which it flew clear, is the way out of a state too near something
    for any route from it to keep clear."""
    back = [pose_from_list(visited.poses[t]) for t in range(k, j, -1)]
    cmds = np.array([command_between(p, q) for p, q in zip(back, back[1:] + [planned.poses[0]])])
    acts = np.array([encode_action(u, 0.0) for u in cmds])
    return replace(planned, poses=back + list(planned.poses), commands=np.concatenate([cmds, planned.commands]),
                   actions=np.concatenate([acts, planned.actions]), perturbed_at=-1)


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
    # a round's corrections read the same but the list of states files, which grows by one a round
    # (each round's own files are in its key by content)
    round_reads = tuple(r for r in reads if r != "aggregate") + tuple(
        f"aggregate.{f.name}" for f in fields(AggregateSpec) if f.name != "states")
    code = WORLD_CODE + ("pipeline.trajectory", "pipeline.shards", "pipeline.wind", "pipeline.visited",
            "pipeline.stages.trajectories")
    inputs = (ENDPOINTS, TRAJECTORIES, QA)
    reuses_record = True        # a round whose flights did not change keeps its corrections

    def extra_key(self, ctx, unit):
        # what the unit's flights were: a states file re-recorded by a changed policy reruns it
        return json.dumps([[r, i, f.digest()] for r, i, f in unit_flights(ctx.spec, unit.id)])

    def round_keys(self, ctx, unit, flights: list) -> dict[str, str]:
        """Per round, what its corrections depend on: the stage's key but for the other rounds'
        flights. A round keeps its previous corrections exactly when its key is unchanged."""
        ins = [self.fingerprint(s, ctx.record(s, unit.id)) for s in self.inputs]
        base = json.dumps([CODE_VERSION, source_digest(self.code + (type(self).__module__,)), self.name,
                           ctx.spec.part_hash(*self.round_reads), ins, unit.plan.seed, unit.id])
        out = {}
        for r in sorted({r for r, _, _ in flights}):
            digest = [[i, f.digest()] for r_, i, f in flights if r_ == r]
            out[str(r)] = hashlib.sha256(json.dumps([base, r, digest]).encode()).hexdigest()
        return out

    def run_unit(self, ctx, unit, inputs):
        rec4, qa = inputs[TRAJECTORIES], inputs[QA]["qa"]
        base = {e["id"]: e for e in rec4["episodes"]}
        cands = {c["id"]: c for c in inputs[ENDPOINTS]["candidates"]}
        flights = unit_flights(ctx.spec, unit.id)
        keys = self.round_keys(ctx, unit, flights)
        prev = ctx.record(self.name, unit.id) or {}
        kept = {r for r, k in keys.items() if prev.get("round_keys", {}).get(r) == k and prev.get("mcap")}
        rounds: dict[str, dict] = {r: prev["rounds"][r] for r in kept}
        fresh = [(r, i, f) for r, i, f in flights if str(r) not in kept]
        chosen = self._choose(ctx, unit, base, qa, cands, fresh, rounds)
        old = self._previous_episodes(ctx, prev, kept)
        if not chosen and not old:
            return {"episodes": [], "qa": {}, "mcap": None, "round_keys": keys, "rounds": rounds,
                    "summary": self._summary(rounds)}
        out = self._write(ctx, unit, base, qa, chosen, old, rounds)
        return dict(out, round_keys=keys, rounds=rounds, summary=self._summary(rounds))

    @staticmethod
    def _summary(rounds: dict) -> dict:
        dropped: dict[str, int] = {}
        for r in rounds.values():
            for k, n in r["dropped"].items():
                _count(dropped, k, n)
        return {"kept": sum(r["kept"] for r in rounds.values()), "frames": sum(r["frames"] for r in rounds.values()),
                "dropped": dropped, "round_frames": {k: r["frames"] for k, r in sorted(rounds.items())}}

    def _previous_episodes(self, ctx, prev: dict, kept: set) -> list:
        """The previous record's corrections of the rounds it keeps, as written (no render)."""
        if not kept:
            return []
        ids = [(e, str(e["round"])) for e in prev["episodes"] if str(e["round"]) in kept]
        with ShardReader(ctx.folder.path(self.name, prev["mcap"])) as rd:
            return [(e, rd.episode(e["id"]), prev["qa"][e["id"]]) for e, _ in ids]

    def _choose(self, ctx, unit, base: dict, qa: dict, cands: dict, flights: list, rounds: dict) -> list:
        """(round, file index, flight, step flown from, planned flight) of each correction, a
        round at a time within its frame budget, in a deterministic order; each round's counts
        into ``rounds``."""
        spec = ctx.spec
        if not flights:
            return []
        world, target = ctx.world(unit.plan), ctx.target(unit)
        recorded = _recorded_positions(ctx, ctx.record(TRAJECTORIES, unit.id))
        budget = spec.aggregate.max_frames_share * sum(e["frames"] for e in base.values())
        chosen = []
        for r in sorted({r for r, _, _ in flights}):
            dropped: dict[str, int] = {}
            ranked = []
            for r_, i, f in flights:
                if r_ != r:
                    continue
                if f.episode not in base or not qa.get(f.episode):
                    _count(dropped, "episode_not_published")
                    continue
                end = pose_from_list(cands[base[f.episode]["endpoint"]]["pose"])
                ranked += [(prio, i, k, f, end, to_stop)
                           for prio, k, to_stop in candidate_states(f, recorded, end.position, spec)]
            ranked.sort(key=lambda c: (c[0], c[1], c[2]))
            used, seen, n = 0, set(), 0
            for _prio, i, k, f, end, to_stop in ranked:
                at = tuple(np.round(f.poses[k], 2))
                if (f.episode, at) in seen:        # the same state flown again (another seed)
                    _count(dropped, "duplicate_state")
                    continue
                seen.add((f.episode, at))
                planned = correction(world, f, k, end, target, spec, in_wind(spec, f.episode), to_stop)
                if planned is None:
                    _count(dropped, "no_clear_route")
                    continue
                j, flight, retraced = planned
                frames = len(flight.poses) + (1 if j > 0 else 0)
                if used + frames > budget:
                    _count(dropped, "over_frame_budget")
                    continue
                used, n = used + frames, n + 1
                chosen.append((r, i, f, j, flight, to_stop, retraced))
            rounds[str(r)] = {"kept": n, "frames": used, "dropped": dropped}
        return chosen

    def _write(self, ctx, unit, base: dict, qa: dict, chosen: list, old: list, rounds: dict) -> dict:
        """The unit's corrections in one MCAP, in round order: kept rounds copied from the
        previous one, the others rendered."""
        spec, camera = ctx.spec, ctx.camera()
        rel = ctx.folder.unit_file(self.name, unit.id, suffix=".mcap")
        path = ctx.folder.path(self.name, rel)
        made = [(int(e["round"]), e["id"], ("old", e, ep, q)) for e, ep, q in old]
        made += [(c[0], "", ("new", c)) for c in chosen]
        made.sort(key=lambda m: m[0])
        episodes, out_qa, render_s = [], {}, 0.0
        with ShardWriter(path, camera, spec.output.fps) as w:
            for _r, _id, item in made:
                if item[0] == "old":
                    _, e, ep, q = item
                    ep.meta = {k: v for k, v in ep.meta.items() if k not in ("frames", "fps", "t0_ns")}
                    w.write_episode(ep)
                    episodes.append(e)
                    out_qa[e["id"]] = q
                    continue
                t0 = time.perf_counter()
                e, ep = self._correction_episode(ctx, unit, base, item[1])
                render_s += time.perf_counter() - t0
                w.write_episode(ep)
                episodes.append(e)
                out_qa[e["id"]] = qa[e["base_episode"]]
        return {"episodes": episodes, "qa": out_qa, "mcap": rel, "sha256": sha256_file(path),
                "timing": {"render_s": render_s}}

    @staticmethod
    def _correction_episode(ctx, unit, base: dict, chosen) -> tuple[dict, Episode]:
        """A correction rendered: the flight's start, then the planner's flight from its state."""
        r, i, f, j, flight, to_stop, retraced = chosen
        camera, world, target = ctx.camera(), ctx.world(unit.plan), ctx.target(unit)
        b = base[f.episode]
        prefix = [pose_from_list(f.poses[0])] if j > 0 else []
        poses = prefix + list(flight.poses)
        eid = f"{f.episode}/r{r}-f{i:05d}-k{j:03d}"
        draw, frames = camera_frames(world, poses, camera, ctx.spec, eid)
        images = [fr.rgb for fr in frames]
        commands = np.concatenate([np.zeros((len(prefix), 5)), flight.commands])
        actions = np.concatenate([np.array([encode_action(np.zeros(5), 0.0)] * len(prefix)).reshape(-1, 7),
                                  flight.actions])
        meta = {"id": eid, "scene": unit.plan.id,
                "environment": unit.plan.environment, "target": unit.id, "target_category": target.category,
                "start": b["start"], "yaw_offset_deg": b["yaw_offset_deg"], "endpoint": b["endpoint"],
                "perturbed": False, "perturbed_at": -1, "variant": flight.variant.name,
                "path_length_m": round(flight.path_length(), 6),
                "source": SOURCE, "round": r, "policy": f.policy, "base_episode": f.episode,
                "flight_seed": f.seed, "flight_start": f.start, "flight_end": f.end,
                "visited_step": j, "to_stop": bool(to_stop), "retraced_steps": retraced, "label_from": len(prefix), **Trajectories.conditions(ctx, unit),
                **({} if draw is None else {"sensor": dict(draw.record(), attempt=0)}),
                **Trajectories.wind_record(ctx.spec, f.episode, ctx.spec.output.fps)}
        states = np.array([p.state() for p in poses])
        ep = Episode(meta=meta, frames=images, states=states, commands=commands, actions=actions)
        return dict(meta, frames=len(images), trajectory_sha256=trajectory_hash(states, commands, actions)), ep
