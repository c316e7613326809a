"""The nine procedural environments, mirroring the paper's UAV-ON variety.

``generate(environment, seed, scene_id, n_targets)`` builds a Scene: a textured ground, the
environment's background (buildings, trees, fences, water, props), the targets with their
auxiliary bodies, occluders placed just outside each target's clear zone (so some start views
are partial or hidden), same-class distractors of the same colour nearby, and the lighting.

Each target keeps a clear zone: nothing but its own low auxiliary bodies within its hemisphere
radius (``HemisphereSpec.radius``, from the spec) plus ``CLEARANCE`` metres, and open sky above
it, so a UAV of radius 0.4 m can fly to the hemisphere endpoints.

Everything is drawn from ``numpy.random.default_rng`` seeded by the scene seed (targets and
distractors from their own derived streams), never from global state: the same seed gives the
same meshes (``Scene.mesh_hash``).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from ..spec import HemisphereSpec
from . import meshes as M
from . import textures as T
from .scene import ENVIRONMENTS, Body, Lighting, Part, Scene, Target
from .targets import COLOURS, DARK, GLASS, WOOD, build_target, car_shell, pick, rgba

CLEARANCE = 1.0        # metres beyond the hemisphere radius kept free around a target
EXTENT = 50.0          # half-size of the ground square

# environment -> target categories that fit it, the first listed most often
ENV_TARGETS: dict[str, tuple[str, ...]] = {
    "urban_block": ("car", "road_sign", "bicycle", "bench", "truck"),
    "industrial_zone": ("truck", "shipping_container", "car", "road_sign", "bench"),
    "construction_site": ("excavator", "truck", "shipping_container", "road_sign", "bench"),
    "residential": ("car", "bicycle", "bench", "basketball", "road_sign"),
    "lakeside_pier": ("wooden_pier", "bench", "bicycle", "car"),
    "campsite": ("tent", "bench", "bicycle", "car", "road_sign"),
    "beach": ("basketball", "bicycle", "bench", "car", "road_sign"),
    "snow_field": ("cabin", "car", "truck", "bench"),
    "informal_settlement": ("shack", "bicycle", "car", "road_sign"),
}

GROUND = {"urban_block": "asphalt", "industrial_zone": "concrete", "construction_site": "dirt",
          "residential": "grass", "lakeside_pier": "grass", "campsite": "grass", "beach": "sand",
          "snow_field": "snow", "informal_settlement": "dirt"}

SKY = {"snow_field": (0.78, 0.82, 0.88), "beach": (0.55, 0.75, 0.95), "industrial_zone": (0.66, 0.7, 0.75)}


@dataclass
class Layout:
    """The scene under construction: bodies, and the circles already taken on the ground."""

    rng: np.random.Generator
    bodies: list[Body] = field(default_factory=list)
    taken: list[tuple[float, float, float]] = field(default_factory=list)     # (x, y, r)
    clear: list[tuple[float, float, float]] = field(default_factory=list)     # target clear zones
    counts: dict[str, int] = field(default_factory=dict)

    def new_id(self, kind: str) -> str:
        n = self.counts.get(kind, 0)
        self.counts[kind] = n + 1
        return f"{kind}_{n:03d}"

    def fits(self, x: float, y: float, r: float, margin: float = 0.3) -> bool:
        if max(abs(x), abs(y)) + r > EXTENT - 1.0:
            return False
        for cx, cy, cr in self.clear + self.taken:
            if math.hypot(x - cx, y - cy) < r + cr + margin:
                return False
        return True

    def add(self, kind: str, parts: list[Part], x: float, y: float, yaw: float = 0.0, r: float = 0.0,
            collides: bool = True, z: float = 0.0) -> Body:
        b = Body(id=self.new_id(kind), kind=kind, parts=parts, position=(float(x), float(y), float(z)),
                 yaw=float(yaw), collides=collides)
        self.bodies.append(b)
        if r > 0:
            self.taken.append((float(x), float(y), float(r)))
        return b

    def scatter(self, n: int, r: float, make: Callable[[float, float, float], None], region=None,
                tries: int = 30) -> int:
        """Place up to ``n`` things of footprint radius ``r`` at free spots; ``make(x, y, yaw)``
        adds each. ``region`` (x0, x1, y0, y1) bounds the spots."""
        x0, x1, y0, y1 = region or (-EXTENT + r + 1, EXTENT - r - 1, -EXTENT + r + 1, EXTENT - r - 1)
        placed = 0
        for _ in range(n):
            for _ in range(tries):
                x, y = float(self.rng.uniform(x0, x1)), float(self.rng.uniform(y0, y1))
                if self.fits(x, y, r):
                    make(x, y, float(self.rng.uniform(-math.pi, math.pi)))
                    placed += 1
                    break
        return placed


def P(name, mesh, colour=(0.7, 0.7, 0.7), texture=None) -> Part:
    mesh = M.combine(mesh) if isinstance(mesh, (list, tuple)) else mesh
    return Part(name, mesh, rgba(colour) if len(colour) == 3 else tuple(colour), texture)


# ------------------------------------------------------------------------------------------------
# scenery builders: each returns the parts of one body in its own frame (origin on the ground)

def building_parts(rng, w, d, h, wall, window=(0.25, 0.32, 0.4), floor_h=3.2, bay=3.5, roof=(0.35, 0.35, 0.37)):
    floors = max(1, int(round(h / floor_h)))
    tex = T.facade(wall, window, floors=1, cols=1, size=64)
    walls = []
    for n, up, c, width in (((1, 0, 0), (0, 0, 1), (w / 2, 0, h / 2), d), ((-1, 0, 0), (0, 0, 1), (-w / 2, 0, h / 2), d),
                            ((0, 1, 0), (0, 0, 1), (0, d / 2, h / 2), w), ((0, -1, 0), (0, 0, 1), (0, -d / 2, h / 2), w)):
        nb = max(1, int(round(width / bay)))
        walls.append(M.quad(c, n, up, width, h, uv_rect=(0, 0, nb, floors)))
    return [P("walls", walls, (1, 1, 1), tex), P("roof", M.box((w + 0.2, d + 0.2, 0.3), (0, 0, h + 0.15)), roof)]


def house_parts(rng, w, d, h, wall_tex, roof_colour):
    tex = wall_tex
    walls = [M.quad((w / 2, 0, h / 2), (1, 0, 0), (0, 0, 1), d, h, uv_rect=(0, 0, 2, 1)),
             M.quad((-w / 2, 0, h / 2), (-1, 0, 0), (0, 0, 1), d, h, uv_rect=(0, 0, 2, 1)),
             M.quad((0, d / 2, h / 2), (0, 1, 0), (0, 0, 1), w, h, uv_rect=(0, 0, 2, 1)),
             M.quad((0, -d / 2, h / 2), (0, -1, 0), (0, 0, 1), w, h, uv_rect=(0, 0, 2, 1))]
    rh = 0.45 * min(w, d)
    roof = M.prism([(-w / 2 - 0.4, 0), (w / 2 + 0.4, 0), (0, rh)], d + 0.5, (0, 0, h), axis="y")
    gables = M.prism([(-w / 2, 0), (w / 2, 0), (0, rh - 0.1)], d - 0.02, (0, 0, h), axis="y")
    return [P("walls", walls, (1, 1, 1), tex), P("gables", gables, (0.85, 0.82, 0.75)),
            P("roof", roof, roof_colour)]


def tree_parts(rng, height, kind="broadleaf"):
    trunk_h = height * (0.4 if kind == "broadleaf" else 0.25)
    trunk = P("trunk", M.cylinder(0.15 + 0.02 * height, trunk_h + 0.3, (0, 0, (trunk_h + 0.3) / 2), sections=8),
              (0.38, 0.26, 0.16))
    if kind == "pine":
        r = 0.3 * height
        cones = [M.cone(r * f, height * 0.45, (0, 0, trunk_h + (height - trunk_h) * k), sections=10)
                 for k, f in ((0.0, 1.0), (0.3, 0.75), (0.58, 0.5))]
        return [trunk, P("canopy", cones, (0.12, 0.35, 0.18))]
    r = 0.32 * height
    g = float(rng.uniform(0.85, 1.1))
    return [trunk, P("canopy", M.sphere(r, (0, 0, trunk_h + r * 0.85)), (0.2 * g, 0.48 * g, 0.16 * g))]


def fence_parts(length, height, kind="wood"):
    if kind == "hedge":
        return [P("hedge", M.box((length, 0.7, height), (0, 0, height / 2), uv_tile=1.0), (1, 1, 1), T.material("leaves"))]
    if kind == "wall":
        return [P("wall", M.box((length, 0.25, height), (0, 0, height / 2), uv_tile=1.2), (1, 1, 1), T.material("brick"))]
    if kind == "metal":
        n = max(2, int(length / 2.5) + 1)
        posts = [M.cylinder(0.04, height, (x, 0, height / 2), sections=6) for x in np.linspace(-length / 2, length / 2, n)]
        return [P("posts", posts, (0.3, 0.3, 0.32)),
                P("panel", M.box((length, 0.03, height - 0.2), (0, 0, height / 2 + 0.05), uv_tile=1.0), (1, 1, 1),
                  T.corrugated((0.6, 0.62, 0.6), (32, 32), 6))]
    n = max(2, int(length / 2.0) + 1)
    posts = [M.box((0.1, 0.1, height + 0.1), (x, 0, (height + 0.1) / 2)) for x in np.linspace(-length / 2, length / 2, n)]
    return [P("posts", posts, (0.35, 0.24, 0.14)),
            P("boards", M.box((length, 0.04, height), (0, 0, height / 2), uv_tile=1.0), (1, 1, 1), T.material("wood", 5))]


def street_light_parts(height=6.0):
    return [P("pole", [M.cylinder(0.08, height, (0, 0, height / 2), sections=8),
                       M.box((1.2, 0.08, 0.08), (0.6, 0, height - 0.05))], (0.3, 0.3, 0.32)),
            P("lamp", M.box((0.45, 0.25, 0.12), (1.2, 0, height - 0.12)), (0.95, 0.92, 0.75))]


def vehicle_parts(rng, colour):
    """A background car (no evidence): the library car's silhouette, simplified."""
    shell, glass = car_shell()
    return [P("body", shell, COLOURS[colour]), P("glass", glass, GLASS),
            P("wheels", [M.cylinder(0.32, 0.22, (x, y, 0.32), sections=10, axis="y") for x in (1.35, -1.35) for y in (0.78, -0.78)], DARK)]


