"""The flights file: one YAML listing a day of real flights, typed as the dataset spec is.

Every field is typed and checked before anything is written; a mistake is reported with the file
and the dotted field (``flights[2].target.lat``). Paths are relative to the flights file.

Example::

    name: field-day
    frames: {width: 224, height: 224}
    flights:
      - id: bike-01
        video: DJI_0001.MP4
        telemetry: DJI_0001.SRT
        format: srt                 # srt | ulog | csv
        target: {category: bicycle, lat: 47.3977, lon: 8.5456, alt: 0.0}
        qa:
          - {category: Text Recognition, question: "What number is on the frame?", answer: "42"}
        offset_s: 0.0               # telemetry time of the video's first frame
        trim_in_s: 2.0              # the pilot's first sight of the target
        trim_out_s: 31.5            # the view that shows the evidence (0: the video's end)
"""
from __future__ import annotations

import re
from dataclasses import dataclass, field
from pathlib import Path

from annotators.config import AnnotatorConfig

from ..spec import GenericVQASpec, SpecError, SplitSpec, read_yaml_mapping, typed_from_dict
from ..world.scene import CATEGORIES, MAX_ANSWER_CHARS

FORMATS = ("srt", "ulog", "csv")
GPS_ORDERS = ("auto", "lon,lat", "lat,lon")
ANNOTATORS = ("none", "vlm", "ocr")
ALTITUDES = ("auto", "relative", "barometer", "absolute")
ID_RE = re.compile(r"^[A-Za-z0-9_.-]{1,64}$")


class FlightsError(SpecError):
    """An invalid flights file: the message names the file and the field."""


@dataclass(frozen=True)
class TargetSpec:
    """What the pilot flew to. Position: geodetic (lat, lon in degrees, alt in metres above the
    take-off point) or ``local`` metres (east, north, up) from the flight's home point."""
    category: str                                   # bicycle, car, truck, road sign, ... (free text)
    lat: float | None = None                        # degrees, WGS84
    lon: float | None = None                        # degrees, WGS84
    alt: float = 0.0                                # metres above the home point (with lat/lon)
    local: tuple[float, float, float] | None = None  # metres east, north, up from home instead of lat/lon


@dataclass(frozen=True)
class PilotQA:
    """A question and short answer the pilot wrote down for the flight's terminal view."""
    question: str
    answer: str                                     # at most 32 characters (the paper's rule)
    category: str = "Attribute Recognition"         # one of the seven question categories
    reasoning: str = ""                             # why the terminal view answers it


@dataclass(frozen=True)
class CameraIntrinsics:
    """The onboard camera. Either a field of view, or a focal length: in 35 mm-equivalent mm (as
    DJI's SRT ``focal_len`` and spec sheets give it) or in pixels of the source video. 0: from
    the SRT's ``focal_len`` when it has one, else the default field of view."""
    hfov_deg: float = 0.0                           # horizontal field of view of the source video
    focal_35mm: float = 0.0                         # 35 mm-equivalent focal length (36 mm wide sensor)
    focal_px: float = 0.0                           # focal length in pixels of the source video
    default_hfov_deg: float = 82.1                  # when nothing else says (a 24 mm-equivalent lens)


@dataclass(frozen=True)
class FlightSpec:
    id: str                                         # unique in the file: letters, digits, _ . -
    video: str                                      # MP4/MOV of the onboard camera (PyAV decodes it)
    telemetry: str                                  # the log: DJI .SRT, PX4 .ulg, or a CSV
    format: str                                     # "srt" | "ulog" | "csv"
    target: TargetSpec                              # what was flown to
    qa: tuple[PilotQA, ...] = ()                    # the pilot's sheet; empty: the annotators' QA
    offset_s: float = 0.0                           # telemetry time (s, the log's own clock from its first record) at the video's first frame
    trim_in_s: float = 0.0                          # video time where the episode starts
    trim_out_s: float = 0.0                         # video time where it ends (0: the video's end)
    altitude: str = "auto"                          # "relative" (rel_alt, H), "barometer", "absolute" (abs_alt, altitude; minus home_altitude_m), "auto": the first the log has
    home_altitude_m: float | None = None            # absolute altitude of the take-off point, for an absolute altitude field (default: the log's first fix)
    gps_order: str = "auto"                         # an SRT's GPS(a, b, ...) tuple: "lon,lat", "lat,lon", or "auto" (from the log: a value beyond 90, the third value; else the target)
    recording: int = 0                              # an SRT holding several recordings (time starts again): which one goes with this video (1, 2, ...); 0: the file must hold one
    camera: CameraIntrinsics = field(default_factory=CameraIntrinsics)
    environment: str = "real"                       # a label for stats (e.g. "campus", "parking lot")


@dataclass(frozen=True)
class FramesSpec:
    """The episodes' frames: the video is centre-cropped to this aspect and resized."""
    width: int = 224
    height: int = 224
    fps: float = 10.0                               # the dataset's rate; telemetry is resampled to it


@dataclass(frozen=True)
class CheckSpec:
    """Bad-input thresholds: a flight that breaks one is reported and skipped."""
    max_gap_s: float = 1.5                          # longest telemetry gap inside the episode (old SRT ticks at 1 s)
    max_speed_mps: float = 50.0                     # a jump faster than this is no UAV (5 m in 0.1 s)
    max_duration_mismatch: float = 0.02             # video vs telemetry duration, relative (an SRT's to one cue: a 1 Hz log knows its end to 1 s)
    max_target_distance_m: float = 5000.0           # a geodetic target farther than this from the flight is a mistake (lat/lon swapped?)


