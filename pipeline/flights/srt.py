"""DJI SRT sidecars, both families and the layouts firmware writes them in, parsed by field name.

- **Per-second** (Phantom 3/4, Inspire, early Mavic; DJI GO 4): ``HOME(lon,lat) YYYY.MM.DD
  hh:mm:ss``, then ``GPS(lon,lat,n) BAROMETER:h``, then exposure fields (``ISO:100 Shutter:60
  EV:0 Fnum:F2.2``). Longitude first, ``n`` the satellite count; BAROMETER is the height above
  the take-off point; GPS rounded to 4 decimals; one cue a second, sometimes starting at 1 s.
  Enterprise firmware (Matrice) writes ``GPS(lat,lon,0.0M) BAROMETER:0.3M``: latitude first, the
  third value an altitude with its unit.
- **One-line** (Mavic Mini, Mini 2, Air 2 early DJI Fly; P4 RTK): ``F/2.8, SS 206.59, ISO 100,
  EV 0, [DZOOM 1.000,] GPS (lon, lat, n), [HOME (lon, lat, h),] D 24.12m, H 6.20m, H.S 0.00m/s,
  V.S 0.00m/s[, F.PRY (p, r, y), G.PRY (p, r, y)]``: ``H`` is the height above take-off, ``D`` the
  distance from home, ``G.PRY`` the gimbal's pitch, roll and yaw (degrees); ``n/a`` before a fix.
  It ticks once a second like the older cue, so it is read as that family.
- **Per-frame** (Mavic 2/3, Air 2S, Mini 3/4, Avata; DJI Fly): ``FrameCnt: n, DiffTime: 33ms``
  (or ``SrtCnt : n``), a timestamp line, then bracketed fields ``[latitude: ..] [longitude: ..]
  [rel_alt: .. abs_alt: ..] [gb_yaw: .. gb_pitch: .. gb_roll: ..] [focal_len: ..]
  [dzoom_ratio: ..]`` inside ``<font>`` tags. Older firmware writes ``[longtitude : ..]`` (sic),
  ``[altitude: ..]`` (absolute) instead of rel_alt, ``[focal_len : 240]`` in tenths of a
  millimetre, ``[dzoom_ratio: 10000, delta:0]`` in ten-thousandths, and ``[Drone: Yaw:..]``.

Spacing around colons, field order, tags, line endings (CRLF), a UTF-8 BOM, blank or truncated
cues at the end, and which fields appear vary by model and firmware, so every cue is reduced to a
``{name: value}`` map and read by name. A cue's time is its SRT start time (video time).

The whole file is checked before any cue is used: cue times must increase from the first cue to
the last. A file where the time goes back holds several recordings one after the other (the cue
numbers and times start again); the flights file's ``recording: N`` picks one (its cues alone are
the log, on their own clock), and without it the file is refused, naming the cue where the time
goes back. A cue without a fix (``0, 0`` or ``n/a``) is kept out of the samples and counted:
before the first fix it is *before GPS lock* (the importer refuses an episode that starts there);
after it the fix was *lost* (the gap it leaves is checked like any other, and named as a lost fix).

GPS tuples do not say their order, so ``gps_order: auto`` reads it from the log itself: a
magnitude above 90 is a longitude; else the third value's kind: an integer satellite count
(consumer firmware: longitude first) or an altitude with a unit or decimals (enterprise firmware:
latitude first). Only a log that says neither is read in the order that puts the fixes nearer
the flight's target. A target that is nearer the fixes read the other way than the way the
log's own evidence reads them is refused, naming both (the target's lat and lon swapped, most
likely). The flights file can name the order; the provenance says which was used and why.
"""
from __future__ import annotations

import math
import re
from pathlib import Path

import numpy as np

from .telemetry import FlightError, Telemetry, compass_to_yaw, geodetic_to_enu, hms

_NUM = r"[-+]?\d+(?:\.\d+)?"
_TIME = re.compile(r"(\d+):(\d+):(\d+)[,.](\d+)\s*-->\s*(\d+):(\d+):(\d+)[,.](\d+)")
_TAG = re.compile(r"<[^>]*>")
_PAIR = re.compile(rf"([A-Za-z_][A-Za-z_0-9]*)\s*:\s*({_NUM}(?:/{_NUM})?|n/a)", re.I)
_TUPLE = re.compile(r"\b(HOME|GPS|G\.PRY|F\.PRY|BAROMETER)\s*\(([^)]*)\)", re.I)
# the one-line layout's unit-suffixed fields: "D 24.12m", "H 6.20m", "H.S 0.00m/s" (also "H=1.5m")
_OSD = re.compile(rf"(?<![\w.])(H\.S|V\.S|D|H|HB)(?:\s+|\s*=\s*)({_NUM}|n/a)", re.I)
_ALIASES = {"longtitude": "longitude", "lat": "latitude", "lon": "longitude", "lng": "longitude",
            "hb": "barometer", "srtcnt": "framecnt", "yaw": "drone_yaw", "pitch": "drone_pitch",
            "roll": "drone_roll", "h": "height", "d": "distance", "h.s": "h_speed", "v.s": "v_speed"}
