"""The target library: objects a question is about, each with evidence parts.

``build_target(category, rng, target_id, position, yaw)`` returns the target's own Body (its id is
``Target.body_id``), any auxiliary bodies (a posed figure, a neighbour object for spatial
questions, a crate of balls) and the ``Target`` with its ``EvidencePart`` list.

Body frame of every target: +x is its front, +y its left side, +z up, origin on the ground under
its middle. "Left of X" in spatial answers means to the left as seen by someone facing X's
front (the target's -y side); ``facts["frame"]`` says so for the QA templates.

Every evidence part states the size of the feature that answers it (``feature``, metres: see
``pipeline.world.evidence`` for the pixel rule that decides, per view, whether a reader makes
it out). Features are a few centimetres to a metre or two, so evidence is legible from close
endpoints and, with few exceptions (a large door, a towel's colour), not from the start
positions 8-16 m away; where it is, the counterfactual filter drops the question.

``EvidencePart.facts`` carries phrasing aids for the QA templates; every part has ``object``
(what the target is called) and, by category: ``part`` (Text, State, Defect, Attribute: the
part's name), ``face`` (Defect: "left side", "right side", "back", "rear"), ``asks`` (Attribute:
"colour"), ``items`` and ``where`` (Counting: "crates", "in the truck bed"), ``who`` (Activity:
"the person at the bench"), ``relation``, ``neighbour`` and ``frame`` (Spatial: "left of", "bin",
"facing the bench's front"; the answer is the neighbour with its article, "a bin").
"""
from __future__ import annotations

import math
from typing import Callable

import numpy as np
import trimesh

from . import meshes as M
from . import textures as T
from .scene import MAX_ANSWER_CHARS, Body, EvidencePart, Part, Target

COLOURS: dict[str, tuple[float, float, float]] = {
    "red": (0.75, 0.1, 0.1), "blue": (0.12, 0.25, 0.7), "white": (0.92, 0.92, 0.92),
    "black": (0.08, 0.08, 0.09), "silver": (0.68, 0.7, 0.72), "green": (0.15, 0.55, 0.2),
    "yellow": (0.95, 0.8, 0.1), "orange": (0.95, 0.45, 0.08), "grey": (0.45, 0.45, 0.47),
    "brown": (0.45, 0.28, 0.14), "purple": (0.45, 0.18, 0.6), "pink": (0.95, 0.5, 0.65),
}
VEHICLE_COLOURS = ("red", "blue", "white", "black", "silver", "green", "grey")
SMALL_PART_COLOURS = ("red", "blue", "yellow", "orange", "green", "purple", "pink", "white", "black")
SKIN = ((0.87, 0.7, 0.56), (0.65, 0.45, 0.3), (0.42, 0.28, 0.18), (0.95, 0.8, 0.68))
DARK = (0.08, 0.08, 0.08)
GLASS = (0.18, 0.24, 0.3)
WOOD = (0.5, 0.33, 0.18)
LETTERS = "ABCDEFGHJKLMNPRSTUVWXYZ"   # no I, O, Q: nothing to confuse with digits
DIGITS = "23456789"


def rgba(c, a: float = 1.0) -> tuple[float, float, float, float]:
    return (float(c[0]), float(c[1]), float(c[2]), a)


def pick(rng: np.random.Generator, seq):
    return seq[int(rng.integers(len(seq)))]


def _code(rng: np.random.Generator, pattern: str) -> str:
    """A code from a pattern: L = letter, D = digit, anything else literal."""
    return "".join(pick(rng, LETTERS) if ch == "L" else pick(rng, DIGITS) if ch == "D" else ch for ch in pattern)


class Assembly:
    """Collects the parts of one body in its own frame and maps points to the world."""

    def __init__(self, body_id: str, kind: str, position, yaw: float):
        self.body_id, self.kind = body_id, kind
        self.position = np.asarray(position, dtype=np.float64)
        self.yaw = float(yaw)
        self.parts: list[Part] = []

    def add(self, name: str, mesh, colour=(0.7, 0.7, 0.7), texture=None) -> Part:
        mesh = M.combine(mesh) if isinstance(mesh, (list, tuple)) else mesh
        p = Part(name=name, mesh=mesh, color=rgba(colour) if len(colour) == 3 else tuple(colour), texture=texture)
        self.parts.append(p)
        return p

    def add_text(self, name: str, style: str, text: str, centre, normal, width: float, height: float,
                 **colours) -> float:
        """An upright quad carrying ``text`` in the texture style ``style`` (``textures.TEXT_STYLES``);
        returns its glyph cap height in metres, the part's answering feature."""
        self.add(name, M.quad(centre, normal, (0, 0, 1), width, height), (1, 1, 1),
                 T.text_texture(style, text, **colours))
        return T.TEXT_STYLES[style].glyph_cap_height(height)

    def part(self, name: str) -> Part:
        return next(p for p in self.parts if p.name == name)

    def to_world(self, p) -> tuple[float, float, float]:
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        x, y, z = (float(v) for v in p)
        return (float(self.position[0] + c * x - s * y), float(self.position[1] + s * x + c * y),
                float(self.position[2] + z))

    def dir_to_world(self, n) -> tuple[float, float, float]:
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        v = np.array([c * n[0] - s * n[1], s * n[0] + c * n[1], n[2]], dtype=np.float64)
        v = v / np.linalg.norm(v)
        return (float(v[0]), float(v[1]), float(v[2]))

    def body(self) -> Body:
        return Body(id=self.body_id, kind=self.kind, parts=self.parts,
                    position=tuple(float(v) for v in self.position), yaw=self.yaw)

    def evidence(self, name: str, category: str, attribute: str, answer: str, link: str, normal,
                 feature: float, max_angle: float = 60.0, min_unoccluded: float = 0.8,
                 centre=None, frame_links=(), with_target: bool = False, axis=None, solid: bool = False,
                 **facts) -> EvidencePart:
        """An evidence part on link ``link`` whose answering feature is ``feature`` metres (see
        ``pipeline.world.evidence``: a glyph's cap height, the gap between counted items, ...),
        along ``axis`` (body frame; None: on the face) or, ``solid``, the whole object. It never
        depends on the answer (an open and a closed door have the same feature), so legibility
        cannot leak the answer."""
        mesh = self.part(link).mesh
        c = mesh.bounds.mean(axis=0) if centre is None else centre
        if len(answer) > MAX_ANSWER_CHARS:
            raise ValueError(f"evidence {name}: answer {answer!r} is longer than {MAX_ANSWER_CHARS} characters")
        return EvidencePart(name=name, category=category, attribute=attribute, answer=answer.lower(),
                            body_id=self.body_id, link=link, centre=self.to_world(c),
                            normal=self.dir_to_world(normal), feature_m=float(feature),
                            max_angle_deg=float(max_angle), min_unoccluded=float(min_unoccluded),
                            frame_links=tuple(frame_links), with_target=bool(with_target),
                            feature_axis=None if axis is None else self.dir_to_world(axis), solid=bool(solid),
                            facts=dict(facts))


# ------------------------------------------------------------------------------------------------
# shared pieces

def wheel(x: float, y: float, r: float, width: float) -> trimesh.Trimesh:
    return M.cylinder(r, width, (x, y, r), sections=12, axis="y")


