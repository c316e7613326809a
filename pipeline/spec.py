"""The dataset spec: one YAML file, typed dataclasses, validated before anything is written.

Every field has a default; a spec file only states what it changes, and may begin from another
spec (``extends: base.yaml``, :func:`read_layered_yaml`). Unknown fields, wrong types and
out-of-range values are reported with the file and the dotted field name.

Example (``manifests/smoke.yaml``)::

    name: smoke
    seed: 7
    environments:
      - {name: urban_block, scenes: 1, targets_per_scene: 1}
    starts: {per_target: 1}
"""
from __future__ import annotations

import dataclasses
import hashlib
import json
import os
import types
import typing
from dataclasses import dataclass, field
from pathlib import Path

import yaml

from annotators.config import AnnotatorsConfig
from .variants import VARIANT_NAMES
from .wind import WindSpec
from .world.sensor import SensorSpec
from .world.weather import WeatherSpec
from .world.scene import CATEGORIES, ENVIRONMENTS, MAX_ANSWER_CHARS

ALTITUDE_PROFILES = ("linear", "held")      # TrajectorySpec.altitude


class SpecError(ValueError):
    """An invalid spec: the message names the file and the field."""


@dataclass(frozen=True)
class EnvironmentSpec:
    name: str                       # one of the nine environments, or any name with scene_file
    scenes: int = 1                 # how many scenes of this environment
    targets_per_scene: int = 1      # targets placed in each scene
    scene_file: str = ""            # a user scene YAML (relative to the spec) instead of a generator


@dataclass(frozen=True)
class StartSpec:
    """Phase 1: where episodes begin. The paper hands over from a macroscopic search agent: the
    target has just entered the view, from a distance."""
    per_target: int = 2                                   # start locations per target
    distance_m: tuple[float, float] = (8.0, 16.0)         # horizontal distance to the target
    altitude_m: tuple[float, float] = (4.0, 9.0)          # height above ground
    yaw_offsets_deg: tuple[float, ...] = (0.0, 15.0, -15.0, 30.0, -30.0)  # from the line of sight
    min_clearance_m: float = 1.0                          # free space around a start, beyond the UAV radius
    attempts: int = 64                                    # candidate positions tried per start
    line_of_sight: bool = False                           # a start must see the target along a straight line


@dataclass(frozen=True)
class CameraSpec:
    width: int = 224
    height: int = 224
    fov_deg: float = 70.0           # vertical field of view
    renderer: str = "tiny"          # "tiny" (pybullet TinyRenderer, CPU, deterministic) or "egl" (GPU)
    sensor: SensorSpec = field(default_factory=SensorSpec, metadata={"omit_default": True})  # the camera model: exposure, noise, blur, flare, ... (all off)

    def camera(self):
        """The pinhole camera every render and every pixel rule of the run uses."""
        from .geometry import Camera
        return Camera(width=self.width, height=self.height, fov_deg=self.fov_deg)


@dataclass(frozen=True)
class VisibilitySpec:
    """Phase 2: which initial views are kept (the annotator classifies; invisible ones drop)."""
    keep: tuple[str, ...] = ("fully", "partially")


@dataclass(frozen=True)
class HemisphereSpec:
    """Phase 3 candidates: an upper hemisphere centred on the target, camera aimed at its centre."""
    radius_scale: float = 1.6       # radius = max(min_radius_m, radius_scale * target radius)
    min_radius_m: float = 2.5
    azimuth_step_deg: float = 30.0
    elevations_deg: tuple[float, ...] = (20.0, 40.0, 60.0)

    def radius(self, target_radius: float) -> float:
        """The hemisphere's radius for a target of ``target_radius`` (the scene keeps this zone,
        plus a margin, clear of occluders)."""
        return max(self.min_radius_m, self.radius_scale * target_radius)


