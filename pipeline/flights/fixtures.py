"""Real-flight fixtures made from the project's own simulation.

``simulate`` flies a simulated trajectory (``pipeline.trajectory.plan_flight`` in a scene of a
dataset spec, at the video's frame rate) and renders every frame with ``pipeline.world``.
``write_flight`` then writes what a pilot would bring home: the frames as an H.264 MP4 (PyAV) and
the poses as telemetry in one of the formats, with the quantisation and noise of real logs:

- ``srt-frame``: a per-frame DJI cue (``<font>`` tags, ``FrameCnt``/``DiffTime``, bracketed
  fields with mixed spacing), GPS to 6 decimals with 0.3 m noise, ``rel_alt`` to 3 decimals,
  ``gb_yaw`` as a compass heading to 0.1 degree, and 0, 0 fixes for the first ``lock_s`` seconds;
- ``srt-second``: the older per-second cue, GPS rounded to 4 decimals (about 11 m), ``BAROMETER``
  to 0.1 m, no attitude;
- ``ulog``: a PX4 ULog written in the ULog format (pyulog's own writer only re-writes a log it
  has parsed): ``vehicle_local_position`` (NED) at 50 Hz, ``vehicle_attitude`` and
  ``gimbal_device_attitude_status`` quaternions, starting ``ulog_lead_s`` before the video;
- ``csv``: 10 Hz rows of time, lat/lon/alt, compass heading and gimbal pitch.

The geodetic origin (``ORIGIN``) is the simulated world's (0, 0, 0); the log's home point is the
first fix (the ULog's reference is the origin itself), so an imported pose equals the simulated
pose less ``home_xy`` of the written flight.
"""
from __future__ import annotations

import math
import struct
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..geometry import Camera, Pose
from .telemetry import enu_to_geodetic, enu_to_ned

ORIGIN = (47.397742, 8.545594)     # a field near Zurich
FORMATS = ("srt-frame", "srt-second", "ulog", "csv")


@dataclass
class SimFlight:
    poses: list[Pose]          # at ``fps``, video time k / fps
    frames: list[np.ndarray]
    fps: float
    target: np.ndarray         # world metres
    category: str

    @property
    def duration_s(self) -> float:
        return len(self.poses) / self.fps

    def pose_at(self, t: np.ndarray) -> np.ndarray:
        """(N, 5) x, y, z, yaw, pitch interpolated at video times ``t``."""
        k = np.arange(len(self.poses)) / self.fps
        a = np.array([[p.x, p.y, p.z, p.yaw, p.pitch] for p in self.poses])
        a[:, 3] = np.unwrap(a[:, 3])
        return np.stack([np.interp(t, k, a[:, i]) for i in range(5)], axis=1)


def simulate(spec_path: str | Path = "manifests/smoke.yaml", fps: float = 15.0, seconds: float = 6.0,
             camera: Camera = Camera(width=192, height=108, fov_deg=40.0), distance: float = 14.0) -> SimFlight:
    """A flight toward the first target of the spec's first scene, rendered at ``fps``."""
    from ..spec import load_spec
    from ..stage import RunContext, units_of
    from ..trajectory import plan_flight
    import tempfile
    spec = load_spec(spec_path)
    unit = units_of(spec)[0]
    with tempfile.TemporaryDirectory() as tmp:
        ctx = RunContext(spec, tmp)
        target = ctx.target(unit)
        world = ctx.world(unit.plan)
        c = np.asarray(target.centre, dtype=np.float64)
        start = Pose.looking_at(c + np.array([distance * 0.8, distance * 0.6, 6.0]), c)
        end = Pose.looking_at(c + np.array([3.0, -1.5, 2.0]), c)
        uav = spec.uav
        f = plan_flight(start, end, c, uav, fps)
        poses = f.poses[: int(seconds * fps)] if seconds else f.poses
        frames = [world.render(p, camera).rgb for p in poses]
        ctx.close()
    return SimFlight(poses, frames, fps, c, target.category)