def figure(rng: np.random.Generator, body_id: str, position, yaw: float, activity: str,
           seat_height: float = 0.45) -> tuple[Body, Assembly]:
    """A person built of boxes and cylinders, facing +x, in one of the activities
    "standing", "waving", "sitting", "crouching", "lying down". Parts: "shirt" (torso and arms,
    the activity evidence), "legs", "head"."""
    a = Assembly(body_id, "figure", position, yaw)
    shirt_c = COLOURS[pick(rng, ("red", "blue", "green", "yellow", "orange", "white", "purple"))]
    legs_c = pick(rng, ((0.15, 0.18, 0.3), (0.2, 0.2, 0.2), (0.45, 0.35, 0.25)))
    skin = pick(rng, SKIN)
    shirt, legs, head = [], [], []
    r_limb = 0.065
    if activity in ("standing", "waving"):
        hip = 0.92
        for s in (-1, 1):
            legs.append(M.rod((0, s * 0.1, hip), (0, s * 0.1, 0.05), 0.075))
            legs.append(M.box((0.24, 0.11, 0.08), (0.06, s * 0.1, 0.04)))
        shirt.append(M.box((0.24, 0.4, 0.56), (0, 0, hip + 0.28)))
        sh = hip + 0.52
        shirt.append(M.rod((0, 0.24, sh), (0.02, 0.27, hip - 0.05), r_limb))
        if activity == "waving":
            shirt.append(M.rod((0, -0.24, sh), (0.05, -0.42, sh + 0.3), r_limb))
            shirt.append(M.rod((0.05, -0.42, sh + 0.3), (0.05, -0.4, sh + 0.62), r_limb))
        else:
            shirt.append(M.rod((0, -0.24, sh), (0.02, -0.27, hip - 0.05), r_limb))
        head.append(M.sphere(0.12, (0, 0, sh + 0.22)))
    elif activity == "sitting":
        hip = seat_height + 0.08
        for s in (-1, 1):
            legs.append(M.rod((0, s * 0.1, hip), (0.45, s * 0.1, hip), 0.08))
            legs.append(M.rod((0.45, s * 0.1, hip), (0.48, s * 0.1, 0.05), 0.07))
        shirt.append(M.box((0.24, 0.4, 0.55), (-0.04, 0, hip + 0.3)))
        sh = hip + 0.52
        for s in (-1, 1):
            shirt.append(M.rod((-0.02, s * 0.24, sh), (0.2, s * 0.25, hip + 0.12), r_limb))
        head.append(M.sphere(0.12, (-0.02, 0, sh + 0.22)))
    elif activity == "crouching":
        hip = 0.5
        for s in (-1, 1):
            legs.append(M.rod((-0.1, s * 0.12, hip), (0.3, s * 0.12, 0.55), 0.08))
            legs.append(M.rod((0.3, s * 0.12, 0.55), (0.2, s * 0.12, 0.05), 0.07))
        shirt.append(M.turned(M.box((0.24, 0.4, 0.52), (0, 0, 0.26)), ry=0.55, about=(0, 0, 0)))
        shirt[-1] = M.moved(shirt[-1], (-0.1, 0, hip))
        for s in (-1, 1):
            shirt.append(M.rod((0.15, s * 0.24, hip + 0.42), (0.45, s * 0.2, 0.2), r_limb))
        head.append(M.sphere(0.12, (0.28, 0, hip + 0.62)))
    elif activity == "lying down":
        # a standing pose rotated onto its back, head towards -x
        for s in (-1, 1):
            legs.append(M.rod((0.0, s * 0.1, 0.12), (0.9, s * 0.1, 0.12), 0.075))
        shirt.append(M.box((0.56, 0.4, 0.22), (-0.28, 0, 0.13)))
        for s in (-1, 1):
            shirt.append(M.rod((-0.52, s * 0.25, 0.12), (-0.05, s * 0.3, 0.08), r_limb))
        head.append(M.sphere(0.12, (-0.7, 0, 0.13)))
    else:
        raise ValueError(f"unknown activity {activity!r}")
    a.add("shirt", shirt, shirt_c)
    a.add("legs", legs, legs_c)
    a.add("head", head, skin)
    return a.body(), a


NEIGHBOURS = ("a bin", "a planter", "a fire hydrant", "a traffic cone", "a crate", "a backpack", "a water bottle")
# what may stand next to a target in each environment (any of NEIGHBOURS elsewhere)
SETTING_NEIGHBOURS = {
    "urban_block": ("a bin", "a planter", "a fire hydrant", "a traffic cone"),
    "industrial_zone": ("a bin", "a traffic cone", "a crate", "a fire hydrant"),
    "construction_site": ("a traffic cone", "a crate", "a bin"),
    "residential": ("a bin", "a planter", "a fire hydrant", "a backpack"),
    "lakeside_pier": ("a bin", "a backpack", "a crate", "a planter"),
    "campsite": ("a backpack", "a crate", "a bin", "a water bottle"),
    "beach": ("a backpack", "a crate", "a bin", "a water bottle"),
    "snow_field": ("a backpack", "a crate", "a bin"),
    "informal_settlement": ("a crate", "a bin", "a backpack", "a traffic cone"),
}


def neighbour_object(rng: np.random.Generator, body_id: str, position, yaw: float,
                     kind: str | None = None) -> tuple[Body, Assembly, str]:
    """A small object for spatial questions; its single part is "object"."""
    kind = kind or pick(rng, NEIGHBOURS)
    a = Assembly(body_id, "neighbour", position, yaw)
    if kind == "a bin":
        a.add("object", [M.cylinder(0.28, 0.9, (0, 0, 0.45)), M.cylinder(0.3, 0.06, (0, 0, 0.93))], (0.15, 0.4, 0.2))
    elif kind == "a planter":
        a.add("object", [M.box((0.7, 0.7, 0.5), (0, 0, 0.25)), M.sphere(0.42, (0, 0, 0.75))], (0.3, 0.55, 0.25))
    elif kind == "a fire hydrant":
        a.add("object", [M.cylinder(0.14, 0.6, (0, 0, 0.3)), M.sphere(0.15, (0, 0, 0.62)),
                         M.cylinder(0.06, 0.4, (0, 0, 0.42), axis="y")], (0.8, 0.1, 0.08))
    elif kind == "a traffic cone":
        a.add("object", [M.box((0.42, 0.42, 0.05), (0, 0, 0.025)), M.cone(0.18, 0.75, (0, 0, 0.05))], (0.97, 0.45, 0.05))
    elif kind == "a crate":
        a.add("object", M.box((0.6, 0.6, 0.5), (0, 0, 0.25), textured=True), (1, 1, 1), T.material("wood"))
    elif kind == "a backpack":
        a.add("object", [M.box((0.25, 0.38, 0.5), (0, 0, 0.25)), M.box((0.1, 0.3, 0.25), (0.16, 0, 0.18))],
              COLOURS[pick(rng, ("red", "blue", "orange", "green"))])
    elif kind == "a water bottle":
        a.add("object", [M.cylinder(0.045, 0.22, (0, 0, 0.11), sections=10), M.cylinder(0.02, 0.05, (0, 0, 0.245), sections=8)],
              COLOURS[pick(rng, ("blue", "green", "white", "red"))])
    else:
        raise ValueError(kind)
    return a.body(), a, kind


def activity_evidence(fa: Assembly, name: str, activity: str, obj: str, who: str) -> EvidencePart:
    """A figure's activity: read on its torso and arms; the feature is the whole person, seen
    from any side (its projected extent), and the whole person (legs and head too) must be in frame."""
    size = float(np.max(np.ptp(np.vstack([p.mesh.vertices for p in fa.parts]), axis=0)))   # the whole person
    return fa.evidence(name, "Activity Recognition", "person_activity", activity, "shirt", (1, 0, 0),
                       feature=size, max_angle=180, min_unoccluded=0.6, frame_links=("legs", "head"),
                       solid=True, object=obj, who=who)


def spatial_evidence(host: Assembly, neigh: Assembly, kind: str, relation: str, obj: str) -> EvidencePart:
    size = float(np.max(np.ptp(neigh.part("object").mesh.vertices, axis=0)))   # how big the object is
    ev = neigh.evidence("neighbour", "Spatial Reasoning", "object_" + relation.replace(" ", "_"), kind, "object",
                        (0, 0, 1), feature=size, max_angle=180.0, min_unoccluded=0.6, with_target=True, solid=True,
                        object=obj, relation=relation, frame=f"facing the {obj}'s front", neighbour=kind[2:])
    return ev


# (relation, local offset direction) as seen facing the host's front (+x): left is -y
RELATIONS = (("left of", (0.0, -1.0)), ("right of", (0.0, 1.0)), ("behind", (-1.0, 0.0)))