# which field gives the height, by the ``altitude`` the flights file asks for ("absolute": minus home)
_ALTITUDE_FIELDS = {"relative": ("rel_alt", "height"), "barometer": ("barometer",),
                    "absolute": ("abs_alt", "altitude")}
_AUTO = {"srt/per-second": ("barometer", "height", "rel_alt", "abs_alt", "altitude"),
         "srt/per-frame": ("rel_alt", "height", "barometer", "abs_alt", "altitude")}


class Cue:
    __slots__ = ("index", "start", "end", "fields", "text", "recording")

    def __init__(self, index: int, start: float, end: float, fields: dict, text: str):
        self.index, self.start, self.end, self.fields, self.text = index, start, end, fields, text
        self.recording = 0           # set when the cue comes from recording N of a file that holds several

    def name(self) -> str:
        where = f"recording {self.recording}, " if self.recording else ""
        return f"{where}cue {self.index} ({hms(self.start)})"


def _seconds(h, m, s, frac) -> float:
    return int(h) * 3600 + int(m) * 60 + int(s) + int(frac) / 10 ** len(frac)


def _value(token: str) -> float:
    """A number with or without its unit ("0.0M", "-57.98m", "110.4°"); NaN for "n/a" or nothing."""
    m = re.match(rf"\s*({_NUM})", token)
    return float(m.group(1)) if m else math.nan


def _fields(text: str) -> dict:
    out: dict = {}
    for m in _TUPLE.finditer(text):
        name, parts = m.group(1).upper(), m.group(2).split(",")
        vals = [_value(p) for p in parts]
        if name in ("GPS", "HOME") and len(vals) >= 2:
            key = name.lower()
            out.setdefault(key, tuple(vals[:2]))
            if name == "GPS" and len(parts) >= 3:   # an altitude with its unit, or a satellite count
                out.setdefault("gps_third", parts[2].strip())
        elif name in ("G.PRY", "F.PRY") and len(vals) >= 3:
            pre = "gb" if name == "G.PRY" else "drone"
            for k, v in zip(("pitch", "roll", "yaw"), vals):
                out.setdefault(f"{pre}_{k}", v)
        elif name == "BAROMETER" and vals:
            out.setdefault("barometer", vals[0])
    text = _TUPLE.sub(" ", text)
    for name, value in _OSD.findall(text):
        out.setdefault(_ALIASES.get(name.lower(), name.lower()), _value(value))
    for name, value in _PAIR.findall(text):
        key = name.lower()
        key = _ALIASES.get(key, key)
        if "/" in value and value.lower() != "n/a":       # shutter 1/1000.0
            continue
        if key == "focal_len" and re.fullmatch(r"\d{3,}", value):
            out.setdefault("focal_len_tenths", True)      # "240": 24.0 mm
        out.setdefault(key, _value(value))
    return out


def _decode(p: Path) -> str:
    try:
        raw = p.read_bytes()
    except OSError as e:
        raise FlightError(f"{p}: cannot read ({e.strerror})") from None
    if raw[:2] in (b"\xff\xfe", b"\xfe\xff"):
        text = raw.decode("utf-16", errors="replace")
    else:
        text = raw.decode("utf-8-sig", errors="replace")
    return text.replace("\r\n", "\n").replace("\r", "\n")


