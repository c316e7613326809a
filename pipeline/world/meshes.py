"""Mesh primitives the procedural world is made of.

Every builder returns a ``trimesh.Trimesh`` built with ``process=False`` (so UV seams survive)
whose triangles wind counter-clockwise seen from outside: TinyRenderer draws one side only, so an
inward-facing triangle is invisible. Textured primitives carry UVs in
``mesh.visual.uv`` with the OBJ convention (v = 0 at the bottom of the image), and the UVs of a
face increase to the right and upwards as a viewer in front of that face sees it, so text reads
the right way round. ``uv_tile`` (metres per texture repeat) tiles a texture over large faces;
TinyRenderer wraps UVs above 1.

Triangle counts are kept small (cylinders have 14 sections) because rendering dominates the
pipeline's cost.
"""
from __future__ import annotations

import math

import numpy as np
import trimesh

SECTIONS = 14
# One shared, image-less material: building a default one per mesh costs more than the mesh.
_MATERIAL = trimesh.visual.material.SimpleMaterial()


def make_mesh(vertices, faces, uv=None) -> trimesh.Trimesh:
    """A mesh that keeps its vertices as given (no merging) and optional per-vertex UVs."""
    m = trimesh.Trimesh(vertices=np.asarray(vertices, dtype=np.float64),
                        faces=np.asarray(faces, dtype=np.int64), process=False)
    if uv is not None:
        m.visual = trimesh.visual.TextureVisuals(uv=np.asarray(uv, dtype=np.float64), material=_MATERIAL)
    return m


def has_uv(mesh: trimesh.Trimesh) -> bool:
    uv = getattr(mesh.visual, "uv", None)
    return uv is not None and len(uv) == len(mesh.vertices)


def combine(meshes: list[trimesh.Trimesh]) -> trimesh.Trimesh:
    """Concatenate meshes into one, keeping UVs when every input has them."""
    meshes = [m for m in meshes if m is not None and len(m.faces)]
    if len(meshes) == 1:
        return meshes[0]
    verts, faces, uvs, off = [], [], [], 0
    keep_uv = all(has_uv(m) for m in meshes)
    for m in meshes:
        verts.append(np.asarray(m.vertices))
        faces.append(np.asarray(m.faces) + off)
        if keep_uv:
            uvs.append(np.asarray(m.visual.uv))
        off += len(m.vertices)
    return make_mesh(np.vstack(verts), np.vstack(faces), np.vstack(uvs) if keep_uv else None)


def transformed(mesh: trimesh.Trimesh, matrix: np.ndarray) -> trimesh.Trimesh:
    """A copy of ``mesh`` under a 4x4 transform (UVs kept; a mirror would flip winding, so none)."""
    v = np.asarray(mesh.vertices) @ matrix[:3, :3].T + matrix[:3, 3]
    return make_mesh(v, mesh.faces, mesh.visual.uv if has_uv(mesh) else None)


def rotation(rx: float = 0.0, ry: float = 0.0, rz: float = 0.0, about=(0.0, 0.0, 0.0),
             offset=(0.0, 0.0, 0.0)) -> np.ndarray:
    """4x4: rotate about x, then y, then z (radians) around ``about``, then translate by ``offset``."""
    cx, sx, cy, sy, cz, sz = math.cos(rx), math.sin(rx), math.cos(ry), math.sin(ry), math.cos(rz), math.sin(rz)
    r = (np.array([[cz, -sz, 0], [sz, cz, 0], [0, 0, 1]])
         @ np.array([[cy, 0, sy], [0, 1, 0], [-sy, 0, cy]])
         @ np.array([[1, 0, 0], [0, cx, -sx], [0, sx, cx]]))
    a = np.asarray(about, dtype=np.float64)
    t = np.eye(4)
    t[:3, :3] = r
    t[:3, 3] = a - r @ a + np.asarray(offset, dtype=np.float64)
    return t


def moved(mesh: trimesh.Trimesh, offset) -> trimesh.Trimesh:
    t = np.eye(4)
    t[:3, 3] = offset
    return transformed(mesh, t)


def turned(mesh: trimesh.Trimesh, rx=0.0, ry=0.0, rz=0.0, about=(0.0, 0.0, 0.0)) -> trimesh.Trimesh:
    return transformed(mesh, rotation(rx, ry, rz, about))