def place_neighbour(rng, host: Assembly, base_id: str, obj: str, dist: float, setting=None, relations=RELATIONS):
    rel, (dx, dy) = pick(rng, relations)
    nb, na, kind = neighbour_object(rng, base_id + "_neighbour", host.to_world((dx * dist, dy * dist, 0.0)),
                                    host.yaw + float(rng.uniform(-0.4, 0.4)),
                                    kind=pick(rng, SETTING_NEIGHBOURS.get(setting, NEIGHBOURS)))
    return nb, spatial_evidence(host, na, kind, rel, obj)


def defect_quad(rng, kind: str, base, centre, normal, up, w: float, h: float) -> tuple[trimesh.Trimesh, np.ndarray, float]:
    """A w x h quad with a defect texture, and the defect's feature size: the width of its finest
    stroke (a crack's width) in metres, whichever defect it is."""
    return M.quad(centre, normal, up, w, h), T.defect_patch(kind, base, rng), T.DEFECT_DETAIL * math.sqrt(w * h)


def _target(a: Assembly, target_id: str, category: str, evidence: list[EvidencePart], colour: str,
            exclude=()) -> Target:
    """The Target for an assembly: centre and size from its parts' bounds (own frame)."""
    parts = [p.mesh for p in a.parts if p.name not in exclude]
    lo = np.min([m.bounds[0] for m in parts], axis=0)
    hi = np.max([m.bounds[1] for m in parts], axis=0)
    return Target(id=target_id, category=category, body_id=a.body_id, centre=a.to_world((lo + hi) / 2.0),
                  size=tuple(float(v) for v in (hi - lo)), evidence=evidence, colour=colour)


def _colour(rng, colour, palette=VEHICLE_COLOURS) -> str:
    return colour if colour is not None else pick(rng, palette)


# ------------------------------------------------------------------------------------------------
# the targets

def car_shell(L: float = 4.2, W: float = 1.76) -> tuple[list, list]:
    """A hatchback's body (lower box, rear deck, sloped cabin) and its windows, front at +x."""
    cab = [(-1.75, 0.91), (0.65, 0.91), (0.05, 1.41), (-1.55, 1.41)]      # (x, z), counter-clockwise
    shell = [M.box((L, W, 0.62), (0, 0, 0.6)), M.box((0.3, W, 0.05), (-1.95, 0, 0.935)),
             M.prism(cab, W - 0.12, (0, 0, 0), axis="y")]
    ws = np.array([-0.6, 0.0, 0.5])
    glass = [M.quad((0.36, 0, 1.16), (0.5, 0, 0.6), ws, W - 0.3, 0.62),
             M.quad((-1.66, 0, 1.16), (-0.93, 0, 0.37), (0.2, 0, 0.5), W - 0.3, 0.44),
             M.quad((-0.65, W / 2 - 0.055, 1.17), (0, 1, 0), (0, 0, 1), 1.7, 0.34),
             M.quad((-0.65, -W / 2 + 0.055, 1.17), (0, -1, 0), (0, 0, 1), 1.7, 0.34)]
    return shell, glass


def car(rng, target_id, body_id, position, yaw, colour=None, setting=None):
    """A hatchback: rear licence plate (Text), hood open/closed (State), roof box colour (Attribute)."""
    cname = _colour(rng, colour)
    col = COLOURS[cname]
    a = Assembly(body_id, "target", position, yaw)
    L, W = 4.2, 1.76
    shell, glass = car_shell(L, W)
    a.add("body", shell, col)
    a.add("glass", glass, GLASS)
    a.add("wheels", [wheel(x, y, 0.32, 0.22) for x in (1.35, -1.35) for y in (W / 2 - 0.1, -W / 2 + 0.1)], DARK)
    a.add("lights", [M.box((0.04, 0.3, 0.12), (L / 2, s * 0.6, 0.75)) for s in (-1, 1)]
          + [M.box((0.04, 0.25, 0.12), (-L / 2, s * 0.65, 0.78)) for s in (-1, 1)], (0.95, 0.9, 0.6))
    plate = _code(rng, "LLD DDL")
    cap = a.add_text("rear_plate", "licence_plate", plate, (-L / 2 - 0.01, 0, 0.55), (-1, 0, 0), 0.52, 0.11)
    # hood: hinged at its rear edge (x = 0.7), open means raised 40 degrees
    hood_open = bool(rng.random() < 0.5)
    hood = M.box((1.35, W - 0.1, 0.05), (0.7 + 0.675, 0, 0.935))
    if hood_open:
        hood = M.turned(hood, ry=-math.radians(40), about=(0.7, 0, 0.96))
    a.add("hood", hood, tuple(0.85 * v for v in col))
    box_c = pick(rng, [c for c in SMALL_PART_COLOURS if c != cname])
    a.add("roof_box", M.box((1.3, 0.75, 0.3), (-0.6, 0, 1.6)), COLOURS[box_c])
    ev = [
        a.evidence("rear_plate", "Text Recognition", "plate_text", plate.lower(), "rear_plate", (-1, 0, 0),
                   feature=cap, axis=(0, 0, 1), max_angle=60, min_unoccluded=0.9, object="car", part="rear licence plate"),
        a.evidence("hood", "State Recognition", "hood_state", "open" if hood_open else "closed", "hood", (0, 0, 1),
                   feature=1.35 * math.sin(math.radians(40)), axis=(0, 0, 1), max_angle=70, object="car", part="hood"),
        a.evidence("roof_box", "Attribute Recognition", "part_colour", box_c, "roof_box", (0, 0, 1),
                   feature=0.5, max_angle=70, object="car", part="roof box", asks="colour"),
    ]
    return [a.body()], _target(a, target_id, "car", ev, cname)


def truck(rng, target_id, body_id, position, yaw, colour=None, setting=None):
    """A flatbed truck: crates in the bed (Counting, from above), rear plate (Text), a defect on
    one bed wall (Defect)."""
    cname = _colour(rng, colour, ("red", "blue", "white", "green", "orange", "yellow"))
    col = COLOURS[cname]
    a = Assembly(body_id, "target", position, yaw)
    L, W = 7.0, 2.4
    a.add("cab", [M.box((1.8, W, 1.9), (2.6, 0, 2.0)), M.box((L, 1.9, 0.35), (0, 0, 0.85))], col)
    a.add("glass", [M.quad((3.51, 0, 2.45), (1, 0, 0), (0, 0, 1), W - 0.3, 0.7),
                    M.quad((2.7, W / 2 + 0.005, 2.45), (0, 1, 0), (0, 0, 1), 0.9, 0.6),
                    M.quad((2.7, -W / 2 - 0.005, 2.45), (0, -1, 0), (0, 0, 1), 0.9, 0.6)], GLASS)
    a.add("wheels", [wheel(x, y, 0.5, 0.35) for x in (2.6, -1.4, -2.5) for y in (W / 2 - 0.2, -W / 2 + 0.2)], DARK)
    grey = (0.5, 0.5, 0.5)
    # bed: floor at z 1.05-1.15 from x -3.5 to 1.6, walls 0.75 high
    x0, x1 = -3.5, 1.6
    walls = {"left side": M.box((x1 - x0, 0.06, 0.75), ((x0 + x1) / 2, W / 2 - 0.03, 1.525)),
             "right side": M.box((x1 - x0, 0.06, 0.75), ((x0 + x1) / 2, -W / 2 + 0.03, 1.525)),
             "tailgate": M.box((0.06, W, 0.75), (x0 + 0.03, 0, 1.525))}
    a.add("bed", [M.box((x1 - x0, W, 0.1), ((x0 + x1) / 2, 0, 1.1)), walls["left side"], walls["right side"],
                  walls["tailgate"], M.box((0.06, W, 0.75), (x1 - 0.03, 0, 1.525))], grey)
    n = int(rng.integers(2, 8))
    slots = [(x, y) for x in np.linspace(x0 + 0.6, x1 - 0.6, 5) for y in (-0.55, 0.55)]
    chosen = sorted(rng.choice(len(slots), size=n, replace=False).tolist())
    crates = [M.box((0.62, 0.62, 0.5), (slots[i][0], slots[i][1], 1.4), textured=True) for i in chosen]
    a.add("crates", crates, (1, 1, 1), T.material("wood", 1))
    plate = _code(rng, "LL DDDD")
    cap = a.add_text("rear_plate", "licence_plate", plate, (x0 - 0.01, 0, 1.45), (-1, 0, 0), 0.52, 0.11)
    face = pick(rng, ("left side", "right side"))
    kind = pick(rng, ("rust", "crack"))
    s = 1 if face == "left side" else -1
    q, tex, detail = defect_quad(rng, kind, grey, ((x0 + x1) / 2 - 0.8, s * (W / 2 + 0.005), 1.5), (0, s, 0), (0, 0, 1), 0.9, 0.55)
    a.add("defect", q, (1, 1, 1), tex)
    ev = [
        a.evidence("crates", "Object Counting", "crate_count", str(n), "crates", (0, 0, 1), feature=0.36,
                   max_angle=45, min_unoccluded=0.8, object="truck", items="crates", where="in the truck bed"),
        a.evidence("rear_plate", "Text Recognition", "plate_text", plate.lower(), "rear_plate", (-1, 0, 0),
                   feature=cap, axis=(0, 0, 1), max_angle=60, min_unoccluded=0.9, object="truck", part="rear licence plate"),
        a.evidence("defect", "Defect Detection", "defect_type", kind, "defect", (0, s, 0), feature=detail,
                   max_angle=60, object="truck", part="cargo bed wall", face=face),
    ]
    return [a.body()], _target(a, target_id, "truck", ev, cname)