@dataclass(frozen=True)
class EvidenceRingSpec:
    """Phase 3 candidates close to each evidence part: around its normal, at the distance where
    its answering feature is ``margin`` times the pixel rule's legibility minimum (never nearer
    than the UAV can fly, never beyond the hemisphere), the camera aimed at the part; backed off
    toward ``backoff_margin`` where that spot is blocked."""
    azimuths_deg: tuple[float, ...] = (-25.0, 0.0, 25.0)   # about the vertical, from the part's normal
    elevations_deg: tuple[float, ...] = (15.0,)            # above the normal (parts facing up: tilt from vertical)
    margin: float = 1.6             # a licence plate's glyphs then span ~13 px, as near as the UAV may fly
    # where that spot is too close to the scene to hover at (a shop sign under a roof's edge), the
    # camera backs off along the same line while the feature still spans this many minimums
    backoff_margin: float = 1.1
    backoff_steps: int = 4

    @property
    def enabled(self) -> bool:
        return bool(self.azimuths_deg and self.elevations_deg)


@dataclass(frozen=True)
class EndpointSpec:
    """Phase 3 review. The automated reviewer ("auto") accepts a candidate whose target centre
    is in frame, whose target is unoccluded, which exposes at least one legible evidence part, and
    (a hemisphere view) which has the whole target in frame; human decisions from ``fgeqa review
    endpoints`` override it."""
    min_unoccluded: float = 0.95    # share of the target's pixels not hidden by occluders
    min_completeness: float = 0.98  # share of the target's surface inside the frame (hemisphere views)
    min_legible_parts: int = 1
    max_per_target: int = 2         # endpoints flown to per target, chosen to cover distinct evidence
    clearance_m: float = 0.3        # free space an endpoint keeps from all geometry beyond the UAV's radius


@dataclass(frozen=True)
class UAVSpec:
    radius_m: float = 0.4           # the UAV as a sphere for collision
    max_speed_mps: float = 4.0
    max_yaw_rate_dps: float = 60.0
    gimbal_range_deg: tuple[float, float] = (-90.0, 20.0)
    max_gimbal_rate_dps: float = 45.0
    min_duration_s: float = 3.0     # the shortest flight, so short hops are not jerky
    wind: WindSpec = field(default_factory=WindSpec, metadata={"omit_default": True})  # Dryden turbulence pushing the flown pose (off)


@dataclass(frozen=True)
class PerturbationSpec:
    """Phase 4: a deterministic share of trajectories get a mid-flight disturbance and recover."""
    share: float = 0.30
    position_m: tuple[float, float] = (0.5, 1.5)      # magnitude of the position jolt
    yaw_deg: tuple[float, float] = (10.0, 30.0)       # magnitude of the attitude jolt in yaw
    pitch_deg: tuple[float, float] = (5.0, 15.0)      # and in gimbal pitch
    at: tuple[float, float] = (0.3, 0.6)              # when, as a share of the flight


@dataclass(frozen=True)
class TrajectorySpec:
    """Phase 4: how a flight's height changes on its way round the target. "linear": evenly with
    the way (cylindrical interpolation); "held": the higher of the start's and the endpoint's
    heights is kept through the middle, climbing early and descending late, so the UAV crosses
    what stands outside the target's clear zone above it and comes down inside the zone.

    ``first``: the path variant tried before the others (``pipeline.variants.VARIANT_NAMES``;
    "lift6" rises 6 m above the higher end, crosses and comes straight down onto the endpoint),
    "" for the fixed order, the direct orbit first.

    ``clearance_m``: the free space a flight keeps from all geometry beyond the UAV's radius, so
    that a policy drifting off the recorded path has room; it shrinks linearly to none over the
    last ``clearance_taper_m`` before the endpoint (which need only be free to hover at).

    ``look_ahead_deg``: through the middle of the flight the camera turns from the target toward
    the way the UAV is going, by up to this angle (all of it flying across, none flying at the
    target), so what the UAV flies into can come into view; the target stays within that angle of
    the axis, and the camera is back on it before the arrival (at most half the field of view)."""
    altitude: str = "linear"        # "linear" or "held"
    first: str = ""                 # a path variant tried before the others, e.g. "lift6"
    clearance_m: float = 0.0        # margin kept from all geometry beyond the UAV's radius (m)
    clearance_taper_m: float = 2.0  # over this last stretch before the endpoint it shrinks to none (m)
    look_ahead_deg: float = 0.0     # the camera leads toward the way the UAV goes by up to this (deg)


