"""Real flights as they come off real vehicles: the SRT layouts firmware writes in the wild, PX4
logs without a gimbal or with only global position, geodetic targets, end to end through the
documented flights file and the command line (import, verify, export to LeRobot)."""
from __future__ import annotations

import json
import math
import os
import subprocess
from pathlib import Path

import numpy as np
import pytest

from pipeline.flights import fixtures
from pipeline.flights.importer import poses_of
from pipeline.flights.srt import parse_srt, read_cues
from pipeline.flights.telemetry import FlightError
from pipeline.run_folder import RunFolder
from tests.conftest import fgeqa
from tests.test_flights import assert_gives_back

# Wild quirks in one file: a UTF-8 BOM, CRLF, <font> tags, both spacings around colons, the
# "longtitude" spelling, a timestamp line with commas, a cue before the lock, fields over two
# lines, a cue whose text holds a blank line, and a blank cue at the end.
PER_FRAME = (
    "\ufeff1\r\n00:00:00,000 --> 00:00:00,033\r\n<font size=\"28\">FrameCnt : 1, DiffTime : 33ms\r\n"
    "2023-01-06 18:56:48,380,821\r\n[iso : 100] [shutter : 1/60.0] [fnum : 280] [focal_len : 240] "
    "[latitude : 0.000000] [longtitude : 0.000000] [rel_alt: 0.000 abs_alt: 0.000] </font>\r\n\r\n"
    "2\r\n00:00:00,033 --> 00:00:00,066\r\n<font size=\"28\">FrameCnt: 2, DiffTime: 33ms\r\n"
    "2023-01-06 18:56:48.413\r\n[iso: 100] [shutter: 1/60.0] [latitude: 22.100000] [longitude : 113.500000]\r\n"
    "\r\n[rel_alt: 1.300 abs_alt: 37.5] [gb_yaw: -110.4 gb_pitch: -20.1 gb_roll: 0.0] </font>\r\n\r\n"
    "3\r\n00:00:01,033 --> 00:00:01,066\r\n<font size=\"28\">FrameCnt: 3, DiffTime: 33ms\r\n"
    "[latitude: 22.100010] [longitude: 113.500010] [rel_alt: 1.400 abs_alt: 37.6] [gb_yaw: -110.0 "
    "gb_pitch: -20.0 gb_roll: 0.0]</font>\r\n\r\n"
    "4\r\n00:00:01,066 --> 00:00:01,066\r\n\r\n")


def test_per_frame_srt_as_written_in_the_wild(tmp_path):
    p = tmp_path / "DJI_0001.SRT"
    p.write_bytes(PER_FRAME.encode("utf-8"))
    assert len(read_cues(p)) == 3                              # the blank last cue is no cue
    tel = parse_srt(p)
    assert tel.parser == "srt/per-frame" and len(tel) == 2 and tel.notes["cues_before_gps_lock"] == 1
    assert tel.t.tolist() == [0.033, 1.033]                    # "00:00:01,033": comma milliseconds
    assert (tel.lat[0], tel.lon[0], tel.up[0]) == (22.1, 113.5, 1.3)
    assert tel.yaw[0] == pytest.approx(math.radians(90 + 110.4 - 360)) and tel.pitch[0] == pytest.approx(math.radians(-20.1))
    assert tel.focal_35mm == 0.0        # the only focal_len is in the cue before the lock
    # absolute altitude on request: minus the take-off point's when the flights file gives it
    assert parse_srt(p, "absolute", home_altitude_m=36.0).up.tolist() == pytest.approx([1.5, 1.6])
    # a truncated last cue is dropped and said; a cue without latitude in the middle is an error
    p.write_bytes(PER_FRAME.replace("[latitude: 22.100010] ", "").encode())
    tel = parse_srt(p)
    assert len(tel) == 1 and tel.notes["dropped_incomplete_last_cue"] == "cue 3 (00:00:01.033)"
    p.write_bytes(PER_FRAME.replace("[latitude: 22.100000] ", "").encode())
    with pytest.raises(FlightError, match=r"DJI_0001.SRT: cue 2 \(00:00:00.033\): missing field 'latitude'"):
        parse_srt(p)


