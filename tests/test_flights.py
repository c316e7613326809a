"""Real flights: conventions, the parsers, import of fixtures flown in the simulation, bad input,
resumption, and stage-1 fine-tuning from a checkpoint on the imported run."""
from __future__ import annotations

import json
import math
import shutil
from pathlib import Path

import numpy as np
import pytest

from pipeline.flights import fixtures
from pipeline.flights.config import FlightsError, load_flights
from pipeline.flights.importer import import_flights, poses_of
from pipeline.flights.units import unit_id
from pipeline.flights.srt import parse_srt
from pipeline.flights.telemetry import (FlightError, compass_to_yaw, geodetic_to_enu, ned_to_enu, ned_yaw_to_yaw,
                                        quat_to_yaw_pitch)
from pipeline.run_folder import QA, TRAJECTORIES, RunFolder
from pipeline.verify import verify_run

# How close an import must come to the simulated poses it was written from (metres; degrees),
# per format, given the quantisation and noise ``pipeline.flights.fixtures`` puts into each log:
# mean and max position error, max yaw and gimbal pitch error (None: the log has no attitude and the
# camera is aimed at the target, so yaw follows the 11 m quantised GPS: not compared).
TOLERANCE = {"srt_frame": (0.6, 1.5, 0.5, 0.5),      # 0.3 m GPS noise, the home point one noisy fix
             "srt_second": (5.0, 10.0, None, None),  # 4-decimal GPS (11 m x 7.5 m here), 1 Hz
             "ulog": (0.15, 0.3, 0.1, 0.1),          # 5 cm noise at 50 Hz
             "csv": (0.4, 0.8, 0.1, 0.1)}            # 0.2 m noise at 10 Hz


def test_yaw_and_frame_conventions():
    # compass: north (0) is +y, i.e. 90 degrees CCW from east; east (90) is +x; west (270) is 180
    assert compass_to_yaw(0.0) == pytest.approx(math.pi / 2)
    assert compass_to_yaw(90.0) == pytest.approx(0.0)
    assert abs(compass_to_yaw(270.0)) == pytest.approx(math.pi)
    assert compass_to_yaw(-110.4) == pytest.approx(math.radians(200.4 - 360))
    assert ned_yaw_to_yaw(math.pi / 2) == pytest.approx(0.0)           # NED yaw 90 deg: facing east
    assert ned_to_enu([[1.0, 2.0, -3.0]]).tolist() == [[2.0, 1.0, 3.0]]  # north 1, east 2, 3 up
    yaw, pitch = quat_to_yaw_pitch(fixtures._quat(math.pi / 2, math.radians(-20)))
    assert yaw[0] == pytest.approx(0.0, abs=1e-9) and pitch[0] == pytest.approx(math.radians(-20))
    e = geodetic_to_enu([47.0 + 1e-4], [8.0], [5.0], 47.0, 8.0)[0]      # 1e-4 degrees north: ~11.1 m
    assert e[0] == pytest.approx(0.0, abs=1e-6) and e[1] == pytest.approx(11.12, abs=0.02)
    assert e[2] == pytest.approx(5.0, abs=0.01)