def quad(centre, normal, up, width: float, height: float, uv_tile: float | None = None,
         uv_rect=(0.0, 0.0, 1.0, 1.0)) -> trimesh.Trimesh:
    """A one-sided rectangle facing ``normal`` with ``up`` along its height.

    UVs run over ``uv_rect`` = (u0, v0, u1, v1) (the whole texture by default) or, with
    ``uv_tile``, repeat every ``uv_tile`` metres."""
    n = np.asarray(normal, dtype=np.float64)
    n = n / np.linalg.norm(n)
    u = np.asarray(up, dtype=np.float64)
    u = u - n * np.dot(u, n)
    u = u / np.linalg.norm(u)
    r = np.array([u[1] * n[2] - u[2] * n[1], u[2] * n[0] - u[0] * n[2], u[0] * n[1] - u[1] * n[0]])  # u x n: the viewer's right
    c = np.asarray(centre, dtype=np.float64)
    hw, hh = width / 2.0, height / 2.0
    v = np.array([c - r * hw - u * hh, c + r * hw - u * hh, c + r * hw + u * hh, c - r * hw + u * hh])
    if uv_tile:
        su, sv = width / uv_tile, height / uv_tile
        uv = np.array([[0, 0], [su, 0], [su, sv], [0, sv]], dtype=np.float64)
    else:
        u0, v0, u1, v1 = uv_rect
        uv = np.array([[u0, v0], [u1, v0], [u1, v1], [u0, v1]], dtype=np.float64)
    return make_mesh(v, [[0, 1, 2], [0, 2, 3]], uv)


_BOX_CORNERS = np.array([[x, y, z] for x in (-0.5, 0.5) for y in (-0.5, 0.5) for z in (-0.5, 0.5)])
# faces of the unit box on the 8 corners above (wound inwards; reversed when used)
_BOX_FACES = np.array([[0, 2, 3], [0, 3, 1],  # -x
                       [4, 5, 7], [4, 7, 6],  # +x
                       [0, 1, 5], [0, 5, 4],  # -y
                       [2, 6, 7], [2, 7, 3],  # +y
                       [0, 4, 6], [0, 6, 2],  # -z
                       [1, 3, 7], [1, 7, 5]])  # +z


def box(size, centre=(0.0, 0.0, 0.0), textured: bool = False, uv_tile: float | None = None) -> trimesh.Trimesh:
    """An axis-aligned box. Untextured boxes have 8 vertices (collision treats them as exact
    boxes); textured ones have 4 vertices a face so each face maps the texture on its own."""
    s = np.asarray(size, dtype=np.float64)
    c = np.asarray(centre, dtype=np.float64)
    if not textured and uv_tile is None:
        return make_mesh(_BOX_CORNERS * s + c, _BOX_FACES[:, ::-1])
    sx, sy, sz = s
    z = (0.0, 0.0, 1.0)
    faces = [
        quad(c + (sx / 2, 0, 0), (1, 0, 0), z, sy, sz, uv_tile),
        quad(c - (sx / 2, 0, 0), (-1, 0, 0), z, sy, sz, uv_tile),
        quad(c + (0, sy / 2, 0), (0, 1, 0), z, sx, sz, uv_tile),
        quad(c - (0, sy / 2, 0), (0, -1, 0), z, sx, sz, uv_tile),
        quad(c + (0, 0, sz / 2), (0, 0, 1), (1, 0, 0), sy, sx, uv_tile),
        quad(c - (0, 0, sz / 2), (0, 0, -1), (1, 0, 0), sy, sx, uv_tile),
    ]
    return combine(faces)


def cylinder(radius: float, height: float, centre=(0.0, 0.0, 0.0), sections: int = SECTIONS,
             axis: str = "z", radius_top: float | None = None) -> trimesh.Trimesh:
    """A closed cylinder (or frustum with ``radius_top``) along ``axis``, centred at ``centre``.
    UVs wrap u around the side and v along the height; caps map to the texture's centre."""
    rt = radius if radius_top is None else radius_top
    a = np.linspace(0.0, 2.0 * math.pi, sections + 1)
    ca, sa = np.cos(a), np.sin(a)
    h = height / 2.0
    verts, uv, faces = [], [], []
    # side: sections+1 columns (the seam is duplicated for UVs)
    for i in range(sections + 1):
        verts.append([radius * ca[i], radius * sa[i], -h])
        verts.append([rt * ca[i], rt * sa[i], h])
        uv += [[i / sections, 0.0], [i / sections, 1.0]]
    for i in range(sections):
        b0, t0, b1, t1 = 2 * i, 2 * i + 1, 2 * i + 2, 2 * i + 3
        faces.append([b0, b1, t1])
        if rt > 1e-9:
            faces.append([b0, t1, t0])
    for z, r, up in ((h, rt, True), (-h, radius, False)):
        if r <= 1e-9:
            continue
        c0 = len(verts)
        verts.append([0.0, 0.0, z])
        uv.append([0.5, 0.5])
        for i in range(sections):
            verts.append([r * ca[i], r * sa[i], z])
            uv.append([0.5 + 0.5 * ca[i], 0.5 + 0.5 * sa[i]])
        for i in range(sections):
            j, k = c0 + 1 + i, c0 + 1 + (i + 1) % sections
            faces.append([c0, j, k] if up else [c0, k, j])
    m = make_mesh(verts, faces, uv)
    if axis == "x":
        m = turned(m, ry=math.pi / 2)
    elif axis == "y":
        m = turned(m, rx=-math.pi / 2)
    return moved(m, centre)


