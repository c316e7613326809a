"""Video and telemetry on one clock: checks, interpolation to the frame times, 10 Hz resampling.

Video time ``tv`` (seconds from the first frame) and log time ``tl`` relate by the flight's
``offset_s``: ``tl = tv + offset_s``. The episode spans ``[trim_in_s, trim_out_s]`` of video time
and is sampled at the dataset's rate (``frames.fps``, 10 Hz): frame ``k`` is the video frame
nearest ``trim_in_s + k / fps``, and its pose the telemetry interpolated linearly to that instant
(yaw unwrapped first, so a turn through north interpolates the short way).

Before anything is interpolated, the whole log is checked for time order (a time that goes back:
two recordings in one file?), then the log over the episode's span, and a flight that fails one
check is refused with the file, the cue or time, and the field: a cue without a fix before GPS
lock inside the span, a gap longer than ``checks.max_gap_s`` (named as a lost fix where the
samples in it had no fix after lock), a jump faster than
``checks.max_speed_mps``, a log whose duration (an SRT) or coverage (a ULog or CSV) disagrees
with the video's by more than ``checks.max_duration_mismatch``; and a video that PyAV cannot open
or that ends before its stream says it does (truncated).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..geometry import Camera, Pose
from .config import CheckSpec, FlightSpec, FramesSpec
from .telemetry import FlightError, Telemetry, geodetic_to_enu, hms


@dataclass
class VideoInfo:
    path: str
    width: int
    height: int
    fps: float
    duration_s: float
    frames: int


def probe_video(path: str | Path) -> VideoInfo:
    import av
    p = Path(path)
    try:
        with av.open(str(p)) as c:
            if not c.streams.video:
                raise FlightError(f"{p}: no video stream")
            s = c.streams.video[0]
            fps = float(s.average_rate or s.guessed_rate or 0)
            if s.duration is not None and s.time_base is not None:
                dur = float(s.duration * s.time_base)
            elif c.duration is not None:
                dur = c.duration / 1e6
            else:
                dur = (s.frames or 0) / fps if fps else 0.0
            info = VideoInfo(str(p), s.codec_context.width, s.codec_context.height, fps, dur, int(s.frames or 0))
    except FlightError:
        raise
    except Exception as e:   # PyAV raises its own error classes for damaged and foreign files
        raise FlightError(f"{p}: unreadable video ({type(e).__name__}: {e})") from None
    if info.fps <= 0 or info.duration_s <= 0 or info.width <= 0:
        raise FlightError(f"{p}: video stream has no frame rate or duration (fps {info.fps}, {info.duration_s} s)")
    return info


def crop_box(w: int, h: int, out_w: int, out_h: int) -> tuple[int, int, int, int]:
    """The centred crop of a w x h image with the output's aspect: (x0, y0, cw, ch)."""
    if w * out_h > h * out_w:
        cw, ch = int(round(h * out_w / out_h)), h
    else:
        cw, ch = w, int(round(w * out_h / out_w))
    return (w - cw) // 2, (h - ch) // 2, cw, ch


def decode_frames(path: str | Path, times: np.ndarray, frames: FramesSpec, info: VideoInfo) -> list[np.ndarray]:
    """The frame nearest each video time (by frame index at the stream's rate), centre-cropped
    and resized to the output size (RGB)."""
    import av
    import cv2
    p = Path(path)
    x0, y0, cw, ch = crop_box(info.width, info.height, frames.width, frames.height)
    wanted = np.maximum(0, np.round(np.asarray(times) * info.fps).astype(int))
    out: list[np.ndarray] = []
    last_t = 0.0
    try:
        with av.open(str(p)) as c:
            s = c.streams.video[0]
            s.thread_type = "AUTO"
            for i, fr in enumerate(c.decode(s)):
                last_t = float(fr.pts * s.time_base) if fr.pts is not None else i / info.fps
                idx = int(round(last_t * info.fps))
                if len(out) < len(wanted) and wanted[len(out)] <= idx:
                    rgb = fr.to_ndarray(format="rgb24")[y0:y0 + ch, x0:x0 + cw]
                    img = cv2.resize(rgb, (frames.width, frames.height), interpolation=cv2.INTER_AREA)
                    while len(out) < len(wanted) and wanted[len(out)] <= idx:
                        out.append(img)
                if len(out) == len(wanted):
                    break
    except Exception as e:   # PyAV raises its own error classes for damaged data
        raise FlightError(f"{p}: video unreadable at {hms(last_t)} ({type(e).__name__}: {e})") from None
    if len(out) < len(wanted):
        raise FlightError(f"{p}: video ends at {hms(last_t)}, before {hms(float(times[len(out)]))} where the "
                          f"episode still needs frames (the stream says {info.duration_s:.3f} s: a truncated file?)")
    return out


