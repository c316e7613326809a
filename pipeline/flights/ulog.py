"""PX4 ULog, read with ``pyulog``.

Position, the first of these that has one (every source passed over is named in the
provenance, with why):

- ``vehicle_local_position`` (``x, y, z`` metres NED from ``ref_lat``/``ref_lon``) where
  ``xy_valid`` and ``z_valid`` are set, with a global origin (the first sample with a
  ``ref_lat``/``ref_lon``: the EKF sets it at the first GPS fix);
- ``vehicle_global_position`` (``lat, lon, alt``; altitude made relative to the first fix);
- the receiver's own fixes, for a log whose estimator never had a valid position:
  ``vehicle_gps_position`` (older PX4: ``lat``/``lon`` in 1e-7 degrees, ``alt`` in mm,
  ``fix_type``, ``satellites_used``) or ``sensor_gps`` (newer: ``latitude_deg``,
  ``longitude_deg``, ``altitude_msl_m``), fields read by name and their scale checked; samples
  without a 3D fix (``fix_type`` below 3) are left out;
- the local position without a global origin (the target must then be given in local metres).

With ``altitude: absolute`` only the geodetic sources are used. A log with none of them is
refused with each topic's reason: which validity flag failed, in how many samples. Yaw:
``vehicle_attitude`` quaternions (body FRD -> NED), else the local position's ``heading``. Gimbal
pitch: ``gimbal_device_attitude_status`` quaternions, else ``mount_orientation``'s
``attitude_euler_angle[1]`` (older PX4), where the vehicle has a gimbal; without one the importer
aims the camera at the target. Samples without a valid position are left out, so a long loss is
reported as a gap. Times are microseconds since boot, taken from the log's start.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from .telemetry import FlightError, Telemetry, hms, ned_to_enu, ned_yaw_to_yaw, quat_to_yaw_pitch

GPS_TOPICS = ("vehicle_gps_position", "sensor_gps")
TOPICS = ["vehicle_local_position", "vehicle_global_position", *GPS_TOPICS, "vehicle_attitude",
          "gimbal_device_attitude_status", "mount_orientation"]
MIN_FIX_TYPE = 3        # a 3D fix (PX4's fix_type: 0-1 none, 2 2D, 3 3D, 4 DGPS, 5-6 RTK)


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


def _good_quats(q: np.ndarray) -> np.ndarray:
    """Rows that are unit quaternions (a gimbal that has not reported yet writes zeros or NaN)."""
    n = np.linalg.norm(q, axis=1)
    return np.isfinite(n) & (np.abs(n - 1.0) < 0.1)


def _local_reference(local: dict) -> tuple[float, float] | None:
    """The geodetic origin of the local frame: the first sample that has one (the EKF sets it at
    the first GPS fix; before that ``ref_lat``/``ref_lon`` are 0)."""
    if "ref_lat" not in local or "ref_lon" not in local:
        return None
    lat, lon = np.asarray(local["ref_lat"], float), np.asarray(local["ref_lon"], float)
    ok = np.isfinite(lat) & np.isfinite(lon) & ((lat != 0) | (lon != 0))
    if "xy_global" in local:
        ok &= np.asarray(local["xy_global"]) != 0
    i = np.flatnonzero(ok)
    return (float(lat[i[0]]), float(lon[i[0]])) if len(i) else None


def _flag_failures(data: dict, flags: tuple[str, ...], n: int) -> tuple[np.ndarray, list[str]]:
    """Rows where every flag present is set, and a note per flag that failed somewhere."""
    keep, why = np.ones(n, bool), []
    for flag in flags:
        if flag in data:
            bad = np.asarray(data[flag]) == 0
            keep &= ~bad
            if bad.any():
                why.append(f"{flag} 0 in {int(bad.sum())} of {n} samples")
    return keep, why


def _local(p: Path, local: dict, t_start: int):
    """(telemetry or None, reference or None, why not usable)."""
    topic = "vehicle_local_position"
    ts = _field(p, local, topic, "timestamp")
    ned = np.stack([_field(p, local, topic, k) for k in ("x", "y", "z")], axis=1)
    keep, why = _flag_failures(local, ("xy_valid", "z_valid"), len(ts))
    nan = ~np.all(np.isfinite(ned), axis=1)
    if nan.any():
        why.append(f"x, y or z NaN in {int(nan.sum())} of {len(ts)} samples")
    keep &= ~nan
    ref = _local_reference(local)
    if ref is None:
        why.append("ref_lat/ref_lon 0 in every sample (no global origin)")
    if keep.sum() < 2:
        return None, ref, why
    tel = Telemetry(str(p), "ulog", (ts[keep] - t_start) / 1e6, [], enu=ned_to_enu(ned[keep]),
                    altitude_source=f"{topic}.z")
    tel.home = ref
    tel.notes = {"samples_without_position": int((~keep).sum())}
    return tel, ref, why


def _geodetic(p: Path, topic: str, ts, lat, lon, alt, keep, t_start, home_altitude_m, alt_name: str) -> Telemetry:
    keep = keep & np.isfinite(lat) & np.isfinite(lon) & np.isfinite(alt) & ((lat != 0) | (lon != 0))
    alt = alt[keep]
    base = home_altitude_m if home_altitude_m is not None else float(alt[0])
    tel = Telemetry(str(p), "ulog", (ts[keep] - t_start) / 1e6, [], lat=lat[keep], lon=lon[keep], up=alt - base,
                    altitude_source=f"{topic}.{alt_name} minus " + ("home_altitude_m" if home_altitude_m is not None
                                                                     else "the first fix"))
    tel.notes = {"samples_without_position": int((~keep).sum())}
    return tel


def _global(p: Path, glob: dict, t_start: int, home_altitude_m):
    topic = "vehicle_global_position"
    ts = _field(p, glob, topic, "timestamp")
    lat, lon, alt = (_field(p, glob, topic, k) for k in ("lat", "lon", "alt"))
    keep, why = _flag_failures(glob, ("lat_lon_valid", "alt_valid"), len(ts))
    fix = np.isfinite(lat) & np.isfinite(lon) & ((lat != 0) | (lon != 0))
    if not fix.any():
        why.append(f"no sample has a fix (lat, lon 0 or NaN in all {len(ts)})")
    if (keep & fix).sum() < 2:
        return None, why
    return _geodetic(p, topic, ts, lat, lon, alt, keep, t_start, home_altitude_m, "alt"), why


def _scaled(p: Path, topic: str, data: dict, names: tuple[str, str], limit: float) -> tuple[np.ndarray, str]:
    """A GPS coordinate in degrees from whichever field the log has: ``*_deg`` in degrees, or the
    older integer field in 1e-7 degrees; the scale is checked against the coordinate's range."""
    deg, raw = names
    if deg in data:
        v, name, scale = np.asarray(data[deg], np.float64), deg, 1.0
    elif raw in data:
        a = np.asarray(data[raw])
        # an integer field is 1e-7 degrees; a float one written in degrees stays within the range
        scale = 1e-7 if a.dtype.kind in "iu" or np.nanmax(np.abs(a.astype(np.float64)), initial=0) > limit else 1.0
        v, name = a.astype(np.float64) * scale, raw
    else:
        raise FlightError(f"{p}: topic {topic}: missing field '{deg}' (or '{raw}' in 1e-7 degrees)")
    if np.nanmax(np.abs(v), initial=0) > limit:
        raise FlightError(f"{p}: topic {topic}: field '{name}': values up to {np.nanmax(np.abs(v)):g} after scaling "
                          f"by {scale:g}: not a coordinate in degrees (beyond {limit:g})")
    return v, f"{name}" + (" (1e-7 degrees)" if scale != 1.0 else "")