def test_focal_length_in_its_firmware_units(tmp_path):
    p = tmp_path / "f.SRT"
    cue = "1\n00:00:00,000 --> 00:00:00,033\n[focal_len{} {}] [latitude: 1.5] [longitude: 2.5] [rel_alt: 3.0 abs_alt: 9.0]\n"
    for sep, value, mm in ((" :", "240] [dzoom_ratio: 10000, delta:0]", 24.0), (":", "24.00", 24.0),
                           (":", "24.00] [dzoom_ratio: 2.00", 48.0), (" :", "280", 28.0)):
        p.write_text(cue.format(sep, value))
        assert parse_srt(p).focal_35mm == pytest.approx(mm), value


def test_per_second_and_one_line_srt(tmp_path):
    p = tmp_path / "old.SRT"
    # Phantom: HOME first, a cue that starts at 1 s, an empty EV, "Fnum:F2.2", a 60-second timestamp
    p.write_text("1\n00:00:58,000 --> 00:00:59,000\nHOME(131.1660,-25.2088) 2017.07.29 15:18:50\n"
                 "GPS(131.1660,-25.2088,14) BAROMETER:0.0\nISO:100 Shutter:60 EV: Fnum:F2.2 \n\n"
                 "2\n00:00:59,000 --> 00:00:60,000\nHOME(131.1660,-25.2088) 2017.07.29 15:18:51\n"
                 "GPS(131.1661,-25.2088,14) BAROMETER:0.5\nISO:100 Shutter:60 EV: Fnum:F2.2 \n")
    tel = parse_srt(p)
    assert tel.home == (-25.2088, 131.166) and tel.t.tolist() == [58.0, 59.0] and tel.notes["video_end_s"] == 60.0
    assert tel.notes["gps_order"].startswith("lon,lat (a value beyond 90")
    # Matrice: latitude first, the third value an altitude with its unit
    p.write_text("1\n00:00:00,000 --> 00:00:01,000\n2022.06.21 16:06:17\nGPS(36.6146,-6.1120,0.0M) BAROMETER:0.3M\n")
    tel = parse_srt(p)
    assert (tel.lat[0], tel.lon[0], tel.up[0]) == (36.6146, -6.112, 0.3) and tel.notes["gps_order"].startswith("lat,lon")
    assert parse_srt(p, gps_order="lon,lat").lat[0] == -6.112                   # the flights file decides
    assert parse_srt(p, near=(36.61, -6.11)).lat[0] == 36.6146                  # a target that agrees
    with pytest.raises(FlightError, match=r"gps_order: auto: the log reads lat,lon \(the third value \('0.0M'\) is an "
                                          r"altitude.*target \(lat -6.11, lon 36.61\).*swapped"):
        parse_srt(p, near=(-6.11, 36.61))                                       # one that does not is refused
    p.write_text("1\n00:00:00,000 --> 00:00:01,000\nGPS(36.6146,-6.1120) BAROMETER:0.3\n")
    assert parse_srt(p, near=(-6.11, 36.61)).lat[0] == -6.112     # a log that says nothing: the target decides
    # Mini: one line a second, n/a before the fix, H the height; P4 RTK: HOME and G.PRY (gimbal p, r, y)
    p.write_text("1\r\n00:00:00,000 --> 00:00:01,000\r\nF/2.8, SS 206.59, ISO 100, EV 0, GPS (n/a, n/a, 4), D n/a, "
                 "H 0.00m, H.S 0.00m/s, V.S 0.00m/s \r\n\r\n2\r\n00:00:01,000 --> 00:00:02,000\r\nF/2.8, SS 206.59, "
                 "ISO 100, EV 0, GPS (8.6512, 50.1234, 19), D 24.12m, H 6.20m, H.S 0.00m/s, V.S 0.00m/s \r\n")
    tel = parse_srt(p)
    assert (tel.lat[0], tel.lon[0], tel.up[0]) == (50.1234, 8.6512, 6.2) and tel.notes["cues_before_gps_lock"] == 1
    assert tel.yaw is None and tel.notes["layout"] == "GPS/D/H one-line"
    p.write_text("1\n00:00:00,000 --> 00:00:01,000\nF/5.6, SS 400, ISO 100, EV 0, GPS (-58.851745, -34.237922, 15), "
                 "HOME (-58.847509, -34.232707, -57.98m), D 698.70m, H 85.80m, H.S 0.00m/s, V.S 0.00m/s, "
                 "F.PRY (2.7\u00b0, -7.0\u00b0, 110.1\u00b0), G.PRY (-24.4\u00b0, 0.0\u00b0, 110.4\u00b0)\n")
    tel = parse_srt(p)
    assert tel.home == (-34.232707, -58.847509) and tel.up[0] == 85.8
    assert tel.pitch[0] == pytest.approx(math.radians(-24.4)) and tel.yaw[0] == pytest.approx(math.radians(90 - 110.4))
    p.write_text("1\n00:00:00,000 --> 00:00:01,000\nGPS(100.5,120.1,3) BAROMETER:1\n")
    with pytest.raises(FlightError, match="both values exceed 90 degrees"):
        parse_srt(p)


