"""The evaluation driver: every item of a split, every policy, every seed, then answers and judges.

An *item* is one episode of the split with one of its kept QA pairs. With ``qa="first"`` (the
default) an episode contributes its first kept QA, so every episode weighs the same; with
``qa="all"`` every kept QA of the episode is its own item (the policy is question-conditioned, so
each gets its own flight).

For each item, policy and seed: fly it (``rollout.fly``), render the terminal view once (views are
cached per pose, so a deterministic baseline renders it once for all seeds), measure the target's
evidence in it, then answer:

- the *shared answerer* of the run's spec (``spec.annotators.answerer``: offline, the oracle that
  answers right only where the question's evidence part is legible) answers from the terminal view
  for every policy without a language head, and from no image for ``blind``;
- a policy with its own answer head (a stage-2 checkpoint) answers with it; the shared answerer's
  answer on the same view is kept beside it (Table 3 compares them).

With ``workers`` > 1 the scenes (or, with fewer scenes than workers, runs of a scene's items) are
flown in processes that load the policies again from their ``--policy`` text; their results are
merged in item order, so the numbers do not depend on the count.

All answers are scored at the end by the run's judge panel (``spec.annotators.judges``) in one
batch, distinct (question, reference, answer) triples once. Seeds: a (seed, item) pair derives its
own seed (``derive_seed``); nothing reads a global RNG, so the same inputs give the same numbers.
"""
from __future__ import annotations

import math
from collections import Counter, defaultdict
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from pipeline.geometry import STOP_THRESHOLD, Camera, Pose
from pipeline.manifest import load_manifest, resolve
from pipeline.shards import ShardReader, decode_jpeg, encode_jpeg
from pipeline.spec import derive_seed, spec_from_manifest

from . import metrics
from .errors import EvalError
from .rollout import EpisodeInfo, EvalPolicy, fly

FORMAT = "fgeqa-eval/1"
SPLITS = ("train", "val", "test", "all")
GIF_FRAMES = 40             # at most this many frames per GIF item (the flights are subsampled)
GIF_TILE_PX = 96            # tile width in the GIF
FLIGHT_THREADS = 1          # torch threads the policies fly with, in this process or in each worker: a
                            # model's float sums, hence its flights, then do not depend on --workers


@dataclass(frozen=True)
class EvalConfig:
    split: str = "test"
    seeds: int = 3
    max_steps: int = 0           # 0: three times the expert's frame count for each episode
    episodes: int = 0            # 0: every episode of the split
    qa: str = "first"            # "first" | "all"
    plot_episodes: int = 4       # items drawn in the top-down trajectory plots
    gif_episodes: int = 2        # items flown in the rollout GIF (seed 0)
    workers: int = 1             # processes flying scenes in parallel (the numbers do not change)
    record_states: bool = False  # keep every flight's visited states (``pipeline.visited``)
    fresh_starts: int = 0        # per item and seed, flights from this many fresh starts too (states only)
    condition: str = ""          # NAME[:SEVERITY] of pipeline.conditions flown under ("": the run's own)

    def __post_init__(self):
        if self.split not in SPLITS:
            raise ValueError(f"split: must be one of {', '.join(SPLITS)}, got {self.split!r}")
        if self.seeds < 1:
            raise ValueError(f"seeds: must be at least 1, got {self.seeds}")
        if self.workers < 1:
            raise ValueError(f"workers: must be at least 1, got {self.workers}")
        if self.max_steps < 0 or self.episodes < 0:
            raise ValueError("max_steps, episodes: must not be negative")
        if self.fresh_starts < 0:
            raise ValueError(f"fresh_starts: must not be negative, got {self.fresh_starts}")
        if self.fresh_starts and not self.record_states:
            raise ValueError("fresh_starts: fresh starts are flown only to record their states (record_states)")
        if self.qa not in ("first", "all"):
            raise ValueError(f"qa: must be 'first' or 'all', got {self.qa!r}")
        if self.condition:
            from pipeline.conditions import parse_one
            parse_one(self.condition, "condition")


