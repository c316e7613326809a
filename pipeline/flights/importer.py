"""Each flight becomes one unit of the run folder, written in the layout the five stages write.

A flight ``ID`` is the unit ``real-ID/t0`` (its one "target"), with

- stage 1: its initial frame as the start view ``real-ID/t0/start0``;
- stage 3: its terminal frame as the one selected endpoint ``real-ID/t0/c00``, reviewed by the pilot;
- stage 4: the episode ``real-ID/t0/start0/e00`` in the unit's MCAP, with ``domain: real``, the
  camera's intrinsics and the provenance (sha256 of each source, the parser, offset and trim);
- stage 5: the QA from the pilot's sheet or a backend on the terminal frame, the counterfactual on
  the initial frame (``curation``), and the reviewers' QA decisions applied as stage 5 applies them.

So ``fgeqa review qa|episodes``, publish, ``verify``, ``export`` and ``train`` read a real flight
as they read a simulated target. The stage-5 record is written last: it marks the flight imported,
and its ``key`` (the flight's entry, the sources' hashes, the importer's code, the QA decisions
about it) lets a rerun skip what did not change. A flight that fails leaves no record (and any
earlier import of it is withdrawn, so the dataset never holds a flight the file no longer yields).
Each record lists the files the importer wrote for it (``files``, relative to its stage folder);
withdrawing a flight removes those files and nothing else, and a flight that fails half-way
removes the files it had written.
Publishing then goes through ``pipeline.publish.publish``, as ``fgeqa run`` does.
"""
from __future__ import annotations

import dataclasses
import fcntl
import hashlib
import json
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..decisions import content_hash
from ..files import sha256_file, write_atomic, write_json_atomic
from ..geometry import Pose
from ..run_folder import ENDPOINTS, INITIAL_VIEWS, QA, STAGE_FOLDERS, TRAJECTORIES, RunFolder
from ..shards import Episode, ShardWriter
from ..spec import CameraSpec, EnvironmentSpec, OutputSpec, Spec
from ..stage import CODE_VERSION, RunContext, source_digest
from ..trajectory import HOVER_FRAMES, label_stop
from ..views import load_view, pose_to_list, save_view
from .align import align, decode_frames, output_camera, probe_video, source_hfov_deg
from .config import FlightsFile, FlightSpec
from .curation import Curators
from .units import DOMAIN, real_units, unit_id
from . import SCENE_PREFIX
from .telemetry import FlightError

FLIGHTS_COPY = "flights.yaml"     # the flights file as imported, in the run folder
CODE = ("pipeline.flights", "pipeline.trajectory", "pipeline.shards", "pipeline.geometry")


def parse_telemetry(ff: FlightsFile, f: FlightSpec):
    """The flight's log parsed by its format, with what the flights file says about reading it."""
    from .csv import parse_csv
    from .srt import parse_srt
    from .ulog import parse_ulog
    path = ff.path(f.telemetry)
    if f.format == "srt":
        near = (f.target.lat, f.target.lon) if f.target.local is None else None
        return parse_srt(path, f.altitude, f.gps_order, near, f.home_altitude_m, f.recording)
    if f.format == "ulog":
        return parse_ulog(path, f.altitude, f.home_altitude_m)
    return parse_csv(path, f.altitude)


@dataclass
class FlightReport:
    flight: str
    status: str              # "imported" | "skipped" (unchanged since the last import) | "failed"
    frames: int = 0
    seconds: float = 0.0
    message: str = ""


@dataclass
class ImportSummary:
    reports: list[FlightReport] = field(default_factory=list)
    published: dict = field(default_factory=dict)

    def count(self, status: str) -> int:
        return sum(r.status == status for r in self.reports)

    def table(self) -> str:
        w = max([24] + [len(r.flight) for r in self.reports])
        lines = [f"{'flight':<{w}} {'status':<9} {'frames':>6} {'s':>6}  note"]
        for r in self.reports:
            lines.append(f"{r.flight:<{w}} {r.status:<9} {r.frames:>6} {r.seconds:>6.1f}  {r.message}")
        lines.append(f"flights: {self.count('imported')} imported, {self.count('skipped')} skipped (unchanged), "
                     f"{self.count('failed')} failed")
        return "\n".join(lines)