@dataclass(frozen=True)
class QASpec:
    categories: tuple[str, ...] = CATEGORIES          # categories to generate
    max_per_endpoint: int = 7
    max_answer_chars: int = MAX_ANSWER_CHARS   # at most the paper's 32


@dataclass(frozen=True)
class SplitSpec:
    """Splits are by target, stratified by target category: a test target never appears in
    training, and a category with two or more targets always has one in training."""
    val: float = 0.1                # share of targets held out for validation
    test: float = 0.2               # share of targets held out for test


@dataclass(frozen=True)
class GenericVQASpec:
    json: str = ""                  # LLaVA-Instruct-150K style JSON (relative to the spec); "" = none
    images: str = ""                # its COCO image folder
    max_samples: int = 0            # 0 = all that pass the filters


@dataclass(frozen=True)
class AggregateSpec:
    """On-policy data aggregation (DAgger): expert corrections of the states a policy visited.

    ``states`` are files of ``fgeqa eval --record-states`` (relative to the spec's folder); the
    k-th file is round k. From each recorded flight a state is taken every ``every_s`` seconds,
    one every ``final_every_s`` seconds over its last ``final_s`` seconds (where it stopped, or
    failed to), and the last free pose of a flight that collided; states within ``min_offset_m``
    of the target's recorded flights (or of the endpoint) are left out, as they add little. From
    each, stage 4's planner flies to the episode's endpoint under the same margin and UAV limits;
    where it finds no clear route, the state backs off along the flown path, up to ``backoff_s``
    (with ``retrace``, the correction starts at the state and flies the path back first).
    A correction of a flight's last seconds flies to the endpoint and stops there; the others keep
    the planner's first ``horizon_s`` seconds from their state (0: all the way to the endpoint).
    A round adds at most ``max_frames_share`` of each target's recorded frames: a collided
    flight's last free pose first, then the flights' last seconds, then the other states farthest
    from the recorded flights first."""
    states: tuple[str, ...] = ()    # states files, one a round, in order
    every_s: float = 1.0            # a visited state every this many seconds of a flight
    final_s: float = 0.0            # and over its last this many seconds, corrected to the stop (0: none)
    final_every_s: float = 0.5      # ... one every this many seconds
    horizon_s: float = 4.0          # each correction flown this long from its state (0: to the endpoint)
    min_offset_m: float = 0.5       # nearer than this to a recorded flight or the endpoint: left out
    backoff_s: float = 3.0          # how far back along the flown path a blocked state may go
    retrace: bool = True            # a blocked state's correction flies that way back (False: starts there)
    max_frames_share: float = 0.5   # of a target's recorded frames, at most this many added a round

    def final_steps(self, last: int, fps: float) -> range:
        """The steps of a flight's last ``final_s`` seconds, back from its last free pose ``last``."""
        if self.final_s <= 0:
            return range(0)
        return range(last, max(-1, last - int(round(self.final_s * fps)) - 1), -max(1, int(round(self.final_every_s * fps))))


@dataclass(frozen=True)
class OutputSpec:
    episodes_per_shard: int = 64
    fps: float = 10.0