def _gps(p: Path, topic: str, gps: dict, t_start: int, home_altitude_m):
    """The receiver's fixes (``vehicle_gps_position`` or ``sensor_gps``), where they are 3D fixes."""
    ts = _field(p, gps, topic, "timestamp")
    lat, lat_name = _scaled(p, topic, gps, ("latitude_deg", "lat"), 90.0)
    lon, _ = _scaled(p, topic, gps, ("longitude_deg", "lon"), 180.0)
    if "altitude_msl_m" in gps:
        alt, alt_name = np.asarray(gps["altitude_msl_m"], np.float64), "altitude_msl_m"
    elif "alt" in gps:
        a = np.asarray(gps["alt"])
        alt, alt_name = (a * 1e-3, "alt (mm)") if a.dtype.kind in "iu" else (a.astype(np.float64), "alt")
    else:
        raise FlightError(f"{p}: topic {topic}: missing field 'altitude_msl_m' (or 'alt' in mm)")
    why = []
    keep = np.ones(len(ts), bool)
    if "fix_type" in gps:
        low = np.asarray(gps["fix_type"]) < MIN_FIX_TYPE
        keep &= ~low
        if low.any():
            why.append(f"fix_type below {MIN_FIX_TYPE} (no 3D fix) in {int(low.sum())} of {len(ts)} samples")
    fix = keep & np.isfinite(lat) & np.isfinite(lon) & ((lat != 0) | (lon != 0))
    if fix.sum() < 2:
        why.append(f"fewer than two 3D fixes in {len(ts)} samples")
        return None, why
    tel = _geodetic(p, topic, ts, lat, lon, alt, keep, t_start, home_altitude_m, alt_name)
    tel.notes["gps_fields"] = f"{lat_name}, {alt_name}"
    if "satellites_used" in gps:
        sats = np.asarray(gps["satellites_used"])[fix]
        tel.notes["satellites_used"] = [int(sats.min()), int(np.median(sats)), int(sats.max())]
    return tel, why