def _flight_key(ff: FlightsFile, f: FlightSpec, hashes: dict, decisions_digest: list) -> str:
    return hashlib.sha256(json.dumps([CODE_VERSION, source_digest(CODE), dataclasses.asdict(f),
                                      dataclasses.asdict(ff.frames), dataclasses.asdict(ff.checks),
                                      ff.qa_generation, ff.counterfactual, ff.vlm.identity(), hashes,
                                      decisions_digest],
                                     sort_keys=True).encode()).hexdigest()


def _remove_files(folder: RunFolder, stage: str, rels) -> None:
    """Remove files a flight's import wrote (paths relative to the stage folder), and the unit's
    folder when that leaves it empty."""
    base = folder.stage_dir(stage).resolve()
    for rel in rels:
        path = (base / rel).resolve()
        if base not in path.parents:        # a record's path never leaves its stage folder
            continue
        path.unlink(missing_ok=True)
        if path.parent != base and path.parent.is_dir() and not any(path.parent.iterdir()):
            path.parent.rmdir()


def _withdraw(folder: RunFolder, uid: str) -> None:
    """Remove a flight's records (the stage-5 one first) and the files the importer recorded in
    them, so it leaves the dataset. Only a real flight's records are read for files."""
    for stage in reversed(STAGE_FOLDERS):
        rec = folder.record(stage, uid)
        folder.record_path(stage, uid).unlink(missing_ok=True)
        if rec is not None and rec.get("domain") == DOMAIN:
            _remove_files(folder, stage, rec.get("files", ()))


def _labelled(poses: list[Pose]):
    """States, commands and actions as the simulated episodes label them (stop ramp, then hover)."""
    cmds, acts = label_stop(list(poses))
    poses = list(poses) + [poses[-1]] * HOVER_FRAMES
    return poses, np.array([p.state() for p in poses]), cmds, acts


