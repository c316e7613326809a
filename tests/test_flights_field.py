"""Real files that break tidy assumptions (DESIGN.md, "Real flight logs"): an SRT holding two
recordings, a fix lost after lock, a PX4 log whose estimator never had a valid position, a target
whose latitude and longitude are swapped; and what a re-import that withdraws a flight leaves."""
from __future__ import annotations

import re
import shutil
from pathlib import Path

import numpy as np
import pytest
import yaml

from pipeline.flights import fixtures
from pipeline.flights.config import load_flights
from pipeline.flights.importer import import_flights, poses_of
from pipeline.flights.units import unit_id
from pipeline.run_folder import ENDPOINTS, INITIAL_VIEWS, QA, TRAJECTORIES, RunFolder
from pipeline.verify import verify_run
from tests.test_flights import TOLERANCE, assert_gives_back

KINDS = ("srt-second", "srt-two-recordings", "srt-lost-fix", "ulog-never-valid", "ulog-never-valid+gps",
         "ulog-never-valid+sensor_gps")


@pytest.fixture(scope="module")
def field(tmp_path_factory):
    root = tmp_path_factory.mktemp("field")
    sim = fixtures.simulate()
    written = {k.replace("-", "_").replace("+", "_"): fixtures.write_flight(sim, root / "in", k) for k in KINDS}
    fixtures.flights_yaml(sim, written, root / "in")
    return root, sim, written


def _import(root: Path, name: str, fid: str, **changes):
    """Import flight ``fid`` alone, its entry changed by ``changes``; (summary, run folder)."""
    d = root / name
    d.mkdir()
    data = yaml.safe_load((root / "in" / "flights.yaml").read_text())
    flight = next(f for f in data["flights"] if f["id"] == fid)
    for k, v in changes.items():
        if isinstance(v, dict):
            flight[k] = dict(flight[k], **v)
        else:
            flight[k] = v
    for k in ("video", "telemetry"):
        flight[k] = str(root / "in" / flight[k])
    data["flights"] = [flight]
    (d / "flights.yaml").write_text(yaml.safe_dump(data))
    return import_flights(load_flights(d / "flights.yaml"), d / "run", progress=False), d / "run"


def _refused(summary) -> str:
    assert summary.count("failed") == 1 and summary.count("imported") == 0, summary.table()
    return summary.reports[0].message


# -- two recordings in one sidecar ------------------------------------------------------------------

SEAM = (r"DJI_two_recordings.SRT: cue 1 \(00:00:00.000\) after cue 6 \(00:00:05.000\): time goes back, and the "
        r"cue numbers start again at 1: two recordings in one file\? It holds 2 .*goes with this video in the "
        r"flights file \(recording: N, 1..2\)")


@pytest.mark.parametrize("trim", [(0.0, 0.0), (0.0, 5.5), (1.0, 3.0), (3.0, 5.0)],
                         ids=["whole", "across-the-seam", "inside-the-first", "inside-the-second"])
def test_two_recordings_without_recording_are_refused_at_the_seam(field, trim):
    root, _, _ = field
    s, run = _import(root, f"seam-{trim[0]}-{trim[1]}", "srt_two_recordings", trim_in_s=trim[0], trim_out_s=trim[1])
    msg = _refused(s)
    assert re.search(SEAM, msg), msg
    assert not (run / "manifest.json").exists()


def _alone(root: Path, k: int) -> Path:
    """Recording ``k`` of the two-recording sidecar as a file of its own."""
    src = root / "in" / "DJI_two_recordings.SRT"
    blocks = src.read_text().strip().split("\n\n")
    seam = next(i for i, b in enumerate(blocks) if i and b.startswith("1\n"))
    out = root / "in" / f"recording{k}_alone.SRT"
    out.write_text("\n\n".join(blocks[:seam] if k == 1 else blocks[seam:]) + "\n")
    return out