def test_srt_parses_by_name_tolerantly(tmp_path):
    p = tmp_path / "a.SRT"
    p.write_text(
        "1\n00:00:00,000 --> 00:00:00,033\n<font size=\"28\">SrtCnt : 1, DiffTime : 33ms\n2024-01-01 10:00:00.000\n"
        "[iso : 100] [latitude : 0.000000] [longtitude : 0.000000] [rel_alt: 1.0 abs_alt: 400.0]</font>\n\n"
        "2\n00:00:00,033 --> 00:00:00,066\n<font size=\"28\">SrtCnt : 2, DiffTime : 33ms\n2024-01-01 10:00:00.033\n"
        "[focal_len : 240] [longtitude : 8.500000] [latitude:47.400000] [rel_alt : 12.5 abs_alt: 412.0]"
        " [iso: 100]</font>\n")
    tel = parse_srt(p)
    assert tel.parser == "srt/per-frame" and len(tel) == 1 and tel.notes["cues_before_gps_lock"] == 1
    assert tel.lat[0] == 47.4 and tel.lon[0] == 8.5 and tel.up[0] == 12.5
    assert tel.focal_35mm == 24.0 and tel.yaw is None            # x10 scale undone; no gb_yaw: aimed at target
    p.write_text("1\n00:00:00,000 --> 00:00:01,000\nHOME(8.5000,47.4000) 2016.09.04 15:00:00\n"
                 "GPS(8.5001,47.4001,16) BAROMETER:3.4\nISO:100 Shutter:500 EV:0 Fnum:2.8\n")
    tel = parse_srt(p)
    assert tel.parser == "srt/per-second" and tel.home == (47.4, 8.5) and tel.up[0] == 3.4
    p.write_text("1\n00:00:00,000 --> 00:00:01,000\nHOME(8.5000,47.4000) 2016.09.04 15:00:00\n"
                 "GPS(8.5001,47.4001,16)\n")
    with pytest.raises(FlightError, match=r"a.SRT: cue 1 \(00:00:00.000\): missing field 'barometer'"):
        parse_srt(p)


def test_flights_file_errors_name_file_and_field(tmp_path):
    (tmp_path / "v.mp4").write_bytes(b"")
    p = tmp_path / "f.yaml"
    p.write_text("flights:\n  - {id: a, video: v.mp4, telemetry: missing.srt, format: srt, target: {category: car, lat: 1, lon: 2}}\n")
    with pytest.raises(FlightsError, match=r"f.yaml: flights\[0\].telemetry: no such file 'missing.srt'"):
        load_flights(p)
    p.write_text("flights:\n  - {id: a, video: v.mp4, telemetry: v.mp4, format: kml, target: {category: car, lat: 1, lon: 2}}\n")
    with pytest.raises(FlightsError, match=r"flights\[0\].format: must be one of srt, ulog, csv"):
        load_flights(p)
    p.write_text("flights:\n  - {id: a, video: v.mp4, telemetry: v.mp4, format: csv, target: {category: car, lat: north}}\n")
    with pytest.raises(FlightsError, match=r"flights\[0\].target.lat: expected a number"):
        load_flights(p)


@pytest.fixture(scope="module")
def sim():
    return fixtures.simulate()


@pytest.fixture(scope="module")
def imported(sim, tmp_path_factory):
    root = tmp_path_factory.mktemp("flights")
    written = {k.replace("-", "_"): fixtures.write_flight(sim, root / "in", k) for k in fixtures.FORMATS}
    ff = fixtures.flights_yaml(sim, written, root / "in")
    summary = import_flights(load_flights(ff), root / "run", progress=False)
    return root, written, summary


def assert_gives_back(sim, folder: RunFolder, fid: str, w, tolerance, until: float | None = None) -> None:
    """The imported poses of flight ``fid`` against the simulated ones it was written from, within
    ``tolerance`` (mean m, max m, yaw degrees, gimbal pitch degrees; None: not compared), up to
    video time ``until`` where given."""
    got = np.array([[p.x, p.y, p.z, p.yaw, p.pitch] for p in poses_of(folder, fid)])
    got = got[:-3]          # the hover frames the stop labelling appends
    t = w.trim_in_s + np.arange(len(got)) / 10.0
    if until is not None:
        got, t = got[t <= until], t[t <= until]
    want = sim.pose_at(t)
    want[:, :2] -= w.home_xy
    err = np.linalg.norm(got[:, :3] - want[:, :3], axis=1)
    mean_m, max_m, yaw_deg, pitch_deg = tolerance
    assert err.mean() < mean_m and err.max() < max_m, (fid, err.mean(), err.max())
    if yaw_deg is not None:
        dyaw = np.degrees(np.abs((got[:, 3] - want[:, 3] + np.pi) % (2 * np.pi) - np.pi))
        assert dyaw.max() < yaw_deg, (fid, dyaw.max())
    if pitch_deg is not None:
        assert np.degrees(np.abs(got[:, 4] - want[:, 4])).max() < pitch_deg, fid


