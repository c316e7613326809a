"""Evidence geometry on real renders: legibility with distance and angle, occlusion by a fence."""
from __future__ import annotations

import math

import numpy as np
import pytest
import trimesh
from PIL import Image, ImageDraw

from pipeline.geometry import Camera, Pose
from pipeline.world.scene import Body, EvidencePart, Lighting, Part, Scene, Target
from pipeline.world.simulator import World

PLATE_W, PLATE_H = 0.52, 0.11


def text_texture(text: str, w: int = 208, h: int = 44) -> np.ndarray:
    im = Image.new("RGB", (w, h), (240, 240, 230))
    d = ImageDraw.Draw(im)
    d.rectangle([0, 0, w - 1, h - 1], outline=(20, 20, 20), width=2)
    d.text((w // 2, h // 2), text, fill=(10, 10, 10), anchor="mm", font_size=32)
    return np.asarray(im)


def plate_quad(y: float, z: float) -> trimesh.Trimesh:
    """A plate in the x-z plane at ``y``, centred on z, readable from -y (normal -y)."""
    hw, hh = PLATE_W / 2, PLATE_H / 2
    m = trimesh.Trimesh([[-hw, y, z - hh], [hw, y, z - hh], [hw, y, z + hh], [-hw, y, z + hh]],
                        [[0, 1, 2], [0, 2, 3]], process=False)
    m.visual = trimesh.visual.TextureVisuals(uv=np.array([[0, 0], [1, 0], [1, 1], [0, 1]], float))
    return m


def car_scene(fence: bool = False) -> Scene:
    """A box 'car' at the origin whose rear (-y) face carries a textured plate."""
    ground = Body("ground", "ground", [Part("ground", trimesh.creation.box(
        (40, 40, 0.02), transform=trimesh.transformations.translation_matrix([0, 0, -0.01])), (0.4, 0.5, 0.35, 1))])
    hull = trimesh.creation.box((1.8, 1.0, 1.0), transform=trimesh.transformations.translation_matrix([0, 0, 0.5]))
    car = Body("car", "target", [Part("hull", hull, (0.7, 0.1, 0.1, 1)),
                                 Part("plate", plate_quad(-0.501, 0.5), texture=text_texture("KX4 27B"))])
    bodies = [ground, car]
    if fence:
        # vertical 5 cm bars every 25 cm, 1.5 m in front of the plate face
        bars = [Part(f"bar{i}", trimesh.creation.box((0.05, 0.05, 1.6), transform=trimesh.transformations.translation_matrix(
            [x, 0, 0.8])), (0.3, 0.3, 0.3, 1)) for i, x in enumerate(np.arange(-1.5, 1.51, 0.25))]
        rail = Part("rail", trimesh.creation.box((3.2, 0.05, 0.05), transform=trimesh.transformations.translation_matrix(
            [0, 0, 1.55])), (0.3, 0.3, 0.3, 1))
        bodies.append(Body("fence", "fence", bars + [rail], position=(0.0, -1.5, 0.0)))
    plate = EvidencePart(name="rear_plate", category="Text Recognition", attribute="plate_text", answer="KX4 27B",
                         body_id="car", link="plate", centre=(0.0, -0.501, 0.5), normal=(0.0, -1.0, 0.0),
                         min_pixels=150, max_angle_deg=60.0, min_unoccluded=0.8)
    target = Target("target_00", "car", "car", centre=(0.0, 0.0, 0.5), size=(1.8, 1.0, 1.0), evidence=[plate])
    return Scene("evidence-test", "urban_block", 0, bodies, [target], lighting=Lighting(shadows=False))


CAM = Camera()   # 224 x 224, the paper's resolution: legibility depends on it


def pose_at(distance: float, angle_deg: float = 0.0, height: float = 0.5) -> Pose:
    """Camera at ``distance`` from the plate, ``angle_deg`` off its normal (about z), aimed at it."""
    a = math.radians(angle_deg)
    c = np.array([0.0, -0.501, 0.5])
    eye = c + distance * np.array([math.sin(a), -math.cos(a), 0.0]) + [0, 0, height - 0.5]
    return Pose.looking_at(eye, c)


@pytest.fixture(scope="module")
def world():
    w = World(car_scene())
    yield w
    w.close()


def test_plate_legibility_falls_with_distance(world):
    ev = {d: world.evidence(pose_at(d), CAM, "target_00").parts["rear_plate"] for d in (1.0, 3.0, 8.0)}
    assert ev[1.0].legible and ev[1.0].pixels > 1000
    assert ev[1.0].pixels > ev[3.0].pixels > ev[8.0].pixels > 0
    assert not ev[8.0].legible and ev[8.0].pixels < 150
    assert ev[8.0].unoccluded == pytest.approx(1.0)           # small, not hidden
    assert ev[1.0].distance == pytest.approx(1.0, abs=1e-6)
    assert ev[1.0].angle_deg == pytest.approx(0.0, abs=1e-6)


def test_plate_legibility_falls_with_angle(world):
    ev = {a: world.evidence(pose_at(1.5, a), CAM, "target_00").parts["rear_plate"] for a in (0, 45, 70, 89)}
    assert ev[0].legible and ev[45].legible
    assert ev[0].pixels > ev[45].pixels > ev[70].pixels
    assert not ev[70].legible and ev[70].angle_deg == pytest.approx(70, abs=0.5)
    assert not ev[89].legible                                   # edge-on
    # seen from behind the plate's face (in front of the car), the plate is hidden and not legible
    back = world.evidence(Pose.looking_at((0, 4, 0.5), (0, 0, 0.5)), CAM, "target_00")
    assert back.parts["rear_plate"].pixels == 0 and not back.parts["rear_plate"].legible
    assert back.pixels > 0 and back.in_frustum


def test_target_fields_and_completeness(world):
    near = world.evidence(pose_at(0.6), CAM, "target_00")      # too close: the car overflows the frame
    far = world.evidence(pose_at(8.0), CAM, "target_00")
    assert far.in_frustum and near.in_frustum
    assert far.completeness > 0.99 and 0.0 < near.completeness < 0.8
    assert far.unoccluded == pytest.approx(1.0)
    assert far.visible_fraction == pytest.approx(far.completeness * far.unoccluded)
    away = world.evidence(Pose(0, -8, 0.5, -math.pi / 2, 0), CAM, "target_00")   # looking away
    assert not away.in_frustum and away.completeness == 0 and away.pixels == 0 and away.visible_fraction == 0
    assert far.distance == pytest.approx(math.dist(pose_at(8.0).position, (0, 0, 0.5)))


def test_passed_frame_is_reused_and_gives_same_answer(world):
    pose = pose_at(2.0, 20)
    frame = world.render(pose, CAM)
    a = world.evidence(pose, CAM, "target_00", frame=frame)
    b = world.evidence(pose, CAM, "target_00")
    assert a == b
    mask = world.part_mask(frame, "car", "plate")
    assert a.parts["rear_plate"].pixels == int(mask.sum())


def test_fence_gives_partial_visibility():
    with World(car_scene(fence=True)) as w:
        ev = w.evidence(pose_at(4.0), CAM, "target_00")
    assert 0.5 < ev.unoccluded < 0.95, ev.unoccluded
    assert 0.0 < ev.visible_fraction < ev.completeness
    plate = ev.parts["rear_plate"]
    assert 0.0 < plate.unoccluded < 1.0
    with World(car_scene(fence=False)) as w:
        clear = w.evidence(pose_at(4.0), CAM, "target_00")
    assert clear.unoccluded == pytest.approx(1.0)
    assert ev.pixels < clear.pixels


def test_fence_blocks_legibility_of_a_readable_plate():
    # From 1.2 m the bare plate is legible; with the fence between, too much of it is hidden.
    pose = Pose.looking_at((0, -2.2, 0.5), (0, -0.501, 0.5))
    with World(car_scene()) as w:
        assert w.evidence(pose, CAM, "target_00").parts["rear_plate"].legible
    with World(car_scene(fence=True)) as w:
        p = w.evidence(pose, CAM, "target_00").parts["rear_plate"]
    assert not p.legible and p.unoccluded < 0.8


def test_counted_items_on_a_roof_are_answerable_from_low_over_the_roof_edge():
    """The generous side of the pixel rule: tyres on a shack's roof, seen 67 degrees off the
    roof's normal from 10 m, are made out (a person counts them there) though not legible by the
    strict side's 45 degrees; from nearly edge-on they are not."""
    from pipeline.world.evidence import PIXEL_RULES, part_evidence
    from pipeline.world.targets import build_target

    _, t = build_target("shack", np.random.default_rng(3), "s/t0", (0, 0, 0), 0.0)
    tyres = next(e for e in t.evidence if e.name == "tyres")
    cam = Camera()
    assert PIXEL_RULES[tyres.category].answerable_angle_deg > tyres.max_angle_deg + 10
    seen = part_evidence(tyres, cam, pixels=400, unoccluded=1.0, angle_deg=67.0, distance=10.0, in_frame=1.0,
                         shrink=math.cos(math.radians(67.0)))
    assert seen.answerable and not seen.legible
    edge_on = part_evidence(tyres, cam, pixels=400, unoccluded=1.0, angle_deg=88.0, distance=10.0, in_frame=1.0)
    assert not edge_on.answerable