@dataclass
class EvalResult:
    metrics: dict                                   # what metrics.json holds
    plots: list = field(default_factory=list)       # per plotted item: scene footprints, paths
    gif: list = field(default_factory=list)         # per GIF item: {policy: [frames]}
    states: list = field(default_factory=list)      # with ``record_states``: every flight's visited states


def select_items(manifest: dict, cfg: EvalConfig) -> list[tuple[dict, dict]]:
    eps = [e for e in manifest["episodes"] if cfg.split == "all" or e["split"] == cfg.split]
    # expert corrections (``source: aggregated``) are training data, not flights to evaluate
    eps = [e for e in eps if e.get("qa") and e.get("source", "planner") != "aggregated"]
    eps.sort(key=lambda e: e["id"])
    if cfg.episodes:
        eps = eps[: cfg.episodes]
    items = []
    for e in eps:
        for qa in (e["qa"][:1] if cfg.qa == "first" else e["qa"]):
            items.append((e, qa))
    return items


def flight_seed(seed: int, ep: dict, qa: dict) -> int:
    """The seed of seed ``seed``'s flight of an item (episode ``ep`` asked ``qa``)."""
    return derive_seed(seed, "eval", ep["id"], qa["id"])


def episode_info(ep: dict, episode, scene, target, camera: Camera, spec, fps: float) -> EpisodeInfo:
    """The ``EpisodeInfo`` of manifest episode ``ep``, read from the shard as ``episode``, about
    ``target`` of ``scene``."""
    return EpisodeInfo(id=ep["id"], scene=ep["scene"], target=ep["target"],
                       target_category=ep.get("target_category", target.category),
                       start=Pose.from_state(episode.states[0]),
                       expert_states=np.asarray(episode.states, dtype=np.float64),
                       expert_path_length_m=float(ep.get("path_length_m", 0.0)),
                       camera=camera, uav=spec.uav, fps=fps, target_state=scene.target_state(target.id),
                       sensor=spec.camera.sensor if spec.camera.sensor.enabled else None)


def terminal_view(world, pose: Pose, camera: Camera, target_id: str, shot=None) -> tuple:
    """The terminal view at ``pose``: (its JPEG, its pixels, the target's evidence in it), through
    the camera model's ``shot`` where the condition has one (the evidence then judged in its pixels)."""
    frame = world.render(pose, camera, shot)
    return encode_jpeg(frame.rgb), frame.rgb, world.evidence(pose, camera, target_id, frame=frame)


def condition_shot(spec, ep: dict, frame: int, previous: Pose | None = None):
    """An evaluation view of episode ``ep`` (its initial view, frame 0, or a terminal view)
    through the spec's camera model, drawn per episode; None without one."""
    from pipeline.world import sensor_draw, shot
    key = f"eval/{ep['id']}"
    return shot(spec, sensor_draw(spec, key), key, frame, previous)


def collided_with(world, scene, ro, target) -> str:
    """What a collided flight touched on its last segment: "target" (its own target's body),
    "ground", or the kind of the obstacle ("tree", "fence", ...); "" when it did not collide."""
    if not ro.collided or ro.blocked is None:
        return ""
    body = world.segment_hit(ro.terminal.position, ro.blocked.position)
    if body == target.body_id:
        return "target"
    return {b.id: b.kind for b in scene.bodies}.get(body, body or "unknown")


def flight_record(ro, ev, qa: dict, info: EpisodeInfo, hit: str = "") -> dict:
    """What a flight measured, before any answer: how it ended (``hit``: what a collision touched,
    ``collided_with``), its path, and what its terminal view shows of the target (``ev``:
    ``TargetEvidence``); the evidence is legible when the QA's evidence part passes the pixel rule
    there."""
    return {"end": ro.end, "collided": ro.collided, "collided_with": hit, "steps": ro.steps, "renders": ro.renders,
            "path_length_m": _r(ro.path_length()),
            "expert_path_length_m": _r(info.expert_path_length_m),
            "terminal_pose": _pose_list(ro.terminal), "chunks": ro.chunks,
            "previous_pose": _pose_list(ro.poses[-2]) if ro.steps else None,
            "endpoint_distance_m": _r(np.linalg.norm(ro.terminal.position - info.expert_states[-1, :3])),
            "detected": bool(ev.in_frustum), "distance_m": _r(ev.distance),
            "visible_fraction": _r(ev.visible_fraction),
            "legible_parts": ev.legible_parts(),
            "evidence_legible": bool(qa.get("evidence") in ev.legible_parts())}