def write_mp4(path: Path, frames: list[np.ndarray], fps: float) -> None:
    import av
    from fractions import Fraction
    with av.open(str(path), "w") as c:
        s = c.add_stream("libx264", rate=Fraction(fps).limit_denominator(1000))
        s.width, s.height = frames[0].shape[1], frames[0].shape[0]
        s.pix_fmt = "yuv420p"
        s.options = {"crf": "18", "preset": "veryfast"}
        for img in frames:
            for pkt in s.encode(av.VideoFrame.from_ndarray(np.ascontiguousarray(img), format="rgb24")):
                c.mux(pkt)
        for pkt in s.encode():
            c.mux(pkt)


def _srt_time(t: float) -> str:
    ms = int(round(t * 1000))
    return f"{ms // 3_600_000:02d}:{ms // 60_000 % 60:02d}:{ms // 1000 % 60:02d},{ms % 1000:03d}"


def _geodetic(xy_up: np.ndarray):
    return enu_to_geodetic(xy_up, *ORIGIN)


def srt_per_frame(sim: SimFlight, rng: np.random.Generator, lock_s: float = 0.5, noise_m: float = 0.3) -> str:
    a = sim.pose_at(np.arange(len(sim.poses)) / sim.fps)
    enu = a[:, :3] + np.c_[rng.normal(0, noise_m, (len(a), 2)), np.zeros(len(a))]
    lat, lon, _ = _geodetic(np.c_[enu[:, :2], np.zeros(len(a))])
    out = []
    for k in range(len(a)):
        t0, t1 = k / sim.fps, (k + 1) / sim.fps
        locked = t0 >= lock_s
        heading = (90.0 - math.degrees(a[k, 3])) % 360.0
        heading = heading - 360.0 if heading > 180 else heading
        spacing = " : " if k % 2 else ": "          # firmware writes both
        fields = [f"[iso{spacing}100]", "[shutter : 1/1000.0]", "[fnum : 280]", "[ev : 0]", "[focal_len : 24.00]",
                  f"[latitude: {lat[k] if locked else 0.0:.6f}]", f"[longitude: {lon[k] if locked else 0.0:.6f}]",
                  f"[rel_alt: {enu[k, 2] + rng.normal(0, 0.05):.3f} abs_alt: {enu[k, 2] + 412.0:.3f}]",
                  f"[gb_yaw: {heading:.1f} gb_pitch: {math.degrees(a[k, 4]):.1f} gb_roll: 0.0]"]
        out.append(f"{k + 1}\n{_srt_time(t0)} --> {_srt_time(t1)}\n"
                   f"<font size=\"28\">FrameCnt: {k + 1}, DiffTime: {1000 / sim.fps:.0f}ms\n"
                   f"2024-05-18 10:{k // int(60 * sim.fps):02d}:{(k / sim.fps) % 60:06.3f}\n"
                   + " ".join(fields) + " </font>\n")
    return "\n".join(out)


def srt_per_second(sim: SimFlight, rng: np.random.Generator) -> str:
    dur = sim.duration_s
    n = int(math.ceil(dur - 1e-9))
    a = sim.pose_at(np.arange(n, dtype=float))
    lat, lon, _ = _geodetic(np.c_[a[:, :2], np.zeros(n)])
    hlat, hlon = lat[0], lon[0]
    out = []
    for k in range(n):
        out.append(f"{k + 1}\n{_srt_time(k)} --> {_srt_time(min(k + 1, dur))}\n"
                   f"HOME({hlon:.4f},{hlat:.4f}) 2016.09.04 15:{k // 60:02d}:{k % 60:02d}\n"
                   f"GPS({lon[k]:.4f},{lat[k]:.4f},16) BAROMETER:{a[k, 2] + rng.normal(0, 0.05):.1f}\n"
                   f"ISO:100 Shutter:500 EV:0 Fnum:2.8\n")
    return "\n".join(out)


