"""The world's content: mesh primitives, textures, the target library and the nine environments."""
from __future__ import annotations

import math
import time

import numpy as np
import pytest

from pipeline.geometry import Camera, Pose
from pipeline.world import meshes as M
from pipeline.world import textures as T
from pipeline.spec import HemisphereSpec
from pipeline.world.environments import ENV_TARGETS, generate, ground_body
from pipeline.world.evidence import PIXEL_RULES
from pipeline.world.scene import CATEGORIES, ENVIRONMENTS, Scene
from pipeline.world.targets import TARGET_LIBRARY, build_target


def face_normals_point(mesh, direction) -> bool:
    return bool(np.all(mesh.face_normals @ np.asarray(direction, dtype=float) > 0.99))


# -- meshes ---------------------------------------------------------------------------------------

@pytest.mark.parametrize("mesh", [
    M.box((1, 2, 3)), M.box((1, 2, 3), textured=True), M.box((4, 4, 1), uv_tile=1.0),
    M.cylinder(0.5, 2.0), M.cylinder(0.5, 2.0, axis="x"), M.cylinder(0.5, 2.0, axis="y"),
    M.cone(1.0, 2.0), M.sphere(1.0), M.prism([(-1, 0), (1, 0), (0, 1)], 3.0),
    M.prism([(-1, 0), (1, 0), (0, 1)], 3.0, axis="x"), M.rod((0, 0, 0), (1, 2, 3), 0.1),
], ids=["box", "tbox", "tiled", "cyl", "cylx", "cyly", "cone", "sphere", "prism", "prismx", "rod"])
def test_primitives_wind_outwards(mesh):
    assert M.outward_fraction(mesh) == 1.0
    assert len(mesh.faces) <= 160


def test_box_and_quad_uvs():
    q = M.quad((0, 0, 1), (1, 0, 0), (0, 0, 1), 0.5, 0.2)
    assert face_normals_point(q, (1, 0, 0))
    uv = q.visual.uv
    # u grows to the right of a viewer facing the quad (+y for a quad facing +x), v upwards
    right = q.vertices[np.argmax(uv[:, 0])] - q.vertices[np.argmin(uv[:, 0])]
    assert right[1] > 0 and np.ptp(uv[:, 1]) == 1.0
    assert q.vertices[np.argmax(uv[:, 1])][2] > q.vertices[np.argmin(uv[:, 1])][2]
    b = M.box((2, 2, 2), uv_tile=0.5)
    assert M.has_uv(b) and b.visual.uv.max() == pytest.approx(4.0)
    assert len(M.box((1, 1, 1)).vertices) == 8      # untextured boxes stay exact boxes for collision
    c = M.combine([M.box((1, 1, 1), textured=True), M.sphere(0.5, (2, 0, 0))])
    assert M.has_uv(c) and len(c.faces) == 12 + 80
    assert not M.has_uv(M.combine([M.box((1, 1, 1)), M.sphere(0.5)]))


# -- textures -------------------------------------------------------------------------------------

def test_textures_are_deterministic_and_carry_their_content():
    assert np.array_equal(T.material("brick"), T.material("brick"))
    assert not np.array_equal(T.material("grass", 0), T.material("grass", 1))
    for name in T.MATERIALS:
        img = T.material(name)
        assert img.shape == (128, 128, 3) and img.dtype == np.uint8 and img.std() > 1.0
    a, b = T.licence_plate("AB1 23C"), T.licence_plate("AB1 23D")
    assert a.shape == (66, 312, 3) and not np.array_equal(a, b)
    assert np.array_equal(T.defect_patch("rust", (0.5, 0.5, 0.5), np.random.default_rng(3)),
                          T.defect_patch("rust", (0.5, 0.5, 0.5), np.random.default_rng(3)))
    rust = T.defect_patch("rust", (0.5, 0.5, 0.5), np.random.default_rng(3)).astype(int)
    assert (rust[..., 0] - rust[..., 2]).max() > 60        # orange-brown blotches on grey
    crack = T.defect_patch("crack", (0.6, 0.6, 0.6), np.random.default_rng(3))
    assert (crack.min(axis=2) < 60).mean() > 0.01          # a dark fissure
    for shape in ("stop", "speed", "warning", "info"):
        assert T.sign_face(shape, "30").shape == (128, 128, 3)


# -- the target library ---------------------------------------------------------------------------

def _library(seeds=(0, 1, 2)):
    for cat in TARGET_LIBRARY:
        for seed in seeds:
            bodies, t = build_target(cat, np.random.default_rng(seed), f"lib/t{seed}", (3.0, -2.0, 0.0), 0.4 * seed)
            yield cat, seed, bodies, t


