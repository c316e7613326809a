"""Rendering: real TinyRenderer frames of small scenes built from trimesh primitives."""
from __future__ import annotations


import numpy as np
import pytest
import trimesh

from pipeline.geometry import Camera, Pose
from pipeline.world.scene import Body, Lighting, Part, Scene
from pipeline.world.simulator import Frame, RendererUnavailable, World


def ground_body(size: float = 60.0) -> Body:
    m = trimesh.creation.box((size, size, 0.02), transform=trimesh.transformations.translation_matrix([0, 0, -0.01]))
    return Body("ground", "ground", [Part("ground", m, (0.35, 0.55, 0.3, 1.0))])


def two_box_scene() -> Scene:
    box = Body("box", "building", [
        Part("main", trimesh.creation.box((1, 1, 1)), (0.8, 0.2, 0.2, 1.0)),
        Part("top", trimesh.creation.box((0.5, 0.5, 0.5),
                                         transform=trimesh.transformations.translation_matrix([0, 0, 0.75])),
             (0.2, 0.2, 0.8, 1.0)),
    ], position=(4.0, 1.0, 0.5), yaw=0.3)
    pole = Body("pole", "pole", [Part("pole", trimesh.creation.cylinder(0.1, 3.0, sections=24,
                                                                      transform=trimesh.transformations.translation_matrix([0, 0, 1.5])))],
                position=(3.0, -1.5, 0.0))
    return Scene("render-test", "urban_block", 0, [ground_body(), box, pole], [],
                 lighting=Lighting(shadows=False))


CAM = Camera(96, 96)
POSE = Pose(0.0, 0.0, 2.0, 0.1, -0.25)


def test_render_shapes_and_types():
    with World(two_box_scene()) as w:
        f = w.render(POSE, CAM)
    assert isinstance(f, Frame)
    assert f.rgb.shape == (96, 96, 3) and f.rgb.dtype == np.uint8
    assert f.depth.shape == (96, 96) and f.depth.dtype == np.float32
    assert f.seg_body.dtype == np.int32 and f.seg_link.dtype == np.int32
    # all three bodies and sky are seen; both parts of the box are seen
    assert set(np.unique(f.seg_body)) == {-1, 0, 1, 2}
    assert set(np.unique(f.seg_link[f.seg_body == 1])) == {0, 1}
    assert np.all(f.seg_link[f.seg_body == -1] == -1)
    # sky gets the scene's sky colour
    sky = np.round(np.asarray(Lighting().sky_color) * 255).astype(np.uint8)
    assert np.all(f.rgb[f.seg_body == -1] == sky)


def test_render_is_deterministic_across_worlds():
    a = World(two_box_scene())
    b = World(two_box_scene())   # two clients alive in one process
    try:
        fa, fb = a.render(POSE, CAM), b.render(POSE, CAM)
        fa2 = a.render(POSE, CAM)
    finally:
        a.close()
        b.close()
    for x, y in ((fa, fb), (fa, fa2)):
        assert np.array_equal(x.rgb, y.rgb)
        assert np.array_equal(x.depth, y.depth)
        assert np.array_equal(x.seg_body, y.seg_body)
        assert np.array_equal(x.seg_link, y.seg_link)


def test_projection_agrees_with_camera_project():
    # Small marker cubes at known points: each must be rendered at the pixel Camera.project gives.
    pts = [(5.0, 0.0, 1.0), (6.0, 2.0, 0.5), (4.0, -1.5, 2.5), (7.0, 1.0, 3.0)]
    bodies = [Body(f"m{i}", "marker", [Part("m", trimesh.creation.box((0.08, 0.08, 0.08)), (1, 0, 0, 1))],
                   position=p) for i, p in enumerate(pts)]
    scene = Scene("proj", "urban_block", 0, bodies, [], lighting=Lighting(shadows=False))
    cam = Camera(160, 120, fov_deg=60)
    pose = Pose(0.0, 0.3, 1.5, 0.15, -0.05)
    with World(scene) as w:
        f = w.render(pose, cam)
    uv, z = cam.project(pose, np.array(pts))
    for i, (u, v) in enumerate(uv):
        ys, xs = np.nonzero(f.seg_body == i)
        assert len(xs) > 0, f"marker {i} not rendered"
        cu, cv = xs.mean() + 0.5, ys.mean() + 0.5
        assert abs(cu - u) <= 1.0 and abs(cv - v) <= 1.0, (i, (cu, cv), (u, v))
        # depth is linear metres along the optical axis (front face is 4 cm nearer than the centre)
        d = float(np.median(f.depth[f.seg_body == i]))
        assert abs(d - z[i]) < 0.08, (d, z[i])