# mean and max position error (m), max yaw and gimbal pitch error (degrees; None: aimed at the
# target, not compared), per variant, given its quantisation and rate (fixtures.SRT_LAYOUTS); a
# 1 Hz log is compared up to its last tick (after it the importer holds the last fix)
TOLERANCE = {"srt_mini": (5.0, 10.0, None, None),        # 4-decimal GPS, 1 Hz
             "srt_matrice": (5.0, 10.0, None, None),
             "srt_p4rtk": (0.5, 2.0, 10.0, 1.0),         # 6 decimals, 1 Hz: between ticks, and the last second held
             "srt_mavic2": (0.6, 1.5, 0.5, None),        # aircraft yaw, no gimbal pitch
             "srt_mini3": (0.6, 1.5, 0.5, 0.5),
             "ulog_local_attitude": (0.15, 0.3, 0.1, None),
             "ulog_global_attitude_mount": (0.15, 0.3, 0.1, 0.1),
             "ulog_local_global_attitude_gimbal": (0.15, 0.3, 0.1, 0.1)}

ONE_HZ = ("srt_mini", "srt_matrice", "srt_p4rtk")


@pytest.fixture(scope="module")
def wild(tmp_path_factory):
    """Every real-world variant of one simulated flight, imported from the command line."""
    root = tmp_path_factory.mktemp("wild")
    sim = fixtures.simulate()
    written = {k.replace("-", "_").replace("+", "_"): fixtures.write_flight(sim, root / "in", k)
               for k in fixtures.VARIANTS}
    ff = fixtures.flights_yaml(sim, written, root / "in")
    r = fgeqa("import", "flights", ff, "--out", root / "run", "--quiet")
    return root, sim, written, r


def test_every_variant_imports_and_gives_back_the_flight(wild):
    root, sim, written, r = wild
    assert f"flights: {len(written)} imported, 0 skipped (unchanged), 0 failed" in r.stdout, r.stdout
    for fid, w in written.items():
        assert_gives_back(sim, RunFolder(root / "run"), fid, w, TOLERANCE[fid],
                          math.ceil(sim.duration_s) - 1 if fid in ONE_HZ else None)
    m = json.loads((root / "run" / "manifest.json").read_text())
    prov = {e["flight"]: e["provenance"] for e in m["episodes"]}
    assert prov["srt_matrice"]["telemetry"]["gps_order"].startswith("lat,lon (the third value ('0.0M') is an altitude")
    assert prov["srt_mini"]["telemetry"]["gps_order"].startswith("lon,lat (the third value (4) is an integer satellite")
    assert prov["srt_mavic2"]["altitude"] == "altitude minus home_altitude_m"
    assert prov["srt_mavic2"]["attitude"] == "log yaw, gimbal pitch aimed at the target"
    assert prov["ulog_local_attitude"]["attitude"] == "log yaw, gimbal pitch aimed at the target"
    assert prov["ulog_global_attitude_mount"]["telemetry"]["gimbal_topic"] == "mount_orientation"
    assert prov["ulog_global_attitude_mount"]["telemetry"]["position_topic"] == "vehicle_global_position"
    cams = {e["flight"]: e["camera"] for e in m["episodes"]}
    assert cams["srt_mavic2"]["source"] == "SRT focal_len" and cams["srt_mavic2"]["source_hfov_deg"] == pytest.approx(73.74, abs=0.01)
    r = fgeqa("verify", root / "run")
    assert f"{len(written)} episodes" in r.stdout and "OK" in r.stdout


