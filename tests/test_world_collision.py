"""Collision: the UAV sphere's swept capsule against the scene's fcl broadphase manager."""
from __future__ import annotations

import numpy as np
import pytest
import trimesh

from pipeline.world.collision import CollisionWorld, _quaternion_z_to
from pipeline.world.scene import Body, Part, Scene
from pipeline.world.simulator import World


def wall_scene() -> Scene:
    # A 5 cm thin wall in the plane x = 5 (4.975 .. 5.025), 10 m wide in y, 6 m tall;
    # a cylinder (a BVH/convex object, not a box) at (0, 8); a non-convex L-shaped mesh at (-6, 0).
    wall = Body("wall", "wall", [Part("w", trimesh.creation.box((0.05, 10.0, 6.0)))], position=(5.0, 0.0, 3.0))
    post = Body("post", "pole", [Part("p", trimesh.creation.cylinder(0.5, 4.0, sections=32))], position=(0.0, 8.0, 2.0))
    l_shape = trimesh.util.concatenate([trimesh.creation.box((2, 0.4, 3)),
                                        trimesh.creation.box((0.4, 2, 3), transform=trimesh.transformations.translation_matrix([0.8, 1.0, 0]))])
    ell = Body("ell", "wall", [Part("l", l_shape)], position=(-6.0, 0.0, 1.5))
    decal = Body("decal", "decal", [Part("d", trimesh.creation.box((1, 1, 1)))], position=(0.0, -8.0, 2.0), collides=False)
    return Scene("collide", "urban_block", 0, [wall, post, ell, decal], [])


@pytest.fixture(scope="module")
def world():
    w = World(wall_scene(), uav_radius=0.3)
    yield w
    w.close()


def test_rotation_takes_z_to_direction():
    for d in ([1, 0, 0], [0, 0, 1], [0, 0, -1], [0.3, -0.4, 0.8]):
        d = np.asarray(d, float) / np.linalg.norm(d)
        w, x, y, z = _quaternion_z_to(*d)
        q = trimesh.transformations.quaternion_matrix([w, x, y, z])[:3, :3]
        assert np.allclose(q @ [0, 0, 1], d)


def test_thin_wall_caught_between_free_endpoints(world):
    p0, p1 = (4.0, 0.0, 2.0), (6.0, 0.0, 2.0)
    assert not world.segment_collides(p0, p0) and not world.segment_collides(p1, p1)
    assert world.segment_collides(p0, p1)
    assert world.segment_collides(p1, p0)
    # at 10 Hz a 20 m/s UAV moves 2 m a step: the wall is still caught
    assert world.segment_collides((3.9, 1.0, 1.0), (6.1, -1.0, 1.5))


def test_segment_beside_wall_clears(world):
    # parallel to the wall, 0.5 m away: a 0.3 m sphere misses, a 0.6 m sphere touches
    assert not world.segment_collides((4.5, -3.0, 2.0), (4.5, 3.0, 2.0))
    assert world.segment_collides((4.5, -3.0, 2.0), (4.5, 3.0, 2.0), radius=0.6)
    # passing around the wall's end (it ends at y = 5)
    assert not world.segment_collides((4.0, 5.5, 2.0), (6.0, 5.5, 2.0))
    # above the wall (top at z = 6)
    assert not world.segment_collides((4.0, 0.0, 6.5), (6.0, 0.0, 6.5))


def test_ground_and_non_colliding_bodies(world):
    assert world.segment_collides((10, 10, 1.0), (12, 10, 0.2))     # dips into the ground
    assert not world.segment_collides((10, 10, 1.0), (12, 10, 0.5))
    assert not world.segment_collides((-1, -8, 2), (1, -8, 2))     # through a decal (collides=False)


def test_meshes_and_solids(world):
    assert world.segment_collides((-2, 8, 1), (2, 8, 1))           # through the cylinder
    assert world.segment_collides((0, 8, 1), (0, 8, 1))            # a point inside the cylinder
    assert world.segment_collides((-8, 0.0, 1.5), (-4, 0.0, 1.5))  # through the L mesh
    assert not world.segment_collides((-6.6, 1.0, 1.5), (-5.6, 1.0, 1.5), radius=0.2)  # inside the L's notch


def test_first_collision_index(world):
    pts = np.array([[0, 0, 2], [2, 0, 2], [4, 0, 2], [6, 0, 2], [8, 0, 2]], float)
    assert world.first_collision(pts) == 2
    assert world.first_collision(pts[:3]) is None
    assert world.first_collision(pts[::-1]) == 1
    assert world.first_collision([[0, 0, 2]]) is None
    assert world.first_collision([[5, 0, 2]]) == 0


def test_clearance(world):
    assert world.clearance((4.0, 0.0, 2.0)) == pytest.approx(0.975, abs=0.01)      # to the wall
    assert world.clearance((20.0, 20.0, 3.0)) == pytest.approx(3.0, abs=0.01)      # to the ground
    assert world.clearance((0.0, 6.0, 2.0)) == pytest.approx(1.5, abs=0.03)        # to the cylinder
    assert world.clearance((5.0, 0.0, 2.0)) == 0.0                                   # inside the wall


def test_collision_world_from_meshes():
    rng = np.random.default_rng(0)
    centres = rng.uniform(-90, 90, (200, 2))
    boxes = [trimesh.creation.box((2, 2, 2), transform=trimesh.transformations.translation_matrix([x, y, 1.0]))
             for x, y in centres]
    cw = CollisionWorld(radius=0.4, extent=100, meshes=boxes)
    assert len(cw) == 201                                        # boxes + ground
    x, y = centres[0]
    assert cw.segment_collides((x - 3, y, 1.0), (x + 3, y, 1.0))
    assert cw.clearance((x, y, 3.0)) == pytest.approx(1.0, abs=1e-6)


def test_rotated_scaled_box_is_exact():
    from pipeline.world.collision import _box_geometry
    body = Body("b", "building", [Part("p", trimesh.creation.box((2.0, 1.0, 1.0)))], position=(0, 0, 5), yaw=np.pi / 4,
                scale=2.0)   # a 4 x 2 x 2 box turned 45 degrees
    assert _box_geometry(body.parts[0].mesh, body.transform()) is not None
    cw = CollisionWorld(Scene("s", "urban_block", 0, [body], []), radius=0.05)
    d = np.array([np.cos(np.pi / 4), np.sin(np.pi / 4), 0.0])
    assert cw.clearance(d * 2.5 + [0, 0, 5]) == pytest.approx(0.5, abs=1e-6)   # along its long axis
    assert cw.clearance(np.array([-d[1], d[0], 0]) * 1.5 + [0, 0, 5]) == pytest.approx(0.5, abs=1e-6)
    assert cw.clearance((0, 0, 5)) == 0.0
    assert _box_geometry(trimesh.creation.icosphere(), np.eye(4)) is None