def bicycle(rng, target_id, body_id, position, yaw, colour=None, setting=None):
    """A bicycle: helmet on the saddle (Attribute), fruit in the front basket (Counting), a
    neighbour object (Spatial)."""
    cname = _colour(rng, colour, ("red", "blue", "black", "green", "white", "yellow"))
    a = Assembly(body_id, "target", position, yaw)
    r = 0.34
    rear, front = (-0.52, 0, r), (0.52, 0, r)
    crank, seat, head = (-0.05, 0, 0.32), (-0.22, 0, 0.82), (0.42, 0, 0.88)
    tubes = [M.rod(rear, crank, 0.02, 6), M.rod(crank, seat, 0.025, 6), M.rod(seat, head, 0.025, 6),
             M.rod(crank, head, 0.028, 6), M.rod(rear, seat, 0.018, 6), M.rod(head, front, 0.022, 6),
             M.rod((0.42, -0.25, 1.0), (0.42, 0.25, 1.0), 0.018, 6), M.rod(head, (0.42, 0, 1.0), 0.02, 6)]
    a.add("frame", tubes, COLOURS[cname])
    wheels = []
    for cx in (rear[0], front[0]):
        pts = [(cx + r * math.cos(t), 0.0, r + r * math.sin(t)) for t in np.linspace(0, 2 * math.pi, 13)]
        wheels += [M.rod(pts[i], pts[i + 1], 0.025, 5) for i in range(12)]
        wheels += [M.rod((cx, 0, r), (cx + r * math.cos(t), 0, r + r * math.sin(t)), 0.006, 4)
                   for t in np.linspace(0, math.pi, 4)[:-1]] + [M.rod((cx + r * math.cos(t + math.pi), 0, r + r * math.sin(t + math.pi)), (cx, 0, r), 0.006, 4) for t in np.linspace(0, math.pi, 4)[:-1]]
    a.add("wheels", wheels, DARK)
    a.add("saddle", M.box((0.26, 0.14, 0.06), (seat[0] - 0.02, 0, seat[2] + 0.04)), DARK)
    helmet_c = pick(rng, [c for c in SMALL_PART_COLOURS if c != cname])
    helmet = M.transformed(M.sphere(1.0), np.diag([0.15, 0.12, 0.1, 1.0]))
    helmet = M.moved(helmet, (seat[0] - 0.02, 0, seat[2] + 0.1))
    a.add("helmet", helmet, COLOURS[helmet_c])
    # front basket (open-top: floor and four walls) with 1-4 oranges
    bx, bz = 0.62, 0.95
    a.add("basket", [M.box((0.4, 0.34, 0.02), (bx, 0, bz)), M.box((0.4, 0.02, 0.18), (bx, 0.17, bz + 0.09)),
                     M.box((0.4, 0.02, 0.18), (bx, -0.17, bz + 0.09)), M.box((0.02, 0.34, 0.18), (bx + 0.2, 0, bz + 0.09)),
                     M.box((0.02, 0.34, 0.18), (bx - 0.2, 0, bz + 0.09))], (0.55, 0.42, 0.25))
    n = int(rng.integers(1, 5))
    spots = [(bx - 0.1, -0.07), (bx + 0.1, 0.07), (bx - 0.1, 0.07), (bx + 0.1, -0.07)]
    a.add("basket_items", [M.sphere(0.065, (x, y, bz + 0.075)) for x, y in spots[:n]], COLOURS["orange"])
    bodies = [a.body()]
    nb, spatial = place_neighbour(rng, a, body_id, "bicycle", 1.1, setting)
    ev = [
        a.evidence("helmet", "Attribute Recognition", "part_colour", helmet_c, "helmet", (0, 0, 1), feature=0.2,
                   max_angle=75, object="bicycle", part="helmet on the saddle", asks="colour"),
        a.evidence("basket_items", "Object Counting", "item_count", str(n), "basket_items", (0, 0, 1),
                   feature=0.065, max_angle=45, object="bicycle", items="oranges", where="in the front basket"),
        spatial,
    ]
    return bodies + [nb], _target(a, target_id, "bicycle", ev, cname)


def basketball(rng, target_id, body_id, position, yaw, colour=None, setting=None):
    """A basketball on a towel: towel colour (Attribute), balls in a crate beside it
    (Counting), a neighbour object (Spatial)."""
    a = Assembly(body_id, "target", position, yaw)
    ball = M.sphere(0.12, (0, 0, 0.132), subdivisions=2)
    a.add("ball", ball, (0.85, 0.4, 0.1))
    # the seams: two thin dark bands
    a.add("seams", [M.cylinder(0.1215, 0.012, (0, 0, 0.132), sections=16),
                    M.cylinder(0.1215, 0.012, (0, 0, 0.132), sections=16, axis="x")], DARK)
    towel_c = pick(rng, ("red", "blue", "yellow", "green", "purple", "pink", "white"))
    a.add("towel", M.box((0.9, 0.55, 0.012), (0.15, 0, 0.006)), COLOURS[towel_c])
    bodies = [a.body()]
    # a crate of balls on the side the neighbour is not on
    rel, (dx, dy) = pick(rng, RELATIONS)
    nb, na, kind = neighbour_object(rng, body_id + "_neighbour", a.to_world((dx * 1.1, dy * 1.1, 0)),
                                    yaw + float(rng.uniform(-0.4, 0.4)), kind=pick(rng, ("a backpack", "a water bottle", "a crate")))
    spatial = spatial_evidence(a, na, kind, rel, "basketball")
    c = Assembly(body_id + "_crate", "prop", a.to_world((-dx * 1.0 + 0.5 * dy, -dy * 1.0, 0)), yaw)
    c.add("crate", [M.box((0.8, 0.55, 0.04), (0, 0, 0.02)), M.box((0.8, 0.03, 0.3), (0, 0.26, 0.17)),
                    M.box((0.8, 0.03, 0.3), (0, -0.26, 0.17)), M.box((0.03, 0.55, 0.3), (0.385, 0, 0.17)),
                    M.box((0.03, 0.55, 0.3), (-0.385, 0, 0.17))], (0.2, 0.2, 0.22))
    n = int(rng.integers(1, 7))
    spots = [(x, y) for y in (-0.12, 0.12) for x in (-0.25, 0.0, 0.25)]
    c.add("balls", [M.sphere(0.12, (x, y, 0.16)) for x, y in spots[:n]], (0.85, 0.4, 0.1))
    ev = [
        a.evidence("towel", "Attribute Recognition", "part_colour", towel_c, "towel", (0, 0, 1), feature=0.55,
                   max_angle=75, object="basketball", part="towel under the basketball", asks="colour"),
        c.evidence("ball_crate", "Object Counting", "ball_count", str(n), "balls", (0, 0, 1), feature=0.12,
                   max_angle=45, object="basketball", items="basketballs", where="in the crate next to the basketball"),
        spatial,
    ]
    return bodies + [nb, c.body()], _target(a, target_id, "basketball", ev, "orange", exclude=("towel",))