def container_parts(rng, colour):
    col = COLOURS[colour]
    return [P("shell", M.box((6.06, 2.44, 2.59), (0, 0, 1.295), textured=True), (1, 1, 1), T.corrugated(col, (64, 64), 8))]


def shack_parts(rng, w, d, h, colour):
    col = COLOURS[colour]
    walls = M.box((w, d, h), (0, 0, h / 2), uv_tile=1.0)
    roof = M.transformed(M.box((w + 0.5, d + 0.4, 0.05), uv_tile=1.0), M.rotation(ry=0.1, offset=(0, 0, h + 0.1)))
    return [P("walls", walls, (1, 1, 1), T.weathered_sheet(col, int(rng.integers(3)), 0.5)),
            P("roof", roof, (1, 1, 1), T.weathered_sheet((0.55, 0.55, 0.57), int(rng.integers(4)), 1.0))]


def ground_body(material: str, variant: int = 0) -> Body:
    return Body("ground", "ground", [P("ground", M.ground_slab(EXTENT, uv_tile=4.0), (1, 1, 1), T.material(material, variant))])


# ------------------------------------------------------------------------------------------------
# occluders and distractors around targets

def add_occluders(lay: Layout, env: str, x: float, y: float, clear_r: float) -> None:
    """One or two occluders just outside a target's clear zone: fences, hedges, walls, trees."""
    rng = lay.rng
    kinds = {"urban_block": ("wall", "metal", "tree"), "industrial_zone": ("metal", "wall", "container"),
             "construction_site": ("metal", "container", "dirt"), "residential": ("hedge", "wood", "tree"),
             "lakeside_pier": ("tree", "wood"), "campsite": ("tree", "tree", "wood"),
             "beach": ("hut", "wood"), "snow_field": ("pine", "pine", "wood"),
             "informal_settlement": ("metal", "wood", "shackwall")}[env]
    n = 2 if env in ("industrial_zone", "construction_site") else int(rng.integers(1, 3))
    az0 = float(rng.uniform(-math.pi, math.pi))
    for k in range(n):
        az = az0 + k * float(rng.uniform(1.6, 3.2))
        kind = pick(rng, kinds)
        if env == "lakeside_pier" and x + (clear_r + 2.0) * math.cos(az) > -1.0:
            # on the water side a moored boat is the occluder
            d = clear_r + 1.3
            px, py = max(4.0, x + d * math.cos(az)), y + d * math.sin(az)
            if lay.fits(px, py, 1.0, margin=0.0):
                lay.add("boat", boat_parts(rng, float(rng.uniform(4.5, 6.5))), px, py, float(rng.uniform(-0.2, 0.2)), r=1.2)
            continue
        if kind in ("tree", "pine"):
            h = float(rng.uniform(5.5, 8.0))
            canopy = 0.32 * h if kind == "tree" else 0.3 * h
            d = clear_r + canopy + 0.3
            px, py = x + d * math.cos(az), y + d * math.sin(az)
            if lay.fits(px, py, 0.4, margin=0.0):
                lay.add("tree", tree_parts(rng, h, "pine" if kind == "pine" else "broadleaf"), px, py, 0.0, r=canopy * 0.7)
            continue
        if kind == "container":
            d = clear_r + 1.4
            px, py = x + d * math.cos(az), y + d * math.sin(az)
            if lay.fits(px, py, 1.2, margin=0.0):
                lay.add("container", container_parts(rng, pick(rng, ("blue", "red", "green", "orange"))), px, py,
                        az + math.pi / 2, r=3.0)
            continue
        if kind == "dirt":
            d = clear_r + 2.2
            px, py = x + d * math.cos(az), y + d * math.sin(az)
            if lay.fits(px, py, 2.0, margin=0.0):
                lay.add("dirt_pile", [P("dirt", M.cone(2.2, 2.4, (0, 0, 0), sections=12), (0.45, 0.34, 0.22))], px, py, r=2.2)
            continue
        if kind == "hut":
            d = clear_r + 1.8
            px, py = x + d * math.cos(az), y + d * math.sin(az)
            if lay.fits(px, py, 1.5, margin=0.0):
                lay.add("hut", hut_parts(rng), px, py, az + math.pi, r=2.0)
            continue
        if kind == "shackwall":
            d = clear_r + 1.6
            px, py = x + d * math.cos(az), y + d * math.sin(az)
            if lay.fits(px, py, 1.3, margin=0.0):
                lay.add("shack", shack_parts(rng, 3.0, 2.6, 2.3, pick(rng, ("blue", "grey", "green", "red"))), px, py,
                        az + math.pi / 2, r=1.9)
            continue
        length = float(rng.uniform(5.0, 9.0))
        height = {"hedge": 1.6, "wall": 2.2, "metal": 2.0, "wood": 1.8}[kind] + float(rng.uniform(-0.1, 0.3))
        d = clear_r + 0.4
        px, py = x + d * math.cos(az), y + d * math.sin(az)
        # a straight segment tangent to the clear circle; its ends lie a little further out
        ok = all(lay.fits(px + s * (length / 2) * -math.sin(az), py + s * (length / 2) * math.cos(az), 0.3, margin=0.0)
                 for s in (-1, 0, 1))
        if ok:
            lay.add("fence" if kind in ("wood", "metal") else kind, fence_parts(length, height, kind), px, py,
                    az + math.pi / 2, r=0.0)
            lay.taken.append((px, py, 0.5))