def cone(radius: float, height: float, base_centre=(0.0, 0.0, 0.0), sections: int = SECTIONS) -> trimesh.Trimesh:
    """A cone standing on ``base_centre`` (apex up)."""
    c = np.asarray(base_centre, dtype=np.float64)
    return cylinder(radius, height, c + (0, 0, height / 2.0), sections, radius_top=0.0)


def sphere(radius: float, centre=(0.0, 0.0, 0.0), subdivisions: int = 1) -> trimesh.Trimesh:
    """An icosphere (80 triangles at one subdivision) with spherical UVs."""
    ico = trimesh.creation.icosphere(subdivisions=subdivisions, radius=1.0)
    v = np.asarray(ico.vertices)
    uv = np.stack([0.5 + np.arctan2(v[:, 1], v[:, 0]) / (2 * math.pi), 0.5 + np.arcsin(np.clip(v[:, 2], -1, 1)) / math.pi], axis=1)
    return make_mesh(v * radius + np.asarray(centre, dtype=np.float64), ico.faces, uv)


def prism(profile, length: float, centre=(0.0, 0.0, 0.0), axis: str = "y") -> trimesh.Trimesh:
    """Extrude a convex 2-D polygon (counter-clockwise, in the plane normal to ``axis``) by
    ``length``. For ``axis="y"`` the profile's coordinates are (x, z): a gable roof is a
    triangle profile extruded along the ridge."""
    p = np.asarray(profile, dtype=np.float64)
    n = len(p)
    h = length / 2.0
    # build along +z with profile in (x, y), then rotate the z axis onto ``axis``
    verts, uv, faces = [], [], []
    perim = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.roll(p, -1, axis=0) - p, axis=1))])
    for i in range(n):
        j = (i + 1) % n
        base = len(verts)
        verts += [[*p[i], -h], [*p[j], -h], [*p[j], h], [*p[i], h]]
        uv += [[perim[i], 0], [perim[i + 1], 0], [perim[i + 1], length], [perim[i], length]]
        faces += [[base, base + 1, base + 2], [base, base + 2, base + 3]]
    for z, top in ((h, True), (-h, False)):
        base = len(verts)
        for q in p:
            verts.append([q[0], q[1], z])
            uv.append([q[0], q[1]])
        for i in range(1, n - 1):
            faces.append([base, base + i, base + i + 1] if top else [base, base + i + 1, base + i])
    m = make_mesh(verts, faces, uv)
    # outward check: the side normals must point away from the profile's centroid
    if axis == "y":
        # profile (x, z), extrusion along y: map (px, py, pz) -> (px, -pz, py) keeps handedness
        m = transformed(m, np.array([[1, 0, 0, 0], [0, 0, -1, 0], [0, 1, 0, 0], [0, 0, 0, 1]], dtype=np.float64))
    elif axis == "x":
        # profile (y, z), extrusion along x: (py, pz, px) cyclic permutation keeps handedness
        m = transformed(m, np.array([[0, 0, 1, 0], [1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 0, 1]], dtype=np.float64))
    return moved(m, centre)


def ground_slab(half_size: float, uv_tile: float = 4.0, thickness: float = 0.2, top: float = 0.0) -> trimesh.Trimesh:
    """A square slab whose textured top face lies at ``top`` (default z = 0)."""
    s = 2.0 * half_size
    return box((s, s, thickness), (0.0, 0.0, top - thickness / 2.0), uv_tile=uv_tile)


def rod(p0, p1, radius: float, sections: int = 8) -> trimesh.Trimesh:
    """A thin cylinder from ``p0`` to ``p1`` (limbs, frame tubes, poles)."""
    a = np.asarray(p0, dtype=np.float64)
    b = np.asarray(p1, dtype=np.float64)
    d = b - a
    L = float(np.linalg.norm(d))
    m = cylinder(radius, L, (0.0, 0.0, 0.0), sections)
    d = d / L
    z = np.array([0.0, 0.0, 1.0])
    v = np.cross(z, d)
    s, c = np.linalg.norm(v), float(np.dot(z, d))
    if s < 1e-9:
        r = np.eye(3) if c > 0 else np.diag([1.0, -1.0, -1.0])
    else:
        k = np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])
        r = np.eye(3) + k + k @ k * ((1 - c) / (s * s))
    t = np.eye(4)
    t[:3, :3] = r
    t[:3, 3] = (a + b) / 2.0
    return transformed(m, t)


def outward_fraction(mesh: trimesh.Trimesh) -> float:
    """Share of faces whose normal points away from the mesh's centroid (1.0 for convex
    primitives wound outwards); a quick check of winding used by the tests."""
    c = np.asarray(mesh.vertices).mean(axis=0)
    tri = np.asarray(mesh.triangles)
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    return float(np.mean(np.einsum("ij,ij->i", n, tri.mean(axis=1) - c) > 0))