SIGN_PLATES = ("no parking", "school zone", "7-19 h", "2 h max", "slow down", "no entry", "bus stop", "one way")


def road_sign(rng, target_id, body_id, position, yaw, colour=None, setting=None):
    """A sign on a pole, facing +x: supplementary plate text (Text), a defect on the back of the
    sign (Defect), the colour of the reflective band on the pole (Attribute)."""
    a = Assembly(body_id, "target", position, yaw)
    shape, text = pick(rng, (("stop", "stop"), ("speed", "30"), ("speed", "50"), ("warning", "!"), ("info", "p")))
    a.add("pole", M.cylinder(0.04, 2.75, (0, 0, 1.375), sections=10), (0.6, 0.62, 0.64))
    a.add("face", M.quad((0.035, 0, 2.35), (1, 0, 0), (0, 0, 1), 0.72, 0.72), (1, 1, 1), T.sign_face(shape, text))
    back_kind = pick(rng, ("rust", "crack"))
    a.add("back", [M.box((0.05, 0.72, 0.72), (0.0, 0, 2.35))], (0.6, 0.6, 0.62))
    q, tex, detail = defect_quad(rng, back_kind, (0.6, 0.6, 0.62), (-0.027, 0, 2.35), (-1, 0, 0), (0, 0, 1), 0.6, 0.6)
    a.add("back_defect", q, (1, 1, 1), tex)
    plate_text = pick(rng, SIGN_PLATES)
    cap = a.add_text("plate", "sign_plate", plate_text, (0.062, 0, 1.83), (1, 0, 0), 0.6, 0.2)
    a.add("plate_back", M.box((0.02, 0.6, 0.2), (0.05, 0, 1.83)), (0.6, 0.6, 0.62))
    band_c = pick(rng, ("red", "yellow", "blue", "green", "white", "orange"))
    a.add("band", M.cylinder(0.048, 0.3, (0, 0, 1.1), sections=10), COLOURS[band_c])
    ev = [
        a.evidence("plate_text", "Text Recognition", "sign_text", plate_text, "plate", (1, 0, 0), feature=cap, axis=(0, 0, 1),
                   max_angle=60, min_unoccluded=0.9, object="road sign", part="plate under the sign"),
        a.evidence("back_defect", "Defect Detection", "defect_type", back_kind, "back_defect", (-1, 0, 0),
                   feature=detail, max_angle=60, object="road sign", part="back of the sign", face="back"),
        a.evidence("band", "Attribute Recognition", "part_colour", band_c, "band", (1, 0, 0), feature=0.096, axis=(0, 0, 1),
                   max_angle=85, object="road sign", part="reflective band on the pole", asks="colour"),
    ]
    return [a.body()], _target(a, target_id, "road_sign", ev, "grey")


def excavator(rng, target_id, body_id, position, yaw, colour=None, setting=None):
    """A tracked excavator, arm towards +x: bucket raised/lowered (State), machine ID on the
    house (Text), a defect on the counterweight or house side (Defect), a worker's activity."""
    cname = _colour(rng, colour, ("yellow", "orange"))
    col = COLOURS[cname]
    a = Assembly(body_id, "target", position, yaw)
    a.add("tracks", [M.box((3.4, 0.6, 0.75), (-1.0, s * 1.05, 0.375)) for s in (-1, 1)], (0.15, 0.15, 0.15))
    a.add("house", [M.box((2.8, 2.3, 1.0), (-1.0, 0, 1.3)), M.box((0.6, 2.3, 0.8), (-2.6, 0, 1.2))], col)
    a.add("cab", M.box((1.0, 0.9, 1.3), (-0.2, 0.65, 2.45)), tuple(0.9 * v for v in col))
    a.add("glass", [M.quad((0.305, 0.65, 2.55), (1, 0, 0), (0, 0, 1), 0.75, 0.9),
                    M.quad((-0.2, 1.105, 2.55), (0, 1, 0), (0, 0, 1), 0.8, 0.8)], GLASS)
    raised = bool(rng.random() < 0.5)
    p0 = np.array([0.3, -0.3, 1.6])
    boom_a, stick_a = (math.radians(45), math.radians(-60)) if raised else (math.radians(12), math.radians(-78))
    p1 = p0 + 3.0 * np.array([math.cos(boom_a), 0, math.sin(boom_a)])
    p2 = p1 + 2.0 * np.array([math.cos(stick_a), 0, math.sin(stick_a)])
    a.add("arm", [M.rod(p0, p1, 0.2, 8), M.rod(p1, p2, 0.14, 8)], col)
    bucket = M.combine([M.box((0.9, 1.0, 0.08), (0.0, 0, -0.25)), M.box((0.08, 1.0, 0.6), (-0.45, 0, 0.0)),
                        M.box((0.9, 0.06, 0.55), (0.0, 0.47, 0.0)), M.box((0.9, 0.06, 0.55), (0.0, -0.47, 0.0))])
    a.add("bucket", M.moved(bucket, p2 + (0.25, 0, -0.05 if raised else 0.0) + (0, 0, 0.28 if not raised else 0.0)),
          (0.3, 0.3, 0.3))
    ident = _code(rng, "ex DDD")
    cap = a.add_text("id_plate", "machine_id", ident, (-1.3, 1.155, 1.35), (0, 1, 0), 0.9, 0.28)
    face = pick(rng, ("rear", "right side"))
    kind = pick(rng, ("rust", "crack"))
    if face == "rear":
        q, tex, detail = defect_quad(rng, kind, col, (-2.905, 0, 1.2), (-1, 0, 0), (0, 0, 1), 0.9, 0.6)
        n = (-1, 0, 0)
    else:
        q, tex, detail = defect_quad(rng, kind, col, (-1.3, -1.155, 1.3), (0, -1, 0), (0, 0, 1), 0.9, 0.6)
        n = (0, -1, 0)
    a.add("defect", q, (1, 1, 1), tex)
    activity = pick(rng, ("waving", "crouching", "standing"))
    fb, fa = figure(rng, body_id + "_worker", a.to_world((0.4, 2.6, 0.0)), yaw - math.pi / 2, activity)
    ev = [
        a.evidence("bucket", "State Recognition", "bucket_state", "raised" if raised else "lowered", "bucket", (0, 0, 1),
                   feature=1.0, axis=(0, 0, 1), max_angle=80, object="excavator", part="bucket"),
        a.evidence("id_plate", "Text Recognition", "machine_id", ident.lower(), "id_plate", (0, 1, 0), feature=cap, axis=(0, 0, 1),
                   max_angle=60, min_unoccluded=0.9, object="excavator", part="machine number on the left side"),
        a.evidence("defect", "Defect Detection", "defect_type", kind, "defect", n, feature=detail, max_angle=60,
                   object="excavator", part="counterweight" if face == "rear" else "engine housing", face=face),
        activity_evidence(fa, "worker", activity, "excavator", "the worker next to the excavator"),
    ]
    return [a.body(), fb], _target(a, target_id, "excavator", ev, cname)


PIER_SIGNS = ("pier 3", "dock b", "no diving", "no fishing", "pier 7", "boats only", "jetty 2")


