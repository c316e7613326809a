"""The camera model, the weather and the wind through the stages: the depot spec built with every
effect on, recorded per episode, flown in wind, the same bytes whatever the worker count; the
pixel rule judged in the pixels the camera saw."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import yaml

from conftest import fgeqa
from depot_scene import make_depot, tree_digest
from pipeline.geometry import Camera, Pose
from pipeline.shards import ShardReader
from pipeline.trajectory import fly_through, plan_flight
from pipeline.spec import UAVSpec
from pipeline.wind import Gusts, WindSpec
from pipeline.world.evidence import survives
from pipeline.world.sensor import SensorDraw, Shot

EFFECTS = {
    "camera": {"sensor": {"exposure_ev": [-0.3, 0.5], "shot_noise": [0.001, 0.002], "read_noise": [0.003, 0.006],
                          "shutter_s": [0.02, 0.04], "vignetting": [0.1, 0.3], "jpeg_quality": [75, 90],
                          "flare": [0.2, 0.5]}},
    "weather": {"sun_elevation_deg": [20, 50], "colour_temperature_k": [4500, 7000], "overcast": [0, 0.4],
                "fog_visibility_m": [150, 400]},
    "uav": {"wind": {"speed_mps": [3, 6]}},
}


@pytest.fixture(scope="module")
def effects_spec(tmp_path_factory) -> Path:
    spec = make_depot(tmp_path_factory.mktemp("depot-effects"))
    data = yaml.safe_load(spec.read_text())
    data.update(EFFECTS)
    spec.write_text(yaml.safe_dump(data, sort_keys=False))
    return spec


@pytest.fixture(scope="module")
def effects_run(effects_spec, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("effects") / "run"
    fgeqa("run", effects_spec, "--out", out, "--workers", "1", "--quiet")
    return out


def test_every_episode_records_what_was_drawn(effects_run):
    m = json.loads((effects_run / "manifest.json").read_text())
    assert m["episodes"]
    for e in m["episodes"]:
        s, w, wind = e["sensor"], e["weather"], e["wind"]
        assert 75 <= s["jpeg_quality"] <= 90 and 0.003 <= s["read_noise"] <= 0.006
        assert 20 <= w["sun_elevation_deg"] <= 50 and 150 <= w["fog_visibility_m"] <= 400
        assert w["sun_azimuth_deg"] is None          # left to the scene
        assert 3 <= wind["w20_mps"] <= 6


def test_the_recorded_states_are_the_poses_flown(effects_run):
    m = json.loads((effects_run / "manifest.json").read_text())
    e = m["episodes"][0]
    ep = ShardReader(effects_run / e["shard"]).episode(e["id"])
    states = np.asarray(ep.states)
    # in wind the hover at the endpoint jitters: the last frames are not one pose
    assert np.ptp(states[-3:, :3], axis=0).max() > 1e-4
    # each command aims from the state reached at the plan, so it differs from the state change
    steps = np.array([Pose.from_state(a).apply(u).position - Pose.from_state(b).position
                      for a, u, b in zip(states[:-1], ep.commands[:-1], states[1:])])
    assert np.abs(steps).max() > 1e-4


def test_same_bytes_whatever_the_worker_count(effects_spec, effects_run, tmp_path):
    out = tmp_path / "two"
    fgeqa("run", effects_spec, "--out", out, "--workers", "2", "--quiet")
    assert tree_digest(out) == tree_digest(effects_run)


def test_fly_through_corrects_toward_the_plan():
    start, end = Pose(10.0, 0.0, 6.0, 3.14, -0.4), Pose(3.0, 0.5, 2.0, 3.0, -0.3)
    plan = plan_flight(start, end, (0.0, 0.0, 1.0), UAVSpec(), 10.0)
    flown = fly_through(plan, Gusts(WindSpec(speed_mps=(6.0, 6.0)), 4, 10.0))
    again = fly_through(plan, Gusts(WindSpec(speed_mps=(6.0, 6.0)), 4, 10.0))
    assert [p.position.tolist() for p in flown.poses] == [p.position.tolist() for p in again.poses]
    assert len(flown.poses) == len(plan.poses) and flown.poses[0] == plan.poses[0]
    off = np.array([np.linalg.norm(a.position - b.position) for a, b in zip(flown.poses, plan.poses)])
    assert 0 < off.max() < 0.5                     # jitter about the plan, not a drift away from it
    for k in range(len(plan.poses) - 1):           # the command from the flown pose lands on the plan
        assert np.allclose(flown.poses[k].apply(flown.commands[k]).position, plan.poses[k + 1].position, atol=1e-9)
    assert np.array_equal(flown.actions[:, 6], plan.actions[:, 6])


def test_survives_keeps_mild_and_drops_destroyed_evidence():
    rng = np.random.default_rng(0)
    clean = np.full((40, 40, 3), 200, np.uint8)
    clean[10:30, 12:28] = 30                       # a dark glyph on a light plate
    clean[14:26, 16:24] = 200
    mask = np.zeros((40, 40), bool)
    mask[8:32, 8:32] = True
    noisy = np.clip(clean + rng.normal(0, 10, clean.shape), 0, 255).astype(np.uint8)
    assert survives(clean, noisy, mask)
    assert survives(clean, (clean * 0.5 + 100).astype(np.uint8), mask)        # a level shift and a gain: fog
    swamped = np.clip(clean + rng.normal(0, 120, clean.shape), 0, 255).astype(np.uint8)
    assert not survives(clean, swamped, mask)
    assert not survives(clean, np.full_like(clean, 250), mask)               # clipped to white


def test_evidence_is_judged_after_the_camera(depot):
    """The depot car's plate, legible in the clean render, is not in a frame the camera blew out."""
    from pipeline.spec import load_spec
    from pipeline.world import build_scene, open_world
    spec = load_spec(depot)
    scene = build_scene(spec.scene_plans()[0], spec)
    car = scene.target("car")
    pose = Pose.looking_at((-5.0, 0.0, 1.0), car.centre)
    cam = Camera(96, 96)
    with open_world(scene, spec) as world:
        clean = world.evidence(pose, cam, "car", frame=world.render(pose, cam))
        mild = world.render(pose, cam, Shot(SensorDraw(read_noise=0.004), 1))
        blown = world.render(pose, cam, Shot(SensorDraw(exposure_ev=8.0), 1))    # 256 times the light
        assert mild.clean is not None and not np.array_equal(mild.rgb, mild.clean)
        assert "rear_plate" in clean.legible_parts()
        assert "rear_plate" in world.evidence(pose, cam, "car", frame=mild).legible_parts()
        gone = world.evidence(pose, cam, "car", frame=blown)
        assert "rear_plate" not in gone.legible_parts() and gone.parts["rear_plate"].answerable
