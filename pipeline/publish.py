"""Publishing: the kept episodes, with their QA, into bounded MCAP shards and ``manifest.json``.

An episode is published when it has at least one QA left after the filters and no reviewer
marked it defective (nothing is deleted: its stage-4 recording stays). Splits are by target: a
deterministic share of targets is test, another val, the rest train, so a test target never
appears in training. Episodes are ordered by id and packed ``episodes_per_shard`` to a shard, so
the bytes do not depend on which worker rendered what. Shards go to ``shards.new/`` first; the
manifest is replaced last, so a manifest never lists an incomplete shard.
"""
from __future__ import annotations

from collections import Counter
import hashlib
import json
import os
import shutil
import time
from pathlib import Path

import numpy as np

from .files import sha256_file, write_json_atomic
from .manifest import FORMAT
from .run_folder import AGGREGATE, ENDPOINTS, QA, STAGE_FOLDERS, TRAJECTORIES
from .shards import ShardReader, ShardWriter
from .spec import derive_seed
from .stage import CODE_VERSION, RunContext, StageReport, Step, record_digest, source_digest


def assign_splits(targets: dict[str, str], spec) -> dict[str, str]:
    """Targets (id -> target category) into test / val / train, stratified by category.

    Within each category the targets are ordered by a hash of (seed, id) and the i-th of n gets
    the position (i + u) / n, u a second hash in [0, 1); all targets sorted by position, the
    first ``splits.test`` share is test, the next ``splits.val`` val. Every category thus spreads
    evenly over the ranking: the held-out shares hold per category, and a category with two or
    more targets keeps at least one in training while less than half is held out (a category
    with a single target may fall in either)."""
    def h(t: str, what: str) -> int:
        return derive_seed(spec.seed, what, t)

    by_cat: dict[str, list[str]] = {}
    for t, c in targets.items():
        by_cat.setdefault(c, []).append(t)
    position = {}
    for members in by_cat.values():
        members.sort(key=lambda t: h(t, "split"))
        for i, t in enumerate(members):
            position[t] = (i + h(t, "split-offset") / 2 ** 63) / len(members)
    ranked = sorted(targets, key=lambda t: (position[t], h(t, "split")))
    n = len(ranked)
    n_test = int(round(spec.splits.test * n))
    n_val = int(round(spec.splits.val * n))
    if spec.splits.test > 0 and n >= 3:
        n_test = max(1, n_test)
    out = {}
    for i, t in enumerate(ranked):
        out[t] = "test" if i < n_test else ("val" if i < n_test + n_val else "train")
    return out


def physical_target(unit) -> str:
    """What a split keeps together: a procedural target is its own (each scene is new geometry);
    the copies of a user scene file's target are one (the file fixes the geometry)."""
    return f"{unit.plan.environment}/t{unit.index}" if unit.plan.scene_file else unit.id


def _stats(x: np.ndarray) -> dict:
    return {"mean": x.mean(0).tolist(), "std": x.std(0).tolist(), "min": x.min(0).tolist(),
            "max": x.max(0).tolist(), "q01": np.quantile(x, 0.01, axis=0).tolist(),
            "q99": np.quantile(x, 0.99, axis=0).tolist(), "count": int(len(x))}


class Publish(Step):
    """The last step: every published episode into shards, and the manifest. It copies the whole
    spec into the manifest, so it reads all of it."""

    name = "publish"
    title = "publish shards + manifest"
    reads = ("*",)
    # of those, the fields that shape the episodes and shards it writes (the rest it only copies
    # into the manifest): a change to one of them replaces the published dataset
    dataset_reads = ("seed", "camera", "splits", "output", "generic_vqa")

    def run(self, ctx: RunContext, units):
        t0 = time.perf_counter()
        from .flights.units import real_units   # flights imported into this run publish with it
        known = {u.id for u in units}
        units = list(units) + [u for u in real_units(ctx.folder) if u.id not in known]
        pub = publish(ctx, units, self)
        return StageReport(self.title, done=1 if pub["written"] else 0, skipped=0 if pub["written"] else 1,
                           frames=pub["frames"], kept=pub["episodes"], dropped=pub["dropped"],
                           wall_s=time.perf_counter() - t0)