def _spread(items: list[tuple[dict, dict]], n: int) -> list[int]:
    """``n`` item indices, one target after another (the first item of each target first)."""
    firsts, rest, seen = [], [], set()
    for i, (ep, _) in enumerate(items):
        (rest if ep["target"] in seen else firsts).append(i)
        seen.add(ep["target"])
    return (firsts + rest)[:n]


def _target_index(ep: dict) -> int:
    scene, _, t = ep["target"].rpartition("/")
    if scene != ep["scene"] or not t.startswith("t") or not t[1:].isdigit():
        raise EvalError(f"manifest.json: episode {ep['id']}: field 'target' {ep['target']!r} is not '<scene>/t<k>'")
    return int(t[1:])


def _footprints(scene) -> list[list[float]]:
    """Axis-aligned xy boxes of the scene's standing bodies, for the top-down plots."""
    out = []
    for b in scene.bodies:
        if b.kind == "ground":
            continue
        lo, hi = b.world_mesh().bounds
        if hi[2] - lo[2] < 0.5:       # flat ground cover (roads, water, decks) would hide the map
            continue
        out.append([float(lo[0]), float(lo[1]), float(hi[0]), float(hi[1])])
    return out


def _r(x, nd=4):
    return None if x is None else round(float(x), nd)


def _pose_list(p: Pose) -> list[float]:
    return [_r(p.x), _r(p.y), _r(p.z), _r(p.yaw), _r(p.pitch)]


def _policy_type(p: EvalPolicy) -> str:
    from .baselines import BASELINES, CheckpointPolicy
    if not p.navigates:
        return "Passive QA"
    if isinstance(p, CheckpointPolicy):
        return f"Stage-{p.stage} model"
    for name, cls in BASELINES.items():
        if type(p) is cls:
            return {"expert": "Upper bound", "random": "Random"}.get(name, "Baseline")
    return "Policy"


@dataclass(frozen=True)
class FlightContext:
    """What every scene's flights share: the run, its spec, the items and what is drawn."""
    m: dict
    spec: object
    cfg: EvalConfig
    items: list
    camera: Camera
    fps: float
    plans: dict                 # scene id -> its plan
    plot_ids: frozenset
    gif_ids: frozenset


@dataclass
class SceneResult:
    """One scene's flights, answered (not yet judged), in item, policy and seed order."""
    records: dict = field(default_factory=dict)        # {policy: [flight record]}
    t3: dict = field(default_factory=dict)             # {view source: {answerer: [triples]}}
    t3_cat: dict = field(default_factory=dict)         # {view source: {category: {answerer: [triples]}}}
    plots: list = field(default_factory=list)
    gifs: list = field(default_factory=list)
    answers_failed: int = 0
    flights: int = 0
    states: list = field(default_factory=list)          # with ``record_states``: the visited states' flights


def fly_scene(ctx: FlightContext, scene_id: str, item_ids: list[int], policies: list[EvalPolicy], answerer,
              tick=lambda: None) -> SceneResult:
    """Fly items ``item_ids`` (all of scene ``scene_id``) with every policy and seed, and answer
    each terminal view; ``tick()`` after each flight."""
    from pipeline.world import build_scene, open_world

    out = SceneResult(records={p.name: [] for p in policies},
                      t3={p.name: defaultdict(list) for p in policies if not p.blind},
                      t3_cat={p.name: defaultdict(lambda: defaultdict(list)) for p in policies if not p.blind})
    readers: dict[str, ShardReader] = {}
    scene = build_scene(ctx.plans[scene_id], ctx.spec)
    try:
        with open_world(scene, ctx.spec) as world:
            for i in item_ids:
                item = _open_item(ctx, scene, readers, i)
                flown, paths = _fly_item(ctx, world, scene, item, policies, out, tick)
                _answer_item(ctx, item, flown, policies, answerer, out)
                if i in ctx.plot_ids:
                    out.plots.append(_plot_entry(scene, item, paths))
                if i in ctx.gif_ids:
                    out.gifs.append(_gif_entry(ctx, world, item, paths))
    finally:
        for r in readers.values():
            r.close()
    # plain dicts, so that a worker's result pickles
    out.t3 = {n: dict(cols) for n, cols in out.t3.items()}
    out.t3_cat = {n: {c: dict(cols) for c, cols in cats.items()} for n, cats in out.t3_cat.items()}
    return out