def test_library_covers_every_category_twice():
    assert {"bicycle", "basketball", "car", "truck", "road_sign"} <= set(TARGET_LIBRARY)
    assert len(TARGET_LIBRARY) >= 10
    covered: dict[str, set] = {c: set() for c in CATEGORIES}
    for cat, _, bodies, t in _library():
        assert 2 <= len(t.evidence) <= 4, cat
        assert bodies[0].id == t.body_id and t.category == cat
        ids = [b.id for b in bodies]
        assert len(set(ids)) == len(ids)
        for e in t.evidence:
            covered[e.category].add(cat)
    for c, cats in covered.items():
        assert len(cats) >= 2, f"{c} covered only by {cats}"


def test_evidence_parts_are_well_formed():
    answers: dict[tuple, set] = {}
    for cat, seed, bodies, t in _library(range(6)):
        by_id = {b.id: b for b in bodies}
        for e in t.evidence:
            assert e.category in CATEGORIES
            body = by_id[e.body_id]
            part = next(p for p in body.parts if p.name == e.link)       # the part exists
            assert 0 < len(e.answer) <= 32 and e.answer == e.answer.lower() and e.answer.strip() == e.answer
            assert abs(np.linalg.norm(e.normal) - 1.0) < 1e-9
            assert 0.005 <= e.feature_m <= 2.5 and e.category in PIXEL_RULES, (cat, e.name)
            assert 0 < e.max_angle_deg <= 180 and 0 < e.min_unoccluded <= 1
            assert e.facts.get("object")
            # the declared centre lies on (or in the box of) the part, in the world frame
            lo, hi = body.world_mesh(part).bounds
            assert np.all(np.asarray(e.centre) >= lo - 0.3) and np.all(np.asarray(e.centre) <= hi + 0.3), (cat, e.name)
            if part.texture is not None:
                assert M.has_uv(part.mesh)
            answers.setdefault((cat, e.name), set()).add(e.answer)
        other = [p for b in bodies for p in b.parts]
        assert all(len(p.mesh.faces) for p in other)
    # answers are drawn from the seed, not fixed
    varied = [k for k, v in answers.items() if len(v) > 1]
    assert len(varied) >= 0.8 * len(answers), sorted(set(answers) - set(varied))


def test_evidence_normals_turn_with_the_target():
    _, a = build_target("car", np.random.default_rng(5), "s/t0", (0, 0, 0), 0.0)
    _, b = build_target("car", np.random.default_rng(5), "s/t0", (10, 0, 0), math.pi / 2)
    pa = next(e for e in a.evidence if e.name == "rear_plate")
    pb = next(e for e in b.evidence if e.name == "rear_plate")
    assert np.allclose(pa.normal, (-1, 0, 0)) and np.allclose(pb.normal, (0, -1, 0), atol=1e-9)
    assert pb.centre[1] < -1.5 and abs(pb.centre[0] - 10) < 0.1
    assert pa.answer == pb.answer


def test_build_target_rejects_unknown_names():
    with pytest.raises(KeyError, match="unknown target category"):
        build_target("spaceship", np.random.default_rng(0), "s/t0", (0, 0, 0), 0.0)
    with pytest.raises(KeyError, match="unknown colour"):
        build_target("car", np.random.default_rng(0), "s/t0", (0, 0, 0), 0.0, colour="mauve")


# -- environments ---------------------------------------------------------------------------------

@pytest.mark.parametrize("env", ENVIRONMENTS)
def test_every_environment_builds(env):
    t0 = time.perf_counter()
    scene = generate(env, 4, f"{env}-004", n_targets=2)
    assert time.perf_counter() - t0 < 2.0
    assert 30 <= len(scene.bodies) <= 130
    ids = [b.id for b in scene.bodies]
    assert len(set(ids)) == len(ids)
    assert [t.id for t in scene.targets] == [f"{env}-004/t0", f"{env}-004/t1"]
    for t in scene.targets:
        assert t.category in ENV_TARGETS[env]
        assert scene.body(t.body_id).kind == "target"
        for e in t.evidence:
            scene.body(e.body_id)
    assert scene.lighting.sun_direction[2] > 0.4
    # same-class distractors sit near the targets
    assert any(b.kind == "distractor" for b in scene.bodies)


def test_same_seed_same_scene_different_seed_different():
    for env in ("urban_block", "lakeside_pier", "informal_settlement"):
        a, b, c = generate(env, 7, "x"), generate(env, 7, "x"), generate(env, 8, "x")
        assert a.mesh_hash() == b.mesh_hash()
        assert a.lighting == b.lighting
        assert [e.answer for t in a.targets for e in t.evidence] == [e.answer for t in b.targets for e in t.evidence]
        assert a.mesh_hash() != c.mesh_hash()


