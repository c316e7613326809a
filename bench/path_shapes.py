"""How forgiving a path shape is: the expert's flights of a run, each replanned with every path
shape and flown again with the kind of error a policy makes, counting what the drifted copies hit.

    python -m bench path_shapes [--run runs/learn] [--split test] [--draws 30]

A policy that imitates the expert does not fly its path exactly: it drifts, more the farther it
has flown. Each drifted copy here carries a position error that grows linearly along the flight
to N(0, 1 m) across and N(0, 0.5 m) up, and a turn about the target's vertical axis that grows to
N(0, 10 deg); its first swept-capsule collision is counted by what it touches (an obstacle by its
kind, the flight's own target, the ground). The same draws fall on every shape, so the shapes
differ only in the path. This is a proxy for the closed loop, which docs/experiments/closed_loop.md measures; it is
cheap (geometry only, nothing rendered), so a shape can be judged before a run is rebuilt with it.

Shapes: ``linear`` (``trajectory.altitude: linear``, the default), ``held`` (``held``), held
with a 0.5 m and a 1 m margin from all geometry (``trajectory.clearance_m``), and ``lift first``
(``trajectory.first: lift6``: the held variants with the path up, across and down onto the
endpoint tried first), without and with the 1 m margin, and held with the 1 m margin and a 25
degree look-ahead (``trajectory.look_ahead_deg``: the camera leads toward the way the UAV goes).
For each shape it also counts how often the way the UAV goes is out of its camera's view: the
share of the recorded 10 Hz steps that move, whose horizontal direction lies outside the
camera's horizontal field of view (a policy cannot see what it flies into there).
"""
from __future__ import annotations

import argparse
import math
import sys
from collections import Counter
from dataclasses import replace
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
DRAWS = 30
ACROSS_M, UP_M, TURN_DEG = 1.0, 0.5, 10.0


def shapes() -> dict:
    """name -> (the variants tried in order, ``trajectory.clearance_m``)."""
    from pipeline.trajectory import variants
    held, lift = variants("held"), variants("held", first="lift6")
    return {"linear": (variants("linear"), 0.0), "held": (held, 0.0), "held, 0.5 m margin": (held, 0.5),
            "held, 1 m margin": (held, 1.0), "lift first": (lift, 0.0), "lift first, 1 m margin": (lift, 1.0),
            "held, 1 m margin, 25 deg look-ahead": (variants("held", look_ahead_deg=25.0), 1.0)}


def blind_steps(flight, half_fov: float) -> tuple[int, int]:
    """(steps that move more than 5 cm across the ground, those of them whose direction lies
    outside the camera's horizontal half field of view ``half_fov``, radians)."""
    from pipeline.geometry import wrap_angle
    p = flight.positions
    way = np.diff(p[:, :2], axis=0)
    moving = np.hypot(way[:, 0], way[:, 1]) > 0.05
    yaw = np.array([q.yaw for q in flight.poses[:-1]])
    off = np.abs(wrap_angle(np.arctan2(way[:, 1], way[:, 0]) - yaw))
    return int(moving.sum()), int((moving & (off > half_fov)).sum())


