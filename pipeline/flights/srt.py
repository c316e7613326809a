"""DJI SRT sidecars, both families, parsed by field name.

- Per-second (Phantom 3/4, early Mavic): ``HOME(lon,lat) YYYY.MM.DD hh:mm:ss``, then
  ``GPS(lon,lat,n) BAROMETER:h``, then exposure fields. Longitude first; BAROMETER is the height
  above the take-off point; GPS rounded to 4 decimals.
- Per-frame (Mini 3/4, Air 2S, Mavic 3): ``FrameCnt: n, DiffTime: 33ms`` (or ``SrtCnt : n``), a
  timestamp line, then bracketed fields ``[latitude: ..] [longitude: ..] [rel_alt: .. abs_alt: ..]
  [gb_yaw: .. gb_pitch: .. gb_roll: ..] [focal_len: ..]``, inside ``<font>`` tags.

Spacing around colons, field order, tags and which fields appear vary by model and firmware, so
every cue is reduced to a ``{name: value}`` map and read by name. A cue's time is its SRT start
time (video time). A cue with a 0, 0 fix (before GPS lock) is kept out of the samples and counted;
the importer refuses an episode that begins before the lock.
"""
from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from .telemetry import FlightError, Telemetry, compass_to_yaw, hms

_TIME = re.compile(r"(\d+):(\d+):(\d+)[,.](\d+)\s*-->\s*(\d+):(\d+):(\d+)[,.](\d+)")
_TAG = re.compile(r"<[^>]*>")
_PAIR = re.compile(r"([A-Za-z_][A-Za-z_0-9]*)\s*:\s*([-+]?\d+(?:\.\d+)?(?:/[-+]?\d+(?:\.\d+)?)?)")
_HOME = re.compile(r"HOME\s*\(\s*([-+\d.]+)\s*,\s*([-+\d.]+)\s*\)")
_GPS = re.compile(r"GPS\s*\(\s*([-+\d.]+)\s*,\s*([-+\d.]+)\s*(?:,\s*([-+\d.]+)\s*)?\)")
# names firmware uses for one quantity (DJI's own "longtitude" included)
_ALIASES = {"longtitude": "longitude", "lat": "latitude", "lon": "longitude", "altitude": "rel_alt",
            "barometer": "barometer", "srtcnt": "framecnt"}


class Cue:
    __slots__ = ("index", "start", "end", "fields", "text")

    def __init__(self, index: int, start: float, end: float, fields: dict, text: str):
        self.index, self.start, self.end, self.fields, self.text = index, start, end, fields, text

    def name(self) -> str:
        return f"cue {self.index} ({hms(self.start)})"


def _seconds(h, m, s, frac) -> float:
    return int(h) * 3600 + int(m) * 60 + int(s) + int(frac) / 10 ** len(frac)


def _fields(text: str) -> dict:
    out = {}
    m = _HOME.search(text)
    if m:
        out["home_longitude"], out["home_latitude"] = float(m.group(1)), float(m.group(2))
    m = _GPS.search(text)
    if m:
        out["longitude"], out["latitude"] = float(m.group(1)), float(m.group(2))
        text = text[:m.start()] + text[m.end():]
    for name, value in _PAIR.findall(text):
        key = name.lower()
        key = _ALIASES.get(key, key)
        if "/" in value:       # shutter 1/1000.0
            continue
        out.setdefault(key, float(value))
    return out