def read_cues(path: str | Path) -> list[Cue]:
    """Every cue of an SRT file with text, its tags stripped and its fields reduced to named numbers.

    A cue starts at its time line (``hh:mm:ss,mmm --> hh:mm:ss,mmm``); the index line before it,
    where there is one, numbers it. Blank lines are not relied on, so a cue whose text holds a
    blank line, or a file without blank lines between cues, reads the same; a cue without text
    (the blank cue some firmware writes last) is left out."""
    p = Path(path)
    lines = [ln.strip() for ln in _decode(p).split("\n")]
    starts = [i for i, ln in enumerate(lines) if _TIME.search(ln)]
    cues = []
    for n, i in enumerate(starts):
        end = starts[n + 1] if n + 1 < len(starts) else len(lines)
        body = lines[i + 1:end]
        if n + 1 < len(starts) and body and re.fullmatch(r"\d+", body[-1]):
            body = body[:-1]                         # the next cue's index
        index = int(lines[i - 1]) if i > 0 and re.fullmatch(r"\d+", lines[i - 1]) else len(cues) + 1
        text = _TAG.sub(" ", " ".join(ln for ln in body if ln)).strip()
        if not text:
            continue
        m = _TIME.search(lines[i])
        cues.append(Cue(index, _seconds(*m.groups()[:4]), _seconds(*m.groups()[4:]), _fields(text), text))
    if not cues:
        raise FlightError(f"{p}: no SRT cues found (expected 'N', 'hh:mm:ss,mmm --> hh:mm:ss,mmm' and text lines)")
    return cues


def recordings(cues: list[Cue]) -> list[list[Cue]]:
    """The file's cues cut where the time goes back: one list per recording."""
    runs = [[cues[0]]]
    for prev, c in zip(cues, cues[1:]):
        if c.start < prev.start:
            runs.append([c])
        else:
            runs[-1].append(c)
    return runs


def _one_recording(p: Path, cues: list[Cue], recording: int) -> tuple[list[Cue], dict]:
    """The cues of the recording the flights file names (0: the file must hold one), after
    checking that time increases over the whole file (see the module docstring)."""
    runs = recordings(cues)
    for run in runs:
        for prev, c in zip(run, run[1:]):
            if c.start <= prev.start:
                raise FlightError(f"{p}: {c.name()}: time does not increase ({hms(c.start)}, as {prev.name()}): "
                                  f"a repeated cue?")
    spans = "; ".join(f"{k}: cues {r[0].index}-{r[-1].index}, {hms(r[0].start)} to {hms(r[-1].end)}"
                      for k, r in enumerate(runs, 1))
    if len(runs) > 1 and not recording:
        c = runs[1][0]
        prev = runs[0][-1]
        restart = f", and the cue numbers start again at {c.index}" if c.index <= prev.index else ""
        raise FlightError(f"{p}: {c.name()} after {prev.name()}: time goes back{restart}: two recordings in one "
                          f"file? It holds {len(runs)} ({spans}): name the one that goes with this video in the "
                          f"flights file (recording: N, 1..{len(runs)})")
    if recording > len(runs):
        raise FlightError(f"{p}: recording: {recording}: the file holds {len(runs)} recording(s)"
                          + (f" ({spans})" if len(runs) > 1 else ""))
    if not recording:
        return cues, {}
    chosen = runs[recording - 1]
    if len(runs) > 1:
        for c in chosen:
            c.recording = recording
    return chosen, {"recording": f"{recording} of {len(runs)} (cues {chosen[0].index}-{chosen[-1].index})"}


def _third_kind(text: str) -> str | None:
    """What a GPS tuple's third value is: "satellites" (a small integer), "altitude" (a unit or
    decimals), or None (nothing readable)."""
    t = text.strip()
    if re.fullmatch(r"\d{1,2}", t):
        return "satellites"
    if re.fullmatch(rf"{_NUM}\s*[A-Za-z]*", t) and (re.search(r"[A-Za-z.]", t) or abs(float(_value(t))) >= 100):
        return "altitude"
    return None


def _nearest_km(pairs: np.ndarray, order: str, near) -> float:
    lat, lon = (pairs[:, 0], pairs[:, 1]) if order == "lat,lon" else (pairs[:, 1], pairs[:, 0])
    enu = geodetic_to_enu(lat, lon, np.zeros(len(pairs)), *near)
    return float(np.min(np.linalg.norm(enu[:, :2], axis=1))) / 1000.0