@dataclass
class Item:
    """One item being flown: its manifest episode and QA, the target, the recording and the
    terminal views rendered so far (one per distinct terminal pose)."""
    ep: dict
    qa: dict
    target: object
    episode: object
    info: EpisodeInfo
    max_steps: int
    world: object = None
    views: dict = field(default_factory=dict)

    def terminal(self, ro, camera: Camera, spec):
        """The terminal view of flight ``ro`` (through the condition's camera, with the motion of
        its last step)."""
        pose, before = ro.terminal, (ro.poses[-2] if len(ro.poses) > 1 else None)
        key = (pose.x, pose.y, pose.z, pose.yaw, pose.pitch) + ((before.x, before.y, before.z) if before else ())
        if key not in self.views:
            self.views[key] = terminal_view(self.world, pose, camera, self.target.id,
                                            condition_shot(spec, self.ep, ro.steps, before))
        return self.views[key]


def _open_item(ctx: FlightContext, scene, readers: dict, i: int) -> Item:
    ep, qa = ctx.items[i]
    k = _target_index(ep)
    if k >= len(scene.targets):
        raise EvalError(f"manifest.json: episode {ep['id']}: target {ep['target']!r} not in the scene")
    target = scene.targets[k]
    if ep["shard"] not in readers:
        readers[ep["shard"]] = ShardReader(resolve(ctx.m, ep["shard"]))
    episode = readers[ep["shard"]].episode(ep["id"])
    info = episode_info(ep, episode, scene, target, ctx.camera, ctx.spec, ctx.fps)
    return Item(ep, qa, target, episode, info, ctx.cfg.max_steps or 3 * info.expert_frames)


def fresh_start(world, spec, target, info: EpisodeInfo, seed: int) -> EpisodeInfo | None:
    """``info`` from a fresh start: a new phase-1 start location of the target (drawn as the
    pipeline draws its starts, seeded by ``seed``, with a line of sight to it) and one of the
    spec's yaw offsets; None where no free start is found."""
    import dataclasses

    from pipeline.stages.initial_views import start_positions, view_poses
    one = dataclasses.replace(spec, starts=dataclasses.replace(spec.starts, per_target=1, line_of_sight=True))
    rng = np.random.default_rng(seed)
    starts = start_positions(world, target, one, rng)
    if not starts:
        return None
    poses = view_poses(starts[0], target, one)
    _off, pose = poses[int(rng.integers(len(poses)))]
    return dataclasses.replace(info, start=pose)


def _fly_item(ctx: FlightContext, world, scene, item: Item, policies, out: SceneResult, tick):
    """Every policy and seed flies the item (and, with ``fresh_starts``, that many fresh starts
    more, kept for the states file only); the flights to answer, and seed 0's paths to draw."""
    from pipeline.visited import flight_entry
    from .rollout import observe
    cfg, camera, ep, qa = ctx.cfg, ctx.camera, item.ep, item.qa
    item.world = world
    initial_rgb = item.episode.rgb(0)
    if cfg.condition:       # the first view as the condition's air and camera show it
        initial_rgb = observe(world.render(item.info.start, camera, condition_shot(ctx.spec, ep, 0)).rgb)
    flown, paths = [], {}
    for policy in policies:
        for seed in range(cfg.seeds):
            s = flight_seed(seed, ep, qa)
            ro = fly(policy, item.info, qa["question"], world, initial_rgb, s, item.max_steps)
            hit = collided_with(world, scene, ro, item.target)
            flown.append((policy, seed, ro, item.terminal(ro, camera, ctx.spec), hit))
            if seed == 0 and policy.navigates:
                paths[policy.name] = ro
            if cfg.record_states and policy.navigates:
                out.states.append(flight_entry(policy.name, ep, qa, seed, "recorded", ro, hit))
            out.flights += 1
            tick()
            for k in range(cfg.fresh_starts if policy.navigates else 0):
                fs = derive_seed(s, "fresh-start", k)
                info = fresh_start(world, ctx.spec, item.target, item.info, fs)
                if info is None:
                    continue
                start_rgb = observe(world.render(info.start, camera, condition_shot(ctx.spec, ep, 0)).rgb)
                fro = fly(policy, info, qa["question"], world, start_rgb, fs & 0x7FFF_FFFF, item.max_steps)
                out.states.append(flight_entry(policy.name, ep, qa, seed, "fresh", fro,
                                               collided_with(world, scene, fro, item.target)))
    return flown, paths


