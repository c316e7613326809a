"""The scene model: ground, static geometry, lighting and targets with evidence parts.

A scene is plain data (trimesh meshes plus numbers); ``pipeline.world.simulator.World`` turns it
into a pybullet client for rendering and a python-fcl broadphase manager for collision. The same
meshes feed both, so what the camera sees is what the UAV can hit.
"""
from __future__ import annotations

import hashlib
from dataclasses import dataclass, field

import typing

import numpy as np

if typing.TYPE_CHECKING:  # trimesh is imported where meshes are made, not to read scene data
    import trimesh

# The seven question categories of the paper, in its order.
CATEGORIES = (
    "Object Counting",
    "State Recognition",
    "Defect Detection",
    "Spatial Reasoning",
    "Attribute Recognition",
    "Activity Recognition",
    "Text Recognition",
)

# The paper's rule for short answers (a spec may ask for shorter: ``qa.max_answer_chars``).
MAX_ANSWER_CHARS = 32

# The nine environments, mirroring the paper's UAV-ON variety.
ENVIRONMENTS = (
    "urban_block",
    "industrial_zone",
    "construction_site",
    "residential",
    "lakeside_pier",
    "campsite",
    "beach",
    "snow_field",
    "informal_settlement",
)


@dataclass
class Part:
    """One rigid link of a body. Evidence parts (a plate, a sign face, a cargo bed) are their own
    Part so that the segmentation mask can count their pixels.

    ``mesh`` is in the body frame. ``texture`` (H, W, 3 uint8) needs UVs in ``mesh.visual.uv``.
    """

    name: str
    mesh: trimesh.Trimesh
    color: tuple[float, float, float, float] = (0.7, 0.7, 0.7, 1.0)
    texture: np.ndarray | None = None


@dataclass
class Body:
    """A static body: one or more parts placed at ``position`` with a yaw about +z."""

    id: str                      # unique in the scene, e.g. "building_003", "target_00"
    kind: str                    # building, wall, fence, tree, pole, vehicle, ground, target, ...
    parts: list[Part]
    position: tuple[float, float, float] = (0.0, 0.0, 0.0)
    yaw: float = 0.0
    collides: bool = True        # the ground is a plane for rendering and collides; decals may not
    scale: float = 1.0

    def transform(self) -> np.ndarray:
        """4x4 body-to-world transform."""
        c, s = np.cos(self.yaw), np.sin(self.yaw)
        t = np.eye(4)
        t[:3, :3] = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]) * self.scale
        t[:3, 3] = self.position
        return t

    def world_mesh(self, part: Part | None = None) -> trimesh.Trimesh:
        """The body (or one part) in world coordinates."""
        import trimesh
        parts = [part] if part is not None else self.parts
        m = trimesh.util.concatenate([p.mesh for p in parts]) if len(parts) > 1 else parts[0].mesh.copy()
        m.apply_transform(self.transform())
        return m


@dataclass
class EvidencePart:
    """A piece of visual evidence that answers one question category.

    ``link`` names a Part of the body ``body_id`` (the target's own body unless it is a
    neighbour, for spatial questions). ``centre`` and ``normal`` are in the world frame; the
    normal points out of the readable face (for counting items in a bed it points up).
    ``feature_m`` is the size of the feature that answers it (a glyph's cap height, the gap
    between counted items, a crack's width, the person's height); a view makes the part legible
    by the pixel rule of ``pipeline.world.evidence`` (that feature's size in the view's pixels, the
    part unoccluded and inside the frame with its ``frame_links``, at most ``max_angle_deg`` off its
    normal). A part without a feature size (a user scene may give only ``min_pixels``) needs
    ``min_pixels`` visible pixels instead.
    """

    name: str
    category: str                # one of CATEGORIES
    attribute: str               # what is asked: "plate_text", "crate_count", "door_state", ...
    answer: str                  # ground-truth short answer (<= 32 characters)
    body_id: str
    link: str
    centre: tuple[float, float, float]
    normal: tuple[float, float, float]
    min_pixels: int = 150        # the pixel need of a part without a feature size
    max_angle_deg: float = 60.0
    min_unoccluded: float = 0.8  # share of the part's pixels that must not be hidden
    facts: dict = field(default_factory=dict)   # phrasing aids for QA templates ("object": "car")
    feature_m: float = 0.0       # size of the answering feature (m); 0: count pixels instead
    frame_links: tuple[str, ...] = ()   # other links of its body that must be in frame with it
    with_target: bool = False    # the target must be in frame with it too (spatial: both objects)
    feature_axis: tuple[float, float, float] | None = None   # the feature's direction (world); None: it
                                 # lies on the face, foreshortened by the angle off the normal
    solid: bool = False          # the feature is the whole object (a person, a bin): its size in a
                                 # view is its projected extent, from any side


@dataclass
class Target:
    """An object a question is about. ``size`` is its axis-aligned extent (m) in its own frame."""

    id: str
    category: str                # bicycle, basketball, car, truck, road_sign, excavator, ...
    body_id: str
    centre: tuple[float, float, float]
    size: tuple[float, float, float]
    evidence: list[EvidencePart]
    colour: str = ""             # its dominant colour name (distractors share it)

    @property
    def radius(self) -> float:
        """Half the diagonal of the extent: a sphere that holds the target."""
        return 0.5 * float(np.linalg.norm(self.size))


@dataclass
class Lighting:
    sun_direction: tuple[float, float, float] = (0.4, 0.3, 0.85)   # towards the sun
    shadows: bool = True
    ambient: float = 0.6
    diffuse: float = 0.35
    specular: float = 0.05
    sky_color: tuple[float, float, float] = (0.62, 0.75, 0.9)
    sun_color: tuple[float, float, float] = (1.0, 1.0, 1.0)    # pybullet's lightColor
    fog_visibility_m: float = 0.0   # haze or fog (Koschmieder; pipeline.world.sensor.fog); 0: clear air


@dataclass
class Scene:
    id: str                      # e.g. "urban_block-003"
    environment: str
    seed: int
    bodies: list[Body]
    targets: list[Target]
    lighting: Lighting = field(default_factory=Lighting)
    extent: float = 60.0         # half-size of the square ground (m)

    def body(self, body_id: str) -> Body:
        for b in self.bodies:
            if b.id == body_id:
                return b
        raise KeyError(body_id)

    def target(self, target_id: str) -> Target:
        for t in self.targets:
            if t.id == target_id:
                return t
        raise KeyError(target_id)

    def target_state(self, target_id: str) -> np.ndarray:
        """The target's pose as a state ``[x, y, z, sin yaw, cos yaw, 0]``: its centre and its
        body's yaw (the frame of ``DataConfig.state_frame: target``)."""
        t = self.target(target_id)
        yaw = float(self.body(t.body_id).yaw)
        return np.array([*map(float, t.centre), np.sin(yaw), np.cos(yaw), 0.0])

    def mesh_hash(self) -> str:
        """sha256 over every part's vertices, faces, colour and texture, in order."""
        h = hashlib.sha256()
        for b in self.bodies:
            h.update(repr((b.id, b.kind, tuple(np.round(b.position, 9)), round(b.yaw, 9), b.scale)).encode())
            for p in b.parts:
                h.update(p.name.encode())
                h.update(np.ascontiguousarray(p.mesh.vertices, dtype=np.float64).tobytes())
                h.update(np.ascontiguousarray(p.mesh.faces, dtype=np.int64).tobytes())
                h.update(repr(tuple(round(c, 6) for c in p.color)).encode())
                if p.texture is not None:
                    h.update(np.ascontiguousarray(p.texture).tobytes())
        return h.hexdigest()