def _gps_order(p: Path, cues: list[Cue], wanted: str, near) -> tuple[str, str]:
    """Which of a GPS tuple's two values is the latitude, and why (``gps_order`` in the docstring)."""
    if wanted != "auto":
        return wanted, "the flights file's gps_order"
    pairs = np.array([c.fields[k] for c in cues for k in ("gps", "home") if k in c.fields], dtype=float)
    pairs = pairs[np.all(np.isfinite(pairs), axis=1) & np.any(pairs != 0, axis=1)]
    if not len(pairs):
        return "lon,lat", "no fix to judge by"
    first_big, second_big = bool((np.abs(pairs[:, 0]) > 90).any()), bool((np.abs(pairs[:, 1]) > 90).any())
    if first_big and second_big:
        raise FlightError(f"{p}: {next(c.name() for c in cues if 'gps' in c.fields)}: GPS: both values exceed 90 "
                          f"degrees: not a latitude and longitude")
    order = why = None
    if first_big != second_big:
        order, why = ("lon,lat" if first_big else "lat,lon"), "a value beyond 90 degrees is the longitude"
    else:
        thirds = [c.fields["gps_third"] for c in cues if "gps_third" in c.fields]
        kinds = {_third_kind(t) for t in thirds} - {None}
        if len(kinds) == 1:
            example = thirds[0]
            order, why = (("lon,lat", f"the third value ({example}) is an integer satellite count, as consumer "
                                      f"firmware writes it after lon, lat") if kinds == {"satellites"} else
                          ("lat,lon", f"the third value ({example!r}) is an altitude, as enterprise firmware "
                                      f"writes it after lat, lon"))
    if order is None:
        if near is None:
            return "lon,lat", "the consumer firmware's order (nothing in the log or the flights file says)"
        order = min(("lon,lat", "lat,lon"), key=lambda o: _nearest_km(pairs, o, near))
        return order, "the order that puts the fixes nearer the target (nothing in the log says)"
    if near is not None and first_big == second_big:    # (with a value beyond 90 the other order is no coordinate)
        other = "lat,lon" if order == "lon,lat" else "lon,lat"
        d_log, d_other = _nearest_km(pairs, order, near), _nearest_km(pairs, other, near)
        if d_other < d_log:
            raise FlightError(f"{p}: gps_order: auto: the log reads {order} ({why}), but the flights file's target "
                              f"(lat {near[0]}, lon {near[1]}) is {d_log:.1f} km from the nearest fix read that way "
                              f"and {d_other:.3f} km from it read {other}: the target's lat and lon swapped? Correct "
                              f"the target, or set gps_order where the log itself is at fault")
    return order, why


def _focal_35mm(f: dict) -> float:
    """The cue's 35 mm-equivalent focal length, digital zoom included (0: none written)."""
    focal = f.get("focal_len", 0.0)
    if not focal or not math.isfinite(focal):
        return 0.0
    if f.get("focal_len_tenths"):
        focal /= 10.0
    zoom = f.get("dzoom_ratio", f.get("dzoom", 1.0))
    if not math.isfinite(zoom) or zoom <= 0:
        zoom = 1.0
    if zoom >= 100:        # "10000": ten-thousandths
        zoom /= 10000.0
    return focal * zoom


