"""Named conditions at severities 1-5 (the ImageNet-C manner): the one severity table.

A condition is a set of spec fields (the camera model ``camera.sensor``, the scene's
``weather``, the UAV's ``uav.wind``) pinned to one value each; ``apply`` returns the spec with
them set, so the evaluation's robustness suite (``fgeqa eval --conditions``), the contact sheet
and the benchmark all fly and render the same thing. ``clean`` changes nothing. A condition
string is ``NAME`` or ``NAME:SEVERITY`` (severity 3 when omitted); ``parse`` refuses an unknown
name or a severity outside 1-5, naming where the string came from.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path

SEVERITIES = (1, 2, 3, 4, 5)
DEFAULT_SEVERITY = 3

# name -> {dotted spec field: (value at severity 1, ..., value at severity 5)}; a value is pinned
# as the point range [v, v] (a camera or wind field) or [v, v] of the weather
TABLE: dict[str, dict[str, tuple]] = {
    "clean": {},
    "noise": {"camera.sensor.shot_noise": (0.0008, 0.0015, 0.003, 0.006, 0.012),
              "camera.sensor.read_noise": (0.004, 0.007, 0.012, 0.02, 0.035)},
    "blur": {"camera.sensor.shutter_s": (0.015, 0.03, 0.05, 0.075, 0.1)},
    "exposure": {"camera.sensor.exposure_ev": (0.6, 1.1, 1.6, 2.1, 2.7),
                 "camera.sensor.highlight_knee": (0.85, 0.8, 0.75, 0.7, 0.65)},
    "flare": {"camera.sensor.flare": (0.25, 0.5, 0.9, 1.4, 2.0),
              "weather.sun_elevation_deg": (24.0, 22.0, 20.0, 18.0, 16.0)},
    "fog": {"weather.fog_visibility_m": (300.0, 150.0, 80.0, 45.0, 25.0)},
    "dusk": {"weather.sun_elevation_deg": (12.0, 9.0, 6.0, 4.0, 2.0),
             "weather.colour_temperature_k": (4200.0, 3600.0, 3100.0, 2700.0, 2300.0),
             "camera.sensor.read_noise": (0.002, 0.003, 0.005, 0.007, 0.01)},
    "wind": {"uav.wind.speed_mps": (2.0, 4.0, 6.0, 9.0, 12.0)},
}
NAMES = tuple(TABLE)


class ConditionError(ValueError):
    """A condition string or file that is not one: the message names where it came from."""


@dataclass(frozen=True)
class Condition:
    name: str
    severity: int = DEFAULT_SEVERITY

    @property
    def label(self) -> str:
        return "clean" if self.name == "clean" else f"{self.name}:{self.severity}"

    def fields(self) -> dict[str, float]:
        return {k: v[self.severity - 1] for k, v in TABLE[self.name].items()}

    def apply(self, spec):
        """``spec`` with this condition's fields pinned (nested frozen dataclasses replaced)."""
        for dotted, value in self.fields().items():
            spec = _replace(spec, dotted.split("."), value)
        return spec


def _replace(obj, path: list[str], value):
    head = path[0]
    if len(path) > 1:
        return dataclasses.replace(obj, **{head: _replace(getattr(obj, head), path[1:], value)})
    cur = getattr(obj, head)
    if isinstance(cur, tuple) or cur is None:
        return dataclasses.replace(obj, **{head: (value, value)})
    return dataclasses.replace(obj, **{head: value})


def parse_one(text: str, where: str) -> Condition:
    name, _, sev = text.strip().partition(":")
    if name not in TABLE:
        raise ConditionError(f"{where}: unknown condition {name!r} (known: {', '.join(NAMES)})")
    if not sev:
        return Condition(name)
    try:
        s = int(sev)
    except ValueError:
        raise ConditionError(f"{where}: {text!r}: the severity must be an integer 1-5") from None
    if s not in SEVERITIES:
        raise ConditionError(f"{where}: {text!r}: the severity must be 1-5, got {s}")
    return Condition(name, s)


def parse(text: str, where: str = "--conditions") -> list[Condition]:
    """``NAME[:SEVERITY],...``, or the path of a YAML file holding ``conditions: [...]`` (a
    list of such strings); duplicates are kept once, in order."""
    p = Path(text)
    if text.endswith((".yaml", ".yml")) or p.is_file():
        from .spec import read_yaml_mapping
        items = read_yaml_mapping(p, ConditionError, "conditions").get("conditions")
        if not isinstance(items, list) or not all(isinstance(i, str) for i in items) or not items:
            raise ConditionError(f"{p}: conditions: must be a list of NAME[:SEVERITY] strings")
        out = [parse_one(s, f"{p}: conditions[{i}]") for i, s in enumerate(items)]
    else:
        parts = [t for t in text.split(",") if t.strip()]
        if not parts:
            raise ConditionError(f"{where}: no condition given (known: {', '.join(NAMES)})")
        out = [parse_one(t, where) for t in parts]
    return list(dict.fromkeys(out))


def every_severity() -> list[Condition]:
    """clean, then each other condition at every severity (the contact sheet's rows)."""
    return [Condition("clean")] + [Condition(n, s) for n in NAMES if n != "clean" for s in SEVERITIES]