def test_a_target_far_from_the_flight_is_refused(wild, tmp_path):
    """Latitude and longitude swapped in the flights file: one message naming the field, the flight skipped."""
    import yaml
    root, _, _, _ = wild
    data = yaml.safe_load((root / "in" / "flights.yaml").read_text())
    f = next(f for f in data["flights"] if f["id"] == "srt_mini3")
    f["target"]["lat"], f["target"]["lon"] = f["target"]["lon"], f["target"]["lat"]
    data["flights"] = [f]
    (root / "in" / "swapped.yaml").write_text(yaml.safe_dump(data))
    r = fgeqa("import", "flights", root / "in" / "swapped.yaml", "--out", tmp_path / "run", "--quiet", check=False)
    assert r.returncode == 1 and "flights: 0 imported, 0 skipped (unchanged), 1 failed" in r.stdout
    assert "DJI_mini3.SRT: target: lat 8.5" in r.stdout and "km from the nearest fix" in r.stdout
    assert "latitude and longitude swapped" in r.stdout
    assert not (tmp_path / "run" / "manifest.json").exists()


@pytest.fixture(scope="module")
def wild_export(wild, tmp_path_factory):
    root, _, written, _ = wild
    out = tmp_path_factory.mktemp("wild-lerobot") / "lr"
    fgeqa("export", "lerobot", root / "run", out, "--quiet")
    return out


def test_wild_run_exports_to_lerobot(wild, wild_export):
    info = json.loads((wild_export / "meta" / "info.json").read_text())
    assert info["total_episodes"] == len(wild[2])


def test_real_lerobot_loads_the_wild_export(wild, wild_export):
    """The export opened by lerobot itself, in an interpreter of its own. (Training from a
    simulation checkpoint and the open-loop eval on imported flights: tests/test_flights.py, on
    the same importer's output.)"""
    py = os.environ.get("FGEQA_LEROBOT_PYTHON", "")
    if not py or not Path(py).is_file():
        pytest.skip("set FGEQA_LEROBOT_PYTHON to an interpreter with lerobot installed to run this check")
    code = ("from lerobot.datasets.lerobot_dataset import LeRobotDataset as D; import sys; "
            "d = D('local/fgeqa-wild', root=sys.argv[1], video_backend='pyav'); x = d[len(d) - 1]; "
            "print(d.num_episodes, d.num_frames, tuple(x['action'].shape))")
    r = subprocess.run([py, "-c", code, str(wild_export)], capture_output=True, text=True, timeout=900)
    assert r.returncode == 0, r.stderr[-2000:]
    assert r.stdout.split()[0] == str(len(wild[2])) and "(7,)" in r.stdout


def test_inspect_reads_the_real_shard(wild):
    root, _, written, _ = wild
    m = json.loads((root / "run" / "manifest.json").read_text())
    r = fgeqa("inspect", "--json", root / "run" / m["shards"][0]["path"])
    eps = json.loads(r.stdout)["episodes"]
    assert len(eps) == len(written) and {e["environment"] for e in eps} == {"real"}