SECOND_RECORDING_SHIFT = (40.0, -25.0)     # metres east, north: where the second recording of a sidecar flies


def second_recording(sim: SimFlight, t: np.ndarray) -> np.ndarray:
    """(N, 5) poses of the second recording that ``srt_two_recordings`` appends: the flight flown
    backwards, ``SECOND_RECORDING_SHIFT`` away, at video time ``t`` of its own clock."""
    a = sim.pose_at(np.clip(sim.duration_s - 1.0 / sim.fps - np.asarray(t, float), 0.0, None))
    a[:, :2] += SECOND_RECORDING_SHIFT
    return a


def _per_second_cues(a: np.ndarray, rng: np.random.Generator, dur: float, home, lost=()) -> list[str]:
    lat, lon, _ = _geodetic(np.c_[a[:, :2], np.zeros(len(a))])
    hlat, hlon = home if home is not None else (lat[0], lon[0])
    out = []
    for k in range(len(a)):
        gps = "N/A,N/A,7" if k in lost else f"{lon[k]:.4f},{lat[k]:.4f},16"
        out.append(f"{k + 1}\n{_srt_time(k)} --> {_srt_time(min(k + 1, dur))}\n"
                   f"HOME({hlon:.4f},{hlat:.4f}) 2016.09.04 15:{k // 60:02d}:{k % 60:02d}\n"
                   f"GPS({gps}) BAROMETER:{a[k, 2] + rng.normal(0, 0.05):.1f}\n"
                   f"ISO:100 Shutter:500 EV:0 Fnum:2.8\n")
    return out


def srt_two_recordings(sim: SimFlight, rng: np.random.Generator) -> str:
    """An older-family sidecar holding two recordings one after the other, as a camera that kept
    one file across a stop writes it: the flight (cues 1..n), then ``second_recording`` with its
    cue numbers and times starting again at 1 and 00:00:00."""
    dur = sim.duration_s
    n = int(math.ceil(dur - 1e-9))
    first = _per_second_cues(sim.pose_at(np.arange(n, dtype=float)), rng, dur, None)
    second = _per_second_cues(second_recording(sim, np.arange(n, dtype=float)), rng, dur, None)
    return "\n".join(first + second)


def srt_lost_fix(sim: SimFlight, rng: np.random.Generator, lost=(3,)) -> str:
    """The older-family sidecar with ``N/A`` fixes at the cues ``lost`` (0-based), after lock."""
    dur = sim.duration_s
    n = int(math.ceil(dur - 1e-9))
    return "\n".join(_per_second_cues(sim.pose_at(np.arange(n, dtype=float)), rng, dur, None, lost))


# Real-world SRT layouts beyond the two above, written from the facts of each firmware's format
# (``pipeline.flights.srt`` describes them): name -> what it imitates.
SRT_LAYOUTS = {
    "mini": "DJI Mini / Mini 2 / Air 2 (early DJI Fly): one line a second, GPS (lon, lat, n), D, H, H.S, V.S; "
            "CRLF, a UTF-8 BOM, n/a before the fix, a blank last cue",
    "matrice": "DJI Matrice (DJI Pilot): a date line and GPS(lat,lon,0.0M) BAROMETER:h M, once a second",
    "p4rtk": "Phantom 4 RTK: one line a second with HOME (lon, lat, alt), F.PRY and G.PRY (gimbal pitch, roll, yaw) "
             "in degrees",
    "mavic2": "Mavic 2 / Air 2S (older firmware): per frame, SrtCnt, [longtitude], absolute [altitude], focal_len in "
              "tenths, dzoom_ratio in ten-thousandths, [Drone: Yaw:..]",
    "mini3": "Mini 3 / Mini 4 / Mavic 3 (DJI Fly): per frame, FrameCnt, fields over two lines, [dzoom_ratio: 1.00], "
             "rel_alt and abs_alt, gb_yaw/gb_pitch, CRLF",
}
HOME_ALT = 412.0     # the take-off point's absolute altitude in the fixtures (m)
# what real logs vary in: every SRT layout, and PX4 logs without a gimbal, with only global
# position and the older mount topic, and with both positions and a local origin set late
VARIANTS = tuple(f"srt-{k}" for k in SRT_LAYOUTS) + ("ulog-local+attitude", "ulog-global+attitude+mount",
                                                       "ulog-local+global+attitude+gimbal")


