"""The world reads the spec: the camera decides what a view needs to read a part, the hemisphere
decides the zone kept clear around each target, and the answer limit binds user scenes."""
from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
import trimesh

from depot_scene import make_depot
from pipeline.geometry import Camera, Pose
from pipeline.spec import HemisphereSpec, ScenePlan, Spec, load_spec
from pipeline.world import build_scene
from pipeline.world.simulator import World
from pipeline.world.targets import build_target
from pipeline.world.user_scene import SceneFileError


def test_pixels_needed_follow_the_camera():
    _, car = build_target("car", np.random.default_rng(0), "x/t0", (0, 0, 0), 0.0)
    plate = next(e for e in car.evidence if e.name == "rear_plate")
    small, big = Camera(224, 224), Camera(448, 448)
    assert plate.pixels_needed(big) == pytest.approx(4 * plate.pixels_needed(small), rel=0.02)


def test_legibility_at_a_higher_resolution_asks_for_more_pixels():
    """At 448 px a part covers four times the pixels it covers at 224 px; so does its need, so
    legibility is a property of the viewpoint, not of the image size."""
    rng = np.random.default_rng(1)
    bodies, car = build_target("car", rng, "x/t0", (0, 0, 0), 0.0)
    from pipeline.world.scene import Scene
    scene = Scene("x", "urban_block", 0, bodies, [car])
    plate = next(e for e in car.evidence if e.name == "rear_plate")
    c, n = np.asarray(plate.centre), np.asarray(plate.normal)
    small, big = Camera(224, 224), Camera(448, 448)
    found = False
    with World(scene) as world:
        for d in np.arange(1.5, 8.0, 0.25):
            pose = Pose.looking_at(c + d * n + [0, 0, 0.3], c)
            e_small = world.evidence(pose, small, car.id).parts["rear_plate"]
            e_big = world.evidence(pose, big, car.id).parts["rear_plate"]
            assert e_big.legible == e_small.legible or abs(e_big.pixels / 4 - plate.pixels_needed(small)) < 0.15 * plate.pixels_needed(small)
            # a view that covers more pixels than the 224 px need at 448 px, yet is not legible there
            if not e_small.legible and e_big.pixels >= plate.pixels_needed(small) and e_big.angle_deg < 30:
                assert not e_big.legible
                found = True
    assert found, "no distance tested the rule"


def _clear_radius(scene, target) -> float:
    """The distance from the target to the nearest standing body that is not its own."""
    own = {target.body_id} | {e.body_id for e in target.evidence}
    best = math.inf
    c = np.asarray(target.centre[:2])
    for b in scene.bodies:
        if b.kind == "ground" or b.id in own or b.id.startswith(target.body_id):
            continue
        mesh = b.world_mesh()
        if mesh.bounds[1][2] - mesh.bounds[0][2] < 0.5:
            continue
        pts, _ = trimesh.sample.sample_surface_even(mesh, 4000, seed=0)
        pts = np.vstack([pts, mesh.vertices])
        best = min(best, float(np.min(np.linalg.norm(pts[:, :2] - c, axis=1))))
    return best


@pytest.mark.parametrize("env", ["urban_block", "construction_site"])
def test_hemisphere_radius_keeps_its_zone_clear(env):
    plan = ScenePlan(f"{env}-000", env, 5, 1)
    wide = dataclasses.replace(Spec(), hemisphere=HemisphereSpec(min_radius_m=9.0))
    default, widened = build_scene(plan, Spec()), build_scene(plan, wide)
    assert default.mesh_hash() != widened.mesh_hash()
    t = widened.targets[0]
    assert _clear_radius(widened, t) >= wide.hemisphere.radius(t.radius)


def test_answer_limit_binds_user_scenes(tmp_path):
    spec = load_spec(make_depot(tmp_path))
    plan = spec.scene_plans()[0]
    assert build_scene(plan, spec).targets            # "kx4 27b" fits the paper's 32
    short = dataclasses.replace(spec, qa=dataclasses.replace(spec.qa, max_answer_chars=5))
    with pytest.raises(SceneFileError, match=r"targets\[0\]\.evidence\[0\]\.answer: .*at most 5"):
        build_scene(plan, short)
