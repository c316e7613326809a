"""The camera model and the weather: a contact sheet of every condition at every severity, and
stage 4's frame rate with every effect on beside the clean renderer's.

- ``python -m bench conditions`` measures, on the smoke spec's scenes, frames per second of what
  stage 4 does per frame (``World.render`` with the episode's ``Shot``, then the shard's JPEG),
  clean and with every effect on at once (each condition's severity-3 values, plus vignetting
  and the camera's own JPEG), the two interleaved frame by frame over the same flights in one
  run (CPU time, robust to other work on the cores); and writes ``docs/conditions_sheet.jpg``.
- ``contact_sheet(path)`` alone draws the sheet: one row per condition, one column per severity,
  each cell the same moving frame of a flight to a licence plate (so blur has motion), with the
  sun put 20 degrees off the camera's axis in the flare row (flare needs the sun near the view).
"""
from __future__ import annotations

import dataclasses
import math
import statistics
import time
from pathlib import Path

import cv2
import numpy as np

from bench import cpu_model
from pipeline.conditions import SEVERITIES, TABLE, Condition
from pipeline.geometry import Pose
from pipeline.shards import encode_jpeg
from pipeline.spec import derive_seed, load_spec
from pipeline.trajectory import plan_flight
from pipeline.wind import gusts_for
from pipeline.world import build_scene, open_world
from pipeline.world.sensor import Shot

ROOT = Path(__file__).resolve().parent.parent
COMMAND = "python -m bench conditions"
SPEC = ROOT / "manifests" / "smoke.yaml"
SHEET = ROOT / "docs" / "conditions_sheet.jpg"
# the sheet's flight: smoke.yaml's urban block, from its first start to the endpoint that reads
# the car's plate (stage 3 picks it), shown BEFORE_ARRIVAL frames before it arrives
SHEET_SCENE = "urban_block-000"
SHEET_START = Pose(0.029529933, 14.420380901, 6.663157252, -1.94218035, -0.494520528)
SHEET_END = Pose(-1.181242223, 5.467315838, 0.757055236, -2.768908047, -0.261799388)
BEFORE_ARRIVAL = 17            # still closing in at ~1.2 m/s, so blur has motion to show
SUN_UP_DEG, SUN_RIGHT_DEG = 26.0, 24.0   # the flare row's sun, off the camera's axis
EVERYTHING = ("noise", "blur", "exposure", "flare", "fog", "dusk")


def everything_on(spec):
    """Every effect on at once: each condition's severity-3 fields, plus vignetting and the
    camera's own JPEG (the dusk row's sun and the flare row's both set it: the later wins)."""
    for name in EVERYTHING:
        spec = Condition(name, 3).apply(spec)
    sensor = dataclasses.replace(spec.camera.sensor, vignetting=(0.3, 0.3), jpeg_quality=(70, 70))
    return dataclasses.replace(spec, camera=dataclasses.replace(spec.camera, sensor=sensor))


def _plan(spec):
    return next(p for p in spec.scene_plans() if p.id == SHEET_SCENE)


def _flight(spec, scene):
    target = scene.targets[0]
    return plan_flight(SHEET_START, SHEET_END, target.centre, spec.uav, spec.output.fps)


def _cell(spec, condition: Condition, sun_ahead: bool = False) -> np.ndarray:
    spec = condition.apply(spec)
    plan = _plan(spec)
    scene = build_scene(plan, spec)
    flight = _flight(spec, scene)
    poses = flight.poses
    k = len(poses) - 1 - 3 - BEFORE_ARRIVAL     # 3 hover frames at the end
    if sun_ahead:
        lit = scene.lighting
        # up and to the right of the axis, where this view sees open sky
        el = poses[k].pitch + math.radians(SUN_UP_DEG)
        az = poses[k].yaw - math.radians(SUN_RIGHT_DEG)
        lit = dataclasses.replace(lit, sun_direction=(math.cos(el) * math.cos(az), math.cos(el) * math.sin(az), math.sin(el)))
        scene = dataclasses.replace(scene, lighting=lit)
    gusts = gusts_for(spec.uav.wind, derive_seed(spec.seed, "wind", "sheet"), spec.output.fps)
    if gusts is not None:
        flown = [gusts.push(p) for p in poses[: k + 1]]
        poses = flown + poses[k + 1:]
    rng = np.random.default_rng(derive_seed(spec.seed, "sensor", "sheet"))
    draw = spec.camera.sensor.draw(rng)
    shot = Shot(draw, derive_seed(spec.seed, "sensor-noise", "sheet"), poses[k - 1], 1.0 / spec.output.fps) if draw else None
    with open_world(scene, spec) as world:
        return world.render(poses[k], spec.camera.camera(), shot).rgb