@dataclass(frozen=True)
class Spec:
    name: str = "dataset"           # the run folder defaults to runs/<name>
    seed: int = 0                   # every unit's seed derives from it and the unit's id
    environments: tuple[EnvironmentSpec, ...] = tuple(EnvironmentSpec(e) for e in ENVIRONMENTS)  # scenes to build
    starts: StartSpec = field(default_factory=StartSpec)              # phase 1
    camera: CameraSpec = field(default_factory=CameraSpec)            # every render
    weather: WeatherSpec = field(default_factory=WeatherSpec, metadata={"omit_default": True})         # lighting and weather per scene (the scene's own)
    visibility: VisibilitySpec = field(default_factory=VisibilitySpec)  # phase 2
    hemisphere: HemisphereSpec = field(default_factory=HemisphereSpec)  # phase 3 candidates
    evidence_ring: EvidenceRingSpec = field(default_factory=EvidenceRingSpec)  # phase 3 close-up candidates
    endpoints: EndpointSpec = field(default_factory=EndpointSpec)     # phase 3 review
    uav: UAVSpec = field(default_factory=UAVSpec)                     # limits for flights and collision
    trajectory: TrajectorySpec = field(default_factory=TrajectorySpec)  # phase 4 path shape
    perturbation: PerturbationSpec = field(default_factory=PerturbationSpec)  # recovery samples
    qa: QASpec = field(default_factory=QASpec)                        # QA generation
    splits: SplitSpec = field(default_factory=SplitSpec)              # by target
    annotators: AnnotatorsConfig = field(default_factory=AnnotatorsConfig)  # who answers each question
    generic_vqa: GenericVQASpec = field(default_factory=GenericVQASpec)  # LLaVA-Instruct mix-in
    output: OutputSpec = field(default_factory=OutputSpec)            # shards
    aggregate: AggregateSpec = field(default_factory=AggregateSpec, metadata={"omit_default": True})  # DAgger rounds
    base_dir: str = field(default="", metadata={"internal": True})  # folder of the spec file

    # -- derived -------------------------------------------------------------------------
    def scene_plans(self) -> list["ScenePlan"]:
        plans = []
        for env in self.environments:
            for k in range(env.scenes):
                sid = f"{env.name}-{k:03d}"
                plans.append(ScenePlan(id=sid, environment=env.name, seed=derive_seed(self.seed, "scene", sid),
                                       n_targets=env.targets_per_scene,
                                       scene_file=str(Path(self.base_dir) / env.scene_file) if env.scene_file else ""))
        return plans

    def to_dict(self) -> dict:
        d = dataclasses.asdict(self)
        d.pop("base_dir")
        _omit_defaults(self, d)
        return d

    def part_hash(self, *paths: str) -> str:
        """Hash of the values of the named fields, dotted paths ("camera", "output.fps"): the
        provenance of a step. ``"*"`` is the whole spec."""
        d = self.to_dict()
        values = {}
        for path in paths:
            v, obj = d, self
            if path != "*":
                for name in path.split("."):
                    if v is _OMITTED:
                        break
                    if not isinstance(v, dict) or not hasattr(obj, name):
                        raise KeyError(f"spec has no field {path!r}")
                    obj = getattr(obj, name)
                    v = v.get(name, _OMITTED)
            if v is not _OMITTED:       # a section left out while off (``_omit_defaults``)
                values[path] = v
        return hashlib.sha256(json.dumps(values, sort_keys=True).encode()).hexdigest()

    def hash(self) -> str:
        return hashlib.sha256(json.dumps(self.to_dict(), sort_keys=True).encode()).hexdigest()


_OMITTED = object()


def _omit_defaults(obj, d: dict) -> None:
    """A section added after datasets were built (``omit_default`` in its field's metadata) is
    left out of ``d`` while it holds its defaults, at any depth, so those datasets' spec hashes
    and every record's key stay what they were."""
    for f in dataclasses.fields(obj):
        value = getattr(obj, f.name)
        if f.metadata.get("omit_default") and value == f.default_factory():
            d.pop(f.name)
        elif dataclasses.is_dataclass(value) and isinstance(d.get(f.name), dict):
            _omit_defaults(value, d[f.name])


@dataclass(frozen=True)
class ScenePlan:
    id: str
    environment: str
    seed: int
    n_targets: int
    scene_file: str = ""


def derive_seed(seed: int, *parts: str | int) -> int:
    """A seed (63 bits) from a base seed and the names of what it is for: the one derivation of
    the project (units, perturbations, splits, evaluation flights, training batches), never from
    a worker count or an order."""
    h = hashlib.sha256(json.dumps([seed, *parts]).encode()).digest()
    return int.from_bytes(h[:8], "little") & 0x7FFF_FFFF_FFFF_FFFF


# -- loading and validation ------------------------------------------------------------------

