"""User scenes: a researcher's own meshes and targets, described in a YAML file.

This is how UAV-ON-like assets exported from Unreal (or anything trimesh loads: OBJ, GLB/glTF,
PLY, STL) come into the toolkit. Paths are relative to the YAML file. Vectors inside a body or a
target (a target's ``centre``, an evidence part's ``centre`` and ``normal``) are in that body's
own frame (z up, after the body's ``up`` conversion, before its position, yaw and scale), so
moving a body keeps its targets with it. A mesh file with several geometries (a GLB exported
from a scene) gives one part per geometry node, named after the node, so a sub-mesh can be an
evidence part; a file with one geometry gives one part named after the file's stem.

Example ``scene.yaml``::

    id: depot-01                 # optional; default: the file's stem
    environment: industrial_zone # optional label; default "user"
    extent: 40                   # half-size of the square ground (m)
    ground: {color: [0.42, 0.45, 0.40]}   # or `ground: false` for no ground body
    lighting:                    # all optional; the defaults of pipeline.world.scene.Lighting
      sun_direction: [0.4, 0.3, 0.85]     # towards the sun
      shadows: false
      ambient: 0.6
      diffuse: 0.35
      specular: 0.05
      sky_color: [0.62, 0.75, 0.9]
    bodies:
      - id: truck
        mesh: meshes/truck.glb   # nodes 'hull' and 'plate' become the body's two parts
        kind: vehicle            # building, wall, fence, tree, pole, vehicle, target, ...
        position: [0, 0, 0]
        yaw: 90                  # degrees, counter-clockwise about +z
        scale: 1.0
        up: z                    # `y` for y-up assets (glTF's convention, most Unreal exports)
        collides: true
      - id: shed
        kind: building
        position: [12, -4, 0]
        parts:                   # or list the parts one file each
          - {name: walls, mesh: meshes/shed.obj, color: [0.7, 0.6, 0.5]}
          - {name: sign, mesh: meshes/sign.obj, texture: textures/sign.png}   # needs UVs
    targets:
      - id: target_00            # optional; default target_NN
        category: truck
        body: truck
        colour: red
        centre: [0, 0, 1.2]      # optional; default: centre of the body's bounds
        size: [6.0, 2.5, 3.0]    # optional; default: extent of the body's bounds
        evidence:
          - name: rear_plate
            category: Text Recognition       # one of pipeline.world.scene.CATEGORIES
            attribute: plate_text
            answer: KX4 27B
            link: plate                      # a part of the body (node name or parts[].name)
            normal: [0, -1, 0]               # out of the readable face
            centre: [0, -3.0, 0.8]           # optional; default: the part's centroid
            feature_m: 0.07                  # optional: the answering feature's size (here the glyphs'
                                             # cap height), judged by the pixel rule of
                                             # pipeline.world.evidence; without it ...
            min_pixels: 150                  # ... the part needs this many visible pixels
            max_angle_deg: 60                # optional
            min_unoccluded: 0.8              # optional
          - name: next_to
            category: Spatial Reasoning
            attribute: neighbour
            answer: shed
            body: shed                       # optional: evidence on another body
            link: walls
            normal: [0, 0, 1]

``color`` is 3 or 4 numbers in [0, 1] and overrides the file's colours; ``texture`` is an image
file applied with the mesh's UVs. Without either, a part takes the file's own texture or colour.
Every mistake raises ``SceneFileError`` naming the file and the field, e.g.
``scene.yaml: bodies[2].mesh: no such file 'x.glb'``.
"""
from __future__ import annotations

import math
import os
from pathlib import Path

import numpy as np
import trimesh
import yaml

from .scene import CATEGORIES, MAX_ANSWER_CHARS, Body, EvidencePart, Lighting, Part, Scene, Target

DEFAULT_COLOR = (0.7, 0.7, 0.7, 1.0)
GROUND_COLOR = (0.42, 0.47, 0.38, 1.0)

_TOP = {"id", "environment", "extent", "ground", "lighting", "bodies", "targets"}
_GROUND = {"color"}
_LIGHTING = {"sun_direction", "shadows", "ambient", "diffuse", "specular", "sky_color"}
_BODY = {"id", "mesh", "parts", "kind", "position", "yaw", "scale", "up", "color", "texture", "collides"}
_PART = {"name", "mesh", "color", "texture"}
_TARGET = {"id", "category", "body", "colour", "centre", "size", "evidence"}
_EVIDENCE = {"name", "category", "attribute", "answer", "link", "body", "normal", "centre",
             "min_pixels", "feature_m", "max_angle_deg", "min_unoccluded", "facts"}


