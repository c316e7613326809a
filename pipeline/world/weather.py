"""Lighting and weather per scene: the sun's place and colour, cloud cover, fog.

``WeatherSpec`` (the spec's ``weather``) gives ranges; ``WeatherSpec.draw`` draws one scene's
weather from them (seeded by the scene's id) and ``Weather.light`` turns a scene's own lighting
into the lit scene's. An empty range keeps what the scene had, so the default leaves every
scene as its generator lit it.

- **Sun**: elevation and azimuth set pybullet's light direction; the direct light on the
  ground falls with the sine of the elevation (relative to the generator's typical 50 degrees),
  and below ~15 degrees the sky turns toward a dusk orange and the ambient light dims.
- **Colour temperature**: the sun's colour is Planck's law sampled at the sRGB primaries'
  dominant wavelengths, normalised so that 6500 K is white and the brightest channel is 1.
- **Overcast** (cloud cover c in [0, 1]): the direct (diffuse-coefficient) light moves into the
  ambient term, so shading flattens and shadows soften; from c = 0.5 the shadow pass is off;
  the sky greys and the sun's colour whitens.
- **Fog**: a meteorological visibility; the renderer's depth blends each pixel toward the sky's
  colour by Koschmieder's law (``pipeline.world.sensor.fog``).
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from .scene import Lighting

# dominant wavelengths of the sRGB primaries (nm); Planck's constants for the colour of the sun
PRIMARIES_NM = (611.0, 549.0, 464.0)
_C2 = 1.438777e-2         # h c / k, m K
WHITE_K = 6500.0
REFERENCE_ELEVATION_DEG = 50.0    # the procedural generator's typical sun (25..75 degrees)
DUSK_BELOW_DEG = 15.0
DUSK_SKY = (0.93, 0.62, 0.45)
OVERCAST_SKY = (0.72, 0.74, 0.77)


def _planck(lam_nm: float, t_k: float) -> float:
    lam = lam_nm * 1e-9
    return 1.0 / (lam ** 5 * (math.exp(_C2 / (lam * t_k)) - 1.0))


def sun_colour(t_k: float) -> tuple[float, float, float]:
    """The colour of a black body at ``t_k`` kelvin relative to one at 6500 K, brightest channel 1."""
    rel = [_planck(l, t_k) / _planck(l, WHITE_K) for l in PRIMARIES_NM]
    m = max(rel)
    return tuple(float(v / m) for v in rel)


def _range(name: str, r: tuple, lo: float, hi: float, what: str, open_lo: bool = False) -> None:
    if len(r) == 0:
        return
    ok = len(r) == 2 and r[0] <= r[1] and (lo < r[0] if open_lo else lo <= r[0]) and r[1] <= hi
    if not ok:
        raise ValueError(f"{name}: must be [] (the scene's own) or [min, max] {what}, got {list(r)}")


@dataclass(frozen=True)
class WeatherSpec:
    """``weather``: each field ``[]`` (keep the scene's own) or a ``[min, max]`` range drawn per
    scene, seeded by the scene's id."""
    sun_elevation_deg: tuple[float, ...] = ()     # the sun above the horizon (time of day)
    sun_azimuth_deg: tuple[float, ...] = ()       # counter-clockwise from +x
    colour_temperature_k: tuple[float, ...] = ()  # the sun's colour (6500 K white; dusk about 2500 K)
    overcast: tuple[float, ...] = ()              # cloud cover, 0 (clear) to 1 (no direct sun)
    fog_visibility_m: tuple[float, ...] = ()      # meteorological visibility of haze or fog (m)

    def __post_init__(self):
        _range("sun_elevation_deg", self.sun_elevation_deg, 0.0, 90.0, "within (0, 90]", open_lo=True)
        _range("sun_azimuth_deg", self.sun_azimuth_deg, -360.0, 360.0, "within -360..360")
        _range("colour_temperature_k", self.colour_temperature_k, 1000.0, 40000.0, "within 1000..40000 K")
        _range("overcast", self.overcast, 0.0, 1.0, "within 0..1")
        _range("fog_visibility_m", self.fog_visibility_m, 0.0, 1e6, "of metres above 0", open_lo=True)

    @property
    def enabled(self) -> bool:
        return self != WeatherSpec()

    def draw(self, rng: np.random.Generator) -> "Weather | None":
        """One scene's weather (None when every field keeps the scene's own); every field is drawn
        in order whether set or not, so one field's range never moves another's value."""
        if not self.enabled:
            return None
        vals = {}
        for f in dataclasses.fields(self):
            r = getattr(self, f.name)
            v = rng.uniform(r[0], r[1]) if r else rng.uniform()
            vals[f.name] = float(v) if r else None
        return Weather(**vals)


@dataclass(frozen=True)
class Weather:
    """One scene's drawn weather; None fields keep the scene's own."""
    sun_elevation_deg: float | None = None
    sun_azimuth_deg: float | None = None
    colour_temperature_k: float | None = None
    overcast: float | None = None
    fog_visibility_m: float | None = None

    def record(self) -> dict:
        return {f.name: (None if getattr(self, f.name) is None else round(getattr(self, f.name), 6))
                for f in dataclasses.fields(self)}

    def light(self, lit: Lighting) -> Lighting:
        """The scene's lighting under this weather."""
        d = np.asarray(lit.sun_direction, dtype=np.float64)
        d = d / np.linalg.norm(d)
        el0 = math.degrees(math.asin(max(-1.0, min(1.0, d[2]))))
        az0 = math.degrees(math.atan2(d[1], d[0]))
        el = el0 if self.sun_elevation_deg is None else self.sun_elevation_deg
        az = az0 if self.sun_azimuth_deg is None else self.sun_azimuth_deg
        er, ar = math.radians(el), math.radians(az)
        direction = (math.cos(er) * math.cos(ar), math.cos(er) * math.sin(ar), math.sin(er))
        ambient, diffuse, specular = lit.ambient, lit.diffuse, lit.specular
        sky = np.asarray(lit.sky_color, dtype=np.float64)
        colour = np.asarray(lit.sun_color if self.colour_temperature_k is None else sun_colour(self.colour_temperature_k))
        shadows = lit.shadows
        if self.sun_elevation_deg is not None:
            rel = math.sin(er) / math.sin(math.radians(REFERENCE_ELEVATION_DEG))
            diffuse *= min(1.2, rel)
            dusk = max(0.0, 1.0 - el / DUSK_BELOW_DEG)
            ambient *= 1.0 - 0.45 * dusk
            sky = (1 - dusk) * sky + dusk * np.asarray(DUSK_SKY) * (1.0 - 0.35 * dusk)
        if self.overcast is not None:
            c = self.overcast
            ambient = ambient + 0.7 * c * diffuse
            diffuse *= 1.0 - c
            specular *= 1.0 - c
            shadows = shadows and c < 0.5
            sky = (1 - c) * sky + c * np.asarray(OVERCAST_SKY)
            colour = (1 - c) * colour + c * np.ones(3)
        fog = lit.fog_visibility_m if self.fog_visibility_m is None else self.fog_visibility_m
        return dataclasses.replace(lit, sun_direction=tuple(float(v) for v in direction), shadows=bool(shadows),
                                   ambient=float(ambient), diffuse=float(diffuse), specular=float(specular),
                                   sky_color=tuple(float(v) for v in np.clip(sky, 0, 1)),
                                   sun_color=tuple(float(v) for v in colour), fog_visibility_m=float(fog))