@dataclass(frozen=True)
class FlightsFile:
    name: str = "flights"                           # the run's name in its manifest
    seed: int = 0                                   # the split assignment derives from it
    frames: FramesSpec = field(default_factory=FramesSpec)
    checks: CheckSpec = field(default_factory=CheckSpec)
    splits: SplitSpec = field(default_factory=SplitSpec)    # by flight target, as the spec's
    qa_generation: str = "none"                     # flights without a pilot's sheet: "none", "vlm" (the VLM on the terminal frame) or "ocr" (the text read at its centre)
    counterfactual: str = "none"                    # "vlm" | "ocr": drop a QA the initial frame already answers (ocr: Text Recognition only)
    vlm: AnnotatorConfig = field(default_factory=AnnotatorConfig)   # the VLM for "vlm" above: backend vlm, model, endpoint
    episodes_per_shard: int = 64
    generic_vqa: GenericVQASpec = field(default_factory=GenericVQASpec)  # the generic VQA stage 2 mixes in
    flights: tuple[FlightSpec, ...] = ()
    base_dir: str = field(default="", metadata={"internal": True})

    def path(self, rel: str) -> Path:
        return Path(self.base_dir) / rel


def _check(ff: FlightsFile) -> None:
    def need(ok: bool, where: str, msg: str):
        if not ok:
            raise FlightsError(f"{where}: {msg}")

    need(len(ff.flights) > 0, "flights", "at least one flight is needed")
    fr = ff.frames
    need(16 <= fr.width <= 4096 and 16 <= fr.height <= 4096, "frames.width", "image size must be 16..4096")
    need(fr.fps > 0, "frames.fps", "must be positive")
    need(ff.checks.max_gap_s > 0 and ff.checks.max_speed_mps > 0 and ff.checks.max_target_distance_m > 0, "checks",
         "thresholds must be positive")
    for name in ("qa_generation", "counterfactual"):
        need(getattr(ff, name) in ANNOTATORS, name, f"must be one of {', '.join(ANNOTATORS)}")
    if "vlm" in (ff.qa_generation, ff.counterfactual):
        need(ff.vlm.backend == "vlm", "vlm.backend", "must be vlm (with model and endpoint) when qa_generation or "
                                                     "counterfactual is vlm: real frames have no oracle")
    need(ff.episodes_per_shard >= 1, "episodes_per_shard", "must be at least 1")
    g = ff.generic_vqa
    if g.json:
        need(ff.path(g.json).is_file(), "generic_vqa.json", f"no such file '{g.json}'")
        need(bool(g.images) and ff.path(g.images).is_dir(), "generic_vqa.images", f"no such folder '{g.images}'")
    seen = set()
    for i, f in enumerate(ff.flights):
        w = f"flights[{i}]"
        need(bool(ID_RE.match(f.id)), f"{w}.id", f"{f.id!r}: use 1-64 letters, digits, _ . -")
        need(f.id not in seen, f"{w}.id", f"{f.id!r} listed twice")
        seen.add(f.id)
        need(f.format in FORMATS, f"{w}.format", f"must be one of {', '.join(FORMATS)}, got {f.format!r}")
        need(f.altitude in ALTITUDES, f"{w}.altitude", f"must be one of {', '.join(ALTITUDES)}")
        need(f.gps_order in GPS_ORDERS, f"{w}.gps_order", f"must be one of {', '.join(GPS_ORDERS)}")
        need(f.recording >= 0, f"{w}.recording", "must be 1, 2, ... (or 0: the file holds one recording)")
        need(f.recording == 0 or f.format == "srt", f"{w}.recording", "applies to an SRT sidecar only")
        for name in ("video", "telemetry"):
            rel = getattr(f, name)
            need(bool(rel) and ff.path(rel).is_file(), f"{w}.{name}", f"no such file '{rel}'")
        t = f.target
        need(bool(t.category.strip()), f"{w}.target.category", "must not be empty")
        geodetic = t.lat is not None or t.lon is not None
        need(geodetic != (t.local is not None), f"{w}.target",
             "give either lat and lon, or local [east, north, up]")
        if geodetic:
            need(t.lat is not None and -90 <= t.lat <= 90, f"{w}.target.lat", "must be a latitude in -90..90")
            need(t.lon is not None and -180 <= t.lon <= 180, f"{w}.target.lon", "must be a longitude in -180..180")
        need(f.trim_in_s >= 0, f"{w}.trim_in_s", "must be at least 0")
        need(f.trim_out_s == 0 or f.trim_out_s > f.trim_in_s, f"{w}.trim_out_s", "must be 0 or after trim_in_s")
        c = f.camera
        need(0 <= c.hfov_deg < 180 and 0 < c.default_hfov_deg < 180, f"{w}.camera.hfov_deg", "must be below 180")
        need(c.focal_35mm >= 0 and c.focal_px >= 0, f"{w}.camera.focal_35mm", "must not be negative")
        for j, q in enumerate(f.qa):
            need(q.category in CATEGORIES, f"{w}.qa[{j}].category",
                 f"unknown category {q.category!r} (known: {', '.join(CATEGORIES)})")
            need(bool(q.question.strip()), f"{w}.qa[{j}].question", "must not be empty")
            need(0 < len(q.answer.strip()) <= MAX_ANSWER_CHARS, f"{w}.qa[{j}].answer",
                 f"must be 1..{MAX_ANSWER_CHARS} characters (the paper's short answers)")


def flights_from_dict(data: dict, base_dir: str, source: str) -> FlightsFile:
    return typed_from_dict(FlightsFile, data, base_dir, source, _check, FlightsError)


def load_flights(path: str | Path) -> FlightsFile:
    p = Path(path)
    return flights_from_dict(read_yaml_mapping(p, FlightsError, "flights"), str(p.parent.resolve()), str(p))