class SceneFileError(ValueError):
    """A scene file that cannot be loaded; the message names the file and the field."""


def looks_like_scene_file(data) -> bool:
    """Whether parsed YAML is a user scene file (it lists bodies) rather than a dataset spec."""
    return isinstance(data, dict) and "bodies" in data


class _Reader:
    def __init__(self, path: Path):
        self.path = path
        self.base = path.parent

    def fail(self, field: str, what: str):
        raise SceneFileError(f"{self.path}: {field}: {what}" if field else f"{self.path}: {what}")

    def mapping(self, value, field: str, allowed: set[str], required=()) -> dict:
        if not isinstance(value, dict):
            self.fail(field, f"expected a mapping, got {_kind(value)}")
        for k in value:
            if k not in allowed:
                self.fail(f"{field}.{k}" if field else str(k),
                          f"unknown field (expected one of {', '.join(sorted(allowed))})")
        for k in required:
            if k not in value:
                self.fail(f"{field}.{k}" if field else str(k), "missing required field")
        return value

    def string(self, value, field: str) -> str:
        if isinstance(value, bool) or not isinstance(value, (str, int, float)):
            self.fail(field, f"expected a string, got {_kind(value)}")
        return str(value)

    def number(self, value, field: str, lo: float | None = None, hi: float | None = None) -> float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            self.fail(field, f"expected a number, got {_kind(value)}")
        v = float(value)
        if not math.isfinite(v) or (lo is not None and v < lo) or (hi is not None and v > hi):
            rng = f"in [{lo}, {hi}]" if hi is not None else f">= {lo}"
            self.fail(field, f"expected a finite number {rng}, got {value!r}")
        return v

    def boolean(self, value, field: str) -> bool:
        if not isinstance(value, bool):
            self.fail(field, f"expected true or false, got {_kind(value)}")
        return value

    def vector(self, value, field: str, n: int = 3) -> tuple[float, ...]:
        if not isinstance(value, (list, tuple)) or len(value) != n:
            self.fail(field, f"expected a list of {n} numbers, got {_kind(value)}")
        return tuple(self.number(v, f"{field}[{i}]") for i, v in enumerate(value))

    def color(self, value, field: str) -> tuple[float, float, float, float]:
        if not isinstance(value, (list, tuple)) or len(value) not in (3, 4):
            self.fail(field, f"expected 3 or 4 numbers in [0, 1], got {_kind(value)}")
        c = [self.number(v, f"{field}[{i}]", 0.0, 1.0) for i, v in enumerate(value)]
        return tuple(c + [1.0] * (4 - len(c)))

    def file(self, value, field: str) -> Path:
        name = self.string(value, field)
        p = Path(name) if os.path.isabs(name) else self.base / name
        if not p.is_file():
            self.fail(field, f"no such file {name!r}")
        return p

    def image(self, value, field: str) -> np.ndarray:
        p = self.file(value, field)
        from PIL import Image
        try:
            with Image.open(p) as im:
                return np.asarray(im.convert("RGB"))
        except Exception as e:
            self.fail(field, f"cannot read image {str(value)!r}: {e}")

    def load_geometries(self, value, field: str) -> list[tuple[str, trimesh.Trimesh]]:
        """(name, mesh) for each geometry in the file, baked with its scene-graph transform."""
        p = self.file(value, field)
        try:
            loaded = trimesh.load(str(p), process=False)
        except Exception as e:
            self.fail(field, f"trimesh cannot load {str(value)!r}: {e}")
        out: list[tuple[str, trimesh.Trimesh]] = []
        if isinstance(loaded, trimesh.Scene):
            # geometries in file order; each node that instances one becomes a part
            for gname, g in loaded.geometry.items():
                if not isinstance(g, trimesh.Trimesh) or len(g.faces) == 0:
                    continue
                for node in sorted(loaded.graph.geometry_nodes.get(gname, [])):
                    tf, _ = loaded.graph[node]
                    m = g.copy()
                    m.apply_transform(tf)
                    out.append((str(node), m))
            if len(out) == 1:
                out = [(p.stem, out[0][1])]
        elif isinstance(loaded, trimesh.Trimesh) and len(loaded.faces):
            out.append((p.stem, loaded))
        if not out:
            self.fail(field, f"{str(value)!r} holds no triangle meshes")
        return out