def _answer_item(ctx: FlightContext, item: Item, flown: list, policies, answerer, out: SceneResult) -> None:
    """The shared answerer (batched per item), the own heads and Table 3's panel on each flight's
    terminal view; the flight records into ``out``."""
    from annotators.base import View
    camera, ep, qa, target = ctx.camera, item.ep, item.qa, item.target
    own_heads = [p for p in policies if p.answers]
    shared_in = [(None if p.blind else View(rgb=tv[1], pose=ro.terminal, camera=camera, target=target,
                                            evidence=tv[2], view_id=f"{ep['id']}/{p.name}/seed{seed}"),
                  qa["question"]) for p, seed, ro, tv, _ in flown]
    shared = answerer.answer(shared_in)
    out.answers_failed += len(getattr(answerer, "failures", ()))
    blind_answer = answerer.answer([(None, qa["question"])])[0]
    out.answers_failed += len(getattr(answerer, "failures", ()))
    own_blind = {h.name: h.answer(None, qa["question"]) for h in own_heads}
    for (p, seed, ro, tv, hit), ans_shared in zip(flown, shared):
        rgb_seen = decode_jpeg(tv[0])
        own = p.answer(rgb_seen, qa["question"]) if p.answers else None
        out.records[p.name].append({
            "episode": ep["id"], "qa": qa["id"], "category": qa["category"],
            "question": qa["question"], "reference": qa["answer"], "seed": seed,
            **flight_record(ro, tv[2], qa, item.info, hit),
            "answer": own if p.answers else ans_shared,
            "answer_source": "own" if p.answers else ("blind" if p.blind else "shared"),
            "answer_shared": ans_shared,
        })
        if p.blind:
            continue
        answers = {"shared": ans_shared, "blind": blind_answer}
        for h in own_heads:
            answers[h.name] = own if h is p else h.answer(rgb_seen, qa["question"])
            answers[f"{h.name}:blind"] = own_blind[h.name]
        for col, a in answers.items():
            out.t3[p.name][col].append((qa["question"], qa["answer"], a))
            out.t3_cat[p.name][qa["category"]][col].append((qa["question"], qa["answer"], a))


def _plot_entry(scene, item: Item, paths: dict) -> dict:
    return {"episode": item.ep["id"], "question": item.qa["question"],
            "target": [float(c) for c in item.target.centre],
            "footprints": _footprints(scene),
            "expert": np.asarray(item.episode.states)[:, :3].tolist(),
            "paths": {n: [list(q.position) for q in ro.poses] for n, ro in paths.items()},
            "ends": {n: ro.end for n, ro in paths.items()}}


def _gif_entry(ctx: FlightContext, world, item: Item, paths: dict) -> dict:
    camera = ctx.camera
    scale = min(1.0, GIF_TILE_PX / camera.width)
    gif_camera = Camera(max(16, round(camera.width * scale)), max(16, round(camera.height * scale)), camera.fov_deg)
    frames = {}
    stride = max(1, math.ceil(max(len(ro.poses) for ro in paths.values()) / GIF_FRAMES))
    for n, ro in paths.items():
        poses = ro.poses[::stride] + ([ro.poses[-1]] if (len(ro.poses) - 1) % stride else [])
        frames[n] = [world.render(q, gif_camera).rgb for q in poses]
    return {"episode": item.ep["id"], "question": item.qa["question"], "frames": frames}


# -- flights in worker processes: each loads the policies again from their --policy text ---------
_WORKER: dict = {}