def test_local_target_and_the_flights_files_camera(wild, tmp_path):
    """The target in local metres from home gives the geodetic import's poses; the camera's field of
    view from the flights file is the one written to the manifest."""
    import yaml

    from pipeline.flights.config import load_flights
    from pipeline.flights.importer import import_flights
    root, sim, written, _ = wild
    w = written["ulog_local_attitude"]          # no gimbal: pitch aimed at the target, so it must sit where it did
    data = yaml.safe_load((root / "in" / "flights.yaml").read_text())
    f = next(f for f in data["flights"] if f["id"] == "ulog_local_attitude")
    local = [float(sim.target[0] - w.home_xy[0]), float(sim.target[1] - w.home_xy[1]), float(sim.target[2])]
    f.update(target={"category": f["target"]["category"], "local": local}, camera={"hfov_deg": 60.0})
    data["flights"] = [f]
    (root / "in" / "local.yaml").write_text(yaml.safe_dump(data))
    s = import_flights(load_flights(root / "in" / "local.yaml"), tmp_path / "run", progress=False)
    assert s.count("imported") == 1, s.table()
    a = np.array([[p.x, p.y, p.z, p.yaw, p.pitch] for p in poses_of(RunFolder(root / "run"), f["id"])])
    b = np.array([[p.x, p.y, p.z, p.yaw, p.pitch] for p in poses_of(RunFolder(tmp_path / "run"), f["id"])])
    assert np.abs(a - b).max() < 0.01        # the geodetic target, through pymap3d, lands within a centimetre
    (e,) = json.loads((tmp_path / "run" / "manifest.json").read_text())["episodes"]
    assert e["camera"]["source"] == "flights file camera.hfov_deg" and e["camera"]["source_hfov_deg"] == 60.0


def _plate_frame(text: str | None, side: int = 320) -> np.ndarray:
    """A frame with a light plate at its centre and ``text`` printed on it (None: the plate only)."""
    import cv2
    img = np.full((side * 3 // 4, side, 3), (90, 120, 90), np.uint8)
    cy, cx = img.shape[0] // 2, side // 2
    cv2.rectangle(img, (cx - 80, cy - 25), (cx + 80, cy + 25), (235, 235, 235), -1)
    if text:
        cv2.putText(img, text, (cx - 68, cy + 13), cv2.FONT_HERSHEY_SIMPLEX, 1.1, (20, 20, 20), 3, cv2.LINE_AA)
    return img


def test_ocr_curation_reads_the_terminal_frame_and_checks_the_initial_one():
    """``qa_generation: ocr`` makes a Text Recognition QA of the text the real OCR reader finds at the
    terminal frame's centre; ``counterfactual: ocr`` drops it only where the initial frame already
    shows it; a terminal frame with nothing legible makes no QA."""
    from types import SimpleNamespace

    from pipeline.flights.curation import Curators
    ff = SimpleNamespace(qa_generation="ocr", counterfactual="ocr")
    flight = SimpleNamespace(qa=(), target=SimpleNamespace(category="car"))
    cur = Curators(ff, cache_path=None)
    terminal = SimpleNamespace(rgb=_plate_frame("KX4 27B"))
    qas, source = cur.generate(flight, terminal, "f0", max_chars=32)
    assert source == "ocr" and len(qas) == 1
    q = qas[0]
    assert q.category == "Text Recognition" and q.evidence == "text" and "car" in q.question
    assert q.answer.replace(" ", "").upper() == "KX427B"
    assert cur.generate(flight, SimpleNamespace(rgb=_plate_frame(None)), "f0", max_chars=32) == ([], "ocr")
    assert cur.generate(flight, terminal, "f0", max_chars=4) == ([], "ocr")      # longer than the answer limit
    import cv2
    far = cv2.resize(cv2.resize(terminal.rgb, (32, 24), interpolation=cv2.INTER_AREA), terminal.rgb.shape[1::-1])
    kept, = cur.counterfactual(flight, SimpleNamespace(rgb=far), qas)
    assert kept["ok"] is False and kept["source"] == "ocr"                 # not legible from afar: kept
    dropped, = cur.counterfactual(flight, terminal, qas)
    assert dropped["ok"] is True                                           # already legible: dropped