def _convert(tp, value, where: str):
    """Convert ``value`` (from YAML) to the annotated type ``tp``, or raise SpecError naming ``where``."""
    origin = typing.get_origin(tp)
    if dataclasses.is_dataclass(tp):
        if not isinstance(value, dict):
            raise SpecError(f"{where}: expected a mapping, got {type(value).__name__}")
        return _build(tp, value, where)
    if origin is tuple:
        args = typing.get_args(tp)
        if not isinstance(value, (list, tuple)):
            raise SpecError(f"{where}: expected a list, got {type(value).__name__}")
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_convert(args[0], v, f"{where}[{i}]") for i, v in enumerate(value))
        if len(value) != len(args):
            raise SpecError(f"{where}: expected {len(args)} values, got {len(value)}")
        return tuple(_convert(a, v, f"{where}[{i}]") for i, (a, v) in enumerate(zip(args, value)))
    if origin in (typing.Union, types.UnionType):
        errors = []
        for a in typing.get_args(tp):
            try:
                return _convert(a, value, where)
            except SpecError as e:
                errors.append(str(e))
        raise SpecError(errors[0])
    if tp is bool:
        if not isinstance(value, bool):
            raise SpecError(f"{where}: expected true or false, got {value!r}")
        return value
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise SpecError(f"{where}: expected an integer, got {value!r}")
        return value
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise SpecError(f"{where}: expected a number, got {value!r}")
        return float(value)
    if tp is str:
        if not isinstance(value, str):
            raise SpecError(f"{where}: expected a string, got {value!r}")
        return value
    if tp is type(None):
        if value is not None:
            raise SpecError(f"{where}: expected null")
        return None
    raise SpecError(f"{where}: unsupported field type {tp}")


def _build(cls, data: dict, where: str):
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls) if not f.metadata.get("internal")}
    for key in data:
        if key not in fields:
            raise SpecError(f"{where + '.' if where else ''}{key}: unknown field (known: {', '.join(fields)})")
    kwargs = {}
    for name in fields:
        if name in data:
            kwargs[name] = _convert(hints[name], data[name], f"{where + '.' if where else ''}{name}")
    try:
        return cls(**kwargs)
    except ValueError as e:  # a config's own __post_init__ check: "field: what is wrong"
        raise SpecError(f"{where + '.' if where else ''}{e}") from None