def add_distractors(lay: Layout, target: Target, seed: list[int], index: int, clear_r: float) -> None:
    """Same-class objects of the target's colour a few metres outside its clear zone (radius
    ``clear_r``)."""
    rng = np.random.default_rng([*seed, 2000 + index])
    n = 1 if target.category in ("wooden_pier", "cabin", "excavator") else int(rng.integers(1, 3))
    cx, cy = target.centre[0], target.centre[1]
    for k in range(n):
        for _ in range(25):
            d = float(rng.uniform(clear_r + target.radius + 1.5, clear_r + target.radius + 9.0))
            az = float(rng.uniform(-math.pi, math.pi))
            px, py = cx + d * math.cos(az), cy + d * math.sin(az)
            if target.category == "wooden_pier":     # another pier along the same shore
                px, py = cx, cy + float(rng.choice([-1, 1])) * d
            if not lay.fits(px, py, target.radius + 0.3):
                continue
            colour = target.colour if target.colour in COLOURS else None
            bodies, _ = build_target(target.category, rng, f"distractor/{index}{k}", (px, py, 0.0),
                                     float(rng.uniform(-math.pi, math.pi)), colour=colour, body_id="tmp")
            b = bodies[0]
            b.id = lay.new_id("distractor")
            b.kind = "distractor"
            lay.bodies.append(b)
            lay.taken.append((px, py, target.radius + 0.3))
            break


# ------------------------------------------------------------------------------------------------
# per-environment background

