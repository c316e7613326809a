"""The world reads the spec: the camera decides what a view needs to read a part, the hemisphere
decides the zone kept clear around each target, and the answer limit binds user scenes."""
from __future__ import annotations

import dataclasses
import math
from pathlib import Path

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


def test_the_pixel_rule_follows_the_camera():
    """The same viewpoint through the spec's camera at 448 px shows the plate's glyphs twice as
    tall as at 224 px: legible there, not at 224 px."""
    rng = np.random.default_rng(1)
    bodies, car = build_target("car", rng, "x/t0", (0, 0, 0), 0.0)
    from pipeline.world.evidence import PIXEL_RULES
    from pipeline.world.scene import Scene
    scene = Scene("x", "urban_block", 0, bodies, [car])
    plate = next(e for e in car.evidence if e.name == "rear_plate")
    c, n = np.asarray(plate.centre), np.asarray(plate.normal)
    need = PIXEL_RULES[plate.category].legible_px
    d = Camera(224, 224).focal_px * plate.feature_m / (0.7 * need)     # 0.7 of the need at 224 px
    pose = Pose.looking_at(c + d * n, c)
    with World(scene) as world:
        small = world.evidence(pose, Camera(224, 224), car.id).parts["rear_plate"]
        big = world.evidence(pose, Camera(448, 448), car.id).parts["rear_plate"]
    assert big.feature_px == pytest.approx(2 * small.feature_px, rel=1e-6)
    assert small.feature_px == pytest.approx(0.7 * need, rel=0.02)
    assert not small.legible and big.legible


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


def test_a_spec_extends_another(tmp_path):
    """``extends:`` begins from another spec: mappings merge key by key, lists and values are
    replaced whole, and the result is the spec written out in full (the same hash, so a run built
    from either is the same run)."""
    from pipeline.spec import SpecError
    (tmp_path / "base.yaml").write_text(
        "name: base\nseed: 5\nenvironments:\n  - {name: urban_block, scenes: 2, targets_per_scene: 1}\n"
        "trajectory: {altitude: held, clearance_m: 1.0}\nsplits: {val: 0.1, test: 0.2}\n")
    (tmp_path / "variant.yaml").write_text(
        "extends: base.yaml\nname: variant\ntrajectory: {clearance_m: 0.5}\n"
        "environments:\n  - {name: beach, scenes: 1, targets_per_scene: 1}\n")
    (tmp_path / "full.yaml").write_text(
        "name: variant\nseed: 5\nenvironments:\n  - {name: beach, scenes: 1, targets_per_scene: 1}\n"
        "trajectory: {altitude: held, clearance_m: 0.5}\nsplits: {val: 0.1, test: 0.2}\n")
    v = load_spec(tmp_path / "variant.yaml")
    assert v.trajectory.altitude == "held" and v.trajectory.clearance_m == 0.5 and v.seed == 5
    assert [e.name for e in v.environments] == ["beach"]
    assert v.hash() == load_spec(tmp_path / "full.yaml").hash()

    (tmp_path / "a.yaml").write_text("extends: b.yaml\nname: a\n")
    (tmp_path / "b.yaml").write_text("extends: a.yaml\nname: b\n")
    with pytest.raises(SpecError, match="cycle"):
        load_spec(tmp_path / "a.yaml")
    (tmp_path / "orphan.yaml").write_text("extends: missing.yaml\nname: orphan\n")
    with pytest.raises(SpecError, match="missing.yaml: no such spec file"):
        load_spec(tmp_path / "orphan.yaml")
    (tmp_path / "bad.yaml").write_text("extends: [base.yaml]\nname: bad\n")
    with pytest.raises(SpecError, match="bad.yaml: extends"):
        load_spec(tmp_path / "bad.yaml")


def test_sections_that_are_off_leave_the_spec_hash_as_it_was():
    """The camera model, the weather, the wind and the expert corrections are left out of the
    spec's dict while they hold their defaults, so a run built before they existed keeps its
    spec hash and its records' keys (the default dataset is byte-identical); once on, they count."""
    from pipeline.spec import spec_from_dict
    root = Path(__file__).resolve().parents[1]
    d = load_spec(root / "manifests" / "default.yaml").to_dict()
    assert "weather" not in d and "aggregate" not in d
    assert "sensor" not in d["camera"] and "wind" not in d["uav"]
    base = Spec()
    assert base.hash() == spec_from_dict({}).hash()
    on = spec_from_dict({"camera": {"sensor": {"shot_noise": [0.001, 0.002]}}, "uav": {"wind": {"speed_mps": [3, 6]}},
                         "weather": {"overcast": [0, 0.4]}})
    assert list(on.to_dict()["camera"]["sensor"]["shot_noise"]) == [0.001, 0.002] and "wind" in on.to_dict()["uav"]
    for path in ("camera", "uav", "weather"):
        assert on.part_hash(path) != base.part_hash(path)
    assert base.part_hash("camera", "weather") == base.part_hash("camera")
    with pytest.raises(KeyError):
        base.part_hash("camera.no_such_field")


def test_a_variant_in_another_folder_keeps_the_bases_files(tmp_path):
    """A base's relative file fields name the files they named from the base's folder, whatever
    the variant's folder (learn.yaml's mix-in, from a DAgger round's folder)."""
    root = Path(__file__).resolve().parents[1]
    (tmp_path / "spec.yaml").write_text(f"extends: {root / 'manifests' / 'learn.yaml'}\nname: moved\n")
    for s in (load_spec(tmp_path / "spec.yaml"), load_spec(root / "manifests" / "learn.yaml")):
        assert (Path(s.base_dir) / s.generic_vqa.json).resolve() == \
            (root / "annotators/fixtures/llava_mini/llava_instruct_mini.json").resolve()
        assert (Path(s.base_dir) / s.generic_vqa.images).is_dir()
