"""What every telemetry parser returns, and the frame conventions between the logs and the toolkit.

The toolkit's world frame is z-up with yaw counter-clockwise from +x (``pipeline.geometry``); for
real flights +x is east and +y north (ENU at the flight's home point). The logs speak otherwise:

- a compass heading ``psi_c`` (DJI ``gb_yaw``, a CSV's ``heading_deg``) is clockwise from north,
  so ``psi = 90 deg - psi_c`` (``compass_to_yaw``);
- PX4's local frame is NED: ENU is (y, x, -z) of it (``ned_to_enu``), and a NED yaw (clockwise from
  north, about down) is a compass heading in radians (``ned_yaw_to_yaw``);
- geodetic fixes become ENU metres through ``pymap3d.geodetic2enu`` (``geodetic_to_enu``).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


class FlightError(Exception):
    """A flight that cannot become an episode: one message naming the file, the cue or time, and
    the field. The importer reports it and skips the flight."""


def compass_to_yaw(heading_deg):
    """Compass heading (degrees, 0 = north, clockwise) -> toolkit yaw (radians, CCW from east)."""
    psi = np.radians(90.0 - np.asarray(heading_deg, dtype=np.float64))
    return (psi + np.pi) % (2 * np.pi) - np.pi


def ned_yaw_to_yaw(yaw_ned_rad):
    """A yaw about NED's down axis (0 = north, clockwise; PX4 ``heading``) -> toolkit yaw."""
    return compass_to_yaw(np.degrees(np.asarray(yaw_ned_rad, dtype=np.float64)))


def ned_to_enu(xyz_ned) -> np.ndarray:
    """(N, 3) north-east-down metres -> east-north-up metres."""
    a = np.atleast_2d(np.asarray(xyz_ned, dtype=np.float64))
    return np.stack([a[:, 1], a[:, 0], -a[:, 2]], axis=1)


def enu_to_ned(xyz_enu) -> np.ndarray:
    """The inverse of ``ned_to_enu`` (the same swap)."""
    return ned_to_enu(xyz_enu)


def geodetic_to_enu(lat, lon, up, home_lat: float, home_lon: float) -> np.ndarray:
    """Fixes (degrees; ``up`` metres above the home point) -> (N, 3) ENU metres at home."""
    import pymap3d
    e, n, u = pymap3d.geodetic2enu(np.asarray(lat, float), np.asarray(lon, float), np.asarray(up, float),
                                   home_lat, home_lon, 0.0)
    return np.stack([np.atleast_1d(e), np.atleast_1d(n), np.atleast_1d(u)], axis=1)


def enu_to_geodetic(enu, home_lat: float, home_lon: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    import pymap3d
    a = np.atleast_2d(np.asarray(enu, dtype=np.float64))
    lat, lon, h = pymap3d.enu2geodetic(a[:, 0], a[:, 1], a[:, 2], home_lat, home_lon, 0.0)
    return np.atleast_1d(lat), np.atleast_1d(lon), np.atleast_1d(h)


def quat_to_yaw_pitch(q_wxyz) -> tuple[np.ndarray, np.ndarray]:
    """PX4 attitude quaternions (w, x, y, z; body FRD -> NED) -> (toolkit yaw, body pitch) in
    radians: the ZYX Euler yaw about down, converted; pitch positive nose-up."""
    q = np.atleast_2d(np.asarray(q_wxyz, dtype=np.float64))
    w, x, y, z = q[:, 0], q[:, 1], q[:, 2], q[:, 3]
    yaw_ned = np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    pitch = np.arcsin(np.clip(2 * (w * y - z * x), -1.0, 1.0))
    return ned_yaw_to_yaw(yaw_ned), pitch


@dataclass
class Telemetry:
    """One log, parsed: samples at times ``t`` (seconds on the log's clock; for an SRT, video time).

    Position is either geodetic (``lat``, ``lon`` degrees and ``up`` metres above the home point)
    or already local ENU (``enu``); ``yaw`` (toolkit convention) and ``pitch`` (gimbal, radians,
    negative down) are None where the log has no attitude: the importer then aims the camera at
    the target and says so in the provenance."""

    path: str
    parser: str                                  # "srt/per-frame", "srt/per-second", "ulog", "csv"
    t: np.ndarray
    cues: list[str]                              # how a message names each sample ("cue 12 (00:00:11.000)")
    lat: np.ndarray | None = None
    lon: np.ndarray | None = None
    up: np.ndarray | None = None
    enu: np.ndarray | None = None
    yaw: np.ndarray | None = None
    pitch: np.ndarray | None = None
    home: tuple[float, float] | None = None      # (lat, lon) of the take-off point, where known
    focal_35mm: float = 0.0                      # the SRT's focal_len, 35 mm-equivalent
    altitude_source: str = ""
    notes: dict = field(default_factory=dict)    # provenance details (e.g. cues before GPS lock)
    lost: list = field(default_factory=list)     # (time, name, reading) of samples whose fix was lost after lock

    def __len__(self) -> int:
        return len(self.t)

    def local(self) -> np.ndarray:
        """(N, 3) ENU metres at the home point (the first fix where the log names none)."""
        if self.enu is not None:
            return self.enu
        home = self.home or (float(self.lat[0]), float(self.lon[0]))
        self.home = home
        return geodetic_to_enu(self.lat, self.lon, self.up, *home)

    def select(self, keep: np.ndarray) -> "Telemetry":
        """The samples where ``keep`` is true."""
        def take(a):
            return None if a is None else np.asarray(a)[keep]
        return Telemetry(self.path, self.parser, self.t[keep], [c for c, k in zip(self.cues, keep) if k],
                         take(self.lat), take(self.lon), take(self.up), take(self.enu), take(self.yaw),
                         take(self.pitch), self.home, self.focal_35mm, self.altitude_source, dict(self.notes),
                         list(self.lost))


def hms(t: float) -> str:
    """Seconds as hh:mm:ss.mmm, the way a message names a time."""
    ms = int(round(t * 1000))
    return f"{ms // 3_600_000:02d}:{ms // 60_000 % 60:02d}:{ms // 1000 % 60:02d}.{ms % 1000:03d}"