def hut_parts(rng):
    return [P("walls", M.box((2.6, 2.4, 2.2), (0, 0, 1.1), uv_tile=1.2), (1, 1, 1), T.material("wood", 4)),
            P("roof", M.prism([(-1.7, 0), (1.7, 0), (0, 1.3)], 3.2, (0, 0, 2.2), axis="y"), (0.85, 0.75, 0.45))]


def _road(lay, x, y, w, l, yaw, mat="asphalt"):
    lay.add("road", [P("surface", M.box((l, w, 0.04), (0, 0, 0.02), uv_tile=4.0), (1, 1, 1), T.material(mat, 1))],
            x, y, yaw, collides=False)


def bg_urban(lay: Layout, env: str) -> None:
    rng = lay.rng
    _road(lay, 0, -3.0, 8.0, 2 * EXTENT, 0.0)
    _road(lay, -3.0, 0, 8.0, 2 * EXTENT, math.pi / 2)
    walls = ((0.75, 0.72, 0.68), (0.62, 0.55, 0.5), (0.8, 0.78, 0.72), (0.55, 0.6, 0.65), (0.7, 0.6, 0.5))

    def building(x, y, yaw):
        w, d, h = float(rng.uniform(8, 14)), float(rng.uniform(8, 14)), float(rng.uniform(9, 28))
        lay.add("building", building_parts(rng, w, d, h, pick(rng, walls)), x, y, yaw=0.0, r=0.5 * max(w, d) * 1.2)

    lay.scatter(14, 8.0, building)
    lay.scatter(10, 0.5, lambda x, y, a: lay.add("pole", street_light_parts(float(rng.uniform(5.5, 7))), x, y, a, r=0.5))
    lay.scatter(6, 2.6, lambda x, y, a: lay.add("vehicle", vehicle_parts(rng, pick(rng, ("white", "black", "silver", "red", "blue"))), x, y, a, r=2.4))
    lay.scatter(6, 2.0, lambda x, y, a: lay.add("tree", tree_parts(rng, float(rng.uniform(5, 7))), x, y, 0.0, r=1.8))


def bg_industrial(lay: Layout, env: str) -> None:
    rng = lay.rng
    _road(lay, 0, 0, 10.0, 2 * EXTENT, float(rng.uniform(-0.2, 0.2)))

    def warehouse(x, y, yaw):
        w, d, h = float(rng.uniform(15, 24)), float(rng.uniform(10, 16)), float(rng.uniform(7, 11))
        tex = T.corrugated(pick(rng, ((0.7, 0.72, 0.75), (0.55, 0.6, 0.68), (0.75, 0.7, 0.6))), (64, 64), 32)
        walls = M.box((w, d, h), (0, 0, h / 2), uv_tile=1.6)
        roof = M.prism([(-w / 2 - 0.3, 0), (w / 2 + 0.3, 0), (0, 1.5)], d + 0.3, (0, 0, h), axis="y")
        lay.add("warehouse", [P("walls", walls, (1, 1, 1), tex), P("roof", roof, (0.4, 0.42, 0.45))], x, y, 0.0,
                r=0.5 * max(w, d) * 1.1)

    def tank(x, y, yaw):
        r, h = float(rng.uniform(2.5, 4.5)), float(rng.uniform(6, 12))
        lay.add("tank", [P("shell", [M.cylinder(r, h, (0, 0, h / 2), sections=16), M.cone(r, 1.0, (0, 0, h), sections=16)],
                           (0.85, 0.86, 0.86))], x, y, 0.0, r=r + 0.3)

    lay.scatter(6, 10.0, warehouse)
    lay.scatter(4, 4.0, tank)
    lay.scatter(10, 3.2, lambda x, y, a: lay.add("container", container_parts(rng, pick(rng, ("blue", "red", "green", "orange", "grey"))), x, y, a, r=3.2))

    def stack(x, y, yaw):   # containers two high, as in a yard
        parts = []
        for i, z in enumerate((0.0, 2.59)):
            p = container_parts(rng, pick(rng, ("blue", "red", "green", "orange", "grey", "white")))[0]
            parts.append(P(f"level{i}", M.moved(p.mesh, (0, 0, z)), p.color, p.texture))
        lay.add("container_stack", parts, x, y, yaw, r=3.2)

    lay.scatter(6, 3.2, stack)
    lay.scatter(6, 0.9, lambda x, y, a: lay.add("pallets", [P("pallets", [M.box((1.2, 1.0, 0.15), (0, 0, 0.075 + 0.15 * k)) for k in range(int(rng.integers(2, 6)))],
                                                              (0.6, 0.45, 0.3))], x, y, a, r=0.9))
    lay.scatter(6, 0.5, lambda x, y, a: lay.add("pole", street_light_parts(8.0), x, y, a, r=0.5))
    lay.scatter(4, 4.0, lambda x, y, a: lay.add("fence", fence_parts(8.0, 2.2, "metal"), x, y, a, r=4.0))