def _position(p: Path, ulog, altitude: str, home_altitude_m) -> tuple[Telemetry, str, dict, dict | None]:
    """The position source (module docstring's order): (telemetry, topic, why the others were
    passed over, the local position's data for the heading)."""
    t_start = ulog.start_timestamp
    local, glob = _topic(ulog, "vehicle_local_position"), _topic(ulog, "vehicle_global_position")
    passed: dict[str, str] = {}
    local_tel = None
    if local is not None and altitude in ("auto", "relative"):
        local_tel, ref, why = _local(p, local, t_start)
        if local_tel is not None and ref is not None:
            return local_tel, "vehicle_local_position", passed, local
        passed["vehicle_local_position"] = "; ".join(why) or "no valid sample"
    elif local is not None:
        passed["vehicle_local_position"] = "present, but altitude: absolute needs a geodetic altitude"
    else:
        passed["vehicle_local_position"] = "not in the log"
    sources = [("vehicle_global_position", glob, lambda d: _global(p, d, t_start, home_altitude_m))]
    sources += [(g, _topic(ulog, g), lambda d, g=g: _gps(p, g, d, t_start, home_altitude_m)) for g in GPS_TOPICS]
    for topic, data, read in sources:
        if data is None:
            passed[topic] = "not in the log"
            continue
        tel, why = read(data)
        if tel is not None:
            return tel, topic, passed, local
        passed[topic] = "; ".join(why)
    if local_tel is not None:
        local_tel.notes["reference"] = "none (no global origin in the log: give the target as local metres)"
        return local_tel, "vehicle_local_position", passed, local
    raise FlightError(f"{p}: no valid position in the log (altitude: {altitude}): "
                      + "; ".join(f"{t}: {why}" for t, why in passed.items()))


def parse_ulog(path: str | Path, altitude: str = "auto", home_altitude_m: float | None = None) -> Telemetry:
    from pyulog import ULog
    p = Path(path)
    if altitude == "barometer":
        raise FlightError(f"{p}: altitude: barometer: a ULog's height is read from vehicle_local_position.z "
                          f"(relative, auto) or a geodetic altitude (absolute)")
    try:
        ulog = ULog(str(p), TOPICS)
    except Exception as e:   # pyulog raises plain exceptions for files that are not ULog
        raise FlightError(f"{p}: not a readable ULog file ({type(e).__name__}: {e})") from None
    t_start = ulog.start_timestamp
    tel, topic, passed, local = _position(p, ulog, altitude, home_altitude_m)
    notes = dict(tel.notes)
    if passed:
        notes["position_passed_over"] = passed
    if len(tel.t) < 2:
        raise FlightError(f"{p}: topic {topic}: fewer than two samples with a position")
    tel.cues = [f"{topic} sample {i} ({hms(t)})" for i, t in enumerate(tel.t)]
    att = _topic(ulog, "vehicle_attitude")
    attitude_topic = ""
    if att is not None:
        q = _quats(p, att, "vehicle_attitude")
        ok = _good_quats(q)
        if ok.sum() >= 1:
            ta = (_field(p, att, "vehicle_attitude", "timestamp")[ok] - t_start) / 1e6
            yaw, _ = quat_to_yaw_pitch(q[ok])
            tel.yaw = np.interp(tel.t, ta, np.unwrap(yaw))
            attitude_topic = "vehicle_attitude"
    if tel.yaw is None and local is not None and "heading" in local:
        ts = (_field(p, local, "vehicle_local_position", "timestamp") - t_start) / 1e6
        h = _field(p, local, "vehicle_local_position", "heading")
        ok = np.isfinite(h)
        if ok.any():
            tel.yaw = np.interp(tel.t, ts[ok], np.unwrap(ned_yaw_to_yaw(h[ok])))
            attitude_topic = "vehicle_local_position.heading"
    gimbal_topic = ""
    gim = _topic(ulog, "gimbal_device_attitude_status")
    if gim is not None:
        q = _quats(p, gim, "gimbal_device_attitude_status")
        ok = _good_quats(q)
        if ok.any():
            tg = (_field(p, gim, "gimbal_device_attitude_status", "timestamp")[ok] - t_start) / 1e6
            _, gpitch = quat_to_yaw_pitch(q[ok])
            tel.pitch = np.interp(tel.t, tg, gpitch)
            gimbal_topic = "gimbal_device_attitude_status"
    mount = _topic(ulog, "mount_orientation") if tel.pitch is None else None
    if mount is not None and "attitude_euler_angle[1]" in mount:
        tm = (_field(p, mount, "mount_orientation", "timestamp") - t_start) / 1e6
        mp = _field(p, mount, "mount_orientation", "attitude_euler_angle[1]")
        ok = np.isfinite(mp)
        if ok.any():
            tel.pitch = np.interp(tel.t, tm[ok], mp[ok])
            gimbal_topic = "mount_orientation"
    tel.notes = dict(notes, samples=len(tel.t), first_fix_s=round(float(tel.t[0]), 3), position_topic=topic,
                     attitude_topic=attitude_topic, gimbal_topic=gimbal_topic)
    return tel
