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
import platform
import statistics
import subprocess
import time
from pathlib import Path

import cv2
import numpy as np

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


def cpu_name() -> str:
    try:
        out = subprocess.run(["lscpu"], capture_output=True, text=True).stdout
        return next(ln.split(":", 1)[1].strip() for ln in out.splitlines() if ln.startswith("Model name"))
    except (OSError, StopIteration):
        return platform.processor() or "unknown CPU"


def main() -> str:
    r = frame_rates()
    contact_sheet()
    ratio = r["effects_fps"] / r["clean_fps"]
    return "\n".join([
        "## Camera model and weather: stage 4's frame rate, clean and with every effect on", "",
        f"`{COMMAND}` on {cpu_name()} ({r['frames']} frames of each, interleaved, medians of CPU time; "
        "a frame is `World.render` of a 224x224 view plus the shard's JPEG, as stage 4 does). "
        "Every effect on: noise, blur, exposure, flare, fog and dusk at severity 3 "
        "(`pipeline/conditions.py`), vignetting 0.3 and the camera's JPEG at quality 70.", "",
        "| frames | ms a frame | frames/s |", "| --- | --- | --- |",
        f"| clean | {r['clean_ms']:.1f} | {r['clean_fps']:.1f} |",
        f"| every effect on | {r['effects_ms']:.1f} | {r['effects_fps']:.1f} |", "",
        f"With every effect on, stage 4 renders **{100 * ratio:.0f}%** of the clean frame rate (the target: at least 85%).",
        f"The contact sheet of every condition at every severity: `docs/{SHEET.name}`.",
    ])


if __name__ == "__main__":
    print(main())
