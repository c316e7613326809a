"""Collision: the UAV as a sphere against one python-fcl broadphase manager for the whole scene.

The manager is built from the same trimesh meshes the renderer draws, in world coordinates, plus
the ground as a large thin box under z = 0. Each part becomes one collision object: an exact
``fcl.Box`` when the part is a box, an ``fcl.Convex`` when it is a closed convex mesh (both are
solid, so a point inside a building collides), otherwise a triangle ``BVHModel`` (a surface).

A sphere moving on a straight segment sweeps a capsule, so ``segment_collides`` is one discrete
capsule query; this is exact for the straight 10 Hz segments of a trajectory and, unlike FCL's
continuous collision (see DESIGN.md's pitfall), it catches a thin wall between two free endpoints.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import fcl
import numpy as np
import trimesh

from .scene import Scene

GROUND_THICKNESS = 1.0


def _quaternion_z_to(dx: float, dy: float, dz: float) -> np.ndarray:
    """Unit quaternion (w, x, y, z) rotating +z onto the unit vector ``(dx, dy, dz)``."""
    w = 1.0 + dz
    if w < 1e-12:
        return np.array([0.0, 1.0, 0.0, 0.0])       # half a turn about x
    n = math.sqrt(w * w + dx * dx + dy * dy)
    return np.array([w / n, -dy / n, dx / n, 0.0])


def _box_geometry(mesh: trimesh.Trimesh, transform: np.ndarray):
    """(fcl.Box, Transform) when ``mesh`` is exactly an axis-aligned box in its own frame, else None.

    ``transform`` (4x4, rotation times a uniform scale, plus translation) places it in the world.
    Checking the corners of the local bounds is cheap, unlike fitting an oriented box."""
    if len(mesh.vertices) != 8 or len(mesh.faces) != 12:
        return None
    v = np.asarray(mesh.vertices, dtype=np.float64)
    lo, hi = v.min(0), v.max(0)
    ext = hi - lo
    if np.any(ext <= 1e-9):
        return None
    tol = 1e-9 * max(1.0, float(np.abs(v).max()))
    at_lo, at_hi = np.abs(v - lo) <= tol, np.abs(v - hi) <= tol
    if not np.all(at_lo ^ at_hi):
        return None
    corners = {tuple(r) for r in at_hi.astype(int)}
    if len(corners) != 8:
        return None
    m = np.asarray(transform, dtype=np.float64)
    lin = m[:3, :3]
    scale = float(np.cbrt(abs(np.linalg.det(lin))))
    rot = lin / scale
    if not np.allclose(rot @ rot.T, np.eye(3), atol=1e-9):
        return None                 # non-uniform scale or shear: not a box any more
    centre = m[:3, :3] @ ((lo + hi) / 2.0) + m[:3, 3]
    return fcl.Box(*(ext * scale)), fcl.Transform(rot, centre)


def _geometry(mesh: trimesh.Trimesh, transform: np.ndarray | None = None):
    """The fcl geometry and world transform for a mesh placed by ``transform``."""
    tf = np.eye(4) if transform is None else np.asarray(transform, dtype=np.float64)
    box = _box_geometry(mesh, tf)
    if box is not None:
        return box
    if transform is not None:
        mesh = mesh.copy()
        mesh.apply_transform(tf)
    v = np.ascontiguousarray(mesh.vertices, dtype=np.float64)
    f = np.ascontiguousarray(mesh.faces, dtype=np.int32)
    if 4 <= len(f) and len(v) <= 256 and mesh.is_watertight and mesh.is_convex:
        faces = np.hstack([np.full((len(f), 1), 3, dtype=np.int32), f]).ravel()
        return fcl.Convex(v, len(f), faces), fcl.Transform()
    bvh = fcl.BVHModel()
    bvh.beginModel(len(v), len(f))
    bvh.addSubModel(v, f)
    bvh.endModel()
    return bvh, fcl.Transform()


@dataclass
class CollisionObjectInfo:
    body_index: int            # index into scene.bodies, -1 for the ground box
    part_index: int


class CollisionWorld:
    """One broadphase manager over a scene's colliding parts and the ground."""

    def __init__(self, scene: Scene | None = None, radius: float = 0.4, ground: bool = True,
                 extent: float | None = None, meshes=()):
        """From a scene's colliding parts and/or extra world-space ``meshes``."""
        self.radius = float(radius)
        self._objects: list[fcl.CollisionObject] = []
        self._geoms = []           # keep geometries alive as long as their objects
        self.info: list[CollisionObjectInfo] = []
        self._by_geometry: dict | None = None     # id(geometry) -> its info, built on the first hit
        if scene is not None:
            for bi, body in enumerate(scene.bodies):
                if not body.collides:
                    continue
                for pi, part in enumerate(body.parts):
                    if len(part.mesh.faces) == 0:
                        continue
                    self.add_mesh(part.mesh, bi, pi, transform=body.transform())
            extent = scene.extent if extent is None else extent
        for mesh in meshes:
            self.add_mesh(mesh)
        if ground:
            e = 2.0 * float(extent if extent is not None else 100.0) + 200.0
            self.add_geometry(fcl.Box(e, e, GROUND_THICKNESS),
                              fcl.Transform(np.array([0.0, 0.0, -GROUND_THICKNESS / 2.0])), -1, 0)
        self.manager = fcl.DynamicAABBTreeCollisionManager()
        self.manager.registerObjects(self._objects)
        self.manager.setup()

    def add_mesh(self, mesh: trimesh.Trimesh, body_index: int = -1, part_index: int = 0,
                 transform: np.ndarray | None = None) -> None:
        # only while constructing: the manager is set up once, at the end of __init__
        geom, tf = _geometry(mesh, transform)
        self.add_geometry(geom, tf, body_index, part_index)

    def add_geometry(self, geom, tf, body_index: int, part_index: int) -> None:
        self._geoms.append(geom)
        self._objects.append(fcl.CollisionObject(geom, tf))
        self.info.append(CollisionObjectInfo(body_index, part_index))

    def __len__(self) -> int:
        return len(self._objects)

    def _collides(self, obj: fcl.CollisionObject) -> bool:
        data = fcl.CollisionData(request=fcl.CollisionRequest())
        self.manager.collide(obj, data, fcl.defaultCollisionCallback)
        return bool(data.result.is_collision)

    def _swept(self, p0, p1, radius: float | None) -> fcl.CollisionObject:
        """The capsule a sphere of ``radius`` sweeps moving straight from ``p0`` to ``p1``."""
        # plain floats: small numpy operations would cost more than the FCL query itself
        r = self.radius if radius is None else float(radius)
        ax, ay, az = (float(c) for c in p0)
        bx, by, bz = (float(c) for c in p1)
        dx, dy, dz = bx - ax, by - ay, bz - az
        length = math.sqrt(dx * dx + dy * dy + dz * dz)
        mid = np.array([(ax + bx) / 2.0, (ay + by) / 2.0, (az + bz) / 2.0])
        if length < 1e-9:
            return fcl.CollisionObject(fcl.Sphere(r), fcl.Transform(mid))
        return fcl.CollisionObject(fcl.Capsule(r, length),
                                   fcl.Transform(_quaternion_z_to(dx / length, dy / length, dz / length), mid))

    def segment_collides(self, p0, p1, radius: float | None = None) -> bool:
        """Whether a sphere of ``radius`` moving straight from ``p0`` to ``p1`` touches anything."""
        return self._collides(self._swept(p0, p1, radius))

    def segment_hit(self, p0, p1, radius: float | None = None) -> CollisionObjectInfo | None:
        """What the sphere moving from ``p0`` to ``p1`` touches (one contact's body and part; the
        ground's body index is -1), or None when it touches nothing."""
        probe = self._swept(p0, p1, radius)
        data = fcl.CollisionData(request=fcl.CollisionRequest(num_max_contacts=1, enable_contact=True))
        self.manager.collide(probe, data, fcl.defaultCollisionCallback)
        if not data.result.is_collision or not data.result.contacts:
            return None
        c = data.result.contacts[0]
        if self._by_geometry is None:
            self._by_geometry = {id(g): info for g, info in zip(self._geoms, self.info)}
        return self._by_geometry.get(id(c.o1)) or self._by_geometry.get(id(c.o2))

    def first_collision(self, points, radius: float | None = None) -> int | None:
        """Index ``i`` of the first segment ``points[i] -> points[i+1]`` that collides, else None.

        A single point is tested as a sphere (index 0)."""
        pts = np.atleast_2d(np.asarray(points, dtype=np.float64))
        if len(pts) == 1:
            return 0 if self.segment_collides(pts[0], pts[0], radius) else None
        for i in range(len(pts) - 1):
            if self.segment_collides(pts[i], pts[i + 1], radius):
                return i
        return None

    def clearance(self, p) -> float:
        """Distance from the point to the nearest geometry (ground included); 0 inside a solid."""
        q = np.asarray(p, dtype=np.float64)
        probe = fcl.CollisionObject(fcl.Sphere(1e-6), fcl.Transform(q))
        if self._collides(probe):
            return 0.0
        data = fcl.DistanceData()
        self.manager.distance(probe, data, fcl.defaultDistanceCallback)
        d = float(data.result.min_distance)
        return max(0.0, d + 1e-6) if math.isfinite(d) else float("inf")