def _track(sim: SimFlight, rng: np.random.Generator, t: np.ndarray, noise_m: float):
    """Poses at ``t`` with horizontal GPS noise: (pose rows, noisy ENU, lat, lon, compass heading)."""
    a = sim.pose_at(t)
    enu = a[:, :3] + np.c_[rng.normal(0, noise_m, (len(t), 2)), np.zeros(len(t))]
    lat, lon, _ = _geodetic(np.c_[enu[:, :2], np.zeros(len(t))])
    heading = (90.0 - np.degrees(a[:, 3])) % 360.0
    return a, enu, lat, lon, np.where(heading > 180, heading - 360.0, heading)


def srt_layout(sim: SimFlight, rng: np.random.Generator, layout: str) -> str:
    """The flight's sidecar in one of ``SRT_LAYOUTS``, as that firmware writes it."""
    per_frame = layout in ("mavic2", "mini3")
    n = len(sim.poses) if per_frame else int(math.ceil(sim.duration_s - 1e-9))
    dt = 1.0 / sim.fps if per_frame else 1.0
    t = np.arange(n) * dt
    a, enu, lat, lon, heading = _track(sim, rng, t, 0.3 if per_frame else 0.0)
    hs = np.r_[0.0, np.hypot(*np.diff(enu[:, :2], axis=0).T) / dt]
    vs = np.r_[0.0, np.diff(enu[:, 2]) / dt]
    cues = []
    for k in range(n):
        head = f"{k + 1}\n{_srt_time(t[k])} --> {_srt_time(t[k] + dt)}\n"
        pitch = math.degrees(a[k, 4])
        if layout == "mini":
            gps = "n/a, n/a, 4" if k == 0 else f"{lon[k]:.4f}, {lat[k]:.4f}, 19"
            dist = "n/a" if k == 0 else f"{math.hypot(enu[k, 0] - enu[1, 0], enu[k, 1] - enu[1, 1]):.2f}m"
            body = (f"F/2.8, SS 206.59, ISO 100, EV 0, DZOOM 1.000, GPS ({gps}), D {dist}, H {enu[k, 2]:.2f}m, "
                    f"H.S {hs[k]:.2f}m/s, V.S {vs[k]:.2f}m/s \n")
        elif layout == "matrice":
            body = (f"2022.06.21 16:06:{17 + k:02d}\nGPS({lat[k]:.4f},{lon[k]:.4f},0.0M) "
                    f"BAROMETER:{enu[k, 2]:.1f}M\n")
        elif layout == "p4rtk":
            body = (f"F/5.6, SS 400, ISO 100, EV 0, GPS ({lon[k]:.6f}, {lat[k]:.6f}, 15), HOME ({lon[0]:.6f}, "
                    f"{lat[0]:.6f}, {HOME_ALT:.2f}m), D {math.hypot(*(enu[k, :2] - enu[0, :2])):.2f}m, "
                    f"H {enu[k, 2]:.2f}m, H.S {hs[k]:.2f}m/s, V.S {vs[k]:.2f}m/s, F.PRY (2.7\u00b0, -7.0\u00b0, "
                    f"{heading[k]:.1f}\u00b0), G.PRY ({pitch:.1f}\u00b0, 0.0\u00b0, {heading[k]:.1f}\u00b0)\n")
        elif layout == "mavic2":
            locked = t[k] >= 0.5
            la, lo, alt = (lat[k], lon[k], HOME_ALT + enu[k, 2]) if locked else (0.0, 0.0, 0.0)
            us = int(round(t[k] * 1e6)) + 774_808
            body = (f"<font size=\"36\">SrtCnt : {k + 1}, DiffTime : {1000 * dt:.0f}ms\n"
                    f"2022-08-07 13:40:{40 + us // 1_000_000:02d},{us // 1000 % 1000:03d},{us % 1000:03d}\n"
                    f"[iso : 100] [shutter : 1/80.0] [fnum : 280] [ev : 0] [ct : 5744] [color_md : default] "
                    f"[focal_len : 240] [dzoom_ratio: 10000, delta:0],[latitude: {la:.6f}] [longtitude: {lo:.6f}] "
                    f"[altitude: {alt:.6f}] [Drone: Yaw:{heading[k]:.1f}, Pitch:0.8, Roll:-1.6] </font>\n")
        elif layout == "mini3":
            body = (f"<font size=\"28\">FrameCnt: {k + 1}, DiffTime: {1000 * dt:.0f}ms\n"
                    f"2024-08-07 12:34:{24 + t[k]:06.3f}\n"
                    f"[iso: 100] [shutter: 1/3200.0] [fnum: 1.7] [ev: 0] [color_md: default] [focal_len: 24.00] "
                    f"[dzoom_ratio: 1.00], [latitude: {lat[k]:.6f}] [longitude: {lon[k]:.6f}]\n"
                    f"[rel_alt: {enu[k, 2]:.3f} abs_alt: {HOME_ALT + enu[k, 2]:.3f}] [gb_yaw: {heading[k]:.1f} "
                    f"gb_pitch: {pitch:.1f} gb_roll: 0.0] [ct: 5310] </font>\n")
        else:
            raise ValueError(f"unknown SRT layout {layout!r} (one of {', '.join(SRT_LAYOUTS)})")
        cues.append(head + body)
    text = "\n".join(cues)
    if layout == "mini":      # a blank cue at the end, CRLF line endings and a byte-order mark
        text = "\ufeff" + (text + f"\n{n + 1}\n{_srt_time(n * dt)} --> {_srt_time(n * dt)}\n\n").replace("\n", "\r\n")
    elif layout == "mini3":
        text = text.replace("\n", "\r\n")
    return text