def test_each_format_gives_back_the_simulated_poses(sim, imported):
    root, written, summary = imported
    assert summary.count("imported") == 4, summary.table()
    for fid, w in written.items():
        assert_gives_back(sim, RunFolder(root / "run"), fid, w, TOLERANCE[fid])


def test_episodes_are_published_like_simulated_ones(imported):
    root, written, _ = imported
    problems, summary = verify_run(root / "run")
    assert not problems, problems
    m = json.loads((root / "run" / "manifest.json").read_text())
    assert m["domains"] == {"real": 4}
    by_flight = {e["flight"]: e for e in m["episodes"]}
    e = by_flight["srt_frame"]
    assert e["domain"] == "real" and e["qa"][0]["answer"] == "red"
    prov = e["provenance"]
    from pipeline.files import sha256_file
    assert prov["sources"][1]["sha256"] == sha256_file(written["srt_frame"].telemetry)
    assert prov["parser"] == "srt/per-frame" and prov["trim_in_s"] == 1.0 and prov["offset_s"] == 0.0
    assert e["camera"]["source"] == "SRT focal_len" and e["camera"]["source_hfov_deg"] == pytest.approx(73.74, abs=0.01)
    assert by_flight["ulog"]["provenance"]["offset_s"] == 5.0
    assert by_flight["srt_second"]["provenance"]["attitude"].startswith("aimed at the target")
    # the stop flag and the actions are those of the simulated labelling: ramp to 1, hover at the end
    from pipeline.shards import ShardReader
    with ShardReader(root / "run" / m["shards"][0]["path"]) as r:
        ep = r.episode(e["id"], images=False)
    assert ep.actions[-4:, 6].tolist() == [1.0] * 4 and ep.actions[0, 6] == 0.0
    assert np.allclose(ep.commands[-3:], 0.0)


def test_rerun_skips_unchanged_flights_and_reimports_a_changed_one(imported):
    root, written, _ = imported
    ff_path = root / "in" / "flights.yaml"
    s = import_flights(load_flights(ff_path), root / "run", progress=False)
    assert (s.count("skipped"), s.count("imported"), s.count("failed")) == (4, 0, 0)
    text = ff_path.read_text()
    ff_path.write_text(text.replace("trim_out_s: 0.0", "trim_out_s: 4.0", 1))
    try:
        s = import_flights(load_flights(ff_path), root / "run", progress=False)
        assert (s.count("skipped"), s.count("imported")) == (3, 1)
    finally:
        ff_path.write_text(text)
        import_flights(load_flights(ff_path), root / "run", progress=False)


def _bad_copy(root: Path, written, fid: str, name: str, mutate) -> Path:
    """A flights file with one flight whose input ``mutate`` damaged."""
    import yaml
    d = root / f"bad-{name}"
    shutil.copytree(root / "in", d)
    data = yaml.safe_load((d / "flights.yaml").read_text())
    flight = next(f for f in data["flights"] if f["id"] == fid)
    data["flights"] = [flight]
    mutate(d, flight)
    (d / "flights.yaml").write_text(yaml.safe_dump(data))
    return d / "flights.yaml"


def _drop_cues(path: Path, keep) -> None:
    blocks = path.read_text().strip().split("\n\n")
    path.write_text("\n\n".join(b for i, b in enumerate(blocks) if keep(i)) + "\n")


def _edit_csv(path: Path, row: int, col: int, value: str) -> None:
    lines = path.read_text().splitlines()
    cells = lines[row].split(",")
    cells[col] = value
    lines[row] = ",".join(cells)
    path.write_text("\n".join(lines) + "\n")