def _check(spec: Spec) -> None:
    def need(ok: bool, fieldname: str, msg: str):
        if not ok:
            raise SpecError(f"{fieldname}: {msg}")

    need(len(spec.environments) > 0, "environments", "at least one environment is needed")
    seen = set()
    for i, e in enumerate(spec.environments):
        f = f"environments[{i}]"
        if e.scene_file:
            path = Path(spec.base_dir) / e.scene_file
            need(path.is_file(), f"{f}.scene_file", f"no such file '{e.scene_file}'")
        else:
            need(e.name in ENVIRONMENTS, f"{f}.name", f"unknown environment {e.name!r} (known: {', '.join(ENVIRONMENTS)})")
        need(e.name not in seen, f"{f}.name", f"environment {e.name!r} listed twice")
        seen.add(e.name)
        need(1 <= e.scenes <= 100_000, f"{f}.scenes", "must be between 1 and 100000")
        need(1 <= e.targets_per_scene <= 16, f"{f}.targets_per_scene", "must be between 1 and 16")
    s = spec.starts
    need(s.per_target >= 1, "starts.per_target", "must be at least 1")
    need(0 < s.distance_m[0] <= s.distance_m[1], "starts.distance_m", "must be 0 < min <= max")
    need(0 < s.altitude_m[0] <= s.altitude_m[1], "starts.altitude_m", "must be 0 < min <= max")
    need(len(s.yaw_offsets_deg) >= 1 and all(abs(y) <= 90 for y in s.yaw_offsets_deg), "starts.yaw_offsets_deg",
         "must list 1 or more offsets within +-90 degrees")
    c = spec.camera
    need(16 <= c.width <= 4096 and 16 <= c.height <= 4096, "camera.width", "image size must be 16..4096")
    need(10 <= c.fov_deg <= 150, "camera.fov_deg", "must be between 10 and 150")
    need(c.renderer in ("tiny", "egl"), "camera.renderer", "must be 'tiny' or 'egl'")
    for i, k in enumerate(spec.visibility.keep):
        need(k in ("fully", "partially"), f"visibility.keep[{i}]", "must be 'fully' or 'partially'")
    h = spec.hemisphere
    need(h.radius_scale > 0 and h.min_radius_m > 0, "hemisphere.radius_scale", "radii must be positive")
    need(1 <= h.azimuth_step_deg <= 180, "hemisphere.azimuth_step_deg", "must be between 1 and 180")
    need(len(h.elevations_deg) > 0 and all(0 < e < 90 for e in h.elevations_deg), "hemisphere.elevations_deg",
         "must list elevations strictly between 0 and 90 degrees (the upper hemisphere)")
    er = spec.evidence_ring
    need(all(-90 < a < 90 for a in er.azimuths_deg), "evidence_ring.azimuths_deg", "must be within +-90 degrees")
    need(all(0 <= e < 90 for e in er.elevations_deg), "evidence_ring.elevations_deg", "must be in [0, 90) degrees")
    need(er.margin >= 1.0, "evidence_ring.margin", "must be at least 1 (the legibility minimum itself)")
    ep = spec.endpoints
    for name in ("min_unoccluded", "min_completeness"):
        need(0 <= getattr(ep, name) <= 1, f"endpoints.{name}", "must be between 0 and 1")
    need(ep.max_per_target >= 1, "endpoints.max_per_target", "must be at least 1")
    u = spec.uav
    need(0 < u.radius_m < 5, "uav.radius_m", "must be between 0 and 5")
    need(0 <= spec.endpoints.clearance_m <= 5, "endpoints.clearance_m", "must be between 0 and 5")
    need(u.max_speed_mps > 0 and u.max_yaw_rate_dps > 0 and u.max_gimbal_rate_dps > 0, "uav.max_speed_mps",
         "speeds and rates must be positive")
    need(-90 <= u.gimbal_range_deg[0] < u.gimbal_range_deg[1] <= 90, "uav.gimbal_range_deg", "must be -90 <= min < max <= 90")
    need(spec.trajectory.altitude in ALTITUDE_PROFILES, "trajectory.altitude",
         f"must be one of {', '.join(ALTITUDE_PROFILES)}")
    need(spec.trajectory.first in ("",) + VARIANT_NAMES, "trajectory.first",
         f"must be one of {', '.join(VARIANT_NAMES)}, or empty")
    need(0 <= spec.trajectory.clearance_m <= 5, "trajectory.clearance_m", "must be between 0 and 5")
    need(spec.trajectory.clearance_taper_m > 0, "trajectory.clearance_taper_m", "must be positive")
    need(0 <= spec.trajectory.look_ahead_deg <= spec.camera.fov_deg / 2, "trajectory.look_ahead_deg",
         "must be between 0 and half the camera's field of view (camera.fov_deg / 2)")
    p = spec.perturbation
    need(0 <= p.share <= 1, "perturbation.share", "must be between 0 and 1")
    need(0 < p.at[0] < p.at[1] < 1, "perturbation.at", "must be 0 < start < end < 1")
    for i, cat in enumerate(spec.qa.categories):
        need(cat in CATEGORIES, f"qa.categories[{i}]", f"unknown category {cat!r} (known: {', '.join(CATEGORIES)})")
    need(1 <= spec.qa.max_answer_chars <= MAX_ANSWER_CHARS, "qa.max_answer_chars",
         f"must be between 1 and {MAX_ANSWER_CHARS} (the paper's rule)")
    sp = spec.splits
    for name in ("val", "test"):
        need(0 <= getattr(sp, name) < 1, f"splits.{name}", "must be at least 0 and below 1 (a share of the targets)")
    need(sp.val + sp.test < 1, "splits", "val + test must be below 1 (the rest is the train share)")
    g = spec.generic_vqa
    if g.json:
        need((Path(spec.base_dir) / g.json).is_file(), "generic_vqa.json", f"no such file '{g.json}'")
        need(bool(g.images) and (Path(spec.base_dir) / g.images).is_dir(), "generic_vqa.images",
             f"no such folder '{g.images}'")
    a = spec.aggregate
    for i, f in enumerate(a.states):
        need((Path(spec.base_dir) / f).is_file(), f"aggregate.states[{i}]",
             f"no such file '{f}' (write one with fgeqa eval --record-states)")
    need(a.every_s > 0, "aggregate.every_s", "must be positive")
    need(a.final_s >= 0, "aggregate.final_s", "must not be negative (0: no final states)")
    need(a.final_every_s > 0, "aggregate.final_every_s", "must be positive")
    need(a.horizon_s >= 0, "aggregate.horizon_s", "must not be negative (0: to the endpoint)")
    need(a.min_offset_m >= 0, "aggregate.min_offset_m", "must not be negative")
    need(a.backoff_s >= 0, "aggregate.backoff_s", "must not be negative")
    need(0 < a.max_frames_share <= 0.5, "aggregate.max_frames_share",
         "must be above 0 and at most 0.5 (a round adds at most half of the recorded frames)")
    need(spec.output.episodes_per_shard >= 1, "output.episodes_per_shard", "must be at least 1")
    need(spec.output.fps > 0, "output.fps", "must be positive")


