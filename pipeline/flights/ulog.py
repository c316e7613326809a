"""PX4 ULog, read with ``pyulog``.

Position: ``vehicle_local_position`` (``x, y, z`` metres NED from ``ref_lat``/``ref_lon``), else
``vehicle_global_position`` (``lat, lon, alt``; altitude made relative to the first fix). Yaw:
``vehicle_attitude`` quaternions (body FRD -> NED), else the local position's ``heading``. Gimbal
pitch: ``gimbal_device_attitude_status`` where the vehicle has a gimbal; without one the importer
aims the camera at the target. Times are microseconds since boot, taken from the log's start.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from .telemetry import FlightError, Telemetry, hms, ned_to_enu, ned_yaw_to_yaw, quat_to_yaw_pitch

TOPICS = ["vehicle_local_position", "vehicle_global_position", "vehicle_attitude", "gimbal_device_attitude_status"]


def _topic(ulog, name):
    try:
        return ulog.get_dataset(name).data
    except (IndexError, KeyError, ValueError):
        return None


def _field(p: Path, data: dict, topic: str, name: str) -> np.ndarray:
    if name not in data:
        raise FlightError(f"{p}: topic {topic}: missing field '{name}'")
    return np.asarray(data[name], dtype=np.float64)


def _quats(p: Path, data: dict, topic: str) -> np.ndarray:
    return np.stack([_field(p, data, topic, f"q[{i}]") for i in range(4)], axis=1)


def parse_ulog(path: str | Path, altitude: str = "auto") -> Telemetry:
    from pyulog import ULog
    p = Path(path)
    try:
        ulog = ULog(str(p), TOPICS)
    except Exception as e:   # pyulog raises plain exceptions for files that are not ULog
        raise FlightError(f"{p}: not a readable ULog file ({type(e).__name__}: {e})") from None
    t_start = ulog.start_timestamp
    local = _topic(ulog, "vehicle_local_position")
    glob = _topic(ulog, "vehicle_global_position")
    if local is not None and "ref_lat" in local and altitude in ("auto", "relative"):
        ts = _field(p, local, "vehicle_local_position", "timestamp")
        ned = np.stack([_field(p, local, "vehicle_local_position", k) for k in ("x", "y", "z")], axis=1)
        tel = Telemetry(str(p), "ulog", (ts - t_start) / 1e6, [], enu=ned_to_enu(ned),
                        altitude_source="vehicle_local_position.z")
        lat0, lon0 = float(local["ref_lat"][0]), float(local["ref_lon"][0])
        tel.home = (lat0, lon0) if (lat0, lon0) != (0.0, 0.0) else None
        topic = "vehicle_local_position"
    elif glob is not None:
        ts = _field(p, glob, "vehicle_global_position", "timestamp")
        alt = _field(p, glob, "vehicle_global_position", "alt")
        tel = Telemetry(str(p), "ulog", (ts - t_start) / 1e6, [],
                        lat=_field(p, glob, "vehicle_global_position", "lat"),
                        lon=_field(p, glob, "vehicle_global_position", "lon"), up=alt - alt[0],
                        altitude_source="vehicle_global_position.alt - first fix")
        topic = "vehicle_global_position"
    else:
        raise FlightError(f"{p}: topic vehicle_local_position: missing (and no vehicle_global_position): the log "
                          f"has no position")
    tel.cues = [f"{topic} sample {i} ({hms(t)})" for i, t in enumerate(tel.t)]
    att = _topic(ulog, "vehicle_attitude")
    if att is not None:
        ta = (_field(p, att, "vehicle_attitude", "timestamp") - t_start) / 1e6
        yaw, _ = quat_to_yaw_pitch(_quats(p, att, "vehicle_attitude"))
        tel.yaw = np.interp(tel.t, ta, np.unwrap(yaw))
    elif local is not None and "heading" in local:
        tel.yaw = np.unwrap(ned_yaw_to_yaw(_field(p, local, "vehicle_local_position", "heading")))
    gim = _topic(ulog, "gimbal_device_attitude_status")
    if gim is not None:
        tg = (_field(p, gim, "gimbal_device_attitude_status", "timestamp") - t_start) / 1e6
        _, gpitch = quat_to_yaw_pitch(_quats(p, gim, "gimbal_device_attitude_status"))
        tel.pitch = np.interp(tel.t, tg, gpitch)
    tel.notes = {"samples": len(tel.t), "first_fix_s": round(float(tel.t[0]), 3), "position_topic": topic,
                 "attitude_topic": "vehicle_attitude" if att is not None else "",
                 "gimbal_topic": "gimbal_device_attitude_status" if gim is not None else ""}
    if len(tel.t) < 2:
        raise FlightError(f"{p}: topic {topic}: fewer than two samples")
    return tel