def bg_construction(lay: Layout, env: str) -> None:
    rng = lay.rng
    # a tower crane far from the middle, and a building under construction with scaffolding
    def crane(x, y, yaw):
        h = float(rng.uniform(22, 28))
        mast = [M.box((1.6, 1.6, h), (0, 0, h / 2), textured=True)]
        jib = M.box((26.0, 1.0, 1.2), (7.0, 0, h + 0.6))
        lay.add("crane", [P("mast", mast, (1, 1, 1), T.corrugated((0.95, 0.78, 0.1), (32, 32), 4)),
                          P("jib", [jib, M.box((3, 2, 2), (-5, 0, h - 1))], (0.95, 0.78, 0.1)),
                          P("cable", M.rod((16, 0, h), (16, 0, h - 12), 0.03, 4), DARK)], x, y, yaw, r=2.0)

    def frame(x, y, yaw):
        w, d, floors = float(rng.uniform(10, 16)), float(rng.uniform(8, 12)), int(rng.integers(2, 5))
        slabs = [M.box((w, d, 0.3), (0, 0, 3.0 * f + 0.15)) for f in range(floors + 1)]
        cols = [M.box((0.4, 0.4, 3.0 * floors), (cx, cy, 1.5 * floors)) for cx in (-w / 2 + 0.3, 0, w / 2 - 0.3)
                for cy in (-d / 2 + 0.3, d / 2 - 0.3)]
        scaff = [M.rod((sx, -d / 2 - 1.0, 0), (sx, -d / 2 - 1.0, 3.0 * floors), 0.05, 5) for sx in np.linspace(-w / 2, w / 2, 5)]
        scaff += [M.rod((-w / 2, -d / 2 - 1.0, z), (w / 2, -d / 2 - 1.0, z), 0.05, 5) for z in np.arange(1.5, 3.0 * floors, 1.5)]
        lay.add("building", [P("concrete", slabs + cols, (0.7, 0.7, 0.68)), P("scaffolding", scaff, (0.85, 0.5, 0.1))],
                x, y, 0.0, r=0.5 * max(w, d) * 1.3)

    # the crane's jib sweeps 20 m around its mast: keep that circle off the targets' sky
    for _ in range(40):
        x, y = float(rng.uniform(-40, 40)), float(rng.uniform(-40, 40))
        if lay.fits(x, y, 2.0) and all(math.hypot(x - cx, y - cy) > 21.0 + cr for cx, cy, cr in lay.clear):
            crane(x, y, float(rng.uniform(-math.pi, math.pi)))
            break
    lay.scatter(3, 9.0, frame)
    lay.scatter(6, 2.5, lambda x, y, a: lay.add("dirt_pile", [P("dirt", M.cone(float(rng.uniform(1.5, 3)), float(rng.uniform(1.2, 2.5)), (0, 0, 0), 12), (0.45, 0.34, 0.22))], x, y, a, r=2.5))
    barrier = lambda x, y, a: lay.add("barrier", [P("red", [M.box((0.3, 1.0, 0.8), (0, 0, 0.4)), M.box((0.3, 1.0, 0.8), (0, 2.0, 0.4))], (0.85, 0.1, 0.1)),
                                                  P("white", [M.box((0.3, 1.0, 0.8), (0, 1.0, 0.4)), M.box((0.3, 1.0, 0.8), (0, -1.0, 0.4))], (0.95, 0.95, 0.95))], x, y, a, r=1.8)
    lay.scatter(8, 1.8, barrier)
    lay.scatter(4, 3.2, lambda x, y, a: lay.add("container", container_parts(rng, pick(rng, ("blue", "green", "orange"))), x, y, a, r=3.2))
    lay.scatter(5, 4.0, lambda x, y, a: lay.add("fence", fence_parts(8.0, 2.0, "metal"), x, y, a, r=4.0))
    lay.scatter(3, 2.6, lambda x, y, a: lay.add("vehicle", vehicle_parts(rng, pick(rng, ("white", "silver", "yellow"))), x, y, a, r=2.4))
    lay.scatter(4, 1.2, lambda x, y, a: lay.add("pipes", [P("pipes", [M.cylinder(0.3, 4.0, (0, y0, z0), 10, axis="x") for y0, z0 in
                                                                      ((-0.62, 0.3), (0.0, 0.3), (0.62, 0.3), (-0.31, 0.82), (0.31, 0.82))],
                                                            (0.55, 0.55, 0.58))], x, y, a, r=2.1))
    lay.scatter(3, 0.8, lambda x, y, a: lay.add("toilet", [P("cabin", M.box((1.1, 1.1, 2.3), (0, 0, 1.15)), (0.1, 0.45, 0.75)),
                                                           P("roof", M.box((1.2, 1.2, 0.1), (0, 0, 2.35)), (0.9, 0.9, 0.9))], x, y, a, r=0.8))


def bg_residential(lay: Layout, env: str) -> None:
    rng = lay.rng
    _road(lay, 0, 0, 7.0, 2 * EXTENT, float(rng.uniform(-0.3, 0.3)))
    roof_cols = ((0.6, 0.2, 0.15), (0.3, 0.3, 0.32), (0.45, 0.3, 0.2), (0.2, 0.3, 0.45))

    def house(x, y, yaw):
        w, d, h = float(rng.uniform(8, 11)), float(rng.uniform(7, 10)), float(rng.uniform(3.0, 6.0))
        tex = T.facade(pick(rng, ((0.9, 0.87, 0.8), (0.85, 0.75, 0.6), (0.75, 0.8, 0.85), (0.9, 0.85, 0.7))),
                       floors=1, cols=2, size=64, door=True)
        lay.add("house", house_parts(rng, w, d, h, tex, pick(rng, roof_cols)), x, y, yaw, r=0.5 * max(w, d) * 1.25)

    lay.scatter(10, 7.0, house)
    lay.scatter(12, 2.0, lambda x, y, a: lay.add("tree", tree_parts(rng, float(rng.uniform(5, 8))), x, y, 0.0, r=2.0))
    lay.scatter(6, 4.0, lambda x, y, a: lay.add("hedge", fence_parts(float(rng.uniform(5, 8)), 1.4, "hedge"), x, y, a, r=4.0))
    lay.scatter(5, 2.6, lambda x, y, a: lay.add("vehicle", vehicle_parts(rng, pick(rng, ("white", "black", "silver", "red", "blue"))), x, y, a, r=2.4))
    lay.scatter(4, 0.5, lambda x, y, a: lay.add("pole", street_light_parts(5.5), x, y, a, r=0.5))