BAD = {
    # name: (flight, mutate, what the one message must name)
    "gap": ("srt_frame", lambda d, f: _drop_cues(d / "flight_frame.SRT", lambda i: not 40 <= i < 70),
            [r"flight_frame.SRT: cue 40 \(00:00:02.600\) to cue 71 \(00:00:04.667\): telemetry gap of 2.067 s",
             "max_gap_s"]),
    "jump": ("csv", lambda d, f: _edit_csv(d / "flight.csv", 20, 1, "47.39900"),
             [r"flight.csv: row 21 \(00:00:01.900\): position: jumps", "max_speed_mps"]),
    "duration": ("srt_second", lambda d, f: _drop_cues(d / "flight_second.SRT", lambda i: i < 3),
                 [r"flight_second.SRT: duration: the SRT lasts 3.000 s, the video .*flight.mp4 6.000 s"]),
    "before_lock": ("srt_frame", lambda d, f: f.update(trim_in_s=0.0),
                    [r"flight_frame.SRT: cue 8 \(00:00:00.467\): latitude/longitude: no fix \(0, 0\) before GPS lock",
                     "trim_in_s to at least 0.533"]),
    "truncated_video": ("csv", lambda d, f: (d / "flight.mp4").write_bytes((d / "flight.mp4").read_bytes()[:4000]),
                        [r"flight.mp4: (unreadable video|video ends at|video unreadable at)"]),
    "missing_field": ("csv", lambda d, f: _edit_csv(d / "flight.csv", 5, 4, ""),
                      [r"flight.csv: row 6: missing field 'heading_deg'"]),
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_bad_input_is_reported_and_the_flight_skipped(imported, case):
    root, written, _ = imported
    fid, mutate, patterns = BAD[case]
    ff = _bad_copy(root, written, fid, case, mutate)
    out = root / f"run-{case}"
    s = import_flights(load_flights(ff), out, progress=False)
    assert s.count("failed") == 1 and s.count("imported") == 0, s.table()
    msg = s.reports[0].message
    import re
    for pat in patterns:
        assert re.search(pat, msg), (case, msg)
    folder = RunFolder(out)
    assert folder.record(QA, unit_id(fid)) is None and folder.record(TRAJECTORIES, unit_id(fid)) is None
    assert not (out / "manifest.json").exists()


def test_cli_import_and_summary(imported, tmp_path):
    from tests.conftest import fgeqa
    root, _, _ = imported
    r = fgeqa("import", "flights", str(root / "in" / "flights.yaml"), "--out", str(tmp_path / "run"), "--quiet")
    assert "flights: 4 imported, 0 skipped (unchanged), 0 failed" in r.stdout
    r = fgeqa("verify", str(tmp_path / "run"))
    assert "4 episodes" in r.stdout and "OK" in r.stdout


def test_stage1_init_trains_the_action_expert_only(imported, tmp_path):
    """Sim-to-real: a checkpoint trained on simulated episodes, fine-tuned on the real run."""
    import yaml
    from safetensors.torch import load_file

    from tests.conftest import fgeqa
    from tests.synthetic_run import make_run
    from train.config import tiny_config
    from train.model import is_action_param
    root, _, _ = imported
    sim_run = make_run(tmp_path / "sim", n_episodes=4, frames=16)
    cfg = tmp_path / "tiny.yaml"
    cfg.write_text(yaml.safe_dump(json.loads(json.dumps(tiny_config(steps=2, save_every=2).to_dict()))))
    fgeqa("train", str(sim_run), "--stage", "1", "--out", str(tmp_path / "sim-ckpt"), "--config", str(cfg), "--quiet")
    fgeqa("train", str(root / "run"), "--stage", "1", "--init", str(tmp_path / "sim-ckpt"), "--out",
          str(tmp_path / "real-ckpt"), "--config", str(cfg), "--quiet")
    a = load_file(str(tmp_path / "sim-ckpt" / "model.safetensors"))
    b = load_file(str(tmp_path / "real-ckpt" / "model.safetensors"))
    changed = {n for n in a if not np.array_equal(a[n].numpy(), b[n].numpy())}
    assert changed and all(is_action_param(n) for n in changed), sorted(changed)[:5]
    # train.init_trains: all trains on from the checkpoint, every parameter
    on = tmp_path / "on.yaml"
    on.write_text(yaml.safe_dump(json.loads(json.dumps(tiny_config(steps=2, save_every=2).replace(
        train={"init_trains": "all"}).to_dict()))))
    fgeqa("train", str(sim_run), "--stage", "1", "--init", str(tmp_path / "sim-ckpt"), "--out",
          str(tmp_path / "sim-on"), "--config", str(on), "--quiet")
    c = load_file(str(tmp_path / "sim-on" / "model.safetensors"))
    assert any(not is_action_param(n) and not np.array_equal(a[n].numpy(), c[n].numpy()) for n in a)

    # open loop on the real episodes: the stage-1 model against the pilot, then a stage-2 one answering
    fgeqa("eval", str(root / "run"), "--policy", str(tmp_path / "real-ckpt"), "--open-loop", "--split", "all",
          "--domain", "real", "--frames", "4", "--out", str(tmp_path / "ol1"), "--quiet")
    m1 = json.loads((tmp_path / "ol1" / "open_loop.json").read_text())
    assert m1["episodes"] == 4 and m1["qa"] is None
    steps = m1["action"]["per_step"]
    assert m1["action"]["frames"] == 16 and steps and all(np.isfinite(r["position_m"]) and r["position_m"] > 0
                                                          for r in steps)
    fgeqa("train", str(root / "run"), "--stage", "2", "--init", str(tmp_path / "real-ckpt"), "--out",
          str(tmp_path / "real-ckpt2"), "--config", str(cfg), "--quiet")
    r = fgeqa("eval", str(root / "run"), "--policy", str(tmp_path / "real-ckpt2"), "--open-loop", "--split", "all",
              "--frames", "2", "--out", str(tmp_path / "ol2"), "--quiet")
    m2 = json.loads((tmp_path / "ol2" / "open_loop.json").read_text())
    assert m2["qa"]["items"] == 4 and len(m2["answers"]) == 4 and 1.0 <= m2["qa"]["qas"] <= 5.0
    assert "QA on terminal frames: 4 items" in r.stdout


def test_stage2_on_a_real_run_mixes_the_generic_vqa_its_flights_file_names(imported, tmp_path):
    """The paper's second fine-tuning step: stage 2 on the real run trains the language side on the
    real QA and the generic VQA the flights file names (their count is in the checkpoint)."""
    import yaml

    from pipeline.manifest import load_manifest
    from tests.conftest import ROOT, fgeqa
    from train.config import tiny_config
    from train.data import load_vqa
    root, _, _ = imported
    d = tmp_path / "in"
    shutil.copytree(root / "in", d)
    data = yaml.safe_load((d / "flights.yaml").read_text())
    llava = ROOT / "annotators" / "fixtures" / "llava_mini"
    data["generic_vqa"] = {"json": str(llava / "llava_instruct_mini.json"), "images": str(llava / "images")}
    (d / "flights.yaml").write_text(yaml.safe_dump(data))
    fgeqa("import", "flights", str(d / "flights.yaml"), "--out", str(tmp_path / "run"), "--quiet")
    vqa = load_vqa(load_manifest(tmp_path / "run"))
    assert vqa
    cfg = tmp_path / "tiny.yaml"
    cfg.write_text(yaml.safe_dump(json.loads(json.dumps(tiny_config(steps=2, save_every=2).to_dict()))))
    samples = {}
    for run in (root / "run", tmp_path / "run"):            # without and with the generic VQA
        out = tmp_path / f"ckpt-{run.parent.name}"
        fgeqa("train", str(run), "--stage", "1", "--out", str(out / "s1"), "--config", str(cfg), "--quiet")
        fgeqa("train", str(run), "--stage", "2", "--init", str(out / "s1"), "--out", str(out / "s2"),
              "--config", str(cfg), "--quiet")
        samples[run] = json.loads((out / "s2" / "config.json").read_text())["samples"]
    plain, mixed = samples[root / "run"], samples[tmp_path / "run"]
    assert mixed["language"] == plain["language"] + len(vqa) and mixed["action"] == plain["action"]


def test_mixed_run_publishes_real_beside_simulated(smoke_run, imported, tmp_path):
    """Flights imported into a simulated run: one manifest, both domains, and a rerun of the spec keeps them."""
    from tests.conftest import fgeqa
    root, _, _ = imported
    run = tmp_path / "mixed"
    shutil.copytree(smoke_run, run)
    sim_eps = len(json.loads((run / "manifest.json").read_text())["episodes"])
    fgeqa("import", "flights", str(root / "in" / "flights.yaml"), "--out", str(run), "--quiet")
    m = json.loads((run / "manifest.json").read_text())
    assert m["domains"] == {"real": 4, "sim": sim_eps}
    real = [e for e in m["episodes"] if e["domain"] == "real"]
    assert {e["camera"]["width"] for e in real} == {m["camera"]["width"]}   # frames at the run's camera size
    assert not verify_run(run)[0]
    fgeqa("run", str(run / "spec.yaml"), "--out", str(run), "--quiet")
    assert json.loads((run / "manifest.json").read_text())["domains"] == {"real": 4, "sim": sim_eps}
    r = fgeqa("stats", str(run), "--out", str(tmp_path / "stats.png"))
    assert "(f) Trajectory length by domain" in r.stdout and "| real | n = 4" in r.stdout
    fgeqa("export", "lerobot", str(run), str(tmp_path / "lr"), "--quiet")


def test_vlm_makes_qa_on_the_terminal_frame_and_checks_the_initial_one(imported, tmp_path):
    """No pilot's sheet: the VLM backend (a real HTTP server on loopback) writes QA from the terminal
    frame, and its counterfactual on the initial frame drops the QA that frame already answers."""
    import yaml

    from annotators.client import encode_image
    from annotators.config import AnnotatorConfig
    from pipeline.flights.align import align, decode_frames, probe_video
    from pipeline.flights.csv import parse_csv
    from pipeline.shards import decode_jpeg, encode_jpeg
    from tests.vlm_server import VLMServer
    root, written, _ = imported
    d = tmp_path / "in"
    shutil.copytree(root / "in", d)
    data = yaml.safe_load((d / "flights.yaml").read_text())
    data["flights"] = [dict(next(f for f in data["flights"] if f["id"] == "csv"), qa=[])]
    ff = load_flights_from(d, data)
    f = ff.flights[0]
    info = probe_video(ff.path(f.video))
    al = align(parse_csv(ff.path(f.telemetry)), f, ff.frames, ff.checks, info)
    frames = decode_frames(ff.path(f.video), al.times, ff.frames, info)
    as_stored = [decode_jpeg(encode_jpeg(frames[i])) for i in (0, -1)]   # the views the stages hand over
    colour, wheels = "What colour is the car?", "How many wheels are visible?"
    with VLMServer() as srv:
        q = AnnotatorConfig().jpeg_quality
        srv.register(encode_image(as_stored[1], q), qa=[
            {"category": "Attribute Recognition", "question": colour, "answer": "red", "reasoning": "paint"},
            {"category": "Object Counting", "question": wheels, "answer": "two", "reasoning": "side view"}],
            answers={colour: "red", wheels: "two"})
        srv.register(encode_image(as_stored[0], q), answers={wheels: "two"})
        data.update(qa_generation="vlm", counterfactual="vlm",
                    vlm={"backend": "vlm", "model": "test-vl", "endpoint": srv.endpoint})
        s = import_flights(load_flights_from(d, data), tmp_path / "run", progress=False)
        assert s.count("imported") == 1, s.table()
    rec = RunFolder(tmp_path / "run").record(QA, unit_id("csv"))
    assert rec["summary"]["dropped"] == {"answerable_from_initial_view": 1}
    m = json.loads((tmp_path / "run" / "manifest.json").read_text())
    (qa,) = m["episodes"][0]["qa"]
    assert (qa["question"], qa["answer"], qa["reviewer"]) == (colour, "red", "vlm:test-vl")


def load_flights_from(folder: Path, data: dict):
    import yaml
    (folder / "flights.yaml").write_text(yaml.safe_dump(data))
    return load_flights(folder / "flights.yaml")


def test_review_moves_the_terminal_frame_of_a_real_episode(imported, tmp_path):
    """``t`` on the episode screen (and a CSV ``terminal`` row) moves the terminal frame; the next
    import ends the episode there, the decision still applies (it judged the pilot's flight), and
    a simulated-style episode id is refused."""
    from annotators.review.batch import import_csv
    from annotators.review.episodes import EpisodeScreen
    from annotators.review.items import RunData
    from pipeline.decisions import ReviewLog, stale_decisions
    from pipeline.errors import UserError
    root, _, _ = imported
    run = tmp_path / "run"
    shutil.copytree(root / "run", run)
    ff = load_flights(root / "in" / "flights.yaml")
    eid = f"{unit_id('ulog')}/start0/e00"
    before = {e["id"]: e for e in json.loads((run / "manifest.json").read_text())["episodes"]}[eid]
    s = EpisodeScreen(RunData(run, "episodes"), ReviewLog(run, "episodes"), "eve", "halfblock")
    s.pos = next(i for i, it in enumerate(s.items) if it["id"] == eid)
    for key in ("t", "4", "0", "enter"):
        s.handle(key)
    out = import_flights(ff, run, progress=False)
    assert (out.count("imported"), out.count("skipped")) == (1, 3), out.table()
    after = {e["id"]: e for e in json.loads((run / "manifest.json").read_text())["episodes"]}[eid]
    assert (before["frames"], after["frames"]) == (63, 41 + 3)
    assert after["provenance"]["terminal_moved"] == {"frame": 40, "by": ["eve"]}
    assert after["episode_reviewer"] == "eve" and not stale_decisions(run)
    assert not verify_run(run)[0]
    bad = tmp_path / "bad.csv"
    bad.write_text(f"item,decision,frame\n{eid},terminal,x\n")
    with pytest.raises(UserError, match="line 2: terminal moves a real flight's terminal frame"):
        import_csv(run, "episodes", "eve", bad, {eid}, 32)
    bad.write_text(f"item,decision,frame\n{eid},terminal,500\n")
    import_csv(run, "episodes", "eve", bad, {eid}, 32)    # eve's latest decision: beyond the flight's end
    out = import_flights(ff, run, progress=False)
    (failed,) = [r for r in out.reports if r.status == "failed"]
    assert "episodes.jsonl: real-ulog/t0/start0/e00: field 'frame': terminal frame 500 is outside" in failed.message


def test_real_lerobot_loads_the_export_of_a_real_run(imported, tmp_path):
    """The export of imported flights, opened by lerobot itself (an interpreter of its own)."""
    import os
    import subprocess
    py = os.environ.get("FGEQA_LEROBOT_PYTHON", "")
    if not py or not Path(py).is_file():
        pytest.skip("set FGEQA_LEROBOT_PYTHON to an interpreter with lerobot installed to run this check")
    from tests.conftest import fgeqa
    root, _, _ = imported
    fgeqa("export", "lerobot", str(root / "run"), str(tmp_path / "lr"), "--quiet")
    code = ("from lerobot.datasets.lerobot_dataset import LeRobotDataset as D; import sys; "
            "d = D('local/fgeqa-real', root=sys.argv[1], video_backend='pyav'); x = d[len(d) - 1]; "
            "print(d.num_episodes, d.num_frames, tuple(x['observation.images.fpv'].shape), tuple(x['action'].shape))")
    r = subprocess.run([py, "-c", code, str(tmp_path / "lr")], capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr[-2000:]
    assert r.stdout.split()[:2] == ["4", "242"] and "(7,)" in r.stdout