def _worker_init(ctx: FlightContext, sources: list[tuple[str, str]]) -> None:
    import annotators
    import torch

    from .baselines import load_policy
    torch.set_num_threads(FLIGHT_THREADS)
    cache = Path(ctx.m["_root"]) / "cache" / "vlm.sqlite"
    _WORKER.update(ctx=ctx, policies=[load_policy(text, device) for text, device in sources],
                   answerer=annotators.build("answerer", ctx.spec.annotators.answerer, cache))


def _worker_scene(job: tuple[str, list[int]]) -> SceneResult:
    scene_id, item_ids = job
    return fly_scene(_WORKER["ctx"], scene_id, item_ids, _WORKER["policies"], _WORKER["answerer"])


def _fly_in_workers(policies: list[EvalPolicy], ctx: FlightContext, jobs: list[tuple[str, list[int]]], bar):
    """Each job's ``SceneResult`` (a job: a scene and some of its items), flown by
    ``ctx.cfg.workers`` processes, yielded in job order."""
    import multiprocessing as mp
    missing = [p.name for p in policies if not getattr(p, "source", None)]
    if missing:
        raise EvalError(f"workers: policy {missing[0]!r} was not loaded from a --policy value, so a worker "
                        "process cannot load it again; use workers 1")
    with mp.get_context("spawn").Pool(min(ctx.cfg.workers, len(jobs)), _worker_init,
                                      (ctx, [p.source for p in policies])) as pool:
        for res in pool.imap(_worker_scene, jobs):
            bar.update(res.flights)
            yield res