def boat_parts(rng, L):
    """A motor boat, bow towards +x: a hull of trapezoid section with a pointed bow, a cabin."""
    sec = [(-0.9, 0.9), (-0.55, 0.0), (0.55, 0.0), (0.9, 0.9)]   # (y, z), counter-clockwise seen from +x
    hull = M.prism(sec, L * 0.75, (-L * 0.125, 0, -0.3), axis="x")
    xb, xt = L * 0.25, L / 2
    bow = M.make_mesh([(xb, -0.9, 0.6), (xb, -0.55, -0.3), (xb, 0.55, -0.3), (xb, 0.9, 0.6), (xt, 0, 0.6), (xt, 0, 0.1)],
                      [[0, 4, 1], [1, 4, 5], [1, 5, 2], [2, 5, 4], [2, 4, 3], [0, 3, 4]])
    col = COLOURS[pick(rng, ("white", "blue", "red", "green", "white"))]
    return [P("hull", [hull, bow], col), P("cabin", M.box((1.4, 1.2, 0.8), (-0.3, 0, 1.0)), (0.92, 0.92, 0.9)),
            P("windscreen", M.quad((0.41, 0, 1.1), (1, 0, 0.4), (0, 0, 1), 1.0, 0.4), GLASS)]


def bg_lakeside(lay: Layout, env: str) -> None:
    rng = lay.rng
    # water covers x > 0 (the pier target, when there is one, runs out over it)
    lay.add("water", [P("water", M.quad((EXTENT / 2, 0, 0.03), (0, 0, 1), (1, 0, 0), 2 * EXTENT, EXTENT, uv_tile=6.0),
                        (1, 1, 1), T.material("water"))], 0, 0, collides=False)
    lay.add("shore", [P("sand", M.quad((0.0, 0, 0.035), (0, 0, 1), (1, 0, 0), 2 * EXTENT, 3.0, uv_tile=3.0),
                        (1, 1, 1), T.material("sand"))], 0, 0, collides=False)

    def boat(x, y, yaw):
        L = float(rng.uniform(4, 7))
        lay.add("boat", boat_parts(rng, L), x, y, yaw, r=L / 2 + 0.5)

    if not any(b.kind == "target" and any(p.name == "deck" for p in b.parts) for b in lay.bodies):
        # no pier target: the lake still has its pier, as scenery
        for _ in range(20):
            y = float(rng.uniform(-EXTENT + 10, EXTENT - 10))
            if lay.fits(4.0, y, 4.5):
                bodies, _ = build_target("wooden_pier", rng, "scenery/pier", (4.0, y, 0.0), float(rng.uniform(-0.2, 0.2)), body_id="tmp")
                b = bodies[0]
                b.id, b.kind = lay.new_id("pier"), "pier"
                lay.bodies.append(b)
                lay.taken.append((4.0, y, 4.5))
                break
    lay.scatter(6, 4.0, boat, region=(8, EXTENT - 5, -EXTENT + 5, EXTENT - 5))
    lay.scatter(14, 2.0, lambda x, y, a: lay.add("tree", tree_parts(rng, float(rng.uniform(5, 9)), pick(rng, ("broadleaf", "broadleaf", "pine"))), x, y, 0.0, r=2.0),
                region=(-EXTENT + 3, -3, -EXTENT + 3, EXTENT - 3))

    def boathouse(x, y, yaw):
        lay.add("house", house_parts(rng, 6.0, 5.0, 3.0, T.material("wood", 6), (0.5, 0.2, 0.15)), x, y, 0.0, r=4.5)

    lay.scatter(3, 4.5, boathouse, region=(-30, -6, -EXTENT + 6, EXTENT - 6))
    lay.scatter(4, 1.0, lambda x, y, a: lay.add("bench", [P("bench", [M.box((0.5, 1.8, 0.08), (0, 0, 0.45)), M.box((0.08, 1.8, 0.5), (-0.25, 0, 0.7))], WOOD)], x, y, a, r=1.0),
                region=(-15, -3, -EXTENT + 4, EXTENT - 4))
    lay.scatter(6, 1.0, lambda x, y, a: lay.add("bush", [P("bush", M.transformed(M.sphere(1.0), np.diag([1.1, 0.9, 0.7, 1.0])), (0.22, 0.45, 0.18))], x, y, a, r=1.1),
                region=(-EXTENT + 3, -3, -EXTENT + 3, EXTENT - 3))
    lay.scatter(3, 0.3, lambda x, y, a: lay.add("pole", street_light_parts(4.5), x, y, a, r=0.5), region=(-12, -3, -EXTENT + 4, EXTENT - 4))


def bg_campsite(lay: Layout, env: str) -> None:
    rng = lay.rng
    lay.scatter(26, 2.2, lambda x, y, a: lay.add("tree", tree_parts(rng, float(rng.uniform(6, 10)), pick(rng, ("pine", "broadleaf"))), x, y, 0.0, r=2.0))

    def camp_tent(x, y, yaw):
        col = COLOURS[pick(rng, ("orange", "green", "blue", "red", "yellow"))]
        lay.add("tent", [P("canvas", M.prism([(-1.0, 0), (1.0, 0), (0, 1.3)], 2.3, (0, 0, 0), axis="x"), col)], x, y, yaw, r=1.8)

    lay.scatter(6, 1.8, camp_tent)

    def fire_pit(x, y, yaw):
        stones = [M.sphere(0.14, (0.55 * math.cos(t), 0.55 * math.sin(t), 0.08)) for t in np.linspace(0, 2 * math.pi, 9)[:-1]]
        logs = [M.rod((-0.35, -0.1, 0.1), (0.35, 0.1, 0.2), 0.06, 6), M.rod((-0.1, 0.35, 0.1), (0.1, -0.35, 0.2), 0.06, 6)]
        lay.add("fire_pit", [P("stones", stones, (0.5, 0.5, 0.5)), P("logs", logs, (0.3, 0.2, 0.1))], x, y, yaw, r=0.9)

    lay.scatter(3, 0.9, fire_pit)
    lay.scatter(3, 1.0, lambda x, y, a: lay.add("table", [P("table", [M.box((1.8, 0.8, 0.06), (0, 0, 0.75)), M.box((1.8, 0.3, 0.05), (0, 0.6, 0.45)),
                                                                      M.box((1.8, 0.3, 0.05), (0, -0.6, 0.45)), M.box((0.1, 1.4, 0.75), (0.7, 0, 0.37)),
                                                                      M.box((0.1, 1.4, 0.75), (-0.7, 0, 0.37))], WOOD)], x, y, a, r=1.2))
    lay.scatter(2, 2.6, lambda x, y, a: lay.add("vehicle", vehicle_parts(rng, pick(rng, ("white", "green", "silver"))), x, y, a, r=2.4))