def test_depth_of_a_wall_is_metric():
    wall = Body("wall", "wall", [Part("w", trimesh.creation.box((0.2, 20, 20)))], position=(10.1, 0, 0))
    scene = Scene("d", "urban_block", 0, [wall], [], lighting=Lighting(shadows=False))
    with World(scene) as w:
        f = w.render(Pose(0, 0, 0, 0, 0), Camera(64, 64))
    assert np.allclose(f.depth, 10.0, atol=0.02)   # a plane perpendicular to the axis: constant depth


def test_part_mask_and_unknown_part():
    with World(two_box_scene()) as w:
        f = w.render(POSE, CAM)
        top = w.part_mask(f, "box", "top")
        main = w.part_mask(f, "box", "main")
        assert top.any() and main.any() and not (top & main).any()
        with pytest.raises(KeyError):
            w.part_mask(f, "box", "nope")


def test_textured_part_shows_its_texture():
    quad = trimesh.Trimesh([[0, -1, -1], [0, 1, -1], [0, 1, 1], [0, -1, 1]], [[0, 2, 1], [0, 3, 2]], process=False)
    assert np.allclose(quad.face_normals[0], [-1, 0, 0])
    quad.visual = trimesh.visual.TextureVisuals(uv=np.array([[1, 0], [0, 0], [0, 1], [1, 1]], float))
    tex = np.zeros((32, 32, 3), np.uint8)
    tex[:16] = (255, 0, 0)      # top half of the image red
    tex[16:] = (0, 0, 255)      # bottom half blue
    scene = Scene("tex", "urban_block", 0, [Body("q", "sign", [Part("face", quad, texture=tex)], position=(3, 0, 1))],
                  [], lighting=Lighting(shadows=False, ambient=1.0, diffuse=0.0, specular=0.0))
    with World(scene) as w:
        f = w.render(Pose(0, 0, 1, 0, 0), Camera(64, 64))
    top, bottom = f.rgb[24, 32].astype(int), f.rgb[40, 32].astype(int)
    assert top[0] > 200 and top[2] < 60, top
    assert bottom[2] > 200 and bottom[0] < 60, bottom


def test_egl_raises_or_works_never_falls_back():
    try:
        w = World(two_box_scene(), renderer="egl")
    except RendererUnavailable as e:
        assert "tiny" in str(e)
        return
    with w:
        f = w.render(POSE, CAM)
        assert (f.seg_body == 1).any()
        assert w._bullet.renderer == "egl"


def test_bad_renderer_name():
    with pytest.raises(ValueError):
        World(two_box_scene(), renderer="vulkan")


def test_same_seed_same_scene_and_render():
    envs = pytest.importorskip("pipeline.world.environments")
    a = envs.generate("beach", seed=5, scene_id="beach-t", n_targets=1)
    b = envs.generate("beach", seed=5, scene_id="beach-t", n_targets=1)
    assert a.mesh_hash() == b.mesh_hash()
    t = a.targets[0]
    pose = Pose.looking_at(np.asarray(t.centre) + [3 * t.radius + 2, 1.0, 2.0], t.centre)
    with World(a) as wa, World(b) as wb:
        fa, fb = wa.render(pose, CAM), wb.render(pose, CAM)
        assert np.array_equal(fa.rgb, fb.rgb) and np.array_equal(fa.seg_body, fb.seg_body)
        assert (fa.seg_body == a.bodies.index(a.body(t.body_id))).any()
        assert wa.evidence(pose, CAM, t.id, frame=fa) == wb.evidence(pose, CAM, t.id, frame=fb)


def test_body_with_more_parts_than_a_multibody_holds():
    # 300 small cubes in a 20 x 15 wall, one part each: every part keeps its own index
    parts = [Part(f"p{i}", trimesh.creation.box((0.15, 0.15, 0.15), transform=trimesh.transformations.translation_matrix(
        [0, (i % 20) * 0.2, (i // 20) * 0.2])), (0.2 + 0.6 * (i % 2), 0.4, 0.6, 1.0)) for i in range(300)]
    scene = Scene("many", "urban_block", 0, [ground_body(), Body("wall", "wall", parts, position=(5, -2, 0))], [],
                  lighting=Lighting(shadows=False))
    pose = Pose.looking_at((0, 0, 1.5), (5, 0, 1.5))
    cam = Camera(200, 200)
    with World(scene) as w:
        f = w.render(pose, cam)
        seen = set(np.unique(f.seg_link[f.seg_body == 1]))
        assert seen == set(range(300))
        for i in (0, 126, 127, 128, 299):
            centre = np.array([5, -2 + (i % 20) * 0.2, (i // 20) * 0.2])
            (u, v), = cam.project(pose, centre[None])[0]
            assert f.seg_link[int(v), int(u)] == i and w.part_mask(f, "wall", f"p{i}")[int(v), int(u)]
