"""A plain CSV log: the way in for any vehicle the other parsers do not know.

A header row names the columns (case and surrounding spaces do not matter, order is free):

==========================  ===========================================================
column                      meaning
==========================  ===========================================================
``time_s``                  seconds on the log's clock (the flight's ``offset_s`` aligns it)
``lat``, ``lon``, ``alt``   WGS84 degrees, metres above the take-off point; **or**
``east``, ``north``, ``up`` metres from the home point (ENU)
``heading_deg``             compass heading, 0 = north, clockwise; **or**
``yaw_deg``                 the toolkit's yaw, 0 = east, counter-clockwise
``gimbal_pitch_deg``        camera pitch, negative looking down (optional)
==========================  ===========================================================

Without a heading or a gimbal column the importer aims the camera at the target. Rows with
``lat`` = ``lon`` = 0 have no fix: before the first fix, before GPS lock; after it, a lost fix
(the gap it leaves is checked like any other). Time must increase from row to row over the file.
"""
from __future__ import annotations

import csv as _csv
import math
from pathlib import Path

import numpy as np

from .telemetry import FlightError, Telemetry, compass_to_yaw, hms


def _number(p: Path, row: int, name: str, text: str) -> float:
    try:
        v = float(text)
    except (TypeError, ValueError):
        raise FlightError(f"{p}: row {row}: field '{name}': not a number ({text!r})") from None
    if not math.isfinite(v):
        raise FlightError(f"{p}: row {row}: field '{name}': not finite ({text!r})")
    return v


def parse_csv(path: str | Path, altitude: str = "auto") -> Telemetry:
    p = Path(path)
    try:
        with open(p, newline="", encoding="utf-8-sig") as f:
            rows = list(_csv.reader(f))
    except (OSError, UnicodeDecodeError) as e:
        raise FlightError(f"{p}: cannot read as CSV ({e})") from None
    if len(rows) < 2:
        raise FlightError(f"{p}: needs a header row and at least one data row")
    header = [h.strip().lower() for h in rows[0]]
    col = {h: i for i, h in enumerate(header)}
    geodetic = "lat" in col or "lon" in col
    need = ["time_s"] + (["lat", "lon", "alt"] if geodetic else ["east", "north", "up"])
    for name in need:
        if name not in col:
            raise FlightError(f"{p}: header: missing field '{name}' (columns: {', '.join(header)})")
    yaw_col = "heading_deg" if "heading_deg" in col else ("yaw_deg" if "yaw_deg" in col else None)
    pitch_col = "gimbal_pitch_deg" if "gimbal_pitch_deg" in col else None
    wanted = need + [c for c in (yaw_col, pitch_col) if c]
    values, names, before_lock, lock_names, lost = [], [], 0, [], []
    for r, row in enumerate(rows[1:], start=2):
        if not any(cell.strip() for cell in row):
            continue
        vals = {}
        for name in wanted:
            cell = row[col[name]].strip() if col[name] < len(row) else ""
            if cell == "":
                raise FlightError(f"{p}: row {r}: missing field '{name}'")
            vals[name] = _number(p, r, name, cell)
        if geodetic and vals["lat"] == 0.0 and vals["lon"] == 0.0:
            if values:
                lost.append((vals["time_s"], f"row {r} ({hms(vals['time_s'])})", "0, 0"))
            else:
                before_lock += 1
                lock_names.append(f"row {r} ({hms(vals['time_s'])})")
            continue
        values.append(vals)
        names.append(f"row {r} ({hms(vals['time_s'])})")
    if not values:
        raise FlightError(f"{p}: no data rows with a position fix")

    def column(name):
        return np.array([v[name] for v in values], dtype=np.float64)

    yaw = None
    if yaw_col == "heading_deg":
        yaw = compass_to_yaw(column("heading_deg"))
    elif yaw_col == "yaw_deg":
        yaw = np.radians(column("yaw_deg"))
    tel = Telemetry(str(p), "csv", column("time_s"), names, yaw=yaw,
                    pitch=np.radians(column(pitch_col)) if pitch_col else None,
                    altitude_source="alt" if geodetic else "up")
    if geodetic:
        tel.lat, tel.lon, tel.up = column("lat"), column("lon"), column("alt")
    else:
        tel.enu = np.stack([column("east"), column("north"), column("up")], axis=1)
    tel.notes = {"rows": len(values) + before_lock + len(lost), "cues_before_gps_lock": before_lock,
                 "cues_without_fix_after_lock": len(lost), "first_fix_s": round(float(tel.t[0]), 3)}
    tel.lost = lost
    if lock_names:
        tel.notes["before_lock"] = [lock_names[0], lock_names[-1], "0, 0"]
    return tel
