"""The camera model: a clean render and its depth in, the sensor's image out.

``develop`` is the one place a frame is degraded; ``World.render`` calls it, so every stage and
the evaluation see the same camera. Its steps follow the light (DESIGN.md, "Camera, wind and
weather"):

1. the clean render is the scene's radiance: sRGB decoded to linear light;
2. the air between scene and lens (``Fog``, from the scene's weather): Koschmieder's law,
   ``I = J e^(-beta d) + A (1 - e^(-beta d))``, ``beta = 3.912 / visibility``, ``d`` the metric
   depth of each pixel, ``A`` the sky's colour;
3. motion blur: over the exposure time the camera moves from where it was a frame earlier
   (``Shot.previous``) to where it is; each pixel is back-projected from its depth, moved with
   that pose change, re-projected, and the image is averaged along that per-pixel flow;
4. lens flare and veiling glare where the sun is in or near the view (its direction and colour
   from the scene's lighting; a sun behind geometry gives glare but no glow);
5. vignetting (light lost toward the corners), then the exposure shift (a gain of ``2^EV``);
6. shot noise (variance proportional to the signal) and read noise (constant variance);
7. the tone curve: linear below the knee, rolling off to the white level above it, clipped
   there (the dynamic range);
8. sRGB encoding, then the camera's own JPEG at its quality.

Every effect of ``SensorSpec`` is off by default and ``World.render`` then returns the render
untouched, so a dataset built without a sensor is the same bytes as before the camera model
existed. Each episode draws its values from the spec's ranges (``SensorSpec.draw``), seeded by
its id; ``SensorDraw.record`` is what the episode's metadata keeps.

Written for speed (a few ms a 224^2 frame against ~15-23 ms of TinyRenderer): lookup tables for
the sRGB curve, the flow on a coarse grid, OpenCV for resampling and JPEG.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, fields

import cv2
import numpy as np

from ..geometry import Camera, Pose, wrap_angle

KOSCHMIEDER = 3.912          # -ln(0.02): the contrast threshold that defines visibility
LINEAR_LEVELS = 4096         # resolution of the linear -> sRGB table
FLOW_STRIDE = 4              # the motion-blur flow is computed every this many pixels
MAX_BLUR_STEPS = 3           # halvings along the flow: at most 8 samples (more cost more than they show)
GLOW_RADIUS = 0.10           # the flare's glow, a share of the image height (Gaussian sigma)
HALO_RADIUS = 0.35           # its wide halo (Lorentzian half width)
HIDDEN_VEIL = 0.3           # the veil of a sun in the view but behind geometry, a share of an open sun's
GLARE_FALLOFF_DEG = 20.0     # veiling glare fades over this angle beyond the view's edge
GHOSTS = ((0.55, 0.06, 0.35), (1.0, 0.035, 0.5), (1.45, 0.09, 0.25))  # (place along the sun-centre line, radius share, strength)


def _srgb_to_linear(c: np.ndarray) -> np.ndarray:
    return np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)


def _linear_to_srgb(c: np.ndarray) -> np.ndarray:
    return np.where(c <= 0.0031308, 12.92 * c, 1.055 * np.power(c, 1 / 2.4) - 0.055)


TO_LINEAR = _srgb_to_linear(np.arange(256) / 255.0).astype(np.float32)
TO_SRGB = np.round(255.0 * _linear_to_srgb(np.linspace(0.0, 1.0, LINEAR_LEVELS))).astype(np.uint8)
TONE_RANGE = 4.0             # the tone curve's table spans linear light 0..4 (two stops over white)
TONE_LEVELS = 4 * LINEAR_LEVELS


def to_linear(rgb: np.ndarray) -> np.ndarray:
    rgb = np.asarray(rgb, dtype=np.uint8)
    return cv2.LUT(rgb, TO_LINEAR) if rgb.ndim >= 2 else TO_LINEAR[rgb]


def to_srgb(lin: np.ndarray) -> np.ndarray:
    """Linear light in [0, 1] (clipped) -> sRGB uint8."""
    idx = np.clip(lin * np.float32(LINEAR_LEVELS - 1) + np.float32(0.5), 0, LINEAR_LEVELS - 1).astype(np.uint16)
    return np.take(TO_SRGB, idx)


_tone_tables: dict = {}


def _tone_table(knee: float) -> np.ndarray:
    """sRGB uint8 of the tone curve (``tone``) over linear 0..TONE_RANGE, TONE_LEVELS steps."""
    key = round(knee, 4)
    if key not in _tone_tables:
        x = np.linspace(0.0, TONE_RANGE, TONE_LEVELS, dtype=np.float64)
        y = tone(x, key)
        _tone_tables[key] = np.round(255.0 * _linear_to_srgb(y)).astype(np.uint8)
        if len(_tone_tables) > 256:
            _tone_tables.pop(next(iter(_tone_tables)))
    return _tone_tables[key]


def encode(lin: np.ndarray, knee: float) -> np.ndarray:
    """Linear light through the tone curve with knee ``knee``, clipped, sRGB-encoded: one table."""
    scale = np.float32((TONE_LEVELS - 1) / TONE_RANGE)
    idx = np.clip(lin * scale + np.float32(0.5), 0, TONE_LEVELS - 1).astype(np.uint16)
    return np.take(_tone_table(knee), idx)


# -- the spec: ranges, drawn per episode ------------------------------------------------------

def _range_ok(name: str, r: tuple, lo: float, hi: float, what: str) -> None:
    if not (lo <= r[0] <= r[1] <= hi):
        raise ValueError(f"{name}: must be {what} with min <= max, got {list(r)}")


@dataclass(frozen=True)
class SensorSpec:
    """``camera.sensor``: each field a ``[min, max]`` range drawn uniformly per episode (seeded by
    the episode's id); the defaults are all off and leave every frame as rendered."""
    exposure_ev: tuple[float, float] = (0.0, 0.0)     # exposure shift in stops (+1: twice the light)
    highlight_knee: tuple[float, float] = (1.0, 1.0)  # linear level above which highlights roll off to white (1: a hard clip)
    shot_noise: tuple[float, float] = (0.0, 0.0)      # shot-noise variance per unit of linear signal (white level 1)
    read_noise: tuple[float, float] = (0.0, 0.0)      # read-noise standard deviation, linear units
    shutter_s: tuple[float, float] = (0.0, 0.0)       # exposure time: motion blur over the camera's own motion (at most a frame)
    flare: tuple[float, float] = (0.0, 0.0)           # lens flare and veiling glare strength, the sun in or near the view
    vignetting: tuple[float, float] = (0.0, 0.0)      # share of the light lost at the image corners
    jpeg_quality: tuple[int, int] = (0, 0)            # the camera's own JPEG quality, 1..100 (0: none)

    def __post_init__(self):
        _range_ok("exposure_ev", self.exposure_ev, -8.0, 8.0, "within -8..8 stops")
        _range_ok("highlight_knee", self.highlight_knee, 0.05, 1.0, "within 0.05..1")
        _range_ok("shot_noise", self.shot_noise, 0.0, 1.0, "within 0..1 (no negative noise)")
        _range_ok("read_noise", self.read_noise, 0.0, 1.0, "within 0..1 (no negative noise)")
        _range_ok("shutter_s", self.shutter_s, 0.0, 1.0, "within 0..1 s")
        _range_ok("flare", self.flare, 0.0, 10.0, "within 0..10")
        _range_ok("vignetting", self.vignetting, 0.0, 1.0, "within 0..1")
        q = self.jpeg_quality
        if not (q == (0, 0) or 1 <= q[0] <= q[1] <= 100):
            raise ValueError(f"jpeg_quality: must be [0, 0] (none) or within 1..100 with min <= max, got {list(q)}")

    @property
    def enabled(self) -> bool:
        return self != SensorSpec()

    def draw(self, rng: np.random.Generator) -> "SensorDraw | None":
        """One episode's camera (None when every effect is off). Every field is drawn, in order,
        whether its range is a point or not, so one field's range never moves another's value."""
        if not self.enabled:
            return None
        vals = {}
        for f in fields(self):
            lo, hi = getattr(self, f.name)
            v = rng.uniform(lo, hi)
            vals[f.name] = int(round(v)) if f.name == "jpeg_quality" else float(v)
        return SensorDraw(**vals)


@dataclass(frozen=True)
class SensorDraw:
    """The values one episode's camera was drawn with (``SensorSpec`` names them)."""
    exposure_ev: float = 0.0
    highlight_knee: float = 1.0
    shot_noise: float = 0.0
    read_noise: float = 0.0
    shutter_s: float = 0.0
    flare: float = 0.0
    vignetting: float = 0.0
    jpeg_quality: int = 0

    def record(self) -> dict:
        return {f.name: (getattr(self, f.name) if f.name == "jpeg_quality" else round(getattr(self, f.name), 6))
                for f in fields(self)}


@dataclass(frozen=True)
class Shot:
    """What one frame's exposure needs besides the render: the episode's draw, this frame's noise
    seed, and where the camera was a frame earlier (None: at rest, no blur)."""
    draw: SensorDraw
    seed: int
    previous: Pose | None = None
    frame_interval_s: float = 0.1


@dataclass(frozen=True)
class Fog:
    """The air of a scene: visibility (m) and the airlight colour (sRGB 0..1, the sky's)."""
    visibility_m: float
    airlight: tuple[float, float, float]

    @property
    def beta(self) -> float:
        return KOSCHMIEDER / self.visibility_m


@dataclass(frozen=True)
class Sun:
    direction: tuple[float, float, float]    # towards the sun, world frame
    colour: tuple[float, float, float] = (1.0, 1.0, 1.0)


# -- the steps ----------------------------------------------------------------------------------

_grids: dict = {}


def _grid(h: int, w: int, stride: int = 1):
    """Pixel-centre coordinates (float32) of an h x w image, sampled every ``stride`` pixels."""
    key = (h, w, stride)
    if key not in _grids:
        ys = np.arange(stride / 2 - 0.5, h, stride, dtype=np.float32) if stride > 1 else np.arange(h, dtype=np.float32)
        xs = np.arange(stride / 2 - 0.5, w, stride, dtype=np.float32) if stride > 1 else np.arange(w, dtype=np.float32)
        _grids[key] = np.meshgrid(xs, ys)
    return _grids[key]


def _basis(pose: Pose):
    fwd = pose.forward
    right = np.array([math.sin(pose.yaw), -math.cos(pose.yaw), 0.0])
    return fwd, right, np.cross(right, fwd)


def fog(lin: np.ndarray, depth: np.ndarray, air: Fog) -> np.ndarray:
    t = cv2.exp(depth * np.float32(-air.beta))[..., None]
    a = to_linear(np.clip(np.round(np.asarray(air.airlight) * 255), 0, 255).astype(np.uint8)[None])[0]
    return a + (lin - a) * t


def _normals(shape: tuple, seed: int) -> np.ndarray:
    """Standard normal noise of ``shape`` from ``seed`` (OpenCV's generator, reseeded per frame:
    about three times numpy's speed here)."""
    out = np.empty(shape, dtype=np.float32)
    cv2.setRNGSeed(int(seed % 0x7FFF_FFFF) + 1)
    cv2.randn(out.reshape(-1, shape[-1] * shape[-2] if len(shape) > 2 else shape[-1]), 0.0, 1.0)   # one channel: cv2 fills only the first of several
    return out


def blur_flow(depth: np.ndarray, camera: Camera, pose: Pose, earlier: Pose) -> tuple[np.ndarray, np.ndarray]:
    """Per-pixel image-space displacement (dx, dy) from where each pixel's scene point is now
    (``pose``) to where it was (``earlier``): back-projected from its depth along the optical
    axis, re-projected through the earlier camera. Computed every FLOW_STRIDE pixels and
    resized (the flow is smooth except at depth edges)."""
    h, w = depth.shape
    s = FLOW_STRIDE
    gx, gy = _grid(h, w, s)
    d = cv2.resize(depth, (gx.shape[1], gx.shape[0]), interpolation=cv2.INTER_NEAREST).astype(np.float64)
    f, cx, cy = camera.focal_px, w / 2.0, h / 2.0
    fwd, right, up = _basis(pose)
    xc, yc = (gx - cx) / f * d, (cy - gy) / f * d
    p = (pose.position[:, None, None] + fwd[:, None, None] * d + right[:, None, None] * xc + up[:, None, None] * yc)
    fwd1, right1, up1 = _basis(earlier)
    rel = p - earlier.position[:, None, None]
    z1 = np.maximum(np.tensordot(fwd1, rel, 1), camera.near)
    u1 = cx + f * np.tensordot(right1, rel, 1) / z1
    v1 = cy - f * np.tensordot(up1, rel, 1) / z1
    dx = cv2.resize((u1 - gx).astype(np.float32), (w, h), interpolation=cv2.INTER_LINEAR)
    dy = cv2.resize((v1 - gy).astype(np.float32), (w, h), interpolation=cv2.INTER_LINEAR)
    return dx, dy


def motion_blur(lin: np.ndarray, dx: np.ndarray, dy: np.ndarray) -> np.ndarray:
    """The image averaged along each pixel's flow (the exposure's path), in linear light.

    By repeated halving: averaging the image with itself sampled half the flow ahead, then that
    with itself a quarter ahead, and so on, gives 2^k samples evenly along the flow with k
    resamplings (exact for a uniform flow; the flow is smooth where it matters)."""
    longest = float(np.sqrt(np.max(dx * dx + dy * dy)))
    if longest < 0.5:
        return lin
    k = min(MAX_BLUR_STEPS, max(1, math.ceil(math.log2(longest + 1.0))))
    gx, gy = _grid(*lin.shape[:2])
    out = lin
    for j in range(1, k + 1):
        a = np.float32(0.5 ** j)
        ahead = cv2.remap(out, gx + a * dx, gy + a * dy, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT)
        out = cv2.addWeighted(out, 0.5, ahead, 0.5, 0.0)
    return out


def flare(lin: np.ndarray, depth: np.ndarray, camera: Camera, pose: Pose, sun: Sun, strength: float,
          far: float) -> np.ndarray:
    """Veiling glare (a lift of the whole frame, fading as the sun moves out of the view), and,
    with the sun in front of the lens and not behind geometry, its glow, halo and ghosts (discs
    along the line from the sun through the image centre)."""
    h, w = depth.shape
    fwd, right, up = _basis(pose)
    s = np.asarray(sun.direction, dtype=np.float64)
    s = s / np.linalg.norm(s)
    sx, sy, sz = float(s @ right), float(s @ up), float(s @ fwd)
    off_axis = math.degrees(math.acos(max(-1.0, min(1.0, sz))))
    half_diag = math.degrees(math.atan(math.hypot(w, h) / 2.0 / camera.focal_px))
    outside = max(0.0, off_axis - half_diag)
    if outside > 4 * GLARE_FALLOFF_DEG:
        return lin
    colour = np.asarray(sun.colour, dtype=np.float32)
    veil = 0.08 * strength * math.exp(-outside / GLARE_FALLOFF_DEG)
    hidden = sz <= 0.05
    if not hidden:
        u = w / 2.0 + camera.focal_px * sx / sz
        v = h / 2.0 - camera.focal_px * sy / sz
        iu, iv = int(round(u)), int(round(v))
        hidden = 0 <= iu < w and 0 <= iv < h and depth[iv, iu] < 0.999 * far
    # a sun behind geometry still lights the lens from the sky around it, far less
    add = np.full((h, w), veil * (HIDDEN_VEIL if hidden and outside == 0 else 1.0), dtype=np.float32)
    if sz > 0.05:
        if not hidden:
            gx, gy = _grid(h, w)
            r2 = (gx - np.float32(u)) ** 2 + (gy - np.float32(v)) ** 2
            sg, sh = (GLOW_RADIUS * h) ** 2, (HALO_RADIUS * h) ** 2
            add += np.float32(strength) * (np.exp(r2 * np.float32(-0.5 / sg)) + np.float32(0.15) / (1 + r2 / np.float32(sh)))
            cx, cy = w / 2.0, h / 2.0
            for place, radius, weight in GHOSTS:
                gxk, gyk = cx + place * (cx - u), cy + place * (cy - v)
                rk2 = ((gx - np.float32(gxk)) ** 2 + (gy - np.float32(gyk)) ** 2) / np.float32((radius * h) ** 2)
                add += np.float32(0.25 * strength * weight) * np.exp(-rk2 * rk2)
    return lin + add[..., None] * colour


_vignettes: dict = {}


def vignette(h: int, w: int, loss: float) -> np.ndarray:
    """The gain toward the corners: 1 at the centre, ``1 - loss`` at the corners, falling as the
    square of the distance from the centre (the leading term of the cos^4 law)."""
    key = (h, w)
    if key not in _vignettes:
        gx, gy = _grid(h, w)
        r2 = ((gx - (w - 1) / 2) ** 2 + (gy - (h - 1) / 2) ** 2) / (((w - 1) / 2) ** 2 + ((h - 1) / 2) ** 2)
        _vignettes[key] = r2.astype(np.float32)
    return 1.0 - np.float32(loss) * _vignettes[key]


def tone(lin: np.ndarray, knee: float) -> np.ndarray:
    """Linear up to ``knee``, then a shoulder with slope 1 at the knee approaching the white
    level 1 (``knee = 1``: a hard clip)."""
    if knee < 1.0:
        span = 1.0 - knee
        lin = np.where(lin > knee, knee + span * (1 - np.exp(-np.maximum(lin - knee, 0) / span)), lin)
    return np.clip(lin, 0.0, 1.0)


def jpeg(rgb: np.ndarray, quality: int) -> np.ndarray:
    ok, buf = cv2.imencode(".jpg", np.ascontiguousarray(rgb[..., ::-1]), [int(cv2.IMWRITE_JPEG_QUALITY), int(quality)])
    return np.ascontiguousarray(cv2.imdecode(buf, cv2.IMREAD_COLOR)[..., ::-1])


def develop(rgb: np.ndarray, depth: np.ndarray, camera: Camera, pose: Pose, shot: Shot | None = None,
            air: Fog | None = None, sun: Sun | None = None) -> np.ndarray:
    """The sensor's image of a clean render ``rgb`` (H, W, 3 uint8 sRGB) with metric ``depth``
    along the optical axis (far for sky), seen from ``pose`` (the module docstring's steps)."""
    if shot is None and air is None:
        return rgb
    lin = to_linear(rgb)
    if air is not None:
        lin = fog(lin, depth, air)
    if shot is not None:
        d = shot.draw
        if d.shutter_s > 0 and shot.previous is not None:
            back = min(1.0, d.shutter_s / shot.frame_interval_s)
            p0, p1 = shot.previous, pose
            earlier = Pose(p1.x + back * (p0.x - p1.x), p1.y + back * (p0.y - p1.y), p1.z + back * (p0.z - p1.z),
                           p1.yaw + back * wrap_angle(p0.yaw - p1.yaw), p1.pitch + back * (p0.pitch - p1.pitch))
            lin = motion_blur(lin, *blur_flow(depth, camera, pose, earlier))
        if d.flare > 0 and sun is not None:
            lin = flare(lin, depth, camera, pose, sun, d.flare, camera.far)
        gain = np.float32(2.0 ** d.exposure_ev)
        if d.vignetting > 0:
            lin = lin * (vignette(*lin.shape[:2], d.vignetting) * gain)[..., None]
        elif gain != 1:
            lin = lin * gain
        if d.shot_noise > 0 or d.read_noise > 0:
            var = np.maximum(lin, 0) * np.float32(d.shot_noise) + np.float32(d.read_noise ** 2)
            lin = lin + cv2.sqrt(var) * _normals(lin.shape, shot.seed)
        out = encode(lin, d.highlight_knee)
        if d.jpeg_quality > 0:
            out = jpeg(out, d.jpeg_quality)
        return out
    return to_srgb(lin)