def _kind(value) -> str:
    if value is None:
        return "nothing"
    if isinstance(value, (dict, list)):
        return type(value).__name__
    return f"{type(value).__name__} {value!r}"


def _file_look(mesh: trimesh.Trimesh) -> tuple[tuple[float, float, float, float], np.ndarray | None]:
    """The colour and texture a mesh carries from its file (GLB PBR, OBJ material, face colours)."""
    vis = mesh.visual
    if isinstance(vis, trimesh.visual.TextureVisuals):
        mat = vis.material
        img = getattr(mat, "baseColorTexture", None) or getattr(mat, "image", None)
        factor = getattr(mat, "baseColorFactor", None)
        if factor is None:
            factor = getattr(mat, "diffuse", None)
        color = DEFAULT_COLOR
        if factor is not None:
            f = np.asarray(factor, dtype=np.float64).ravel()[:4]
            f = f / 255.0 if f.max() > 1.0 else f
            color = tuple(float(c) for c in np.concatenate([f, [1.0] * (4 - len(f))]))
        if img is not None and vis.uv is not None and len(vis.uv) == len(mesh.vertices):
            return color, np.asarray(img.convert("RGB"))
        return color, None
    if isinstance(vis, trimesh.visual.ColorVisuals) and vis.defined:
        c = np.asarray(vis.main_color, dtype=np.float64) / 255.0
        return tuple(float(x) for x in c), None
    return DEFAULT_COLOR, None


def _y_up_to_z_up() -> np.ndarray:
    return trimesh.transformations.rotation_matrix(math.pi / 2.0, [1, 0, 0])


def _has_uv(mesh: trimesh.Trimesh) -> bool:
    uv = getattr(mesh.visual, "uv", None)
    return uv is not None and len(uv) == len(mesh.vertices)


def _make_part(r: _Reader, name: str, mesh: trimesh.Trimesh, up: str, color, texture, field: str) -> Part:
    if up == "y":
        mesh.apply_transform(_y_up_to_z_up())
    file_color, file_tex = _file_look(mesh)
    tex = texture if texture is not None else (file_tex if color is None else None)
    if texture is not None and not _has_uv(mesh):
        r.fail(f"{field}.texture", f"part {name!r} has no texture coordinates (UVs) to map it with")
    return Part(name=name, mesh=mesh, color=color if color is not None else file_color, texture=tex)


def _body(r: _Reader, entry, i: int, ids: set[str]) -> Body:
    f = f"bodies[{i}]"
    r.mapping(entry, f, _BODY, required=("id",))
    bid = r.string(entry["id"], f"{f}.id")
    if bid in ids:
        r.fail(f"{f}.id", f"duplicate body id {bid!r}")
    if ("mesh" in entry) == ("parts" in entry):
        r.fail(f, "give exactly one of 'mesh' or 'parts'")
    up = r.string(entry.get("up", "z"), f"{f}.up").lower()
    if up not in ("y", "z"):
        r.fail(f"{f}.up", f"expected 'z' or 'y', got {up!r}")
    color = r.color(entry["color"], f"{f}.color") if "color" in entry else None
    texture = r.image(entry["texture"], f"{f}.texture") if "texture" in entry else None
    parts: list[Part] = []
    if "mesh" in entry:
        for name, mesh in r.load_geometries(entry["mesh"], f"{f}.mesh"):
            parts.append(_make_part(r, name, mesh, up, color, texture, f))
    else:
        plist = entry["parts"]
        if not isinstance(plist, list) or not plist:
            r.fail(f"{f}.parts", f"expected a non-empty list, got {_kind(plist)}")
        for j, pe in enumerate(plist):
            pf = f"{f}.parts[{j}]"
            r.mapping(pe, pf, _PART, required=("mesh",))
            geoms = r.load_geometries(pe["mesh"], f"{pf}.mesh")
            name = r.string(pe.get("name", geoms[0][0] if len(geoms) == 1 else f"part{j}"), f"{pf}.name")
            mesh = geoms[0][1] if len(geoms) == 1 else trimesh.util.concatenate([g for _, g in geoms])
            pc = r.color(pe["color"], f"{pf}.color") if "color" in pe else color
            pt = r.image(pe["texture"], f"{pf}.texture") if "texture" in pe else texture
            parts.append(_make_part(r, name, mesh, up, pc, pt, pf))
    names = [p.name for p in parts]
    if len(set(names)) != len(names):
        dup = sorted({n for n in names if names.count(n) > 1})
        r.fail(f"{f}.parts" if "parts" in entry else f"{f}.mesh", f"duplicate part names {dup}")
    scale = r.number(entry.get("scale", 1.0), f"{f}.scale")
    if scale <= 0:
        r.fail(f"{f}.scale", f"expected a positive number, got {entry['scale']!r}")
    return Body(id=bid, kind=r.string(entry.get("kind", "object"), f"{f}.kind"), parts=parts,
                position=r.vector(entry.get("position", [0, 0, 0]), f"{f}.position"),
                yaw=math.radians(r.number(entry.get("yaw", 0.0), f"{f}.yaw")),
                collides=r.boolean(entry.get("collides", True), f"{f}.collides"), scale=scale)