def typed_from_dict(cls, data: dict, base_dir: str, source: str, check, error=SpecError):
    """A typed file (a spec, a flights file) from its YAML mapping: built, given the folder its
    relative paths start from, checked; a mistake is raised as ``error`` naming ``source``."""
    try:
        obj = dataclasses.replace(_build(cls, data or {}, ""), base_dir=str(base_dir))
        check(obj)
    except SpecError as e:
        raise error(f"{source}: {e}") from None
    return obj


def spec_from_dict(data: dict, base_dir: str = ".", source: str = "<spec>") -> Spec:
    return typed_from_dict(Spec, data, base_dir, source, _check)


def spec_from_manifest(manifest: dict) -> Spec:
    """The spec a run was built from (scene files resolved against the spec's folder)."""
    return spec_from_dict(manifest["spec"], base_dir=manifest.get("spec_dir", "."), source="manifest.json: spec")


def read_yaml_mapping(p: Path, error: type[Exception], what: str) -> dict:
    """A YAML file of fields (a spec, a flights file): ``error`` names the file otherwise."""
    if not p.is_file():
        raise error(f"{p}: no such {what} file")
    try:
        data = yaml.safe_load(p.read_text())
    except yaml.YAMLError as e:
        raise error(f"{p}: not valid YAML ({e})") from None
    if data is not None and not isinstance(data, dict):
        raise error(f"{p}: the {what} must be a mapping of fields")
    return data or {}


EXTENDS = "extends"


def read_layered_yaml(p: Path, error: type[Exception], what: str, _seen: tuple = (), rebase=None) -> dict:
    """A YAML file of fields that may begin from another: ``extends: base.yaml`` (a path relative
    to this file's folder) takes that file's fields, and this file's replace them, mappings merged
    key by key, lists and values whole. A variant then states only what it changes. ``rebase(data,
    src, dst)`` makes a base's relative file fields relative to the variant's folder, where they
    are resolved."""
    data = read_yaml_mapping(p, error, what)
    if EXTENDS not in data:
        return data
    base = data.pop(EXTENDS)
    if not isinstance(base, str) or not base:
        raise error(f"{p}: {EXTENDS}: must be the path of another {what} file")
    here = p.resolve()
    bp = (here.parent / base).resolve()
    if bp in _seen + (here,):
        raise error(f"{p}: {EXTENDS}: {base} extends {p.name} again (a cycle)")
    base_data = read_layered_yaml(bp, error, what, _seen + (here,), rebase)
    if rebase is not None and bp.parent != here.parent:
        base_data = rebase(base_data, bp.parent, here.parent)
    return merge_fields(base_data, data)


def _rebase_spec_paths(data: dict, src: Path, dst: Path) -> dict:
    """A base spec's relative file fields (``generic_vqa``'s, scene files, states files), from
    its folder ``src`` to ``dst``."""
    def move(v):
        if not isinstance(v, str) or not v or Path(v).is_absolute():
            return v
        return os.path.relpath(src / v, dst)
    out = dict(data)
    g = out.get("generic_vqa")
    if isinstance(g, dict):
        out["generic_vqa"] = {k: move(v) if k in ("json", "images") else v for k, v in g.items()}
    envs = out.get("environments")
    if isinstance(envs, list):
        out["environments"] = [dict(e, scene_file=move(e["scene_file"])) if isinstance(e, dict) and "scene_file" in e
                               else e for e in envs]
    a = out.get("aggregate")
    if isinstance(a, dict) and isinstance(a.get("states"), list):
        out["aggregate"] = dict(a, states=[move(v) for v in a["states"]])
    return out