def scene_jobs(by_scene: dict[str, list[int]], workers: int) -> list[tuple[str, list[int]]]:
    """(scene, items) jobs in scene order: a scene each, and a scene's items split in runs when
    there are fewer scenes than workers."""
    pieces = max(1, -(-workers // len(by_scene))) if workers > 1 else 1
    jobs = []
    for scene_id in sorted(by_scene):
        ids = by_scene[scene_id]
        n = -(-len(ids) // min(pieces, len(ids)))
        jobs += [(scene_id, ids[k:k + n]) for k in range(0, len(ids), n)]
    return jobs


def evaluate(manifest_path, policies: list[EvalPolicy], cfg: EvalConfig = EvalConfig(),
             progress: bool = True) -> EvalResult:
    """Every item flown by every policy and seed, answered and judged (see the module docstring);
    the answerer and the judge panel are closed at the end, whatever happens."""
    opened: list = []
    try:
        return _evaluate(manifest_path, policies, cfg, progress, opened)
    finally:
        for a in opened:
            a.close()


def _evaluate(manifest_path, policies: list[EvalPolicy], cfg: EvalConfig, progress: bool,
              opened: list) -> EvalResult:
    import annotators
    from pipeline.errors import manifest_failures

    names = [p.name for p in policies]
    dup = [n for n, c in Counter(names).items() if c > 1]
    if dup:
        raise EvalError(f"--policy: two policies are named {dup[0]!r}; label one: NAME=POLICY")
    m = load_manifest(manifest_path)
    spec = spec_from_manifest(m)
    if cfg.condition:           # the robustness suite: the run's spec under a named condition
        from pipeline.conditions import parse_one
        spec = parse_one(cfg.condition, "condition").apply(spec)
    items = select_items(m, cfg)
    if not items:
        raise EvalError(f"{Path(m['_root']) / 'manifest.json'}: no episodes with QA in split {cfg.split!r}")
    camera = spec.camera.camera()
    cache = Path(m["_root"]) / "cache" / "vlm.sqlite"
    answerer = annotators.build("answerer", spec.annotators.answerer, cache)
    opened.append(answerer)
    panel = annotators.build_panel(spec.annotators.judges, cache)
    opened.append(panel)
    for p in policies:      # a user's policy class need not have every hook of EvalPolicy
        if hasattr(p, "plan_flights"):
            p.plan_flights(len(items) * cfg.seeds * (1 + (cfg.fresh_starts if getattr(p, "navigates", True) else 0)))
    ctx = FlightContext(m=m, spec=spec, cfg=cfg, items=items, camera=camera, fps=float(m.get("fps", spec.output.fps)),
                        plans={p.id: p for p in spec.scene_plans()},
                        plot_ids=frozenset(_spread(items, cfg.plot_episodes)),
                        gif_ids=frozenset(_spread(items, cfg.gif_episodes)))
    merged = _fly_all(ctx, policies, answerer, progress)
    scored = _judge(merged.records, merged.t3, panel)
    seeds = list(range(cfg.seeds))
    out_policies = {p.name: _policy_entry(p, merged.records[p.name], scored, seeds) for p in policies}
    answerer_label = spec.annotators.answerer.label
    result = {
        "format": FORMAT, "run": m.get("name", ""), "spec_hash": m.get("spec_hash", ""),
        "split": cfg.split, "seeds": seeds, "qa": cfg.qa,
        "max_steps": cfg.max_steps or "3x expert frames", "items": len(items),
        "episodes": len({e["id"] for e, _ in items}),
        "answerer": answerer_label, "judges": [j.name for j in panel.judges],
        "stop_threshold": STOP_THRESHOLD,
        "policies": out_policies,
        "terminal_view_answerability": _t3_table(merged, scored, [p for p in policies if p.answers], answerer_label),
        # work that failed and counts against the figures: a rerun retries it (replies that
        # succeeded come from the cache), and ``fgeqa eval`` exits non-zero while any is left
        "lost": {"answers_failed": merged.answers_failed,
                 # distinct answers judged: those no quorum of the panel scored, and those some judge failed on
                 "unscored_answers": sum(not ps.scored for ps in scored.values()),
                 "panel_incomplete_answers": sum(bool(ps.incomplete) for ps in scored.values()),
                 "run_failed_items": manifest_failures(m)},
    }
    agreement = panel.agreement(list(scored.values()))
    if agreement:
        result["judge_agreement"] = _round_tree(agreement)
    return EvalResult(metrics=result, plots=merged.plots, gif=merged.gifs, states=merged.states)


def _fly_all(ctx: FlightContext, policies: list[EvalPolicy], answerer, progress: bool) -> SceneResult:
    """Every scene's flights (in worker processes with ``workers`` > 1), merged in item order,
    whatever the workers: the same bytes out."""
    import torch
    from tqdm import tqdm
    by_scene: dict[str, list[int]] = defaultdict(list)
    for i, (ep, _qa) in enumerate(ctx.items):
        by_scene[ep["scene"]].append(i)
    unknown = [s for s in sorted(by_scene) if s not in ctx.plans]
    if unknown:
        raise EvalError(f"manifest.json: scene {unknown[0]!r} is not in the run's spec")
    merged = SceneResult(records={p.name: [] for p in policies},
                         t3={p.name: defaultdict(list) for p in policies if not p.blind},
                         t3_cat={p.name: defaultdict(lambda: defaultdict(list)) for p in policies if not p.blind})
    bar = tqdm(total=len(ctx.items) * len(policies) * ctx.cfg.seeds, desc="eval", unit="flight", disable=not progress)
    threads = torch.get_num_threads()
    torch.set_num_threads(FLIGHT_THREADS)
    try:
        jobs = scene_jobs(by_scene, ctx.cfg.workers)
        if ctx.cfg.workers > 1 and len(jobs) > 1:
            done = _fly_in_workers(policies, ctx, jobs, bar)
        else:
            done = (fly_scene(ctx, scene_id, ids, policies, answerer, lambda: bar.update(1)) for scene_id, ids in jobs)
        for res in done:
            for name, recs in res.records.items():
                merged.records[name].extend(recs)
            for name, cols in res.t3.items():
                for col, lst in cols.items():
                    merged.t3[name][col].extend(lst)
            for name, cats in res.t3_cat.items():
                for cat, cols in cats.items():
                    for col, lst in cols.items():
                        merged.t3_cat[name][cat][col].extend(lst)
            merged.plots += res.plots
            merged.gifs += res.gifs
            merged.states += res.states
            merged.answers_failed += res.answers_failed
    finally:
        torch.set_num_threads(threads)
        bar.close()
    return merged


def _judge(records: dict, t3: dict, panel) -> dict:
    """The panel's score of every distinct (question, reference, answer) triple, each once."""
    triples = set()
    for recs in records.values():
        for r in recs:
            triples.add((r["question"], r["reference"], r["answer"]))
            triples.add((r["question"], r["reference"], r["answer_shared"]))
    for row in t3.values():
        for lst in row.values():
            triples.update(lst)
    order = sorted(triples)
    return dict(zip(order, panel.score(order))) if order else {}


def _policy_entry(p: EvalPolicy, recs: list[dict], scored: dict, seeds: list[int]) -> dict:
    """A policy's scored flights, per-seed and aggregated metrics (and, for a policy with its own
    answer head, the same with the shared answerer's answers)."""
    for r in recs:
        ps = scored[(r["question"], r["reference"], r["answer"])]
        r["score"], r["scores"], r["correct"] = _r(ps.value), list(ps.scores), bool(ps.correct)
        r["scored"], r["panel_incomplete"] = ps.scored, ps.incomplete
        r["success"] = bool(r["detected"] and r["correct"])
        sh = scored[(r["question"], r["reference"], r["answer_shared"])]
        r["score_shared"], r["correct_shared"] = _r(sh.value), bool(sh.correct)
        r["scored_shared"], r["panel_incomplete_shared"] = sh.scored, sh.incomplete

    def per_seed(rs):
        return [metrics.summarize([r for r in rs if r["seed"] == s], p.navigates) for s in seeds]

    def rounded(ss):
        return [{k: _r(v) if isinstance(v, float) else v for k, v in s.items()} for s in ss]

    ps_ = per_seed(recs)
    entry = {"type": _policy_type(p), "navigates": p.navigates, "answers": "own" if p.answers else
             ("blind" if p.blind else "shared"),
             "per_seed": rounded(ps_),
             "summary": _round_tree(metrics.aggregate(ps_)),
             "per_category": _round_tree(metrics.per_category(recs)),
             "end_reasons": dict(sorted(Counter(r["end"] for r in recs).items())),
             "collided_with": dict(sorted(Counter(r["collided_with"] for r in recs if r["collided"]).items())),
             "episodes": recs}
    if p.answers:
        alt = [dict(r, score=r["score_shared"], correct=r["correct_shared"], scored=r["scored_shared"],
                    panel_incomplete=r["panel_incomplete_shared"]) for r in recs]
        alt_seed = per_seed(alt)
        entry["shared_answerer"] = {"per_seed": rounded(alt_seed), "summary": _round_tree(metrics.aggregate(alt_seed))}
    return entry


def _t3_table(merged: SceneResult, scored: dict, own_heads: list, answerer_label: str) -> dict:
    """Table 3: for each view source, the answers of each answerer on the same frozen terminal
    views, overall and per question category."""
    t3_out = {"answerers": ["shared", "blind"] + [c for h in own_heads for c in (h.name, f"{h.name}:blind")],
              "answerer_labels": {"shared": answerer_label, "blind": f"{answerer_label}, no image",
                                  **{h.name: f"{h.name} (own head)" for h in own_heads},
                                  **{f"{h.name}:blind": f"{h.name} (own head), no image" for h in own_heads}},
              "rows": {}}

    def t3_cols(row):
        cols = {a: metrics.answer_summary([scored[t] for t in lst]) for a, lst in row.items()}
        seeing = [c for a, c in cols.items() if a != "blind" and not a.endswith(":blind") and c["qas"] is not None]
        cols["mean"] = {"qas": sum(c["qas"] for c in seeing) / len(seeing) if seeing else None,
                        "qac": sum(c["qac"] for c in seeing) / len(seeing) if seeing else None}
        return _round_tree(cols)

    for src, row in merged.t3.items():
        t3_out["rows"][src] = t3_cols(row)
    t3_out["by_category"] = {src: {cat: t3_cols(row) for cat, row in sorted(cats.items())}
                             for src, cats in merged.t3_cat.items()}
    return t3_out


def _round_tree(x, nd=4):
    if isinstance(x, float):
        return None if math.isnan(x) else round(x, nd)
    if isinstance(x, dict):
        return {k: _round_tree(v, nd) for k, v in x.items()}
    if isinstance(x, list):
        return [_round_tree(v, nd) for v in x]
    return x