def test_every_category_is_reachable_in_every_environment():
    for env, allowed in ENV_TARGETS.items():
        cats = set()
        for cat in allowed:
            _, t = build_target(cat, np.random.default_rng(0), "s/t0", (0, 0, 0), 0.0)
            cats |= {e.category for e in t.evidence}
        assert cats == set(CATEGORIES), (env, set(CATEGORIES) - cats)
    seen = {generate(env, s, "x").targets[0].category for env in ("urban_block",) for s in range(12)}
    assert len(seen) >= 3


def _endpoints(t):
    R, c = HemisphereSpec().radius(t.radius), np.asarray(t.centre)
    for el in (20, 40, 60):
        e = math.radians(el)
        for k in range(12):
            az = 2 * math.pi * k / 12
            yield Pose.looking_at(c + R * np.array([math.cos(e) * math.cos(az), math.cos(e) * math.sin(az), math.sin(e)]), c)


@pytest.mark.parametrize("env", ENVIRONMENTS)
def test_targets_have_open_sky_and_free_endpoints(env):
    from pipeline.world.collision import CollisionWorld
    for seed in (0, 1):
        scene = generate(env, seed, "x", n_targets=2)
        world = CollisionWorld(scene, radius=0.4)
        for t in scene.targets:
            tb = scene.body(t.body_id)
            top = tb.world_mesh().bounds[1][2]
            above = np.array([t.centre[0], t.centre[1], top + 2.0])   # a 1.5 m ball 0.5 m over the top
            assert not world.segment_collides(above, above, radius=1.5), (env, seed, t.category)
            # open sky: a UAV can climb straight up from just over the target
            assert not world.segment_collides(above - (0, 0, 1.0), above + (0, 0, 35.0)), (env, seed, t.category)
            # most hemisphere endpoints are free for a UAV of radius 0.4 m (some may touch the
            # target's own figure or neighbour, or the target itself at 20 degrees)
            free = [not world.segment_collides(p.position, p.position) for p in _endpoints(t)]
            assert np.mean(free) >= 0.7, (env, seed, t.category, np.mean(free))
            assert all(free[24:]), (env, seed, t.category)          # all 60-degree endpoints


# -- legibility on real renders ------------------------------------------------------------------

def _glyph_px_in_render(w, frame, e) -> float:
    """A text part's glyph cap height as the render shows it: the height of the part's visible
    mask (its quad) times the share of the quad the glyphs take."""
    rows = np.nonzero(w.part_mask(frame, e.body_id, e.link).any(axis=1))[0]
    body = w.scene.body(e.body_id)
    quad_h = float(np.ptp(next(p for p in body.parts if p.name == e.link).mesh.vertices[:, 2]))
    return (rows.max() - rows.min() + 1) * e.feature_m / quad_h if len(rows) else 0.0


@pytest.mark.parametrize("category", sorted(TARGET_LIBRARY))
def test_evidence_needs_the_right_viewpoint(category):
    """On real renders: no evidence part is legible from start views 15 m away (4 and 10 m up);
    each is legible from some candidate endpoint (the hemisphere or its part's ring); and no part
    called legible has its feature below its category's pixel minimum (a text's glyphs measured
    in the render itself)."""
    from pipeline.spec import Spec
    from pipeline.stages.endpoints import candidates
    from pipeline.world.simulator import World
    bodies, t = build_target(category, np.random.default_rng(11), "s/t0", (0, 0, 0), 0.6)
    scene = Scene("s", "urban_block", 11, [ground_body("asphalt")] + bodies, [t])
    cam = Camera()
    c = np.asarray(t.centre)
    with World(scene) as w:
        for k in range(4):
            az = 2 * math.pi * k / 4 + 0.3
            z = 4.0 if k % 2 else 10.0
            ev = w.evidence(Pose.looking_at((c[0] + 15 * math.cos(az), c[1] + 15 * math.sin(az), z), c), cam, t.id)
            assert ev.in_frustum and ev.pixels > 0
            assert not ev.legible_parts(), (k, {n: p for n, p in ev.parts.items() if p.legible})
        legible = set()
        for cand in candidates(t, Spec(), cam):
            pose = Pose.looking_at(cand.position, cand.look_at)
            frame = w.render(pose, cam)
            ev = w.evidence(pose, cam, t.id, frame=frame)
            for e in t.evidence:
                pe = ev.parts[e.name]
                if not pe.legible:
                    continue
                rule = PIXEL_RULES[e.category]
                assert pe.feature_px >= rule.legible_px and pe.in_frame >= rule.in_frame_legible
                assert pe.unoccluded >= e.min_unoccluded and pe.pixels > 0
                if e.category == "Text Recognition":
                    assert _glyph_px_in_render(w, frame, e) >= 0.8 * rule.legible_px, (e.name, cand)
                legible.add(e.name)
    assert legible == {e.name for e in t.evidence}