def drifted(points: np.ndarray, centre: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """``points`` (N, 3) with one draw of the growing error."""
    s = np.linspace(0.0, 1.0, len(points))
    turn = rng.normal(0.0, math.radians(TURN_DEG)) * s
    rel = points[:, :2] - centre[:2]
    c, sn = np.cos(turn), np.sin(turn)
    xy = np.stack([c * rel[:, 0] - sn * rel[:, 1], sn * rel[:, 0] + c * rel[:, 1]], 1) + centre[:2]
    return np.concatenate([xy, points[:, 2:3]], 1) + s[:, None] * rng.normal(0.0, [ACROSS_M, ACROSS_M, UP_M])


def measure(run: Path, split: str = "test", draws: int = DRAWS) -> dict:
    from pipeline.geometry import Pose
    from pipeline.manifest import load_manifest
    from pipeline.shards import ShardReader
    from pipeline.spec import spec_from_manifest
    from pipeline.stages.trajectories import fly
    from pipeline.world import build_scene, open_world
    m = load_manifest(run / "manifest.json")
    spec = spec_from_manifest(m)
    plans = {p.id: p for p in spec.scene_plans()}
    eps = [e for e in m["episodes"] if e["split"] == split and not e["perturbed"]]
    shape_variants = shapes()
    hits = {k: Counter() for k in shape_variants}
    cam = spec.camera.camera()
    half_fov = math.atan(0.5 * cam.width / cam.focal_px)
    frames = {k: [] for k in shape_variants}
    states_of = {}
    for shard in sorted({e["shard"] for e in eps}):
        with ShardReader(run / shard) as r:
            states_of.update({e["id"]: np.asarray(r.episode(e["id"], images=False).states)
                              for e in eps if e["shard"] == shard})
    for e in eps:
        states = states_of[e["id"]]
        scene = build_scene(plans[e["scene"]], spec)
        target = next(t for t in scene.targets if t.id == e["target"])
        kinds = {b.id: b.kind for b in scene.bodies}
        centre = np.asarray(target.centre, dtype=np.float64)
        start, end = Pose.from_state(states[0]), Pose.from_state(states[-1])
        with open_world(scene, spec) as world:
            for name, (vs, clearance) in shape_variants.items():
                flown = replace(spec, trajectory=replace(spec.trajectory, clearance_m=clearance))
                flight = fly(world, start, end, centre, flown, 0.0, tried=vs)
                if flight is None:
                    hits[name]["no free path"] += 1
                    continue
                frames[name].append(len(flight.poses))
                moving, blind = blind_steps(flight, half_fov)
                hits[name]["moving steps"] += moving
                hits[name]["blind steps"] += blind
                for k in range(draws):
                    q = drifted(flight.positions, centre, np.random.default_rng(k))
                    i = world.first_collision(q)
                    hits[name]["flights"] += 1
                    if i is not None:
                        body = world.segment_hit(q[i], q[i + 1])
                        hits[name]["target" if body == target.body_id else kinds.get(body, "ground")] += 1
    return {"run": str(run), "split": split, "episodes": len(eps), "draws": draws,
            "shapes": {k: {"frames": float(np.mean(frames[k])) if frames[k] else 0.0, **hits[k]} for k in hits}}


def table(res: dict) -> str:
    lines = ["| path shape | frames a flight | the way ahead out of view | drifted copies | hit an obstacle | "
             "of them trees | hit the target | hit the ground |",
             "| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: |"]
    counts = ("frames", "flights", "no free path", "target", "ground", "moving steps", "blind steps")
    for name, h in res["shapes"].items():
        n = max(h.get("flights", 0), 1)
        obstacles = sum(v for k, v in h.items() if k not in counts)
        lines.append(f"| {name} | {h['frames']:.0f} | {100 * h.get('blind steps', 0) / max(h.get('moving steps', 0), 1):.0f}% | "
                     f"{h.get('flights', 0)} | {100 * obstacles / n:.1f}% | "
                     f"{100 * h.get('tree', 0) / n:.1f}% | {100 * h.get('target', 0) / n:.1f}% | "
                     f"{100 * h.get('ground', 0) / n:.1f}% |")
    return "\n".join(lines) + "\n"


def main(argv=None):
    ap = argparse.ArgumentParser(prog="python -m bench.path_shapes", description=__doc__.splitlines()[0])
    ap.add_argument("--run", default=str(ROOT / "runs/learn"))
    ap.add_argument("--split", default="test")
    ap.add_argument("--draws", type=int, default=DRAWS)
    a = ap.parse_args(argv or [])
    run = Path(a.run)
    if not (run / "manifest.json").is_file():
        print(f"bench path_shapes: no run at {run} (build it: fgeqa run manifests/learn.yaml --out {run})",
              file=sys.stderr)
        return None
    res = measure(run, a.split, a.draws)
    shown = run.resolve().relative_to(ROOT) if run.resolve().is_relative_to(ROOT) else run
    return (f"## Path shapes under a policy's drift\n\n`python -m bench path_shapes --run {shown} --split {a.split}`: "
            f"the {res['episodes']} unperturbed {a.split} episodes of `{run.name}`, each replanned with every "
            f"shape and flown {res['draws']} times with a growing error (to {ACROSS_M:g} m across, {UP_M:g} m up, "
            f"{TURN_DEG:g} deg round the target, the same draws for every shape); geometry only. The way ahead "
            f"out of view: the share of a shape's 10 Hz steps that move (more than 5 cm across the ground) whose "
            f"direction lies outside the camera's horizontal field of view.\n\n" + table(res))


if __name__ == "__main__":
    sys.path[0] = str(ROOT)
    out = main(sys.argv[1:])
    print(out if out else "", end="")
    sys.exit(0 if out else 1)