def read_cues(path: str | Path) -> list[Cue]:
    """Every cue of an SRT file, its text stripped of tags and reduced to named numbers."""
    p = Path(path)
    try:
        raw = p.read_bytes().decode("utf-8-sig", errors="replace")
    except OSError as e:
        raise FlightError(f"{p}: cannot read ({e.strerror})") from None
    blocks = re.split(r"\r?\n\s*\r?\n", raw.replace("\r\n", "\n").strip())
    cues = []
    for b in blocks:
        lines = [ln.strip() for ln in b.split("\n") if ln.strip()]
        if len(lines) < 2:
            continue
        m = _TIME.search(lines[1]) or _TIME.search(lines[0])
        if not m:
            continue
        try:
            index = int(lines[0])
        except ValueError:
            index = len(cues) + 1
        text = _TAG.sub(" ", " ".join(lines[2:] if _TIME.search(lines[1]) else lines[1:]))
        cues.append(Cue(index, _seconds(*m.groups()[:4]), _seconds(*m.groups()[4:]), _fields(text), text))
    if not cues:
        raise FlightError(f"{p}: no SRT cues found (expected 'N', 'hh:mm:ss,mmm --> hh:mm:ss,mmm' and text lines)")
    return cues


def parse_srt(path: str | Path, altitude: str = "auto") -> Telemetry:
    p = Path(path)
    cues = read_cues(p)
    per_second = any("home_latitude" in c.fields for c in cues) or any("GPS" in c.text for c in cues)
    family = "srt/per-second" if per_second else "srt/per-frame"
    alt_field = {"auto": ("barometer", "rel_alt") if per_second else ("rel_alt", "barometer"),
                 "relative": ("rel_alt",), "barometer": ("barometer",), "absolute": ("abs_alt",)}[altitude]
    chosen = next((f for f in alt_field if any(f in c.fields for c in cues)), alt_field[0])
    t, lat, lon, up, yaw, pitch, names = [], [], [], [], [], [], []
    before_lock, home, focal = [], None, 0.0
    has_yaw = any("gb_yaw" in c.fields for c in cues)
    has_pitch = any("gb_pitch" in c.fields for c in cues)
    for c in cues:
        f = c.fields
        for need in ("latitude", "longitude", chosen):
            if need not in f:
                raise FlightError(f"{p}: {c.name()}: missing field '{need}' ({family} cue: {c.text.strip()[:80]!r})")
        if has_yaw and "gb_yaw" not in f:
            raise FlightError(f"{p}: {c.name()}: missing field 'gb_yaw' (other cues of the file have it)")
        if has_pitch and "gb_pitch" not in f:
            raise FlightError(f"{p}: {c.name()}: missing field 'gb_pitch' (other cues of the file have it)")
        if f["latitude"] == 0.0 and f["longitude"] == 0.0:
            before_lock.append(c)
            continue
        if home is None and "home_latitude" in f and not (f["home_latitude"] == 0 and f["home_longitude"] == 0):
            home = (f["home_latitude"], f["home_longitude"])
        if not focal and f.get("focal_len"):
            focal = f["focal_len"]
        t.append(c.start)
        lat.append(f["latitude"])
        lon.append(f["longitude"])
        up.append(f[chosen])
        yaw.append(f.get("gb_yaw", 0.0))
        pitch.append(f.get("gb_pitch", 0.0))
        names.append(c.name())
    if chosen == "abs_alt" and up:
        up = list(np.asarray(up) - up[0])     # absolute altitude, minus the first fix's (the take-off)
    if focal > 200:     # some firmware writes focal_len x10 (240 for 24 mm)
        focal /= 10.0
    tel = Telemetry(str(p), family, np.asarray(t, float), names, lat=np.asarray(lat), lon=np.asarray(lon),
                    up=np.asarray(up, float),
                    yaw=compass_to_yaw(yaw) if has_yaw else None,
                    pitch=np.radians(np.asarray(pitch, float)) if has_pitch else None,
                    home=home, focal_35mm=focal, altitude_source=chosen)
    tel.notes = {"cues": len(cues), "cues_before_gps_lock": len(before_lock),
                 "first_fix_s": round(float(t[0]), 3) if t else None,
                 "video_end_s": round(max(c.end for c in cues), 3)}
    if before_lock:
        tel.notes["before_lock"] = [before_lock[0].name(), before_lock[-1].name()]
    if not t:
        raise FlightError(f"{p}: {cues[0].name()}: latitude/longitude: every cue is a 0, 0 fix (no GPS lock in "
                          f"the whole file)")
    return tel