def bg_beach(lay: Layout, env: str) -> None:
    rng = lay.rng
    lay.add("water", [P("water", M.quad((EXTENT * 0.75, 0, 0.03), (0, 0, 1), (1, 0, 0), 2 * EXTENT, EXTENT / 2, uv_tile=6.0),
                        (1, 1, 1), T.material("water", 1))], 0, 0, collides=False)

    def umbrella(x, y, yaw):
        col = COLOURS[pick(rng, ("red", "yellow", "blue", "white", "orange"))]
        lay.add("umbrella", [P("pole", M.cylinder(0.03, 2.3, (0, 0, 1.15), sections=6), (0.9, 0.9, 0.9)),
                             P("canopy", M.cone(1.3, 0.5, (0, 0, 2.0), sections=12), col),
                             P("towel", M.box((1.8, 0.8, 0.01), (0.9, 0, 0.005)), COLOURS[pick(rng, ("blue", "pink", "green", "yellow"))])],
                x, y, yaw, r=1.6)

    lay.scatter(16, 1.6, umbrella, region=(-30, 20, -EXTENT + 3, EXTENT - 3))
    # boats pulled up on the sand by the water's edge, and a few out at sea
    lay.scatter(3, 2.6, lambda x, y, a: lay.add("boat", boat_parts(rng, float(rng.uniform(4, 5.5))), x, y, math.pi + float(rng.uniform(-0.3, 0.3)), r=2.6, z=0.3),
                region=(20, 24, -EXTENT + 4, EXTENT - 4))
    lay.scatter(3, 3.0, lambda x, y, a: lay.add("boat", boat_parts(rng, float(rng.uniform(4, 7))), x, y, a, r=3.0), region=(30, EXTENT - 4, -EXTENT + 4, EXTENT - 4))
    lay.scatter(5, 2.2, lambda x, y, a: lay.add("hut", hut_parts(rng), x, y, a, r=2.2), region=(-EXTENT + 3, -15, -EXTENT + 3, EXTENT - 3))

    def palm(x, y, yaw):
        h = float(rng.uniform(6, 9))
        lean = float(rng.uniform(-0.4, 0.4))
        top = (h * 0.15 * math.sin(lean), 0, h)
        fronds = [M.transformed(M.box((2.6, 0.5, 0.05), (1.3, 0, 0)), M.rotation(ry=0.35, rz=t, offset=top)) for t in np.linspace(0, 2 * math.pi, 7)[:-1]]
        lay.add("tree", [P("trunk", M.rod((0, 0, 0), top, 0.18, 8), (0.5, 0.38, 0.25)), P("fronds", fronds, (0.2, 0.5, 0.15))],
                x, y, yaw, r=1.0)

    lay.scatter(8, 1.0, palm, region=(-EXTENT + 3, 10, -EXTENT + 3, EXTENT - 3))
    lay.scatter(3, 1.4, lambda x, y, a: lay.add("lifeguard_tower", [P("legs", [M.box((0.15, 0.15, 2.0), (sx, sy, 1.0)) for sx in (-0.8, 0.8) for sy in (-0.8, 0.8)], WOOD),
                                                                    P("cabin", M.box((2.0, 2.0, 1.6), (0, 0, 2.8)), (0.95, 0.95, 0.95)),
                                                                    P("roof", M.box((2.4, 2.4, 0.1), (0, 0, 3.65)), (0.85, 0.15, 0.1))], x, y, a, r=1.6),
                region=(0, 22, -EXTENT + 4, EXTENT - 4))


def bg_snow(lay: Layout, env: str) -> None:
    rng = lay.rng
    lay.scatter(28, 2.0, lambda x, y, a: lay.add("tree", tree_parts(rng, float(rng.uniform(6, 11)), "pine"), x, y, 0.0, r=2.0))

    def hut(x, y, yaw):
        w, d = float(rng.uniform(5, 7)), float(rng.uniform(4, 6))
        parts = house_parts(rng, w, d, 2.8, T.material("wood", 7), (0.9, 0.92, 0.95))
        lay.add("cabin", parts, x, y, yaw, r=0.5 * max(w, d) * 1.3)

    lay.scatter(4, 4.5, hut)
    lay.scatter(6, 2.0, lambda x, y, a: lay.add("snow_pile", [P("snow", M.transformed(M.sphere(1.0), np.diag([float(rng.uniform(1.2, 2.2)), float(rng.uniform(1, 1.8)), 0.8, 1])), (0.95, 0.96, 0.98))], x, y, a, r=2.0))
    lay.scatter(2, 2.6, lambda x, y, a: lay.add("vehicle", vehicle_parts(rng, pick(rng, ("red", "black", "blue"))), x, y, a, r=2.4))