def publish(ctx: RunContext, units, step: Publish) -> dict:
    spec, folder = ctx.spec, ctx.folder
    recs4 = {u.id: ctx.record(TRAJECTORIES, u.id) for u in units}
    recs5 = {u.id: ctx.record(QA, u.id) for u in units}
    # the expert corrections of visited states (``pipeline.stages.aggregate``), where the spec asks
    recs6 = {u.id: ctx.record(AGGREGATE, u.id) or {} for u in units} if spec.aggregate.states else {}
    review = ctx.decisions("episodes")
    vqa_key = ""
    if spec.generic_vqa.json:
        vqa_key = sha256_file(Path(spec.base_dir) / spec.generic_vqa.json)
    digests = [(u.id, record_digest(recs4[u.id]), record_digest(recs5[u.id])) for u in units]
    if recs6:
        digests = [d + (record_digest(recs6[d[0]]),) for d in digests]
    key = hashlib.sha256(json.dumps([CODE_VERSION, source_digest(("pipeline.publish", "pipeline.shards")),
                                     spec.part_hash(*step.reads), digests,
                                     review.digest(), vqa_key]).encode()).hexdigest()
    manifest_path = folder.manifest_path
    if manifest_path.is_file():
        try:
            old = json.loads(manifest_path.read_text())
        except json.JSONDecodeError:
            old = {}
        if old.get("publish_key") == key and all((folder.root / s["path"]).is_file() for s in old.get("shards", [])):
            return {"written": False, "episodes": len(old["episodes"]),
                    "frames": sum(s["frames"] for s in old["shards"]), "dropped": old.get("publish_dropped", {})}

    dropped: dict[str, int] = {}
    chosen = []   # (episode id, unit id, episode meta, qa, review decision, stage of its recording)
    for u in units:
        sources = [(TRAJECTORIES, recs4[u.id], recs5[u.id]["qa"])]
        if recs6.get(u.id):
            sources.append((AGGREGATE, recs6[u.id], recs6[u.id]["qa"]))
        for stage, rec, qa in sources:
            for e in rec["episodes"]:
                d = review.get(e["id"], e.get("trajectory_sha256"))
                if d is not None and d["decision"] == "defective":
                    dropped["defective"] = dropped.get("defective", 0) + 1
                elif not qa.get(e["id"]):
                    dropped["no_qa_left"] = dropped.get("no_qa_left", 0) + 1
                else:
                    chosen.append((e["id"], u.id, e, qa[e["id"]], d, stage))
    chosen.sort(key=lambda c: c[0])
    # only targets with an episode to publish take a place in the split
    # a physical target takes one place in the split: the copies of a user scene's target (a
    # scene_file with scenes > 1 is the same geometry each time) all fall in one split
    group = {u.id: physical_target(u) for u in units}
    by_group = {group[uid]: e.get("target_category", "") for _, uid, e, *_ in chosen}
    group_split = assign_splits(by_group, spec)
    splits = {uid: group_split[group[uid]] for _, uid, *_ in chosen}
    copies = {}
    for uid in sorted(splits):
        copies.setdefault(group[uid], []).append(uid)
    copies = {g: us for g, us in sorted(copies.items()) if len(us) > 1}
    reviewers = {c["id"]: c["reviewer"] for u in units
                 for c in (ctx.record(ENDPOINTS, u.id) or {}).get("candidates", [])}

    new_dir = folder.new_shards_dir
    shutil.rmtree(new_dir, ignore_errors=True)
    new_dir.mkdir(parents=True)
    per = spec.output.episodes_per_shard
    shards, episodes = [], []
    states_train, actions_train, states_all, actions_all = [], [], [], []
    readers: dict[str, ShardReader] = {}
    try:
        for s0 in range(0, len(chosen), per):
            name = folder.shard_name(s0 // per)
            rel = folder.shard_rel(name)
            nframes = 0
            batch = chosen[s0:s0 + per]
            with ShardWriter(new_dir / name, ctx.camera(), spec.output.fps) as w:
                for eid, uid, e, qa, d, stage in batch:
                    if (stage, uid) not in readers:
                        rec = recs4[uid] if stage == TRAJECTORIES else recs6[uid]
                        readers[(stage, uid)] = ShardReader(folder.path(stage, rec["mcap"]))
                    ep = readers[(stage, uid)].episode(eid)
                    clean_qa = [{k: q[k] for k in ("id", "category", "question", "answer", "reasoning", "evidence", "reviewer")}
                                for q in qa]
                    ep.qa = clean_qa
                    ep.meta = {k: v for k, v in ep.meta.items() if k not in ("frames", "fps", "t0_ns")}
                    ep.meta["split"] = splits[uid]
                    w.write_episode(ep)
                    nframes += len(ep)
                    episodes.append(dict(e, shard=rel, split=splits[uid], fps=spec.output.fps, qa=clean_qa,
                                         domain=e.get("domain", "sim"),
                                         endpoint_reviewer=reviewers[e["endpoint"]],
                                         episode_reviewer=",".join(d.get("reviewers", [])) if d else "auto"))
                    # a correction's first frame is the flight's start, not a labelled state
                    lf = int(e.get("label_from", 0))
                    (states_train if splits[uid] == "train" else states_all).append(ep.states[lf:])
                    (actions_train if splits[uid] == "train" else actions_all).append(ep.actions[lf:])
            shards.append({"path": rel, "episodes": len(batch), "frames": nframes})
    finally:
        for r in readers.values():
            r.close()
    for s in shards:
        p = new_dir / Path(s["path"]).name
        s["sha256"] = sha256_file(p)
        s["bytes"] = p.stat().st_size

    vqa = None
    if spec.generic_vqa.json:
        from annotators.generic_vqa import build_vqa_shard
        info = build_vqa_shard(Path(spec.base_dir) / spec.generic_vqa.json, Path(spec.base_dir) / spec.generic_vqa.images,
                               new_dir / folder.GENERIC_VQA, max_samples=spec.generic_vqa.max_samples)
        vqa = {"path": folder.shard_rel(folder.GENERIC_VQA), "sha256": sha256_file(new_dir / folder.GENERIC_VQA),
               "samples": info["samples"], "dropped": info["dropped"]}

    src_s = states_train or states_all
    src_a = actions_train or actions_all
    stats = {}
    if src_s:
        stats = {"observation.state": _stats(np.concatenate(src_s)), "action": _stats(np.concatenate(src_a)),
                 "source_split": "train" if states_train else "all"}
    stage_counts = {}
    for stage in STAGE_FOLDERS:
        report = StageReport(stage)
        for u in units:
            report.merge((ctx.record(stage, u.id) or {}).get("summary", {}))
        stage_counts[stage] = {"kept": report.kept, "dropped": report.dropped, "failed": report.failed,
                               **report.tallies}
    if recs6:
        report = StageReport(AGGREGATE)
        for rec in recs6.values():
            report.merge(rec.get("summary", {}))
        stage_counts[AGGREGATE] = {"kept": report.kept, "dropped": report.dropped, "failed": report.failed,
                                   **report.tallies}
    stage_counts["publish"] = {"kept": len(episodes), "dropped": dropped}
    manifest = {"format": FORMAT, "name": spec.name, "spec": spec.to_dict(), "spec_hash": spec.hash(),
                "spec_dir": spec.base_dir,
                "camera": {"width": spec.camera.width, "height": spec.camera.height, "fov_deg": spec.camera.fov_deg},
                "fps": spec.output.fps, "shards": shards, "episodes": episodes, "generic_vqa": vqa,
                "splits": {t: s for t, s in sorted(splits.items())}, "split_groups": copies,
                "stages": stage_counts, "stats": stats,
                "domains": dict(sorted(Counter(e["domain"] for e in episodes).items())),
                "publish_key": key, "publish_dropped": dropped}
    # swap in: no manifest while the shard folder is replaced, the new manifest last
    manifest_path.unlink(missing_ok=True)
    old_dir = folder.shards_dir
    if old_dir.exists():
        shutil.rmtree(old_dir)
    os.replace(new_dir, old_dir)
    write_json_atomic(manifest_path, manifest)
    return {"written": True, "episodes": len(episodes), "frames": sum(s["frames"] for s in shards), "dropped": dropped}