def _label(img: np.ndarray, text: str) -> np.ndarray:
    out = img.copy()
    cv2.rectangle(out, (0, 0), (8 * len(text) + 6, 16), (0, 0, 0), -1)
    cv2.putText(out, text, (3, 12), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (255, 255, 255), 1, cv2.LINE_AA)
    return out


def contact_sheet(path: Path = SHEET, quality: int = 85) -> Path:
    spec = load_spec(SPEC)
    clean = _cell(spec, Condition("clean"))
    rows = []
    for name in TABLE:
        if name == "clean":
            continue
        cells = [_label(clean, "clean")]
        for s in SEVERITIES:
            cells.append(_label(_cell(spec, Condition(name, s), sun_ahead=name == "flare"), f"{name}:{s}"))
        rows.append(np.concatenate(cells, axis=1))
    sheet = np.concatenate(rows, axis=0)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(encode_jpeg(sheet, quality))
    return path


def frame_rates(reps: int = 2) -> dict:
    """Frames/s of stage 4's per-frame work, clean and with every effect on, interleaved."""
    spec = load_spec(SPEC)
    on = everything_on(spec)
    camera = spec.camera.camera()
    fps = spec.output.fps
    times = {"clean": [], "effects": []}
    clock = time.process_time
    for plan in spec.scene_plans():
        worlds = {"clean": open_world(build_scene(plan, spec), spec), "effects": open_world(build_scene(plan, on), on)}
        try:
            scene = worlds["clean"].scene
            t = scene.targets[0]
            c = np.asarray(t.centre)
            start = Pose.looking_at(c + [10.0, 6.0, 6.0], c)
            end = Pose.looking_at(c + [3.0, -2.0, 1.5], c)
            poses = plan_flight(start, end, c, spec.uav, fps).poses
            draw = on.camera.sensor.draw(np.random.default_rng(0))
            for rep in range(reps + 1):
                for j, pose in enumerate(poses):
                    for which in (("clean", "effects") if (rep + j) % 2 else ("effects", "clean")):
                        shot = Shot(draw, j, poses[j - 1] if j else None, 1.0 / fps) if which == "effects" else None
                        t0 = clock()
                        encode_jpeg(worlds[which].render(pose, camera, shot).rgb)
                        if rep:
                            times[which].append(clock() - t0)
        finally:
            for w in worlds.values():
                w.close()
    med = {k: statistics.median(v) for k, v in times.items()}
    return {"clean_fps": 1.0 / med["clean"], "effects_fps": 1.0 / med["effects"],
            "clean_ms": 1e3 * med["clean"], "effects_ms": 1e3 * med["effects"], "frames": len(times["clean"])}


LEGIBILITY_SPEC = {     # learn.yaml's kind of scenes, a few of each environment, stages 1-3 only
    "name": "bench-conditions", "seed": 39,
    "environments": [{"name": e, "scenes": 3, "targets_per_scene": 1} for e in (
        "urban_block", "industrial_zone", "construction_site", "residential", "lakeside_pier", "campsite",
        "beach", "snow_field", "informal_settlement")],
    "starts": {"per_target": 1, "yaw_offsets_deg": [0]},
    "endpoints": {"max_per_target": 2},
}