def _poses(run: Path, fid: str) -> np.ndarray:
    return np.array([[p.x, p.y, p.z, p.yaw, p.pitch] for p in poses_of(RunFolder(run), fid)])


@pytest.mark.parametrize("k, trim", [(1, (1.0, 3.0)), (2, (2.0, 5.0))])
def test_recording_k_imports_what_a_file_of_that_recording_alone_gives(field, k, trim):
    root, sim, _ = field
    s, run = _import(root, f"rec{k}", "srt_two_recordings", recording=k, trim_in_s=trim[0], trim_out_s=trim[1])
    assert s.count("imported") == 1, s.table()
    s, alone = _import(root, f"rec{k}-alone", "srt_two_recordings", telemetry=str(_alone(root, k)),
                       trim_in_s=trim[0], trim_out_s=trim[1])
    assert s.count("imported") == 1, s.table()
    got, want = _poses(run, "srt_two_recordings"), _poses(alone, "srt_two_recordings")
    # the same fixes; only the barometer's 5 cm noise differs between the two writes
    assert got.shape == want.shape and np.abs(got[:, :3] - want[:, :3]).max() < 0.3
    t = trim[0] + np.arange(len(got) - 3) / 10.0
    track = sim.pose_at(t) if k == 1 else fixtures.second_recording(sim, t)
    home = np.array([sim.poses[0].x, sim.poses[0].y]) if k == 1 else fixtures.second_recording(sim, np.zeros(1))[0, :2]
    err = np.linalg.norm(got[:-3, :2] - (track[:, :2] - home), axis=1)
    assert err.max() < 15.0, err          # 4-decimal GPS (11 m x 7.5 m here), the home point rounded too
    other = fixtures.second_recording(sim, t) if k == 1 else sim.pose_at(t)
    other_home = fixtures.second_recording(sim, np.zeros(1))[0, :2] if k == 1 else np.array([sim.poses[0].x, sim.poses[0].y])
    assert np.linalg.norm(got[:-3, :2] - (other[:, :2] - other_home), axis=1).max() > 5.0    # not the other one
    prov = RunFolder(run).record(TRAJECTORIES, unit_id("srt_two_recordings"))["episodes"][0]["provenance"]
    assert prov["telemetry"]["recording"] == f"{k} of 2 (cues 1-6)"
    assert not verify_run(run)[0]


def test_a_recording_the_file_does_not_hold_is_refused(field):
    root, _, _ = field
    msg = _refused(_import(root, "rec3", "srt_two_recordings", recording=3)[0])
    assert "DJI_two_recordings.SRT: recording: 3: the file holds 2 recording(s)" in msg, msg


# -- N/A after lock ------------------------------------------------------------------------------

def test_a_fix_lost_after_lock_is_named_as_such(field):
    root, sim, written = field
    msg = _refused(_import(root, "lost", "srt_lost_fix")[0])
    assert ("DJI_lost_fix.SRT: cue 3 (00:00:02.000) to cue 5 (00:00:04.000): telemetry gap of 2.000 s" in msg
            and "1 cue(s) between them without a fix after GPS lock (n/a from cue 4 (00:00:03.000))" in msg), msg
    assert "before GPS lock" not in msg and "0, 0" not in msg, msg
    # a window that ends before the loss imports, and the provenance counts the lost cue apart
    s, run = _import(root, "lost-ok", "srt_lost_fix", trim_out_s=1.9)
    assert s.count("imported") == 1, s.table()
    assert_gives_back(sim, RunFolder(run), "srt_lost_fix", written["srt_lost_fix"], TOLERANCE["srt_second"], 1.9)
    notes = RunFolder(run).record(TRAJECTORIES, unit_id("srt_lost_fix"))["episodes"][0]["provenance"]["telemetry"]
    assert (notes["cues_before_gps_lock"], notes["cues_without_fix_after_lock"]) == (0, 1)


# -- a PX4 log whose local position never became valid ---------------------------------------------