def _to_world(body: Body, p) -> tuple[float, float, float]:
    return tuple(float(c) for c in (body.transform() @ np.append(np.asarray(p, float), 1.0))[:3])


def _rotate(body: Body, n) -> tuple[float, float, float]:
    c, s = math.cos(body.yaw), math.sin(body.yaw)
    v = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]]) @ np.asarray(n, float)
    return tuple(float(x) for x in v / max(np.linalg.norm(v), 1e-12))


def _target(r: _Reader, entry, i: int, bodies: dict[str, Body], max_answer_chars: int) -> Target:
    f = f"targets[{i}]"
    r.mapping(entry, f, _TARGET, required=("category", "body"))
    bid = r.string(entry["body"], f"{f}.body")
    if bid not in bodies:
        r.fail(f"{f}.body", f"no body {bid!r} in bodies")
    body = bodies[bid]
    local = trimesh.util.concatenate([p.mesh for p in body.parts]) if len(body.parts) > 1 else body.parts[0].mesh
    lo, hi = local.bounds
    centre = _to_world(body, r.vector(entry["centre"], f"{f}.centre") if "centre" in entry else (lo + hi) / 2)
    if "size" in entry:
        size = r.vector(entry["size"], f"{f}.size")
        if min(size) <= 0:
            r.fail(f"{f}.size", "expected three positive numbers")
    else:
        size = tuple(float(c) for c in (hi - lo) * body.scale)
    evidence: list[EvidencePart] = []
    elist = entry.get("evidence", [])
    if not isinstance(elist, list):
        r.fail(f"{f}.evidence", f"expected a list, got {_kind(elist)}")
    seen = set()
    for j, e in enumerate(elist):
        ef = f"{f}.evidence[{j}]"
        r.mapping(e, ef, _EVIDENCE, required=("name", "category", "attribute", "answer", "link", "normal"))
        name = r.string(e["name"], f"{ef}.name")
        if name in seen:
            r.fail(f"{ef}.name", f"duplicate evidence name {name!r}")
        seen.add(name)
        cat = r.string(e["category"], f"{ef}.category")
        if cat not in CATEGORIES:
            r.fail(f"{ef}.category", f"unknown category {cat!r} (expected one of {', '.join(CATEGORIES)})")
        answer = r.string(e["answer"], f"{ef}.answer")
        if len(answer) > max_answer_chars:
            r.fail(f"{ef}.answer", f"answers are at most {max_answer_chars} characters (qa.max_answer_chars), "
                                   f"got {len(answer)}")
        ebid = r.string(e.get("body", bid), f"{ef}.body")
        if ebid not in bodies:
            r.fail(f"{ef}.body", f"no body {ebid!r} in bodies")
        ebody = bodies[ebid]
        link = r.string(e["link"], f"{ef}.link")
        part = next((p for p in ebody.parts if p.name == link), None)
        if part is None:
            r.fail(f"{ef}.link", f"body {ebid!r} has no part {link!r} (its parts: "
                                 f"{', '.join(p.name for p in ebody.parts)})")
        normal = r.vector(e["normal"], f"{ef}.normal")
        if np.linalg.norm(normal) == 0:
            r.fail(f"{ef}.normal", "the normal must not be zero")
        ecentre = (_to_world(ebody, r.vector(e["centre"], f"{ef}.centre")) if "centre" in e
                   else tuple(float(c) for c in ebody.world_mesh(part).centroid))
        facts = e.get("facts", {})
        if not isinstance(facts, dict):
            r.fail(f"{ef}.facts", f"expected a mapping, got {_kind(facts)}")
        kw = {}
        if "min_pixels" in e:
            kw["min_pixels"] = int(r.number(e["min_pixels"], f"{ef}.min_pixels", 0))
        if "feature_m" in e:
            kw["feature_m"] = r.number(e["feature_m"], f"{ef}.feature_m", 0.0)
        if "max_angle_deg" in e:
            kw["max_angle_deg"] = r.number(e["max_angle_deg"], f"{ef}.max_angle_deg", 0.0, 90.0)
        if "min_unoccluded" in e:
            kw["min_unoccluded"] = r.number(e["min_unoccluded"], f"{ef}.min_unoccluded", 0.0, 1.0)
        evidence.append(EvidencePart(name=name, category=cat, attribute=r.string(e["attribute"], f"{ef}.attribute"),
                                     answer=answer, body_id=ebid, link=link, centre=ecentre,
                                     normal=_rotate(ebody, normal), facts=dict(facts), **kw))
    tid = r.string(entry.get("id", f"target_{i:02d}"), f"{f}.id")
    return Target(id=tid, category=r.string(entry["category"], f"{f}.category"), body_id=bid, centre=centre,
                  size=size, evidence=evidence, colour=r.string(entry.get("colour", ""), f"{f}.colour"))