def import_flight(ff: FlightsFile, f: FlightSpec, folder: RunFolder, key: str, hashes: dict, decisions: dict,
                  curators: Curators, max_answer_chars: int) -> int:
    """Write one flight's unit; returns its frame count. Raises FlightError before any record."""
    from ..stages.trajectories import trajectory_hash
    uid = unit_id(f.id)
    start_id, end_id = f"{uid}/start0", f"{uid}/c00"
    eid = f"{start_id}/e00"
    t0 = time.perf_counter()
    info = probe_video(ff.path(f.video))
    tel = parse_telemetry(ff, f)
    al = align(tel, f, ff.frames, ff.checks, info)
    poses, states, cmds, acts = _labelled(al.poses)
    # what a reviewer of the episode judges: the flight as the pilot's trim gives it
    judged = trajectory_hash(states, cmds, acts)
    moved = decisions["episodes"].get(eid, judged)
    times = al.times
    if moved is not None and moved["decision"] == "terminal":
        k = int(moved["frame"])
        if not 1 <= k < len(al.poses):
            raise FlightError(f"{folder.review_log('episodes')}: {eid}: field 'frame': terminal frame {k} is outside "
                              f"the flight's frames 1..{len(al.poses) - 1} (decided by {', '.join(moved['reviewers'])})")
        times = al.times[:k + 1]
        poses, states, cmds, acts = _labelled(al.poses[:k + 1])
    images = decode_frames(ff.path(f.video), times, ff.frames, info)
    images += [images[-1]] * HOVER_FRAMES
    hfov, cam_source = source_hfov_deg(f, tel, info)
    cam = output_camera(hfov, info, ff.frames)
    path_len = float(np.linalg.norm(np.diff(states[:, :3], axis=0), axis=1).sum())
    camera_meta = {"width": cam.width, "height": cam.height, "fov_deg": round(cam.fov_deg, 6),
                   "K": [round(float(v), 6) for v in cam.intrinsics().ravel()], "source": cam_source,
                   "source_hfov_deg": round(hfov, 6), "source_size": [info.width, info.height]}
    provenance = {"sources": [{"role": "video", "path": f.video, "sha256": hashes["video"]},
                              {"role": "telemetry", "path": f.telemetry, "sha256": hashes["telemetry"]}],
                  "parser": tel.parser, "offset_s": f.offset_s, "trim_in_s": f.trim_in_s,
                  "trim_out_s": round(float(times[-1]), 6),
                  "terminal_moved": {"frame": int(moved["frame"]), "by": moved["reviewers"]}
                  if moved is not None and moved["decision"] == "terminal" else None, "altitude": tel.altitude_source,
                  "attitude": al.attitude, "video_fps": info.fps, "telemetry": tel.notes,
                  "home": list(tel.home) if tel.home else None}
    meta = {"id": eid, "scene": uid.split("/")[0], "environment": f.environment, "target": uid,
            "target_category": f.target.category, "start": start_id, "yaw_offset_deg": 0.0,
            "endpoint": end_id, "perturbed": False, "perturbed_at": -1, "variant": "pilot",
            "path_length_m": round(path_len, 6), "domain": DOMAIN, "flight": f.id, "camera": camera_meta,
            "provenance": provenance}
    # files first (each atomic), records after them, the stage-5 record last
    start_rel = folder.unit_file(INITIAL_VIEWS, uid, "start0.jpg")
    end_rel = folder.unit_file(ENDPOINTS, uid, "c00.jpg")
    mcap_rel = folder.unit_file(TRAJECTORIES, uid, suffix=".mcap")
    written = {INITIAL_VIEWS: [start_rel], ENDPOINTS: [end_rel], TRAJECTORIES: [mcap_rel]}
    dist = float(np.linalg.norm(al.target - poses[-1].position))
    d0 = float(np.linalg.norm(al.target - poses[0].position))
    try:
        save_view(folder.path(INITIAL_VIEWS, start_rel), images[0])
        render_sha = save_view(folder.path(ENDPOINTS, end_rel), images[-1])
        mcap = folder.path(TRAJECTORIES, mcap_rel)
        with ShardWriter(mcap, cam, ff.frames.fps) as w:
            w.write_episode(Episode(meta=meta, frames=images, states=states, commands=cmds, actions=acts))

        # -- QA (pilot's sheet, VLM or OCR on the terminal frame), the reviewers' decisions, the counterfactual
        terminal = curators.view(load_view(folder.path(ENDPOINTS, end_rel)), poses[-1], cam, f, end_id)
        initial = curators.view(load_view(folder.path(INITIAL_VIEWS, start_rel)), poses[0], cam, f, start_id)
        generated, source = curators.generate(f, terminal, uid, max_answer_chars)
        kept, gen_rec, dropped, survivors = [], [], {}, []
        for qa in generated:
            content = content_hash(qa.question, qa.answer)
            filters = {"self_consistency": {"ok": True, "failed": False, "source": source,
                                            "reason": "the pilot's own answer" if f.qa else "made from the terminal frame"}}
            d = decisions["qa"].get(qa.id, content)
            filters["human"] = dict(d) if d is not None else {"decision": "auto"}
            gen_rec.append({"endpoint": end_id, "id": qa.id, "category": qa.category, "question": qa.question,
                            "answer": qa.answer, "reasoning": qa.reasoning, "filters": dict(filters), "content": content})
            if d is not None and d["decision"] == "reject":
                dropped["rejected_by_reviewer"] = dropped.get("rejected_by_reviewer", 0) + 1
                continue
            if d is not None and d["decision"] == "correct" and d.get("answer"):
                qa = dataclasses.replace(qa, answer=d["answer"])
            reviewer = (",".join(d.get("reviewers", [])) or "human") if d is not None else source
            survivors.append((qa, filters, reviewer))
        for (qa, filters, reviewer), cf in zip(survivors, curators.counterfactual(f, initial, [q for q, _, _ in survivors])):
            if cf["ok"]:
                dropped["answerable_from_initial_view"] = dropped.get("answerable_from_initial_view", 0) + 1
                continue
            kept.append({"id": qa.id, "category": qa.category, "question": qa.question, "answer": qa.answer,
                         "reasoning": qa.reasoning, "evidence": qa.evidence, "reviewer": reviewer,
                         "filters": dict(filters, counterfactual=cf)})

        frames = len(images)
        episode = dict(meta, frames=frames, trajectory_sha256=judged)
        common = {"unit": uid, "domain": DOMAIN, "environment": f.environment, "flight": f.id}
        start_view = {"id": start_id, "pose": pose_to_list(poses[0]), "image": start_rel, "yaw_offset_deg": 0.0,
                      "evidence": {"distance": round(d0, 6)}}
        candidate = {"id": end_id, "index": 0, "pose": pose_to_list(poses[-1]), "image": end_rel,
                     "render_sha256": render_sha, "reviewer": "pilot", "source": "terminal frame",
                     "evidence": {"distance": round(dist, 6), "parts": {}}}
        folder.write_record(INITIAL_VIEWS, uid, dict(common, key=key, views=[start_view], files=written[INITIAL_VIEWS],
                                                     summary={"kept": 1}))
        folder.write_record(ENDPOINTS, uid, dict(common, key=key, candidates=[candidate], selected=[0],
                                                 files=written[ENDPOINTS], summary={"kept": 1}))
        folder.write_record(TRAJECTORIES, uid, dict(common, key=key, episodes=[episode], mcap=mcap_rel,
                                                    files=written[TRAJECTORIES],
                                                    sha256=sha256_file(mcap),
                                                    timing={"import_s": time.perf_counter() - t0},
                                                    summary={"kept": 1, "frames": frames, "dropped": {}}))
        folder.write_record(QA, uid, dict(common, key=key, qa={eid: kept}, generated=gen_rec, failures=[],
                                          summary={"kept": len(kept), "dropped": dropped, "failed": 0}))
    except FlightError:         # a backend failed half-way: the files written so far go too
        for stage, rels in written.items():
            _remove_files(folder, stage, rels)
        raise
    return frames