@pytest.mark.parametrize("fid, topic, fields", [
    ("ulog_never_valid_gps", "vehicle_gps_position", "lat (1e-7 degrees), alt (mm)"),
    ("ulog_never_valid_sensor_gps", "sensor_gps", "latitude_deg, altitude_msl_m")])
def test_a_never_valid_ulog_imports_from_the_receivers_fixes(field, fid, topic, fields):
    root, sim, written = field
    s, run = _import(root, f"nv-{fid}", fid)
    assert s.count("imported") == 1, s.table()
    assert_gives_back(sim, RunFolder(run), fid, written[fid], (0.15, 0.3, 0.1, None))
    notes = RunFolder(run).record(TRAJECTORIES, unit_id(fid))["episodes"][0]["provenance"]["telemetry"]
    assert notes["position_topic"] == topic and notes["gps_fields"] == fields
    assert notes["samples_without_position"] == 1 and notes["satellites_used"] == [11, 12, 13]
    assert notes["position_passed_over"]["vehicle_local_position"].startswith("xy_valid 0 in 300 of 300 samples")
    assert not verify_run(run)[0]


def test_a_never_valid_ulog_without_fixes_says_which_flag_failed(field):
    root, _, _ = field
    msg = _refused(_import(root, "nv-none", "ulog_never_valid")[0])
    assert ("flight_never_valid_nogps.ulg: no valid position in the log (altitude: auto): vehicle_local_position: "
            "xy_valid 0 in 300 of 300 samples; z_valid 0 in 300 of 300 samples; ref_lat/ref_lon 0 in every sample"
            in msg), msg
    assert "vehicle_gps_position: not in the log" in msg and "sensor_gps: not in the log" in msg, msg
    msg = _refused(_import(root, "nv-abs", "ulog_never_valid", altitude="absolute")[0])
    assert ("vehicle_local_position: present, but altitude: absolute needs a geodetic altitude; "
            "vehicle_global_position: not in the log" in msg), msg


def test_absolute_altitude_reads_a_present_global_position(field, tmp_path):
    """``altitude: absolute`` on a log with both positions uses vehicle_global_position (it once
    claimed that topic was missing)."""
    root, sim, _ = field
    w = fixtures.write_flight(sim, root / "in", "ulog-local+global+attitude+gimbal")
    data = yaml.safe_load((root / "in" / "flights.yaml").read_text())
    entry = dict(data["flights"][0], id="both", telemetry=w.telemetry.name, format="ulog", offset_s=5.0,
                 trim_in_s=0.0, altitude="absolute", home_altitude_m=fixtures.HOME_ALT)
    data["flights"].append(entry)
    (root / "in" / "flights.yaml").write_text(yaml.safe_dump(data))
    s, run = _import(root, "abs-both", "both")
    assert s.count("imported") == 1, s.table()
    notes = RunFolder(run).record(TRAJECTORIES, unit_id("both"))["episodes"][0]["provenance"]["telemetry"]
    assert notes["position_topic"] == "vehicle_global_position"


# -- gps_order: the log's own evidence over the target ----------------------------------------------

def test_a_swapped_target_below_90_degrees_is_refused_naming_both(field):
    root, _, _ = field
    data = yaml.safe_load((root / "in" / "flights.yaml").read_text())
    t = next(f for f in data["flights"] if f["id"] == "srt_second")["target"]
    assert abs(t["lat"]) < 90 and abs(t["lon"]) < 90
    msg = _refused(_import(root, "swapped", "srt_second", target={"lat": t["lon"], "lon": t["lat"]})[0])
    assert ("flight_second.SRT: gps_order: auto: the log reads lon,lat (the third value (16) is an integer "
            f"satellite count" in msg and f"target (lat {t['lon']}, lon {t['lat']})" in msg
            and "read lat,lon: the target's lat and lon swapped?" in msg), msg
    s, _ = _import(root, "unswapped", "srt_second")
    assert s.count("imported") == 1, s.table()