def csv_log(sim: SimFlight, rng: np.random.Generator, rate: float = 10.0, noise_m: float = 0.2) -> str:
    t = np.arange(0, sim.duration_s - 1e-9, 1 / rate)
    a = sim.pose_at(t)
    enu = a[:, :3] + np.c_[rng.normal(0, noise_m, (len(t), 2)), np.zeros(len(t))]
    lat, lon, _ = _geodetic(np.c_[enu[:, :2], np.zeros(len(t))])
    rows = ["time_s,lat,lon,alt,heading_deg,gimbal_pitch_deg"]
    for k in range(len(t)):
        rows.append(f"{t[k]:.3f},{lat[k]:.7f},{lon[k]:.7f},{enu[k, 2]:.2f},"
                    f"{(90.0 - math.degrees(a[k, 3])) % 360.0:.2f},{math.degrees(a[k, 4]):.2f}")
    return "\n".join(rows) + "\n"


# -- ULog (the format's definitions and data messages, as PX4 writes them) ----------------------
_ULOG_MAGIC = b"ULog\x01\x12\x35"


def _msg(kind: bytes, payload: bytes) -> bytes:
    return struct.pack("<HB", len(payload), kind[0]) + payload


def _quat(yaw_ned: float, pitch: float) -> list[float]:
    """ZYX quaternion (w, x, y, z) of yaw about down, then pitch (nose up positive, FRD)."""
    cy, sy = math.cos(yaw_ned / 2), math.sin(yaw_ned / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    return [cy * cp, -sy * sp, cy * sp, sy * cp]


ULOG_TOPICS = ("local", "attitude", "gimbal")     # what a PX4 log with a gimbal holds; also "global", "mount"


GPS_EVERY = 5           # the receiver's topics at a fifth of the log's rate (10 Hz at 50 Hz)


def ulog_bytes(sim: SimFlight, rng: np.random.Generator, lead_s: float = 5.0, rate: float = 50.0,
               noise_m: float = 0.05, boot_us: int = 20_000_000, topics: tuple[str, ...] = ULOG_TOPICS,
               origin_after_s: float = 0.0, home_alt: float = 412.0, local_valid: bool = True) -> bytes:
    """A PX4 ULog of the flight: ``topics`` picks which of ``vehicle_local_position`` ("local",
    NED from the origin, with ``xy_valid``/``xy_global`` flags), ``vehicle_global_position``
    ("global"), the receiver's ``vehicle_gps_position`` ("gps": older PX4, 1e-7 degrees and mm)
    or ``sensor_gps`` ("sensor_gps": newer, degrees and metres), at ``GPS_EVERY``-th of the rate
    with no 3D fix in its first sample, ``vehicle_attitude``,
    ``gimbal_device_attitude_status`` ("gimbal") or the older ``mount_orientation`` ("mount") it
    holds. ``origin_after_s``: the local frame's geodetic origin (``ref_lat``/``ref_lon``) is 0 for
    that long from the log's start, as before the EKF's first fix. ``local_valid`` False: the
    local position never becomes valid (``xy_valid``, ``z_valid`` 0 and no origin in every sample),
    as in a log whose estimator never fused GPS."""
    t_video = np.arange(0, sim.duration_s - 1e-9, 1 / rate)
    a = sim.pose_at(t_video)
    enu = a[:, :3] + rng.normal(0, noise_m, (len(a), 3))
    ned = enu_to_ned(enu)
    lat, lon, h = _geodetic(enu)
    yaw_ned = np.radians(90.0) - a[:, 3]
    t_log = lead_s + t_video
    ts = (boot_us + t_log * 1e6).astype(np.uint64)

    def ref(k):
        return ORIGIN if t_log[k] >= origin_after_s and local_valid else (0.0, 0.0)

    def fix(k):         # fix type and satellites: no fix in the receiver's first sample, then 3D fixes
        return (3, 11 + k % 3) if k else (0, 3)

    table = {
        "local": ("vehicle_local_position", "uint64_t timestamp;bool xy_valid;bool z_valid;bool xy_global;float x;"
                                            "float y;float z;float heading;double ref_lat;double ref_lon;float ref_alt;",
                  lambda k: struct.pack("<Q???ffffddf", int(ts[k]), local_valid, local_valid, ref(k) != (0.0, 0.0),
                                        *ned[k], float(yaw_ned[k]), *ref(k), home_alt)),
        "gps": ("vehicle_gps_position", "uint64_t timestamp;int32_t lat;int32_t lon;int32_t alt;uint8_t fix_type;"
                                        "uint8_t satellites_used;",
                lambda k: None if k % GPS_EVERY else struct.pack(
                    "<QiiiBB", int(ts[k]), *(int(round(v * 1e7)) for v in (lat[k], lon[k])),
                    int(round((h[k] + home_alt) * 1000)), *fix(k))),
        "sensor_gps": ("sensor_gps", "uint64_t timestamp;double latitude_deg;double longitude_deg;"
                                     "double altitude_msl_m;uint8_t fix_type;uint8_t satellites_used;",
                       lambda k: None if k % GPS_EVERY else struct.pack(
                           "<QdddBB", int(ts[k]), float(lat[k]), float(lon[k]), float(h[k]) + home_alt, *fix(k))),
        "global": ("vehicle_global_position", "uint64_t timestamp;double lat;double lon;float alt;",
                   lambda k: struct.pack("<Qddf", int(ts[k]), float(lat[k]), float(lon[k]), float(h[k]) + home_alt)),
        "attitude": ("vehicle_attitude", "uint64_t timestamp;float[4] q;",
                     lambda k: struct.pack("<Q4f", int(ts[k]), *_quat(float(yaw_ned[k]), 0.0))),
        "gimbal": ("gimbal_device_attitude_status", "uint64_t timestamp;float[4] q;",
                   lambda k: struct.pack("<Q4f", int(ts[k]), *_quat(float(yaw_ned[k]), float(a[k, 4])))),
        "mount": ("mount_orientation", "uint64_t timestamp;float[3] attitude_euler_angle;",
                  lambda k: struct.pack("<Q3f", int(ts[k]), 0.0, float(a[k, 4]), float(yaw_ned[k]))),
    }
    chosen = [table[k] for k in topics]
    out = bytearray(_ULOG_MAGIC + b"\x01" + struct.pack("<Q", boot_us))
    out += _msg(b"B", bytes(40))    # flag bits: nothing incompatible, no appended data
    for name, fmt, _ in chosen:
        out += _msg(b"F", f"{name}:{fmt}".encode())
    info = b"char[6] sys_name"
    out += _msg(b"I", bytes([len(info)]) + info + b"fixtur")
    for i, (name, _, _) in enumerate(chosen):
        out += _msg(b"A", struct.pack("<BH", 0, i) + name.encode())
    for k in range(len(ts)):
        for i, (_, _, pack) in enumerate(chosen):
            data = pack(k)
            if data is not None:
                out += _msg(b"D", struct.pack("<H", i) + data)
    return bytes(out)


@dataclass
class WrittenFlight:
    video: Path
    telemetry: Path
    format: str              # the flights file's format field
    home_xy: np.ndarray      # world xy of the log's home point
    offset_s: float
    trim_in_s: float
    extra: dict = field(default_factory=dict)    # more fields of the flight's entry (e.g. home_altitude_m)


def write_flight(sim: SimFlight, folder: Path, kind: str, seed: int = 0, video: Path | None = None) -> WrittenFlight:
    """The MP4 (once per folder unless given) and one telemetry file of ``kind``."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(seed)
    if video is None:
        video = folder / "flight.mp4"
        if not video.exists():
            write_mp4(video, sim.frames, sim.fps)
    first_xy = np.array([sim.poses[0].x, sim.poses[0].y])
    if kind == "srt-frame":
        p = folder / "flight_frame.SRT"
        p.write_text(srt_per_frame(sim, rng))
        lock_k = int(math.ceil(0.5 * sim.fps))     # the first fix is the home point
        return WrittenFlight(video, p, "srt", np.array([sim.poses[lock_k].x, sim.poses[lock_k].y]), 0.0, 1.0)
    if kind == "srt-second":
        p = folder / "flight_second.SRT"
        p.write_text(srt_per_second(sim, rng))
        return WrittenFlight(video, p, "srt", first_xy, 0.0, 0.0)
    if kind == "srt-two-recordings":
        p = folder / "DJI_two_recordings.SRT"
        p.write_text(srt_two_recordings(sim, rng))
        return WrittenFlight(video, p, "srt", first_xy, 0.0, 0.0)
    if kind == "srt-lost-fix":
        p = folder / "DJI_lost_fix.SRT"
        p.write_text(srt_lost_fix(sim, rng))
        return WrittenFlight(video, p, "srt", first_xy, 0.0, 0.0)
    if kind == "csv":
        p = folder / "flight.csv"
        p.write_text(csv_log(sim, rng))
        return WrittenFlight(video, p, "csv", first_xy, 0.0, 0.0)
    if kind == "ulog":
        p = folder / "flight.ulg"
        p.write_bytes(ulog_bytes(sim, rng))
        return WrittenFlight(video, p, "ulog", np.zeros(2), 5.0, 0.0)
    if kind.startswith("ulog-never-valid"):     # ulog-never-valid+gps, ulog-never-valid+sensor_gps
        topics = ("local", "attitude") + tuple(kind.split("+")[1:])
        p = folder / f"flight_never_valid_{'_'.join(topics[2:]) or 'nogps'}.ulg"
        p.write_bytes(ulog_bytes(sim, rng, topics=topics, local_valid=False))
        home = sim.pose_at(np.array([GPS_EVERY / 50.0]))[0, :2]      # the receiver's first 3D fix
        return WrittenFlight(video, p, "ulog", home, 5.0, 0.0, {"home_altitude_m": HOME_ALT})
    if kind.startswith("ulog-"):     # ulog-local+attitude, ulog-global+attitude+mount, ...
        topics = tuple(kind[5:].split("+"))
        p = folder / f"flight_{'_'.join(topics)}.ulg"
        p.write_bytes(ulog_bytes(sim, rng, topics=topics, origin_after_s=2.0))
        if "local" in topics:
            return WrittenFlight(video, p, "ulog", np.zeros(2), 5.0, 0.0)
        # only global fixes: home is the first, its absolute altitude the take-off point's
        return WrittenFlight(video, p, "ulog", first_xy, 5.0, 0.0, {"home_altitude_m": HOME_ALT})
    if kind.startswith("srt-") and kind[4:] in SRT_LAYOUTS:
        layout = kind[4:]
        p = folder / f"DJI_{layout}.SRT"
        p.write_bytes(srt_layout(sim, rng, layout).encode("utf-8"))
        first = {"mini": 1.0, "mavic2": math.ceil(0.5 * sim.fps) / sim.fps}.get(layout, 0.0)   # the first fix
        x, y = sim.pose_at(np.array([first]))[0, :2]
        extra = {"home_altitude_m": HOME_ALT} if layout == "mavic2" else {}
        return WrittenFlight(video, p, "srt", np.array([x, y]), 0.0, math.ceil(first), extra)
    raise ValueError(f"unknown fixture kind {kind!r} (one of {', '.join(FORMATS)})")


def flights_yaml(sim: SimFlight, written: dict[str, WrittenFlight], folder: Path, qa: list[dict] | None = None,
                 trim_out_s: float = 0.0) -> Path:
    """A flights file listing the written flights, the target at its true geodetic position."""
    import yaml
    lat, lon, _ = _geodetic(np.array([[sim.target[0], sim.target[1], 0.0]]))
    flights = []
    for fid, w in written.items():
        flights.append({"id": fid, "video": str(Path(w.video).relative_to(folder)),
                        "telemetry": str(Path(w.telemetry).relative_to(folder)), "format": w.format,
                        "target": {"category": sim.category, "lat": float(lat[0]), "lon": float(lon[0]),
                                   "alt": float(sim.target[2])},
                        "offset_s": w.offset_s, "trim_in_s": w.trim_in_s, "trim_out_s": trim_out_s, **w.extra,
                        "qa": qa if qa is not None else [
                            {"category": "Attribute Recognition", "question": f"What colour is the {sim.category}?",
                             "answer": "red"}]})
    p = Path(folder) / "flights.yaml"
    p.write_text(yaml.safe_dump({"name": "fixture-flights", "frames": {"width": 96, "height": 96},
                                 "splits": {"val": 0.0, "test": 0.0}, "flights": flights}, sort_keys=False))
    return p


def main(argv=None) -> int:
    """``python -m pipeline.flights.fixtures OUT``: one simulated flight in every format, and its
    flights file (the README's worked example)."""
    import argparse
    ap = argparse.ArgumentParser(prog="python -m pipeline.flights.fixtures", description=main.__doc__)
    ap.add_argument("out", help="folder for the MP4, the four logs and flights.yaml")
    ap.add_argument("--spec", default="manifests/smoke.yaml", help="the dataset spec whose first target is flown to")
    ap.add_argument("--variants", action="store_true",
                    help="also the real-world layouts: " + ", ".join(VARIANTS))
    args = ap.parse_args(argv)
    sim = simulate(args.spec)
    out = Path(args.out)
    kinds = FORMATS + (VARIANTS if args.variants else ())
    written = {k.replace("-", "_").replace("+", "_"): write_flight(sim, out, k) for k in kinds}
    print(flights_yaml(sim, written, out))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