def wooden_pier(rng, target_id, body_id, position, yaw, colour=None, setting=None):
    """A wooden pier running out along +x (the land end at -x): crates on the deck (Counting),
    the sign at its end (Text), a defect on one post (Defect), a person at the end (Activity)."""
    a = Assembly(body_id, "target", position, yaw)
    L, W, deck = 8.0, 2.4, 0.9
    a.add("deck", M.box((L, W, 0.12), (0, 0, deck - 0.06), uv_tile=1.2), (1, 1, 1), T.material("wood"))
    xs = np.linspace(-L / 2 + 0.3, L / 2 - 0.3, 4)
    # posts stand in the water and rise 0.5 m above the deck, flush with its edges
    top = deck + 0.5
    posts = [M.box((0.3, 0.3, top + 0.6), (x, s * (W / 2 - 0.12), (top - 0.6) / 2)) for x in xs for s in (-1, 1)]
    a.add("posts", posts, WOOD)
    # the outer face of one post carries a defect, above the deck
    side = pick(rng, ("left side", "right side"))
    s = 1 if side == "left side" else -1
    kind = pick(rng, ("crack", "rot"))
    px = xs[2]
    q, tex, detail = defect_quad(rng, kind, WOOD, (px, s * (W / 2 + 0.031), 0.95), (0, s, 0), (0, 0, 1), 0.28, 0.8)
    a.add("post_defect", q, (1, 1, 1), tex)
    sign_text = pick(rng, PIER_SIGNS)
    a.add("sign_post", M.box((0.1, 0.1, 1.4), (L / 2 - 0.2, -W / 2 + 0.3, deck + 0.7)), WOOD)
    cap = a.add_text("sign", "pier_sign", sign_text, (L / 2 - 0.2 + 0.055, -W / 2 + 0.3, deck + 1.2), (1, 0, 0), 0.8, 0.35)
    n = int(rng.integers(1, 6))
    spots = [(x, y) for x in (-1.5, -0.7, 0.1, 0.9, 1.7) for y in (0.6,)]
    order = rng.permutation(len(spots))[:n]
    # plastic crates: wooden ones would vanish against the deck
    a.add("crates", [M.box((0.5, 0.5, 0.4), (spots[i][0], spots[i][1], deck + 0.2)) for i in sorted(order)],
          (0.15, 0.35, 0.75))
    activity = pick(rng, ("sitting", "waving", "lying down", "crouching"))
    fpos = (L / 2 - 0.5, 0.3, deck) if activity != "lying down" else (L / 2 - 1.2, 0.0, deck)
    fb, fa = figure(rng, body_id + "_person", a.to_world(fpos), yaw + (0.0 if activity == "sitting" else math.pi),
                    activity, seat_height=0.0)
    if activity == "sitting":   # sitting on the deck edge, legs over the end
        fb = Body(fb.id, fb.kind, [Part(p.name, M.moved(p.mesh, (-0.3, 0, -0.1)), p.color) for p in fb.parts],
                  fb.position, fb.yaw)
        fa.parts = fb.parts
    ev = [
        a.evidence("crates", "Object Counting", "crate_count", str(n), "crates", (0, 0, 1), feature=0.3,
                   max_angle=45, object="pier", items="crates", where="on the pier"),
        a.evidence("sign", "Text Recognition", "sign_text", sign_text, "sign", (1, 0, 0), feature=cap, axis=(0, 0, 1),
                   max_angle=60, min_unoccluded=0.9, object="pier", part="sign at the end of the pier"),
        a.evidence("post_defect", "Defect Detection", "defect_type", kind, "post_defect", (0, s, 0), feature=detail,
                   max_angle=60, object="pier", part="post", face=side),
        activity_evidence(fa, "person", activity, "pier", "the person at the end of the pier"),
    ]
    return [a.body(), fb], _target(a, target_id, "wooden_pier", ev, "brown")


def shipping_container(rng, target_id, body_id, position, yaw, colour=None, setting=None):
    """A 20 ft container, doors at -x: doors open/closed (State), container ID on the left side
    (Text), a rust or crack patch on one side (Defect)."""
    cname = _colour(rng, colour, ("red", "blue", "green", "orange", "grey", "brown", "white"))
    col = COLOURS[cname]
    a = Assembly(body_id, "target", position, yaw)
    L, W, H = 6.06, 2.44, 2.59
    ident = _code(rng, "LLLU DDDDDD")
    a.add("shell", [M.quad((0, W / 2, H / 2), (0, 1, 0), (0, 0, 1), L, H, uv_rect=(0, 0, 2, 1)),
                    M.quad((0, -W / 2, H / 2), (0, -1, 0), (0, 0, 1), L, H, uv_rect=(0, 0, 2, 1)),
                    M.quad((0, 0, H), (0, 0, 1), (1, 0, 0), W, L, uv_rect=(0, 0, 1, 2)),
                    M.quad((L / 2, 0, H / 2), (1, 0, 0), (0, 0, 1), W, H)], (1, 1, 1), T.corrugated(col, (128, 128), 8))
    a.add("floor", M.box((L, W, 0.1), (0, 0, 0.05)), (0.2, 0.2, 0.2))
    a.add("interior", M.quad((-L / 2 + 0.3, 0, H / 2), (-1, 0, 0), (0, 0, 1), W - 0.1, H - 0.1), (0.12, 0.12, 0.12))
    opened = bool(rng.random() < 0.5)
    leaves = []
    for sgn in (-1, 1):
        leaf = M.box((0.05, W / 2, H - 0.05), (-L / 2 - 0.025, sgn * W / 4, H / 2), textured=True)
        if opened:   # swung about the hinge at the container corner, 100 degrees outward
            leaf = M.turned(leaf, rz=sgn * math.radians(-100), about=(-L / 2, sgn * W / 2, 0))
        leaves.append(leaf)
    a.add("doors", leaves, (1, 1, 1), T.corrugated(tuple(0.9 * v for v in col), (64, 64), 8))
    cap = a.add_text("id_panel", "container_id", ident, (L / 2 - 1.2, W / 2 + 0.01, H - 0.35), (0, 1, 0), 1.5, 0.3,
                     bg=tuple(0.7 * v for v in col), fg=DARK if cname == "white" else (0.95, 0.95, 0.95))
    face = pick(rng, ("left side", "right side"))
    kind = pick(rng, ("rust", "crack"))
    s = 1 if face == "left side" else -1
    q, tex, detail = defect_quad(rng, kind, col, (-0.8, s * (W / 2 + 0.01), 1.1), (0, s, 0), (0, 0, 1), 1.0, 0.8)
    a.add("defect", q, (1, 1, 1), tex)
    ev = [
        a.evidence("doors", "State Recognition", "door_state", "open" if opened else "closed", "doors", (-1, 0, 0),
                   feature=W / 2, axis=(0, 1, 0), max_angle=70, object="shipping container", part="doors",
                   centre=(-L / 2, 0, H / 2)),
        a.evidence("id_panel", "Text Recognition", "container_id", ident.lower(), "id_panel", (0, 1, 0),
                   feature=cap, axis=(0, 0, 1), max_angle=60, min_unoccluded=0.9, object="shipping container",
                   part="container number"),
        a.evidence("defect", "Defect Detection", "defect_type", kind, "defect", (0, s, 0), feature=detail,
                   max_angle=60, object="shipping container", part="side wall", face=face),
    ]
    return [a.body()], _target(a, target_id, "shipping_container", ev, cname)