def parse_srt(path: str | Path, altitude: str = "auto", gps_order: str = "auto", near=None,
              home_altitude_m: float | None = None, recording: int = 0) -> Telemetry:
    """One SRT sidecar as telemetry. ``near``: the target's (lat, lon), where the flights file gives
    it, to read an ambiguous GPS tuple and to check the order the log reads; ``home_altitude_m``:
    the take-off point's absolute altitude, for an absolute altitude field (default: the first
    fix's); ``recording``: which recording of a file that holds several (1, 2, ...; 0: one only)."""
    p = Path(path)
    cues, rec_notes = _one_recording(p, read_cues(p), recording)
    tuples = any("gps" in c.fields for c in cues)
    family = "srt/per-second" if tuples else "srt/per-frame"
    layout = ("GPS/D/H one-line" if any("height" in c.fields or "distance" in c.fields for c in cues)
              else "HOME/GPS/BAROMETER") if tuples else "bracketed"
    order, why = _gps_order(p, cues, gps_order, near) if tuples else ("", "")
    for c in cues:      # tuples become named fields
        f = c.fields
        for key, lat_key, lon_key in (("gps", "latitude", "longitude"), ("home", "home_latitude", "home_longitude")):
            if key in f:
                a, b = f[key]
                f.setdefault(lat_key, a if order == "lat,lon" else b)
                f.setdefault(lon_key, b if order == "lat,lon" else a)
    candidates = _AUTO[family] if altitude == "auto" else _ALTITUDE_FIELDS[altitude]
    chosen = next((k for k in candidates if any(k in c.fields for c in cues)), candidates[0])
    # a truncated last cue (the recording stopped mid-write) is dropped, not an error
    dropped_last = None
    if len(cues) > 1 and not all(k in cues[-1].fields for k in ("latitude", "longitude", chosen)):
        dropped_last = cues.pop().name()
    yaw_key = "gb_yaw" if any("gb_yaw" in c.fields for c in cues) else (
        "drone_yaw" if any("drone_yaw" in c.fields for c in cues) else None)
    has_pitch = any("gb_pitch" in c.fields for c in cues)
    t, lat, lon, up, yaw, pitch, names, focals = [], [], [], [], [], [], [], []
    no_fix, lost, home = [], [], None
    for c in cues:
        f = c.fields
        for need in ("latitude", "longitude", chosen):
            if need not in f:
                raise FlightError(f"{p}: {c.name()}: missing field '{need}' ({family} cue: {c.text[:100]!r})")
        la, lo = f["latitude"], f["longitude"]
        if not (math.isfinite(la) and math.isfinite(lo)) or (la == 0.0 and lo == 0.0):
            (lost if t else no_fix).append((c, "n/a" if not (math.isfinite(la) and math.isfinite(lo)) else "0, 0"))
            continue
        if not math.isfinite(f[chosen]):
            raise FlightError(f"{p}: {c.name()}: field '{chosen}': no value ({c.text[:100]!r})")
        hl, hn = f.get("home_latitude", math.nan), f.get("home_longitude", math.nan)
        if home is None and math.isfinite(hl) and math.isfinite(hn) and (hl, hn) != (0.0, 0.0):
            home = (hl, hn)
        focals.append(_focal_35mm(f))
        t.append(c.start)
        lat.append(la)
        lon.append(lo)
        up.append(f[chosen])
        yaw.append(f.get(yaw_key, math.nan) if yaw_key else math.nan)
        pitch.append(f.get("gb_pitch", math.nan))
        names.append(c.name())
    if not t:
        raise FlightError(f"{p}: {cues[0].name()}: latitude/longitude: no cue has a fix (0, 0 or n/a: no GPS lock "
                          f"in the whole file)")
    up = np.asarray(up, float)
    absolute = chosen in _ALTITUDE_FIELDS["absolute"]
    if absolute:
        up = up - (home_altitude_m if home_altitude_m is not None else up[0])
    notes = {**rec_notes, "cues": len(cues) + (dropped_last is not None), "cues_before_gps_lock": len(no_fix),
             "cues_without_fix_after_lock": len(lost),
             "first_fix_s": round(float(t[0]), 3), "video_end_s": round(max(c.end for c in cues), 3),
             "cue_period_s": round(float(np.median([c.end - c.start for c in cues])), 3), "layout": layout,
             "altitude_field": chosen + (f" minus {'home_altitude_m' if home_altitude_m is not None else 'the first fix'}"
                                         if absolute else "")}
    if tuples:
        notes["gps_order"] = f"{order} ({why})"
    if no_fix:
        notes["before_lock"] = [no_fix[0][0].name(), no_fix[-1][0].name(), no_fix[-1][1]]
    if dropped_last:
        notes["dropped_incomplete_last_cue"] = dropped_last
    yaw_arr, pitch_arr = _filled(yaw, t, notes, "yaw"), _filled(pitch, t, notes, "gimbal pitch")
    if yaw_key == "drone_yaw":
        notes["yaw_field"] = "the aircraft's yaw (no gimbal yaw in the file)"
    focal = next((v for v in focals if v), 0.0)
    nonzero = [v for v in focals if v]
    if nonzero and max(nonzero) > 1.01 * min(nonzero):
        notes["focal_35mm_range"] = [round(min(nonzero), 3), round(max(nonzero), 3)]
    tel = Telemetry(str(p), family, np.asarray(t, float), names, lat=np.asarray(lat), lon=np.asarray(lon), up=up,
                    yaw=compass_to_yaw(yaw_arr) if yaw_arr is not None else None,
                    pitch=np.radians(pitch_arr) if has_pitch and pitch_arr is not None else None,
                    home=home, focal_35mm=focal, altitude_source=notes["altitude_field"])
    tel.notes = notes
    tel.lost = [(c.start, c.name(), reading) for c, reading in lost]
    return tel


def _filled(values: list, t: list, notes: dict, what: str):
    """An attitude column with the cues that lack it interpolated from their neighbours (counted in
    the notes); None where no cue has it."""
    a = np.asarray(values, dtype=np.float64)
    ok = np.isfinite(a)
    if not ok.any():
        return None
    if not ok.all():
        notes[f"cues_without_{what.replace(' ', '_')}"] = int((~ok).sum())
        tt = np.asarray(t, float)
        a = np.interp(tt, tt[ok], np.unwrap(np.radians(a[ok])) if what == "yaw" else a[ok])
        if what == "yaw":
            a = np.degrees(a)
    return a
