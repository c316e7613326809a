"""Plan before you pay: what a spec will build and what it will cost, rendering no frame.

``plan_spec(spec, costs)`` walks the spec's scenes with the stages' own functions, on the scenes'
collision geometry only (no renderer):

- scenes and targets: ``Spec.scene_plans`` and ``build_scene``;
- start locations and views: ``initial_views.start_positions`` (seeded as the stage seeds it, so
  these are the run's own starts) and ``initial_views.view_poses``;
- candidate endpoints: ``endpoints.candidates`` (the hemisphere and the evidence ring), blocked
  ones by ``endpoints.is_blocked``;
- flights: ``trajectories.fly`` (the path variants, swept-capsule checked) and
  ``trajectories.perturb``, for a spread of start-view x candidate pairs of each target.

What only rendering can tell comes from a real run, measured by ``python -m bench pipeline`` and
stored in ``pipeline/costs.json`` with the per-frame costs (``Costs``): for each target of that
run, the share of its start views the visibility filter kept, the share of its free candidates
the review accepted and the share of its trajectories published (QA left), taken jointly per
environment; and the ratio of the frames of the flights flown to those of the planned pairs
(which endpoints are chosen depends on what their renders show). Expected trajectories of a
target are then the mean, over that environment's measured targets, of
``sighted views x kept x min(max_per_target, round(accepted x free candidates)) x collision-free share``,
where a sighted view is one whose start has a straight line of sight to the target (``sees``):
a view without one shows nothing of it, and the filter drops it whatever the measured share.

Environments with many scenes are planned on the first ``sample`` scenes and scaled by their
count (scenes of an environment are drawn alike, differing by seed). Costs are CPU seconds per
frame of each stage (per view, per episode where a stage renders nothing), per environment, plus
what each unit pays once to build its scene or open its World; a camera of another size scales
them (and the bytes) by the pixel count. Wall time for N cores: each stage's core-seconds over N, or the driver's write
time for the bytes the stage moves when that is longer (Ray without a shared disk), plus publish,
which runs on the driver alone.
"""
from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .run_folder import AGGREGATE, ENDPOINTS, INITIAL_VIEWS, QA, STAGE_FOLDERS, TRAJECTORIES, VISIBILITY

COSTS_PATH = Path(__file__).with_name("costs.json")
SAMPLE_SCENES = 4           # scenes per environment planned in full
PAIRS_PER_TARGET = 12       # start view x candidate flights planned per target
DEFAULT_CORES = (2, 16, 64, 256)


class _Geometry:
    """What planning asks of a World: its scene and collision queries, not its renderer."""

    def __init__(self, scene, spec):
        from .world.collision import CollisionWorld
        self.scene = scene
        self._collision = CollisionWorld(scene, radius=spec.uav.radius_m)

    def clearance(self, p) -> float:
        return self._collision.clearance(p)

    def segment_collides(self, p0, p1, radius=None) -> bool:
        return self._collision.segment_collides(p0, p1, radius)

    def first_collision(self, points, radius=None):
        return self._collision.first_collision(points, radius)


@dataclass
class TargetSurvey:
    """One target, from its geometry: exact counts, and flights for a spread of pairs."""
    unit: str
    environment: str
    views: int
    candidates: int
    free_candidates: int
    sighted: int = 0                            # views with a line of sight to the target
    pairs: int = 0
    flown: int = 0                              # pairs with a collision-free variant
    frames: list = field(default_factory=list)  # frames of each flown pair
    perturbed_extra: list = field(default_factory=list)   # extra frames a recovery adds
    lengths: list = field(default_factory=list)            # path length (m) of each flown pair
    perturbed_lengths: list = field(default_factory=list)  # and of its perturbed flight (kept unperturbed
                                                            # when every perturbation collides)