def bench(rng, target_id, body_id, position, yaw, colour=None, setting=None):
    """A park bench facing +x: a person on or by it (Activity), a neighbour (Spatial), the
    colour of a bag on the seat (Attribute)."""
    cname = _colour(rng, colour, ("brown", "green", "grey", "blue"))
    a = Assembly(body_id, "target", position, yaw)
    slats = [M.box((0.12, 1.8, 0.035), (x, 0, 0.45)) for x in (0.18, 0.04, -0.1, -0.24)]
    slats += [M.turned(M.box((0.035, 1.8, 0.12), (-0.3, 0, z)), ry=-0.2, about=(-0.3, 0, 0.5)) for z in (0.62, 0.78)]
    a.add("slats", slats, COLOURS[cname] if cname != "brown" else WOOD)
    legs = [M.box((0.5, 0.06, 0.06), (0, s * 0.8, 0.42)) for s in (-1, 1)]
    legs += [M.box((0.06, 0.06, 0.42), (x, s * 0.8, 0.21)) for x in (0.2, -0.25) for s in (-1, 1)]
    legs += [M.box((0.06, 0.06, 0.5), (-0.33, s * 0.8, 0.68)) for s in (-1, 1)]
    a.add("frame", legs, (0.15, 0.15, 0.16))
    bag_c = pick(rng, [c for c in ("red", "blue", "yellow", "green", "purple", "pink", "orange", "black") if c != cname])
    activity = pick(rng, ("sitting", "lying down", "waving", "crouching"))
    bag_y = 0.55 if activity != "lying down" else 0.0
    bag_pos = (0.05, bag_y, 0.47) if activity != "lying down" else (0.45, 0.0, 0.0)
    a.add("bag", [M.box((0.3, 0.22, 0.25), (bag_pos[0], bag_pos[1], bag_pos[2] + 0.125)),
                  M.box((0.04, 0.16, 0.1), (bag_pos[0], bag_pos[1], bag_pos[2] + 0.3))], COLOURS[bag_c])
    if activity == "sitting":
        fb, fa = figure(rng, body_id + "_person", a.to_world((0.0, -0.35, 0)), yaw, "sitting", seat_height=0.45)
    elif activity == "lying down":
        fb, fa = figure(rng, body_id + "_person", a.to_world((0.0, 0.0, 0.47)), yaw + math.pi / 2, "lying down")
        fb = Body(fb.id, fb.kind, [Part(p.name, M.moved(p.mesh, (0.1, 0, -0.05)), p.color) for p in fb.parts],
                  fb.position, fb.yaw)
        fa.parts = fb.parts
    else:
        fb, fa = figure(rng, body_id + "_person", a.to_world((1.9, -0.6, 0)), yaw + math.pi, activity)
    nb, spatial = place_neighbour(rng, a, body_id, "bench", 1.5, setting)
    ev = [
        activity_evidence(fa, "person", activity, "bench", "the person at the bench"),
        spatial,
        a.evidence("bag", "Attribute Recognition", "part_colour", bag_c, "bag", (0, 0, 1), feature=0.22,
                   max_angle=75, object="bench", part="bag on the bench" if activity != "lying down" else "bag in front of the bench",
                   asks="colour"),
    ]
    return [a.body(), fb, nb], _target(a, target_id, "bench", ev, cname, exclude=("bag",))


def tent(rng, target_id, body_id, position, yaw, colour=None, setting=None):
    """A ridge tent, entrance at +x: flap open/closed (State), a camper's activity (Activity),
    the colour of the backpack by the entrance (Attribute)."""
    cname = _colour(rng, colour, ("orange", "green", "blue", "red", "yellow"))
    col = COLOURS[cname]
    a = Assembly(body_id, "target", position, yaw)
    L, W, H = 2.4, 2.0, 1.4
    a.add("canvas", M.prism([(-W / 2, 0), (W / 2, 0), (0, H)], L, (0, 0, 0), axis="x"), col)
    opened = bool(rng.random() < 0.5)
    x = L / 2 + 0.01
    # the "entrance" link is what fills the doorway: the dark inside when open, the flap when closed
    doorway = M.make_mesh([(x, -0.6, 0.02), (x, 0.6, 0.02), (x, 0, 1.2)], [[0, 1, 2]])
    if opened:
        a.add("entrance", doorway, (0.05, 0.05, 0.05))
        flap = M.make_mesh([(x, 0, 0.02), (x, 0.6, 0.02), (x, 0, 1.2)], [[0, 1, 2], [0, 2, 1]])
        a.add("flap_rolled", M.turned(flap, rz=math.radians(-110), about=(x, 0.6, 0)), tuple(0.75 * v for v in col))
    else:
        a.add("entrance", doorway, tuple(0.75 * v for v in col))
    a.add("ropes", [M.rod((s * L / 2, 0, H), (s * (L / 2 + 0.9), 0, 0.0), 0.01, 4) for s in (-1, 1)]
          + [M.box((0.04, 0.04, 0.2), (s * (L / 2 + 0.9), 0, 0.1)) for s in (-1, 1)], (0.85, 0.85, 0.8))
    pack_c = pick(rng, [c for c in ("red", "blue", "yellow", "green", "purple", "black", "orange") if c != cname])
    a.add("backpack", [M.box((0.25, 0.35, 0.5), (L / 2 + 0.35, -0.85, 0.25)), M.box((0.1, 0.28, 0.25), (L / 2 + 0.5, -0.85, 0.18))],
          COLOURS[pack_c])
    activity = pick(rng, ("sitting", "waving", "crouching", "lying down"))
    fpos = a.to_world((L / 2 + 1.2, 0.7, 0))
    fb, fa = figure(rng, body_id + "_camper", fpos, yaw + math.pi + float(rng.uniform(-0.5, 0.5)), activity, seat_height=0.0)
    ev = [
        a.evidence("flap", "State Recognition", "flap_state", "open" if opened else "closed", "entrance", (1, 0, 0),
                   feature=1.2, axis=(0, 0, 1), max_angle=65, object="tent", part="entrance flap"),
        activity_evidence(fa, "camper", activity, "tent", "the person by the tent"),
        a.evidence("backpack", "Attribute Recognition", "part_colour", pack_c, "backpack", (0, 0, 1),
                   feature=0.25, max_angle=75, object="tent", part="backpack by the entrance", asks="colour"),
    ]
    return [a.body(), fb], _target(a, target_id, "tent", ev, cname, exclude=("ropes", "backpack"))


SHOP_SIGNS = ("spaza shop", "tuck shop", "salon", "phone repair", "shoe repair", "barber", "tailor",
              "airtime", "fresh bread", "car wash")


def shack(rng, target_id, body_id, position, yaw, colour=None, setting=None):
    """A corrugated-iron shack, door at +x: door open/closed (State), tyres holding the roof
    down (Counting, from above), the painted sign (Text), a resident's activity (Activity)."""
    cname = _colour(rng, colour, ("blue", "green", "red", "grey", "yellow"))
    col = COLOURS[cname]
    a = Assembly(body_id, "target", position, yaw)
    L, W, H0, H1 = 3.2, 2.8, 2.1, 2.5    # the roof slopes from the back (H1) to the front (H0)
    wall_tex = T.corrugated(col, (64, 64), 8, rust=0.6, rng=rng)
    a.add("walls", [M.quad((L / 2, 0, H0 / 2), (1, 0, 0), (0, 0, 1), W, H0, uv_tile=1.0),
                    M.quad((-L / 2, 0, H1 / 2), (-1, 0, 0), (0, 0, 1), W, H1, uv_tile=1.0),
                    M.make_mesh([(-L / 2, W / 2, 0), (L / 2, W / 2, 0), (L / 2, W / 2, H0), (-L / 2, W / 2, H1)],
                                [[0, 1, 2], [0, 2, 3]][::1], [(0, 0), (L, 0), (L, H0), (0, H1)]),
                    M.make_mesh([(L / 2, -W / 2, 0), (-L / 2, -W / 2, 0), (-L / 2, -W / 2, H1), (L / 2, -W / 2, H0)],
                                [[0, 1, 2], [0, 2, 3]], [(0, 0), (L, 0), (L, H1), (0, H0)])], (1, 1, 1), wall_tex)
    slope = math.atan2(H1 - H0, L)
    roof = M.box((L + 0.5, W + 0.4, 0.05), (0, 0, 0), uv_tile=1.0)
    roof = M.transformed(roof, M.rotation(ry=slope, offset=(0, 0, (H0 + H1) / 2 + 0.03)))
    a.add("roof", roof, (1, 1, 1), T.corrugated((0.55, 0.55, 0.57), (64, 64), 8, rust=1.0, rng=rng))
    opened = bool(rng.random() < 0.5)
    leaf = M.box((0.04, 0.8, 1.8), (L / 2 + 0.03, 0.4, 0.9))
    # the "door" link fills the doorway: the dark inside when open, the closed leaf otherwise
    if opened:
        a.add("door", M.quad((L / 2 + 0.012, 0.4, 0.9), (1, 0, 0), (0, 0, 1), 0.8, 1.8), (0.04, 0.04, 0.04))
        a.add("door_leaf", M.turned(leaf, rz=math.radians(-95), about=(L / 2 + 0.03, 0.0, 0)), (0.45, 0.3, 0.18))
    else:
        a.add("door", leaf, (0.45, 0.3, 0.18))
    sign_text = pick(rng, SHOP_SIGNS)
    cap = a.add_text("sign", "shop_sign", sign_text, (L / 2 + 0.02, -0.7, 1.75), (1, 0, 0), 1.0, 0.35)
    n = int(rng.integers(1, 6))
    spots = [(x, y) for x in (-0.9, 0.1, 1.0) for y in (-0.7, 0.7)]
    order = sorted(rng.permutation(len(spots))[:n].tolist())
    tyres = []
    for i in order:
        x, y = spots[i]
        z = H0 + (H1 - H0) * (L / 2 - x) / L + 0.17
        tyres.append(M.cylinder(0.3, 0.2, (x, y, z), sections=12))
    a.add("tyres", tyres, (0.06, 0.06, 0.06))
    activity = pick(rng, ("sitting", "waving", "crouching", "standing"))
    # beside the doorway, facing out: clear of the sign, and a view of the person's front has room
    fb, fa = figure(rng, body_id + "_resident", a.to_world((L / 2 + 1.1, 1.9, 0)), yaw, activity,
                    seat_height=0.0)
    ev = [
        a.evidence("door", "State Recognition", "door_state", "open" if opened else "closed", "door", (1, 0, 0),
                   feature=0.8, axis=(0, 1, 0), max_angle=70, object="shack", part="door"),
        a.evidence("tyres", "Object Counting", "tyre_count", str(n), "tyres", (0, 0, 1), feature=0.4,
                   max_angle=45, object="shack", items="tyres", where="on the roof"),
        a.evidence("sign", "Text Recognition", "sign_text", sign_text, "sign", (1, 0, 0), feature=cap, axis=(0, 0, 1),
                   max_angle=60, min_unoccluded=0.9, object="shack", part="painted sign"),
        activity_evidence(fa, "resident", activity, "shack", "the person in front of the shack"),
    ]
    return [a.body(), fb], _target(a, target_id, "shack", ev, cname)