def source_hfov_deg(flight: FlightSpec, tel: Telemetry, info: VideoInfo) -> tuple[float, str]:
    """The source video's horizontal field of view, and what it came from."""
    c = flight.camera
    if c.hfov_deg:
        return c.hfov_deg, "flights file camera.hfov_deg"
    if c.focal_px:
        return math.degrees(2 * math.atan(info.width / (2 * c.focal_px))), "flights file camera.focal_px"
    focal, source = (c.focal_35mm, "flights file camera.focal_35mm") if c.focal_35mm else (
        tel.focal_35mm, "SRT focal_len")
    if focal:
        return math.degrees(2 * math.atan(36.0 / (2 * focal))), source
    return c.default_hfov_deg, "flights file camera.default_hfov_deg"


def output_camera(hfov_deg: float, info: VideoInfo, frames: FramesSpec) -> Camera:
    """The pinhole camera of the episode's frames after the centred crop and resize."""
    focal_src = info.width / (2 * math.tan(math.radians(hfov_deg) / 2))
    _, _, cw, _ = crop_box(info.width, info.height, frames.width, frames.height)
    focal = focal_src * frames.width / cw
    vfov = math.degrees(2 * math.atan(frames.height / (2 * focal)))
    return Camera(width=frames.width, height=frames.height, fov_deg=vfov)


def check_time_order(tel: Telemetry) -> None:
    """Time strictly increasing over the whole log, before any window of it is used: a window
    cut from a log whose time goes back reads another recording's samples as this one's."""
    dt = np.diff(tel.t)
    bad = np.flatnonzero(dt <= 0)
    if len(bad):
        j = int(bad[0]) + 1
        back = "goes back" if dt[j - 1] < 0 else "does not increase"
        raise FlightError(f"{tel.path}: {tel.cues[j]}: time {back} ({hms(float(tel.t[j]))} after "
                          f"{hms(float(tel.t[j - 1]))} at {tel.cues[j - 1]}): two recordings in one file?")


def _lost_between(tel: Telemetry, a: float, b: float) -> str:
    """How a gap names the samples inside it that had lost their fix after lock, if any."""
    inside = [x for x in tel.lost if a < x[0] < b]
    if not inside:
        return ""
    return (f"; {len(inside)} cue(s) between them without a fix after GPS lock ({inside[0][2]} from "
            f"{inside[0][1]}): the fix was lost mid-flight")


def _window_check(tel: Telemetry, flight: FlightSpec, checks: CheckSpec, info: VideoInfo, t0: float, t1: float,
                  tel_rel: str) -> None:
    """Refuse a log that does not fit the video or the span (the module docstring lists why)."""
    p = tel.path
    lo, hi = t0 + flight.offset_s, t1 + flight.offset_s
    bl = tel.notes.get("before_lock")
    first_fix = float(tel.t[0])
    if bl and lo < first_fix - 1e-6:
        reading = bl[2] if len(bl) > 2 else "0, 0"
        raise FlightError(f"{p}: {bl[1]}: latitude/longitude: no fix ({reading}) before GPS lock, inside the "
                          f"episode, which starts at {hms(lo)}; the first fix is at {hms(first_fix)}: set trim_in_s "
                          f"to at least {first_fix - flight.offset_s:.3f}")
    tol = checks.max_duration_mismatch
    if tel.parser.startswith("srt"):
        tel_dur = float(tel.notes.get("video_end_s") or tel.t[-1])
        # a cue's length is as close as the SRT knows its end (a 1 Hz sidecar: to the second)
        allowed = max(tol * info.duration_s, float(tel.notes.get("cue_period_s") or 0.0))
        if abs(tel_dur - info.duration_s) > allowed:
            raise FlightError(f"{p}: duration: the SRT lasts {tel_dur:.3f} s, the video {info.path} {info.duration_s:.3f} s "
                              f"(they differ by {abs(tel_dur - info.duration_s) / info.duration_s:.1%}, more than "
                              f"{tol:.0%} and more than one cue: the sidecar of another video?)")
    else:
        slack = tol * (hi - lo)
        if lo < tel.t[0] - slack or hi > tel.t[-1] + slack:
            raise FlightError(f"{p}: offset_s: the episode needs log time {hms(lo)} to {hms(hi)} but the log covers "
                              f"{hms(float(tel.t[0]))} to {hms(float(tel.t[-1]))} (more than {tol:.0%} of the "
                              f"episode outside it: check offset_s and the trim)")
    # the samples that bracket the span
    i0 = max(0, int(np.searchsorted(tel.t, lo, side="right")) - 1)
    i1 = min(len(tel) - 1, int(np.searchsorted(tel.t, hi, side="left")))
    t = tel.t[i0:i1 + 1]
    if len(t) < 2:
        raise FlightError(f"{p}: fewer than two telemetry samples between {hms(lo)} and {hms(hi)}")
    dt = np.diff(t)
    gaps = np.nonzero(dt > checks.max_gap_s)[0]
    if len(gaps):
        j = i0 + int(gaps[0])
        raise FlightError(f"{p}: {tel.cues[j]} to {tel.cues[j + 1]}: telemetry gap of {dt[gaps[0]]:.3f} s "
                          f"(more than checks.max_gap_s = {checks.max_gap_s} s)"
                          f"{_lost_between(tel, float(tel.t[j]), float(tel.t[j + 1]))}")
    xyz = tel.local()[i0:i1 + 1]
    step = np.linalg.norm(np.diff(xyz, axis=0), axis=1)
    speed = step / dt
    fast = np.nonzero(speed > checks.max_speed_mps)[0]
    if len(fast):
        j = int(fast[0])
        raise FlightError(f"{p}: {tel.cues[i0 + j + 1]}: position: jumps {step[j]:.1f} m in {dt[j]:.3f} s "
                          f"({speed[j]:.0f} m/s; no UAV flies faster than checks.max_speed_mps = "
                          f"{checks.max_speed_mps:g})")