def bg_informal(lay: Layout, env: str) -> None:
    rng = lay.rng
    cols = ("blue", "grey", "green", "red", "yellow", "brown")
    # a dense grid of small shacks with narrow alleys
    cells = [(gx, gy) for gx in np.arange(-EXTENT + 4, EXTENT - 3, 5.0) for gy in np.arange(-EXTENT + 4, EXTENT - 3, 5.5)]
    # nearest the middle first, so the cap on bodies keeps the settlement dense around the targets
    cells.sort(key=lambda c: math.hypot(*c) + float(rng.uniform(0, 6)))
    for gx, gy in cells:
        if len(lay.bodies) >= 95:
            break
        x, y = float(gx + rng.uniform(-0.5, 0.5)), float(gy + rng.uniform(-0.5, 0.5))
        w, d, h = float(rng.uniform(2.5, 3.6)), float(rng.uniform(2.5, 3.8)), float(rng.uniform(2.1, 2.7))
        if lay.fits(x, y, 0.55 * max(w, d), margin=0.6):
            yaw = float(rng.choice([0.0, math.pi / 2])) + float(rng.uniform(-0.1, 0.1))
            lay.add("shack", shack_parts(rng, w, d, h, pick(rng, cols)), x, y, yaw, r=0.55 * max(w, d))
    lay.scatter(8, 0.5, lambda x, y, a: lay.add("clutter", [P("barrels", [M.cylinder(0.3, 0.9, (0, 0, 0.45), 10), M.cylinder(0.3, 0.9, (0.65, 0.1, 0.45), 10)],
                                                                COLOURS[pick(rng, ("blue", "red", "grey"))])], x, y, a, r=0.5))
    lay.scatter(4, 0.4, lambda x, y, a: lay.add("pole", [P("pole", M.cylinder(0.1, 7.0, (0, 0, 3.5), sections=8), (0.4, 0.3, 0.2))], x, y, a, r=0.4))


BACKGROUND: dict[str, Callable[[Layout, str], None]] = {
    "urban_block": bg_urban, "industrial_zone": bg_industrial, "construction_site": bg_construction,
    "residential": bg_residential, "lakeside_pier": bg_lakeside, "campsite": bg_campsite, "beach": bg_beach,
    "snow_field": bg_snow, "informal_settlement": bg_informal,
}


# ------------------------------------------------------------------------------------------------

def _lighting(rng: np.random.Generator, env: str) -> Lighting:
    elev = math.radians(float(rng.uniform(25.0, 75.0)))
    az = float(rng.uniform(-math.pi, math.pi))
    d = (math.cos(elev) * math.cos(az), math.cos(elev) * math.sin(az), math.sin(elev))
    return Lighting(sun_direction=tuple(float(v) for v in d), shadows=bool(rng.random() < 0.8),
                    ambient=float(rng.uniform(0.5, 0.68)), diffuse=float(rng.uniform(0.3, 0.45)),
                    specular=0.05, sky_color=SKY.get(env, (0.62, 0.75, 0.9)))


def _target_spot(env: str, category: str, attempt: int, rng) -> tuple[float, float, float]:
    """Where a target goes: (x, y, yaw), near the middle of the scene; later attempts spread out."""
    h = min(12.0 + 0.8 * attempt, EXTENT - 14.0)
    yaw = float(rng.uniform(-math.pi, math.pi))
    if env == "lakeside_pier" and category == "wooden_pier":
        return 4.0 + float(rng.uniform(-0.5, 0.5)), float(rng.uniform(-h, h)), float(rng.uniform(-0.25, 0.25))
    if env == "lakeside_pier":       # on land, west of the shore
        return float(rng.uniform(-h - 2, -6)), float(rng.uniform(-h, h)), yaw
    if env == "beach":               # on the sand, short of the sea at x > 25
        return float(rng.uniform(-h, min(h, 12.0))), float(rng.uniform(-h, h)), yaw
    return float(rng.uniform(-h, h)), float(rng.uniform(-h, h)), yaw


def choose_categories(env: str, rng: np.random.Generator, n: int) -> list[str]:
    allowed = ENV_TARGETS[env]
    w = np.array([3.0] + [1.0] * (len(allowed) - 1))
    return [allowed[int(i)] for i in rng.choice(len(allowed), size=n, p=w / w.sum(), replace=n > len(allowed))]


def generate(environment: str, seed: int, scene_id: str, n_targets: int = 1,
             hemisphere: HemisphereSpec = HemisphereSpec()) -> Scene:
    """Build one procedural scene of ``environment`` from ``seed``, each target's hemisphere
    (``hemisphere.radius``) kept clear."""
    if environment not in ENVIRONMENTS:
        raise KeyError(f"unknown environment {environment!r}; known: {', '.join(ENVIRONMENTS)}")
    if n_targets < 1:
        raise ValueError("n_targets must be at least 1")
    seed = int(seed)
    env_no = ENVIRONMENTS.index(environment)
    rng = np.random.default_rng([seed, env_no, 0])
    lay = Layout(rng=np.random.default_rng([seed, env_no, 1]))
    lay.bodies.append(ground_body(GROUND[environment]))
    lighting = _lighting(rng, environment)
    targets: list[Target] = []
    for k, category in enumerate(choose_categories(environment, rng, n_targets)):
        trng = np.random.default_rng([seed, env_no, 1000 + k])
        for attempt in range(40):
            x, y, yaw = _target_spot(environment, category, attempt, rng)
            bodies, target = build_target(category, trng if attempt == 0 else np.random.default_rng([seed, env_no, 1000 + k, attempt]),
                                          f"{scene_id}/t{k}", (x, y, 0.0), yaw, body_id=f"target_{k:02d}",
                                          setting=environment)
            r = hemisphere.radius(target.radius) + CLEARANCE
            if lay.fits(target.centre[0], target.centre[1], r, margin=4.0):
                break
        else:
            raise RuntimeError(f"{environment} seed {seed}: no room for target {k}")
        lay.bodies.extend(bodies)
        lay.clear.append((target.centre[0], target.centre[1], r))
        targets.append(target)
    for k, target in enumerate(targets):
        add_occluders(lay, environment, target.centre[0], target.centre[1], lay.clear[k][2])
        add_distractors(lay, target, [seed, env_no], k, lay.clear[k][2])
    BACKGROUND[environment](lay, environment)
    return Scene(id=scene_id, environment=environment, seed=seed, bodies=lay.bodies, targets=targets,
                 lighting=lighting, extent=EXTENT)