def legibility_rates(run_dir: Path, ocr_severity: int = 3) -> dict:
    """Per condition and severity: the share of the terminal views' legible evidence parts (the
    selected endpoints of a run built with ``LEGIBILITY_SPEC``, stages 1-3) still legible to the
    pixel rule in the perturbed frame; and at ``ocr_severity`` the share of Text Recognition
    answers RapidOCR reads in it (clean: in the clean render)."""
    from annotators import ocr
    from pipeline.cli import main as cli
    from pipeline.run_folder import ENDPOINTS, RunFolder
    from pipeline.spec import spec_from_dict
    from pipeline.stage import units_of
    from pipeline.views import pose_from_list
    from pipeline.world import sensor_draw, shot
    spec = spec_from_dict(LEGIBILITY_SPEC, base_dir=str(ROOT / "manifests"))
    if not (Path(run_dir) / "stages").exists():
        spec_path = Path(run_dir).with_suffix(".yaml")
        spec_path.parent.mkdir(parents=True, exist_ok=True)
        import yaml
        spec_path.write_text(yaml.safe_dump(LEGIBILITY_SPEC, sort_keys=False))
        cli(["run", str(spec_path), "--out", str(run_dir), "--stage", "3", "--quiet"])
    folder = RunFolder(run_dir)
    views = []       # (unit, pose, {part: (category, answer)})
    for unit in units_of(spec):
        rec = folder.record(ENDPOINTS, unit.id)
        if not rec:
            continue
        for i in rec["selected"]:
            c = rec["candidates"][i]
            if c["legible"]:
                views.append((unit, pose_from_list(c["pose"]), c["legible"]))
    rows = {}
    cam = spec.camera.camera()
    conditions = [Condition("clean")] + [Condition(n, s) for n in TABLE if n not in ("clean", "wind") for s in SEVERITIES]
    for cond in conditions:
        cspec = cond.apply(spec)
        kept = total = read = texts = 0
        by_scene: dict = {}
        for unit, pose, parts in views:
            by_scene.setdefault(unit.plan.id, []).append((unit, pose, parts))
        for sid, group in by_scene.items():
            plan = group[0][0].plan
            with open_world(build_scene(plan, cspec), cspec) as world:
                for unit, pose, parts in group:
                    key = f"bench/{unit.id}/{pose.x:.3f}"
                    frame = world.render(pose, cam, shot(cspec, sensor_draw(cspec, key), key, 0))
                    target = world.scene.targets[unit.index]
                    ev = world.evidence(pose, cam, target.id, frame=frame)
                    kept += sum(ev.parts[p].legible for p in parts)
                    total += len(parts)
                    if cond.severity == ocr_severity or cond.name == "clean":
                        for e in target.evidence:
                            if e.name in parts and e.category == "Text Recognition":
                                texts += 1
                                read += ocr.reads_answer(ocr.read_text(frame.rgb), e.answer)
        rows[cond.label] = {"legible": kept / total if total else float("nan"), "parts": total,
                            "ocr_read": read / texts if texts else None, "texts": texts}
    return rows


def legibility_markdown(rows: dict) -> list[str]:
    names = [n for n in TABLE if n not in ("clean", "wind")]
    clean = rows["clean"]
    out = ["### Evidence still in the pixels, per condition", "",
           f"The terminal views of {clean['parts']} legible evidence parts (the endpoints stage 3 selects on "
           f"`bench/conditions.py`'s LEGIBILITY_SPEC: 27 scenes of the nine environments), rendered under each "
           "condition; the share the pixel rule still finds legible in the perturbed frame "
           "(`pipeline/world/evidence.py`, `survives`), and at severity 3 the share of the "
           f"{clean['texts']} Text Recognition answers RapidOCR reads in it. Wind moves the pose, not the "
           "pixels, and is measured by the evaluation's suite. Blur is the camera's own motion over the "
           "exposure, and a terminal view is a hover, so it leaves these views as they are; it blurs the "
           "approach (the contact sheet's blur row is a frame still closing in).", "",
           "| condition | " + " | ".join(f"sev {s}" for s in SEVERITIES) + " | OCR reads (sev 3) |",
           "| --- |" + " ---: |" * (len(SEVERITIES) + 1),
           f"| clean | {100 * clean['legible']:.0f}% |" + " |" * (len(SEVERITIES) - 1)
           + f" {100 * clean['ocr_read']:.0f}% |" if clean["ocr_read"] is not None else "| clean | |"]
    for n in names:
        cells = [f"{100 * rows[f'{n}:{s}']['legible']:.0f}%" for s in SEVERITIES]
        o = rows[f"{n}:3"]["ocr_read"]
        out.append(f"| {n} | " + " | ".join(cells) + f" | {'--' if o is None else f'{100 * o:.0f}%'} |")
    return out


def main() -> str:
    r = frame_rates()
    contact_sheet()
    rows = legibility_rates(ROOT / "runs" / "bench-conditions")
    ratio = r["effects_fps"] / r["clean_fps"]
    return "\n".join([
        "## Camera model and weather: stage 4's frame rate, clean and with every effect on", "",
        f"`{COMMAND}` on {cpu_model()} ({r['frames']} frames of each, interleaved, medians of CPU time; "
        "a frame is `World.render` of a 224x224 view plus the shard's JPEG, as stage 4 does). "
        "Every effect on: noise, blur, exposure, flare, fog and dusk at severity 3 "
        "(`pipeline/conditions.py`), vignetting 0.3 and the camera's JPEG at quality 70.", "",
        "| frames | ms a frame | frames/s |", "| --- | --- | --- |",
        f"| clean | {r['clean_ms']:.1f} | {r['clean_fps']:.1f} |",
        f"| every effect on | {r['effects_ms']:.1f} | {r['effects_fps']:.1f} |", "",
        f"With every effect on, stage 4 renders **{100 * ratio:.0f}%** of the clean frame rate (the target: at least 85%).",
        f"The contact sheet of every condition at every severity: `docs/{SHEET.name}`.", "",
        *legibility_markdown(rows),
    ])


if __name__ == "__main__":
    print(main())