# -- a re-import that withdraws a flight --------------------------------------------------------------

def test_a_withdrawn_flight_leaves_none_of_its_files(field):
    root, _, _ = field
    d = root / "withdraw"
    d.mkdir()
    data = yaml.safe_load((root / "in" / "flights.yaml").read_text())
    data["flights"] = [f for f in data["flights"] if f["id"] in ("srt_second", "ulog_never_valid_gps")]
    for f in data["flights"]:
        for k in ("video", "telemetry"):
            f[k] = str(root / "in" / f[k])
    (d / "flights.yaml").write_text(yaml.safe_dump(data))
    run = d / "run"
    s = import_flights(load_flights(d / "flights.yaml"), run, progress=False)
    assert s.count("imported") == 2, s.table()
    folder = RunFolder(run)
    uid, other = unit_id("srt_second"), unit_id("ulog_never_valid_gps")
    stages = (INITIAL_VIEWS, ENDPOINTS, TRAJECTORIES)
    before = {st: folder.unit_files(st, uid) for st in stages}
    assert all(before.values()), before
    mine = folder.stage_dir(INITIAL_VIEWS) / before[INITIAL_VIEWS][0].split("/")[0] / "reviewer-notes.txt"
    mine.write_text("not the importer's")          # a file the importer did not write stays
    # the same flight, now failing: a trim past the video's end
    next(f for f in data["flights"] if f["id"] == "srt_second")["trim_out_s"] = 99.0
    (d / "flights.yaml").write_text(yaml.safe_dump(data))
    s = import_flights(load_flights(d / "flights.yaml"), run, progress=False)
    assert (s.count("failed"), s.count("skipped")) == (1, 1), s.table()
    assert {st: folder.unit_files(st, uid) for st in stages} == {
        INITIAL_VIEWS: [f"{before[INITIAL_VIEWS][0].split('/')[0]}/reviewer-notes.txt"], ENDPOINTS: [], TRAJECTORIES: []}
    assert all(folder.record(st, uid) is None for st in stages + (QA,))
    assert all(folder.unit_files(st, other) for st in stages)       # the other flight keeps its files
    assert not verify_run(run)[0]


def test_stats_say_real_qa_for_real_flights(field, tmp_path):
    from pipeline.export.stats import collect, markdown
    root, _, _ = field
    s, run = _import(root, "stats", "srt_second")
    assert s.count("imported") == 1, s.table()
    st = collect(run)
    text = markdown(st)
    assert st.qa_label == "real QA" and "1 distinct real QA pairs" in text and "simulated QA" not in text, text


def test_any_log_whose_time_goes_back_is_refused_before_a_window_is_cut(tmp_path):
    """The whole-file order check is the aligner's too, for a CSV or ULog log (not only an SRT)."""
    from pipeline.flights.align import check_time_order
    from pipeline.flights.csv import parse_csv
    from pipeline.flights.telemetry import FlightError
    p = tmp_path / "log.csv"
    rows = ["time_s,lat,lon,alt"] + [f"{t:.1f},47.3977,8.5456,{t:.1f}" for t in (0.0, 0.1, 0.2, 0.0, 0.1)]
    p.write_text("\n".join(rows) + "\n")
    with pytest.raises(FlightError, match=r"log.csv: row 5 \(00:00:00.000\): time goes back \(00:00:00.000 after "
                                          r"00:00:00.200 at row 4 \(00:00:00.200\)\): two recordings in one file\?"):
        check_time_order(parse_csv(p))
    p.write_text("\n".join(rows[:4] + ["0.3,0,0,0.3", "0.4,47.3977,8.5456,0.4"]) + "\n")
    tel = parse_csv(p)
    check_time_order(tel)
    assert tel.notes["cues_without_fix_after_lock"] == 1 and tel.lost[0][1] == "row 5 (00:00:00.300)"