def survey_target(world, target, unit_id: str, environment: str, spec, pairs: int = PAIRS_PER_TARGET):
    from .geometry import Pose
    from .stages.endpoints import candidates, is_blocked
    from .stages.initial_views import sees, start_positions, start_rng, view_poses
    from .stages.trajectories import fly, perturb
    starts = start_positions(world, target, spec, start_rng(spec, unit_id))
    views = [(i, off, pose) for i, p in enumerate(starts) for off, pose in view_poses(p, target, spec)]
    cands = candidates(target, spec, spec.camera.camera(), lambda p: not is_blocked(world, p, spec))
    free = [(k, Pose.looking_at(c.position, c.look_at)) for k, c in enumerate(cands)
            if not is_blocked(world, c.position, spec)]
    s = TargetSurvey(unit_id, environment, len(views), len(cands), len(free))
    # the visibility filter drops a view that shows nothing of the target: at a start whose line
    # of sight is blocked (a street canyon, from far out) every view goes; plan only the others
    seen = [sees(world, p, target) for p in starts]      # one sight line a start, not a view
    views = [v for v in views if seen[v[0]]]
    s.sighted = len(views)
    if not views or not free:
        return s
    n = min(pairs, len(views) * len(free))
    for j in range(n):    # spread over views and candidates alike
        i, off, start = views[j % len(views)]
        k, end = free[(j * 7 + j // len(views)) % len(free)]
        flight = fly(world, start, end, target.centre, spec, off)
        s.pairs += 1
        if flight is None:
            continue
        s.flown += 1
        s.frames.append(len(flight.poses))
        s.lengths.append(flight.path_length())
        eid = f"{unit_id}/s{i}/yaw{off:+03.0f}/e{k:02d}"
        p = perturb(world, flight, end, target.centre, spec, eid)
        s.perturbed_extra.append(len(p.poses) - len(flight.poses) if p is not None else 0)
        s.perturbed_lengths.append((p or flight).path_length())
    return s


def survey(spec, sample: int = SAMPLE_SCENES, pairs: int = PAIRS_PER_TARGET):
    """Per environment: (scenes in the spec, scenes surveyed, [TargetSurvey])."""
    from .world import build_scene
    out: dict[str, list] = {}
    for env in spec.environments:
        plans = [p for p in spec.scene_plans() if p.environment == env.name]
        chosen = plans[:sample] if sample > 0 else plans
        targets = []
        for plan in chosen:
            scene = build_scene(plan, spec)
            world = _Geometry(scene, spec)
            for k, target in enumerate(scene.targets):
                targets.append(survey_target(world, target, f"{plan.id}/t{k}", env.name, spec, pairs))
        out[env.name] = [len(plans), len(chosen), targets]
    return out


# -- costs and rates, as measured on a real run ---------------------------------------------------

@dataclass(frozen=True)
class Costs:
    """``pipeline/costs.json``: what ``python -m bench pipeline`` measured (see ``measure``)."""
    about: dict
    camera: tuple[int, int]
    seconds: dict            # environment (or "*", all pooled) -> stage -> core-seconds per item
    bytes: dict              # stage -> bytes per item; "shards" per published frame; "records" per unit
    targets: dict            # environment (or "*") -> [[kept views share, accepted share, published share]]
    frames_ratio: float      # frames per trajectory flown / per planned pair
    driver_write_bytes_per_s: float

    @staticmethod
    def load(path: str | Path = COSTS_PATH) -> "Costs":
        from .errors import UserError
        p = Path(path)
        try:
            d = json.loads(p.read_text())
            return Costs(d["about"], tuple(d["camera"]), d["seconds"], d["bytes"], d["targets"],
                         float(d["frames_ratio"]), float(d["driver_write_bytes_per_s"]))
        except FileNotFoundError:
            raise UserError(f"{p}: no such costs file (python -m bench pipeline writes it)") from None
        except (ValueError, KeyError, TypeError) as e:
            raise UserError(f"{p}: not a costs file ({e})") from None

    def to_dict(self) -> dict:
        return {"about": self.about, "camera": list(self.camera), "seconds": self.seconds, "bytes": self.bytes,
                "targets": self.targets, "frames_ratio": self.frames_ratio,
                "driver_write_bytes_per_s": self.driver_write_bytes_per_s}

    def seconds_for(self, env: str, stage: str) -> float:
        return self.seconds.get(env, self.seconds["*"]).get(stage, self.seconds["*"][stage])

    def targets_for(self, env: str) -> list:
        return self.targets.get(env) or self.targets["*"]


# What each stage's cost is counted in: rendered frames, views annotated, episodes annotated.
COST_UNITS = {INITIAL_VIEWS: "frames", VISIBILITY: "views", ENDPOINTS: "frames", TRAJECTORIES: "frames",
              QA: "episodes", AGGREGATE: "frames, at most", "publish": "published frames"}


# Stages whose units open the scene's World (build it and load it into the renderer); the others
# build the scene only (to know the target). Each unit of a stage pays that once.
OPENS_WORLD = (INITIAL_VIEWS, ENDPOINTS, TRAJECTORIES)


def unit_overhead(costs_seconds: dict, stage: str) -> float:
    return costs_seconds.get("world" if stage in OPENS_WORLD else "scene", 0.0)


def measure(run_dir: Path, overheads: dict | None = None, frames_ratio: float | None = None) -> dict:
    """Per-item costs and per-target rates of a finished run (its records and ``run_report.json``,
    every stage run in that invocation): what ``python -m bench pipeline`` stores as costs. Costs
    are CPU seconds of the process that ran each unit (publish: of the driver).
    ``overheads``: environment -> {"scene": s, "world": s}, the time to build a scene and to open
    its World, measured apart; each unit's share of it is taken out of its per-item cost."""
    overheads = overheads or {}
    from .run_folder import RunFolder
    from .spec import spec_from_manifest
    folder = RunFolder(run_dir)
    manifest = json.loads(folder.manifest_path.read_text())
    spec = spec_from_manifest(manifest)
    report = json.loads(folder.report_path.read_text())
    # CPU seconds, not wall: a run on a shared machine waits for cores it is not using
    unit_s = {s["title"]: s["unit_cpu_s"] for s in report["stages"] if "unit_cpu_s" in s}
    published = {}
    for e in manifest["episodes"]:
        published[e["target"]] = published.get(e["target"], 0) + 1
    from .stages import STAGES
    env_of = {p.id: p.environment for p in spec.scene_plans()}
    items_of = {INITIAL_VIEWS: lambda r: r["summary"]["frames"], VISIBILITY: lambda r: len(r["views"]),
                ENDPOINTS: lambda r: r["summary"]["frames"], TRAJECTORIES: lambda r: r["summary"]["frames"],
                QA: lambda r: len(r["qa"])}
    secs: dict[str, dict[str, list[float]]] = {}     # env -> stage -> [seconds, items]
    nbytes = {INITIAL_VIEWS: [0, 0], ENDPOINTS: [0, 0], TRAJECTORIES: [0, 0]}
    record_bytes, units = 0, 0
    targets: dict[str, list] = {}
    for stage in STAGES:
        for uid, s in unit_s.get(stage.title, {}).items():
            acc = secs.setdefault(env_of[uid.split("/")[0]], {}).setdefault(stage.name, [0.0, 0, 0])
            acc[0] += s
            acc[1] += items_of[stage.name](folder.record(stage.name, uid))
            acc[2] += 1
    for uid in folder.units(INITIAL_VIEWS):
        env = env_of[uid.split("/")[0]]
        units += 1
        for stage in STAGE_FOLDERS:
            record_bytes += folder.record_path(stage, uid).stat().st_size
        for stage in nbytes:
            rec = folder.record(stage, uid)
            nbytes[stage][0] += sum(folder.path(stage, f).stat().st_size for f in folder.unit_files(stage, uid))
            nbytes[stage][1] += rec["summary"]["frames"]
        views = folder.record(VISIBILITY, uid)["views"]
        cands = folder.record(ENDPOINTS, uid)["candidates"]
        free = [c for c in cands if not c["blocked"]]
        episodes = folder.record(TRAJECTORIES, uid)["episodes"]
        targets.setdefault(env, []).append([
            round(sum(v["kept"] for v in views) / len(views), 4) if views else 0.0,
            round(sum(c["accepted"] for c in free) / len(free), 4) if free else 0.0,
            round(published.get(uid, 0) / len(episodes), 4) if episodes else 0.0])
    pub = next(s for s in report["stages"] if s["title"] == "publish shards + manifest")
    shard_frames = sum(s["frames"] for s in manifest["shards"])
    shard_bytes = sum(s["bytes"] for s in manifest["shards"])
    # seconds per item, once each unit's scene build / World open is taken out
    for env, per in secs.items():
        for st, a in per.items():
            a[0] = max(0.0, a[0] - a[2] * unit_overhead(overheads.get(env, {}), st))
    seconds = {env: {**{st: round(a[0] / a[1], 6) for st, a in per.items() if a[1]},
                     **{k: round(v, 4) for k, v in overheads.get(env, {}).items()}} for env, per in secs.items()}
    pooled: dict[str, list[float]] = {}
    for per in secs.values():
        for st, a in per.items():
            p = pooled.setdefault(st, [0.0, 0])
            p[0] += a[0]
            p[1] += a[1]
    seconds["*"] = {st: round(a[0] / a[1], 6) for st, a in pooled.items() if a[1]}
    for k in ("scene", "world"):
        vals = [o[k] for o in overheads.values() if k in o]
        seconds["*"][k] = round(float(np.mean(vals)), 4) if vals else 0.0
    seconds["*"]["publish"] = round(pub["cpu_s"] / shard_frames, 8) if shard_frames else 0.0
    targets["*"] = [t for env, ts in sorted(targets.items()) for t in ts]
    return {"camera": [spec.camera.width, spec.camera.height], "seconds": seconds,
            "bytes": {**{st: round(b / n, 1) for st, (b, n) in nbytes.items() if n},
                      "shards": round(shard_bytes / shard_frames, 1) if shard_frames else 0.0,
                      "records": round(record_bytes / units, 1) if units else 0.0},
            "targets": targets, "frames_ratio": frames_ratio if frames_ratio is not None else 1.0}


# -- the plan ------------------------------------------------------------------------------------

@dataclass
class EnvPlan:
    environment: str
    scenes: int
    surveyed: int
    targets: float = 0.0
    views: float = 0.0
    candidates: float = 0.0
    kept_views: float = 0.0
    endpoints: float = 0.0          # selected endpoints
    trajectories: float = 0.0
    frames: float = 0.0             # stage 4
    published: float = 0.0          # episodes
    published_frames: float = 0.0
    aggregate_frames: float = 0.0   # expert corrections (``aggregate.states``), at most
    length_m: float = 0.0           # published episodes x their mean path length (m), summed
    core_s: dict = field(default_factory=dict)      # stage -> core-seconds
    bytes: dict = field(default_factory=dict)       # stage folder or "shards" -> bytes


@dataclass
class Plan:
    spec_name: str
    environments: list[EnvPlan]
    costs: Costs
    scale: float                    # pixel ratio to the measured camera
    sample: int
    share: float = 0.0              # perturbed share of the trajectories

    def total(self, name: str) -> float:
        return sum(getattr(e, name) for e in self.environments)

    def _summed(self, name: str) -> dict[str, float]:
        """A per-stage dict of the environments (``core_s``, ``bytes``), summed over them."""
        out: dict[str, float] = {}
        for e in self.environments:
            for k, v in getattr(e, name).items():
                out[k] = out.get(k, 0.0) + v
        return out

    def core_s(self) -> dict[str, float]:
        return self._summed("core_s")

    def mean_length_m(self) -> float:
        """The published episodes' mean path length (m), as ``fgeqa stats`` measures it on a run."""
        n = self.total("published")
        return self.total("length_m") / n if n else 0.0

    def bytes(self) -> dict[str, float]:
        return self._summed("bytes")

    def core_hours(self) -> float:
        return sum(self.core_s().values()) / 3600.0

    def wall_s(self, cores: int) -> float:
        """Stage by stage (each waits for the one before): its core-seconds over the cores, or
        the driver's write time for what it moves when longer; publish on the driver alone."""
        cs, by = self.core_s(), self.bytes()
        moved = {INITIAL_VIEWS: by.get(INITIAL_VIEWS, 0), ENDPOINTS: by.get(ENDPOINTS, 0),
                 TRAJECTORIES: by.get(TRAJECTORIES, 0)}
        bps = self.costs.driver_write_bytes_per_s or math.inf
        wall = 0.0
        for stage in (*STAGE_FOLDERS, AGGREGATE):
            wall += max(cs.get(stage, 0.0) / max(1, cores), moved.get(stage, 0.0) / bps)
        return wall + cs.get("publish", 0.0)

    def to_dict(self, cores=DEFAULT_CORES) -> dict:
        return {"spec": self.spec_name, "sample_scenes": self.sample,
                "environments": [e.__dict__ for e in self.environments],
                "totals": {k: self.total(k) for k in ("scenes", "targets", "views", "candidates", "kept_views",
                                                      "endpoints", "trajectories", "frames", "published",
                                                      "published_frames")},
                "core_s": self.core_s(), "core_hours": self.core_hours(), "bytes": self.bytes(),
                "wall_s": {str(c): self.wall_s(c) for c in cores}, "pixel_scale": self.scale,
                "mean_length_m": self.mean_length_m()}


def plan_spec(spec, costs: Costs, sample: int = SAMPLE_SCENES, pairs: int = PAIRS_PER_TARGET) -> Plan:
    scale = (spec.camera.width * spec.camera.height) / float(costs.camera[0] * costs.camera[1])
    k = spec.endpoints.max_per_target
    share = spec.perturbation.share
    flights_by_env = aggregate_flights(spec) if spec.aggregate.states else {}
    envs = []
    for env, (n_scenes, n_surveyed, targets) in survey(spec, sample, pairs).items():
        e = EnvPlan(env, n_scenes, n_surveyed)
        rates = costs.targets_for(env)
        f = n_scenes / n_surveyed if n_surveyed else 0.0
        for t in targets:
            flown = t.flown / t.pairs if t.pairs else 0.0
            per_flight = (np.mean(t.frames) + share * np.mean(t.perturbed_extra)) * costs.frames_ratio if t.frames else 0.0
            length = ((1 - share) * np.mean(t.lengths) + share * np.mean(t.perturbed_lengths)) if t.lengths else 0.0
            kept = [t.sighted * v for v, _, _ in rates]
            chosen = [min(k, int(math.floor(a * t.free_candidates + 0.5))) for _, a, _ in rates]
            traj = [kv * c * flown for kv, c in zip(kept, chosen)]
            pub = [tr * p for tr, (_, _, p) in zip(traj, rates)]
            e.targets += f
            e.views += f * t.views
            e.candidates += f * t.candidates
            e.kept_views += f * float(np.mean(kept))
            e.endpoints += f * float(np.mean(chosen))
            e.trajectories += f * float(np.mean(traj))
            e.frames += f * float(np.mean(traj)) * per_flight
            e.published += f * float(np.mean(pub))
            e.published_frames += f * float(np.mean(pub)) * per_flight
            e.length_m += f * float(np.mean(pub)) * length
        def sec(st):
            return costs.seconds_for(env, st) * (scale if st in OPENS_WORLD else 1.0)

        items = {INITIAL_VIEWS: e.views, VISIBILITY: e.views, ENDPOINTS: e.candidates, TRAJECTORIES: e.frames,
                 QA: e.trajectories}
        e.core_s = {st: n * sec(st) + e.targets * costs.seconds_for(env, "world" if st in OPENS_WORLD else "scene")
                    for st, n in items.items()}
        e.core_s["publish"] = e.published_frames * costs.seconds["*"]["publish"] * scale
        b = costs.bytes
        e.bytes = {INITIAL_VIEWS: e.views * b[INITIAL_VIEWS] * scale, ENDPOINTS: e.candidates * b[ENDPOINTS] * scale,
                   TRAJECTORIES: e.frames * b[TRAJECTORIES] * scale, "records": e.targets * b["records"],
                   "shards": e.published_frames * b["shards"] * scale}
        if spec.aggregate.states:
            _price_aggregate(e, spec, flights_by_env.get(env, []), sec(TRAJECTORIES), b[TRAJECTORIES] * scale, b["shards"] * scale)
        envs.append(e)
    return Plan(spec.name, envs, costs, scale, sample, share)


def aggregate_flights(spec) -> dict[str, list]:
    """The recorded flights of the spec's ``aggregate.states`` files, by environment."""
    from .visited import read_visited
    env_of = {p.id: p.environment for p in spec.scene_plans()}
    out: dict[str, list] = {}
    for f in spec.aggregate.states:
        for v in read_visited(Path(spec.base_dir) / f):
            out.setdefault(env_of.get(v.target.split("/")[0], ""), []).append(v)
    return out


def _price_aggregate(e: EnvPlan, spec, flights: list, frame_s: float, frame_bytes: float, shard_bytes: float) -> None:
    """The expert corrections' frames at most (``pipeline.stages.aggregate``): every candidate
    state of every flight corrected for ``horizon_s`` (a flight's last seconds: for as long as a
    recorded trajectory, which a stop correction never exceeds by much), capped by ``max_frames_share`` of the
    environment's stage-4 frames a round; priced as stage 4's frames."""
    a = spec.aggregate
    stride = max(1, int(round(a.every_s * spec.output.fps)))
    whole = e.frames / e.trajectories if e.trajectories else 0
    per = (a.horizon_s * spec.output.fps + 2) if a.horizon_s > 0 else whole
    rounds = len(a.states)
    wanted = sum((len(range(0, len(f.poses) - 1, stride)) + f.collided) * per
                 + len(a.final_steps(len(f.poses) - 1, spec.output.fps)) * whole for f in flights)
    e.aggregate_frames = min(wanted, a.max_frames_share * e.frames * rounds)
    e.core_s[AGGREGATE] = e.aggregate_frames * frame_s
    e.bytes[AGGREGATE] = e.aggregate_frames * frame_bytes
    e.bytes["shards"] += e.aggregate_frames * shard_bytes
    e.published_frames += e.aggregate_frames


# -- printing --------------------------------------------------------------------------------------

def _n(x: float) -> str:
    return f"{x:,.0f}"


def _size(b: float) -> str:
    for unit, div in (("TB", 1e12), ("GB", 1e9), ("MB", 1e6), ("KB", 1e3)):
        if b >= div:
            return f"{b / div:.1f} {unit}"
    return f"{b:.0f} B"


def _duration(s: float) -> str:
    if s >= 86400:
        return f"{s / 86400:.1f} d"
    if s >= 3600:
        return f"{s / 3600:.1f} h"
    if s >= 60:
        return f"{s / 60:.1f} min"
    return f"{s:.0f} s"


def render_plan(plan: Plan, cores=DEFAULT_CORES, source: str = "") -> str:
    c = plan.costs
    lines = [f"Plan of {source or plan.spec_name} (no frame rendered; starts, candidates and flights from "
             f"the stages' own functions on the scenes' collision geometry"
             + (f", the first {plan.sample} scenes of each environment scaled by its scene count" if plan.sample else "")
             + ")", "",
             "| environment | scenes | targets | start views | candidates | kept views | endpoints | trajectories | "
             "frames (stage 4) | published episodes |",
             "| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |"]
    cols = ("targets", "views", "candidates", "kept_views", "endpoints", "trajectories", "frames", "published")
    for e in plan.environments:
        lines.append(f"| {e.environment} | {e.scenes}" + "".join(f" | {_n(getattr(e, k))}" for k in cols) + " |")
    lines.append(f"| **total** | {plan.total('scenes')}" + "".join(f" | **{_n(plan.total(k))}**" for k in cols) + " |")
    from .paper import TRAJECTORY_FIGURE, paper_mean_text, within_paper_mean
    mean = plan.mean_length_m()
    lines += ["", f"Trajectory length: mean **{mean:.1f} m** over the published episodes (flights of the planned "
                  f"pairs, {100 * plan.share:.0f}% perturbed); the paper's flights average {paper_mean_text()} "
                  f"({TRAJECTORY_FIGURE}): {'within' if within_paper_mean(mean) else 'outside'} it."]
    cs, by = plan.core_s(), plan.bytes()
    about = c.about
    lines += ["", f"Costs: `pipeline/costs.json`, measured by `{about.get('command', '?')}` on {about.get('cpu', '?')} "
                  f"({about.get('date', '?')}, {c.camera[0]}x{c.camera[1]} px"
                  + (f"; scaled x{plan.scale:.2f} by pixel count" if abs(plan.scale - 1) > 1e-9 else "") + ").", "",
              "| stage | counted in | items | core-hours |", "| --- | --- | ---: | ---: |"]
    items = {INITIAL_VIEWS: plan.total("views"), VISIBILITY: plan.total("views"), ENDPOINTS: plan.total("candidates"),
             TRAJECTORIES: plan.total("frames"), QA: plan.total("trajectories"), AGGREGATE: plan.total("aggregate_frames"),
             "publish": plan.total("published_frames")}
    for st in (*STAGE_FOLDERS, *((AGGREGATE,) if AGGREGATE in cs else ()), "publish"):
        lines.append(f"| {st} | {COST_UNITS[st]} | {_n(items[st])} | {cs.get(st, 0) / 3600:.2f} |")
    lines += [f"| **all** | | | **{plan.core_hours():.1f}** |", "",
              f"Disk: stage folders {_size(by[INITIAL_VIEWS] + by[ENDPOINTS] + by[TRAJECTORIES] + by['records'] + by.get(AGGREGATE, 0))} "
              f"(stage 4's episode MCAPs {_size(by[TRAJECTORIES])}), published shards {_size(by['shards'])}; "
              f"in all **{_size(sum(by.values()))}**.", "",
              "| cores | wall time |", "| ---: | ---: |"]
    for n in cores:
        lines.append(f"| {n} | {_duration(plan.wall_s(n))} |")
    return "\n".join(lines)