def _is_simulated_run(folder: RunFolder) -> bool:
    return any(not u.startswith(SCENE_PREFIX) for u in folder.units(TRAJECTORIES))


def run_spec(ff: FlightsFile, folder: RunFolder, first_camera) -> tuple[Spec, bool]:
    """The spec publish runs under: the simulated run's own when RUN holds one (a mixed run),
    else one made from the flights file."""
    from ..spec import GenericVQASpec, SpecError, load_spec
    if _is_simulated_run(folder) and folder.spec_path.is_file():
        try:
            return load_spec(folder.spec_path), True
        except SpecError as e:
            from ..errors import UserError
            raise UserError(str(e)) from None
    cam = first_camera or CameraSpec(width=ff.frames.width, height=ff.frames.height)
    spec = Spec(name=ff.name, seed=ff.seed, environments=(EnvironmentSpec(DOMAIN),), camera=cam,
                splits=ff.splits, output=OutputSpec(episodes_per_shard=ff.episodes_per_shard, fps=ff.frames.fps),
                generic_vqa=ff.generic_vqa if ff.generic_vqa.json else GenericVQASpec())
    return dataclasses.replace(spec, base_dir=ff.base_dir), False


def import_flights(ff: FlightsFile, out: str | Path, progress: bool = True, publish_run: bool = True) -> ImportSummary:
    from tqdm import tqdm

    from ..decisions import load
    from ..publish import Publish, publish
    from ..runner import RunLocked
    from ..world.scene import MAX_ANSWER_CHARS
    folder = RunFolder(out)
    folder.root.mkdir(parents=True, exist_ok=True)
    lock = open(folder.lock_path, "w")
    try:
        fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        lock.close()
        raise RunLocked(f"{folder.root}: another fgeqa run or import is using this folder") from None
    summary = ImportSummary()
    try:
        mixed = _is_simulated_run(folder)
        if mixed:   # a simulated run's frames have its camera's size: the real ones are made to match
            from ..spec import load_spec
            c = load_spec(folder.spec_path).camera
            ff = dataclasses.replace(ff, frames=dataclasses.replace(ff.frames, width=c.width, height=c.height))
        decisions = {kind: load(folder.root, kind) for kind in ("qa", "episodes")}
        curators = Curators(ff, folder.cache_path)
        try:
            bar = tqdm(ff.flights, desc="import flights", unit="flight", disable=not progress)
            for f in bar:
                uid = unit_id(f.id)
                t0 = time.perf_counter()
                hashes = {"video": sha256_file(ff.path(f.video)), "telemetry": sha256_file(ff.path(f.telemetry))}
                key = _flight_key(ff, f, hashes, [decisions[k].digest(uid) for k in sorted(decisions)])
                rec = folder.record(QA, uid)
                if rec is not None and rec.get("key") == key and all(
                        (folder.record(s, uid) or {}).get("key") == key for s in (INITIAL_VIEWS, ENDPOINTS, TRAJECTORIES)):
                    summary.reports.append(FlightReport(f.id, "skipped", sum(e["frames"] for e in folder.record(
                        TRAJECTORIES, uid)["episodes"]), 0.0, "unchanged since the last import"))
                    continue
                _withdraw(folder, uid)
                try:
                    n = import_flight(ff, f, folder, key, hashes, decisions, curators, MAX_ANSWER_CHARS)
                except FlightError as e:
                    _withdraw(folder, uid)
                    summary.reports.append(FlightReport(f.id, "failed", 0, time.perf_counter() - t0, str(e)))
                    continue
                summary.reports.append(FlightReport(f.id, "imported", n, time.perf_counter() - t0))
        finally:
            curators.close()
        write_atomic(folder.root / FLIGHTS_COPY, _flights_yaml(ff))
        if publish_run:
            units = real_units(folder)
            first = next((folder.record(TRAJECTORIES, u.id)["episodes"][0]["camera"] for u in units), None)
            cam = CameraSpec(width=first["width"], height=first["height"], fov_deg=first["fov_deg"]) if first else None
            spec, mixed = run_spec(ff, folder, cam)
            ctx = RunContext(spec, folder.root)
            if mixed:
                from ..stage import units_of
                units = units_of(spec) + units
            summary.published = publish(ctx, units, Publish()) if units else {}
            write_json_atomic(folder.root / "import_report.json",
                              {"flights": [dataclasses.asdict(r) for r in summary.reports], "mixed": mixed})
    finally:
        fcntl.flock(lock, fcntl.LOCK_UN)
        lock.close()
    return summary


def _flights_yaml(ff: FlightsFile) -> str:
    import yaml
    d = dataclasses.asdict(ff)
    d.pop("base_dir")
    return yaml.safe_dump(d, sort_keys=True)


def poses_of(folder: RunFolder, flight_id: str) -> list[Pose]:
    """The imported poses of one flight (as its stage-4 recording stores them)."""
    from ..shards import ShardReader
    uid = unit_id(flight_id)
    rec = folder.record(TRAJECTORIES, uid)
    with ShardReader(folder.path(TRAJECTORIES, rec["mcap"])) as r:
        return r.episode(rec["episodes"][0]["id"], images=False).poses()