def merge_fields(base: dict, over: dict) -> dict:
    out = dict(base)
    for k, v in over.items():
        out[k] = merge_fields(out[k], v) if isinstance(v, dict) and isinstance(out.get(k), dict) else v
    return out


def load_spec(path: str | Path) -> Spec:
    p = Path(path)
    return spec_from_dict(read_layered_yaml(p, SpecError, "spec", rebase=_rebase_spec_paths),
                          base_dir=str(p.parent.resolve()), source=str(p))


def schema_markdown() -> str:
    """The spec's fields, types, defaults and comments as Markdown (manifests/README.md)."""
    import inspect
    import re
    from annotators.config import AnnotatorConfig, JudgePanelConfig

    def section(cls, title: str) -> list[str]:
        doc = inspect.getdoc(cls) or ""
        out = [f"### `{title}`", ""]
        if doc and not doc.startswith(cls.__name__ + "("):
            out += [doc, ""]
        out += ["| field | type | default | meaning |", "| --- | --- | --- | --- |"]
        comments = {}
        for line in inspect.getsource(cls).splitlines():
            m = re.match(r"\s+(\w+):\s*[^=#]+(?:=[^#]*)?#\s*(.*)$", line)
            if m:
                comments[m.group(1)] = m.group(2).strip()
        hints = typing.get_type_hints(cls)
        for f in dataclasses.fields(cls):
            if f.metadata.get("internal"):
                continue
            if f.default is not dataclasses.MISSING:
                default = f.default
            elif f.default_factory is not dataclasses.MISSING:
                default = f.default_factory()
            else:
                default = ""
            if dataclasses.is_dataclass(default):
                shown = "see below"
            elif isinstance(default, tuple) and default and dataclasses.is_dataclass(default[0]):
                shown = "see below"
            else:
                shown = f"`{json.dumps(default)}`"
            tp = getattr(hints[f.name], "__name__", str(hints[f.name]).replace("typing.", ""))
            out.append(f"| `{f.name}` | {tp} | {shown} | {comments.get(f.name, '')} |")
        return out + [""]

    lines = ["# Dataset specs", "",
             "A spec is a YAML file; every field has a default and a file states only what it changes. "
             "`fgeqa run` checks it before writing anything and names the file and field of any mistake.",
             "Shipped: `default.yaml` (the embedded default, `make dataset`), `smoke.yaml` (all five "
             "stages in well under a minute), `paper_scale.yaml` (about 40K trajectories with the paper's "
             "flight lengths, its starts farther out than the default's; a cluster job: `fgeqa plan` it first), `plan_check.yaml` (the small spec the plan is checked against) and `paper_check.yaml` "
             "(paper_scale's starts on nine scenes, run for real to check its flight lengths); `learn.yaml` "
             "(the learning curve's: many targets, few episodes each). `experiments/` holds the closed-loop "
             "study's variants of it (`experiments/learn_*.yaml`, measured in docs/experiments/closed_loop.md), "
             "each of which extends it or another variant and states only what it changes.",
             "",
             "`extends: FILE` (a path relative to the spec's folder) begins a spec from another's fields: "
             "the file's own fields replace them, mappings merged key by key, lists and values whole. A file "
             "path in the base (`generic_vqa.json` and `.images`, an environment's `scene_file`, "
             "`aggregate.states`) stays the file it named from the base's folder, so a variant may live in "
             "another folder. The run records the spec in full (`RUN/spec.yaml`), so it is the same run as the spec written out.", "",
             "This page is generated from `pipeline/spec.py`: `python -m pipeline.spec > manifests/README.md`.", ""]
    lines += section(Spec, "top level")
    for f in dataclasses.fields(Spec):
        tp = typing.get_type_hints(Spec)[f.name]
        if dataclasses.is_dataclass(tp):
            lines += section(tp, f.name)
    lines += section(SensorSpec, "camera.sensor")
    lines += section(WindSpec, "uav.wind")
    lines += section(EnvironmentSpec, "environments[]")
    lines += section(AnnotatorConfig, "annotators.<question> (visibility, qa_generation, qa_verification, counterfactual, answerer)")
    lines += section(JudgePanelConfig, "annotators.judges")
    return "\n".join(lines).rstrip() + "\n"


if __name__ == "__main__":
    import sys
    sys.stdout.write(schema_markdown())