def target_enu(flight: FlightSpec, tel: Telemetry, checks: CheckSpec | None = None) -> np.ndarray:
    t = flight.target
    if t.local is not None:
        return np.asarray(t.local, dtype=np.float64)
    if tel.home is None and tel.enu is not None:
        raise FlightError(f"{tel.path}: target: the log is local (no home fix); give the target as local [east, north, up]")
    xyz = tel.local()   # fixes the home point
    enu = geodetic_to_enu([t.lat], [t.lon], [t.alt], *tel.home)[0]
    far = checks.max_target_distance_m if checks is not None else math.inf
    d = float(np.min(np.linalg.norm(xyz[:, :2] - enu[:2], axis=1)))
    if d > far:
        raise FlightError(f"{tel.path}: target: lat {t.lat}, lon {t.lon} is {d / 1000:.1f} km from the nearest fix of "
                          f"the flight (home lat {tel.home[0]:.6f}, lon {tel.home[1]:.6f}; more than "
                          f"checks.max_target_distance_m = {far:g} m): latitude and longitude swapped, in the flights "
                          f"file or in the log (an SRT's gps_order)?")
    return enu


@dataclass
class Aligned:
    times: np.ndarray          # video time of each 10 Hz frame
    poses: list[Pose]
    target: np.ndarray         # ENU metres at home
    attitude: str              # where yaw and pitch came from


def align(tel: Telemetry, flight: FlightSpec, frames: FramesSpec, checks: CheckSpec, info: VideoInfo) -> Aligned:
    t0 = flight.trim_in_s
    last = info.duration_s - 1.0 / info.fps       # the start of the video's last frame
    t1 = flight.trim_out_s or last
    if t1 > last + 1e-6:
        raise FlightError(f"{info.path}: trim_out_s {t1} is after the video's last frame ({last:.3f} s)")
    check_time_order(tel)
    _window_check(tel, flight, checks, info, t0, t1, flight.telemetry)
    n = int(math.floor((t1 - t0) * frames.fps + 1e-6)) + 1
    if n < 2:
        raise FlightError(f"{info.path}: trim_in_s..trim_out_s: the episode has fewer than 2 frames at {frames.fps:g} Hz")
    tv = t0 + np.arange(n) / frames.fps
    tl = tv + flight.offset_s
    xyz = tel.local()
    pos = np.stack([np.interp(tl, tel.t, xyz[:, i]) for i in range(3)], axis=1)
    target = target_enu(flight, tel, checks)
    d = target - pos
    look_yaw = np.arctan2(d[:, 1], d[:, 0])
    look_pitch = np.arctan2(d[:, 2], np.hypot(d[:, 0], d[:, 1]))
    yaw = np.interp(tl, tel.t, np.unwrap(tel.yaw)) if tel.yaw is not None else look_yaw
    pitch = np.interp(tl, tel.t, tel.pitch) if tel.pitch is not None else look_pitch
    attitude = {(True, True): "log", (True, False): "log yaw, gimbal pitch aimed at the target",
                (False, True): "yaw aimed at the target, log gimbal pitch",
                (False, False): "aimed at the target (the log has no attitude)"}[(tel.yaw is not None, tel.pitch is not None)]
    yaw = (yaw + np.pi) % (2 * np.pi) - np.pi
    poses = [Pose(float(p[0]), float(p[1]), float(p[2]), float(y), float(g)) for p, y, g in zip(pos, yaw, pitch)]
    return Aligned(tv, poses, target, attitude)