def cabin(rng, target_id, body_id, position, yaw, colour=None, setting=None):
    """A log cabin with a gable roof, door at +x: the number board by the door (Text), skis
    leaning on the front wall (Counting), a defect on one wall (Defect), a person (Activity)."""
    a = Assembly(body_id, "target", position, yaw)
    L, W, H = 4.0, 5.0, 2.6
    a.add("walls", M.box((L, W, H), (0, 0, H / 2), uv_tile=1.5), (1, 1, 1), T.material("wood", 3))
    roof_c = pick(rng, ("red", "green", "grey", "brown"))
    a.add("roof", [M.prism([(-W / 2 - 0.4, 0), (W / 2 + 0.4, 0), (0, 1.6)], L + 0.6, (0, 0, H), axis="x")], COLOURS[roof_c])
    ang = math.atan2(1.6, W / 2 + 0.4)
    slabs = [M.transformed(M.box((L + 0.62, math.hypot(W / 2 + 0.4, 1.6), 0.08)),
                           M.rotation(rx=-s * ang, offset=(0, s * (W / 2 + 0.4) / 2, H + 0.85)))
             for s in (-1, 1)]
    a.add("snow_roof", slabs, (0.95, 0.96, 0.98))
    a.add("door", M.box((0.05, 0.9, 1.9), (L / 2 + 0.02, 0.8, 0.95)), (0.35, 0.22, 0.12))
    a.add("windows", [M.quad((L / 2 + 0.01, -1.2, 1.5), (1, 0, 0), (0, 0, 1), 0.9, 0.8),
                      M.quad((0, W / 2 + 0.01, 1.5), (0, 1, 0), (0, 0, 1), 1.0, 0.8),
                      M.quad((0, -W / 2 - 0.01, 1.5), (0, -1, 0), (0, 0, 1), 1.0, 0.8)], GLASS)
    number = str(int(rng.integers(2, 60)))
    cap = a.add_text("number", "house_number", number, (L / 2 + 0.012, 1.6, 2.05), (1, 0, 0), 0.45, 0.3)
    n = int(rng.integers(1, 5))
    skis = []
    for i in range(n):
        y = -0.3 - 0.25 * i
        skis.append(M.transformed(M.box((0.03, 0.09, 1.7), (0, 0, 0.85)), M.rotation(ry=-0.25, offset=(L / 2 + 0.3, y, 0))))
    a.add("skis", skis, COLOURS[pick(rng, ("red", "blue", "yellow", "black"))])
    face = pick(rng, ("left side", "right side", "back"))
    kind = pick(rng, ("crack", "rot"))
    if face == "back":
        q, tex, detail, nrm = *defect_quad(rng, kind, WOOD, (-L / 2 - 0.01, 0.5, 1.2), (-1, 0, 0), (0, 0, 1), 0.8, 0.7), (-1, 0, 0)
    else:
        s = 1 if face == "left side" else -1
        q, tex, detail, nrm = *defect_quad(rng, kind, WOOD, (-1.2, s * (W / 2 + 0.012), 1.0), (0, s, 0), (0, 0, 1), 0.8, 0.7), (0, s, 0)
    a.add("defect", q, (1, 1, 1), tex)
    activity = pick(rng, ("waving", "crouching", "standing", "lying down"))
    fb, fa = figure(rng, body_id + "_person", a.to_world((L / 2 + 1.6, 1.8, 0)), yaw + math.pi + 0.4, activity)
    ev = [
        a.evidence("number", "Text Recognition", "house_number", number, "number", (1, 0, 0), feature=cap, axis=(0, 0, 1),
                   max_angle=60, min_unoccluded=0.9, object="cabin", part="number board by the door"),
        a.evidence("skis", "Object Counting", "ski_count", str(n), "skis", (1, 0, 0), feature=0.09, axis=(0, 1, 0),
                   min_unoccluded=0.6,   # their tops lean under the roof's overhang
                   max_angle=55, object="cabin", items="skis", where="leaning on the front wall"),
        a.evidence("defect", "Defect Detection", "defect_type", kind, "defect", nrm, feature=detail, max_angle=60,
                   object="cabin", part="log wall", face=face),
        activity_evidence(fa, "person", activity, "cabin", "the person in front of the cabin"),
    ]
    return [a.body(), fb], _target(a, target_id, "cabin", ev, "brown")


TARGET_LIBRARY: dict[str, Callable] = {
    "bicycle": bicycle, "basketball": basketball, "car": car, "truck": truck, "road_sign": road_sign,
    "excavator": excavator, "wooden_pier": wooden_pier, "shipping_container": shipping_container,
    "bench": bench, "tent": tent, "shack": shack, "cabin": cabin,
}


def default_body_id(target_id: str) -> str:
    """The body id for a target id: ``urban_block-003/t1`` -> ``target_01``."""
    tail = target_id.rsplit("/", 1)[-1]
    digits = "".join(ch for ch in tail if ch.isdigit())
    return f"target_{int(digits):02d}" if digits else "target_" + "".join(ch if ch.isalnum() else "_" for ch in tail)


def build_target(category: str, rng: np.random.Generator, target_id: str, position, yaw: float,
                 colour: str | None = None, body_id: str | None = None,
                 setting: str | None = None) -> tuple[list[Body], Target]:
    """Build one target of ``category`` at ``position`` (on the ground) facing ``yaw``.

    ``colour`` fixes its dominant colour (a name in ``COLOURS``), ``body_id`` its body's id
    (default from ``target_id``), ``setting`` (an environment name) what may stand next to it.
    Returns the target's body (id ``Target.body_id``) first, then auxiliary bodies."""
    if category not in TARGET_LIBRARY:
        raise KeyError(f"unknown target category {category!r}; known: {', '.join(sorted(TARGET_LIBRARY))}")
    if colour is not None and colour not in COLOURS:
        raise KeyError(f"unknown colour {colour!r}; known: {', '.join(COLOURS)}")
    bid = body_id or default_body_id(target_id)
    pos = tuple(float(v) for v in position)
    return TARGET_LIBRARY[category](rng, target_id, bid, pos, float(yaw), colour, setting)