def load_scene_file(path, scene_id: str | None = None, seed: int = 0,
                    max_answer_chars: int = MAX_ANSWER_CHARS) -> Scene:
    """Load a user scene YAML file (format in the module docstring) into a Scene; evidence
    answers may be at most ``max_answer_chars`` long (the spec's ``qa.max_answer_chars``)."""
    path = Path(path)
    r = _Reader(path)
    if not path.is_file():
        raise SceneFileError(f"{path}: no such file")
    try:
        data = yaml.safe_load(path.read_text())
    except yaml.YAMLError as e:
        raise SceneFileError(f"{path}: not valid YAML: {e}") from None
    r.mapping(data, "", _TOP, required=("bodies",))
    extent = r.number(data.get("extent", 60.0), "extent", 1.0)
    lit = Lighting()
    if "lighting" in data:
        L = r.mapping(data["lighting"], "lighting", _LIGHTING)
        lit = Lighting(
            sun_direction=r.vector(L.get("sun_direction", lit.sun_direction), "lighting.sun_direction"),
            shadows=r.boolean(L.get("shadows", lit.shadows), "lighting.shadows"),
            ambient=r.number(L.get("ambient", lit.ambient), "lighting.ambient", 0.0),
            diffuse=r.number(L.get("diffuse", lit.diffuse), "lighting.diffuse", 0.0),
            specular=r.number(L.get("specular", lit.specular), "lighting.specular", 0.0),
            sky_color=r.color(L.get("sky_color", lit.sky_color), "lighting.sky_color")[:3])
    blist = data["bodies"]
    if not isinstance(blist, list) or not blist:
        r.fail("bodies", f"expected a non-empty list, got {_kind(blist)}")
    bodies: list[Body] = []
    g = data.get("ground", {})
    if g is not False:
        g = r.mapping(g if g is not None else {}, "ground", _GROUND)
        gcolor = r.color(g["color"], "ground.color") if "color" in g else GROUND_COLOR
        gm = trimesh.creation.box((2 * extent, 2 * extent, 0.02),
                                  transform=trimesh.transformations.translation_matrix([0, 0, -0.01]))
        bodies.append(Body("ground", "ground", [Part("ground", gm, gcolor)]))
    ids = {b.id for b in bodies}
    for i, entry in enumerate(blist):
        b = _body(r, entry, i, ids)
        ids.add(b.id)
        bodies.append(b)
    by_id = {b.id: b for b in bodies}
    tlist = data.get("targets", [])
    if not isinstance(tlist, list):
        r.fail("targets", f"expected a list, got {_kind(tlist)}")
    targets = [_target(r, t, i, by_id, max_answer_chars) for i, t in enumerate(tlist)]
    tids = [t.id for t in targets]
    if len(set(tids)) != len(tids):
        r.fail("targets", f"duplicate target ids {sorted({t for t in tids if tids.count(t) > 1})}")
    sid = scene_id or (r.string(data["id"], "id") if "id" in data else path.stem)
    env = r.string(data.get("environment", "user"), "environment")
    return Scene(id=sid, environment=env, seed=int(seed), bodies=bodies, targets=targets, lighting=lit, extent=extent)
