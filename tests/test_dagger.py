"""DAgger: visited states from ``fgeqa eval --record-states`` (any policy, a served one included),
the aggregate stage's expert corrections, and the round driver ``bench.dagger``."""
from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pytest

from conftest import fgeqa, steps_done

ROOT = Path(__file__).resolve().parents[1]


def _round_spec(path: Path, *states: Path, **aggregate) -> Path:
    import yaml
    body = {"extends": str(ROOT / "manifests" / "smoke.yaml"),
            "aggregate": {"states": [str(s) for s in states], **aggregate}}
    path.write_text(yaml.safe_dump(body))
    return path


def _aggregated(run: Path) -> list[dict]:
    m = json.loads((run / "manifest.json").read_text())
    return [e for e in m["episodes"] if e.get("source") == "aggregated"]


def _round_keys(run: Path, r: int) -> dict[str, str]:
    """Per unit of the aggregate stage, the key its round ``r`` was made under."""
    recs = [json.loads(p.read_text()) for p in sorted((run / "stages" / "6_aggregate").glob("*.json"))]
    return {rec["unit"]: rec["round_keys"][str(r)] for rec in recs if str(r) in rec.get("round_keys", {})}


@pytest.fixture(scope="module")
def served_round(smoke_run, tiny_checkpoint, tmp_path_factory):
    """One round for a policy behind ``fgeqa serve``: its train-split flights (recorded and fresh
    starts) recorded, then aggregated into a round folder made from the smoke run."""
    from bench.dagger import prepare_round_run
    from test_serving import ServeProcess
    root = tmp_path_factory.mktemp("dagger")
    srv = ServeProcess(tiny_checkpoint, root / "serve.log")
    try:
        r = fgeqa("eval", smoke_run, "--split", "train", "--policy", f"served={srv.url}", "--seeds", "1",
                  "--fresh-starts", "1", "--record-states", root / "states.json", "--out", root / "eval",
                  "--gif", "0", "--plots", "0", "--quiet", check=False)
    finally:
        srv.stop()
    assert r.returncode == 0, r.stdout + r.stderr
    spec = _round_spec(root / "round.yaml", root / "states.json", final_s=2.0, retrace=True)
    prepare_round_run(smoke_run, root / "run")
    r = fgeqa("run", spec, "--out", root / "run", "--workers", "1", "--quiet", check=False)
    assert r.returncode == 0, r.stdout + r.stderr
    return root, r.stdout


def test_a_served_policy_gets_expert_labels_for_its_own_flights(served_round, smoke_run):
    root, out = served_round
    doc = json.loads((root / "states.json").read_text())
    assert doc["format"] == "fgeqa-visited/1" and doc["split"] == "train"
    assert doc["policies"]["served"].startswith("served=ws://")
    base = json.loads((smoke_run / "manifest.json").read_text())
    train = [e for e in base["episodes"] if e["split"] == "train" and e.get("qa")]
    flights = doc["flights"]
    assert {f["start"] for f in flights} == {"recorded", "fresh"}
    assert len([f for f in flights if f["start"] == "recorded"]) == len(train)
    by_id = {e["id"]: e for e in train}
    for f in flights:
        poses = np.asarray(f["poses"])
        assert poses.shape[1] == 5 and f["chunk_starts"][0] == 0
        assert f["chunk_starts"] == sorted(f["chunk_starts"]) and f["chunk_starts"][-1] < max(len(poses), 1)
        assert f["endpoint"] == by_id[f["episode"]]["endpoint"]
        assert (f["end"] == "collision") == (f["blocked"] is not None)
    assert steps_done(out)["QA + filters"] == 0          # stages 1-5 reused, nothing built again
    agg = _aggregated(root / "run")
    assert agg, "the served policy's flights gave no correction"
    base_ids = {e["id"] for e in base["episodes"]}
    for e in agg:
        assert e["round"] == 1 and e["policy"] == "served" and e["split"] == "train"
        assert e["base_episode"] in base_ids and e["id"].startswith(e["base_episode"] + "/r1-")
        assert e["label_from"] in (0, 1) and e["qa"]
    new = json.loads((root / "run" / "manifest.json").read_text())
    # the recorded episodes are published as they were
    old = {e["id"]: e["trajectory_sha256"] for e in base["episodes"]}
    assert {e["id"]: e["trajectory_sha256"] for e in new["episodes"] if e["id"] in old} == old
    frames = {e["id"]: e["frames"] for e in base["episodes"] if e["split"] == "train"}
    assert sum(e["frames"] for e in agg) <= 0.5 * sum(frames.values())
    r = fgeqa("verify", root / "run")
    assert "OK" in r.stdout


def test_corrections_fly_clear_from_the_visited_state_to_the_endpoint(served_round):
    """Each correction starts at a pose the policy flew (after its start frame), keeps clear of
    the scene by the spec's margin, and stays within the UAV's speed limit."""
    from pipeline.manifest import load_manifest, resolve
    from pipeline.shards import ShardReader
    from pipeline.spec import spec_from_manifest
    root, _ = served_round
    states = json.loads((root / "states.json").read_text())["flights"]
    m = load_manifest(root / "run")
    spec = spec_from_manifest(m)
    step = spec.uav.max_speed_mps / spec.output.fps
    for e in _aggregated(root / "run"):
        with ShardReader(resolve(m, e["shard"])) as rd:
            ep = rd.episode(e["id"], images=False)
        flown = [f for f in states if f["episode"] == e["base_episode"]]
        first = ep.states[e["label_from"]][:3]
        assert any(np.min(np.linalg.norm(np.asarray(f["poses"])[:, :3] - first, axis=1)) < 1e-4 for f in flown)
        moves = np.linalg.norm(np.diff(ep.states[e["label_from"]:, :3], axis=0), axis=1)
        assert moves.max() <= step + 1e-6
        if e["to_stop"]:            # a flight's last seconds: flown on to the endpoint, and stopped there
            assert ep.actions[-1][6] == 1.0 and ep.actions[e["label_from"]:-1, 6].min() < 1.0
        else:
            assert len(ep.states) - e["label_from"] <= int(round(spec.aggregate.horizon_s * spec.output.fps)) + 1
    assert any(e["to_stop"] for e in _aggregated(root / "run"))


def test_a_flights_last_seconds_are_corrected_to_the_stop():
    """The candidate states: a collided flight's last free pose, then its last ``final_s``
    seconds (to the stop), then one every ``every_s``; those near the recorded flights left out."""
    from dataclasses import replace

    from pipeline.spec import AggregateSpec, Spec
    from pipeline.stages.aggregate import candidate_states
    from pipeline.visited import VisitedFlight
    spec = replace(Spec(), aggregate=AggregateSpec(every_s=1.0, final_s=2.0, final_every_s=0.5))
    poses = np.zeros((51, 5))
    poses[:, 0] = np.linspace(0.0, 10.0, 51)
    flight = VisitedFlight("p", "e", "t", "ep", "q", 0, "recorded", "collision", poses, (0,), (10.2, 0, 0, 0, 0), "tree")
    recorded = np.array([[0.0, 0.0, 0.0], [9.1, 0.0, 0.0]])       # covers steps 0 and 45
    got = {k: (prio[0], to_stop) for prio, k, to_stop in candidate_states(flight, recorded, np.array([20.0, 0, 0]), spec)}
    assert got[50] == (0, True)                                  # the last free pose, once
    assert {k for k, (c, _) in got.items() if c == 1} == {40, 35, 30}
    assert all(t for c, t in got.values() if c < 2) and not any(t for c, t in got.values() if c == 2)
    assert {k for k, (c, _) in got.items() if c == 2} == {10, 20}   # 0: recorded; 30, 40: final
    ranked = sorted(candidate_states(flight, recorded, np.array([20.0, 0, 0]), spec), key=lambda c: c[0])
    assert [k for prio, k, _ in ranked if prio[0] == 2] == [20, 10]           # farthest from the recorded first
    off = replace(spec, aggregate=AggregateSpec(final_s=0.0))
    assert not any(t for _, k, t in candidate_states(replace(flight, end="stop"), recorded, np.zeros(3) + 20, off))


def test_a_blocked_state_is_corrected_the_way_the_policy_came():
    """``retrace``: from a state too near something for any route, the correction flies the
    flown path back to the state the planner's route starts from, then that route."""
    from pipeline.geometry import Pose
    from pipeline.spec import UAVSpec
    from pipeline.stages.aggregate import _retraced
    from pipeline.trajectory import plan_flight
    from pipeline.visited import VisitedFlight
    poses = np.zeros((12, 5))
    poses[:, 0] = np.linspace(0.0, 1.1, 12)
    poses[:, 3] = np.linspace(0.0, 0.3, 12)
    flight = VisitedFlight("p", "e", "t", "ep", "q", 0, "recorded", "collision", poses, (0,), None, "target")
    planned = plan_flight(Pose(*poses[6]), Pose(-2.0, 1.0, 0.5, 1.0, -0.2), (0.0, 3.0, 0.0), UAVSpec(), 10.0)
    got = _retraced(flight, 11, 6, planned)
    assert [p.state().tolist() for p in got.poses[:6]] == [Pose(*poses[k]).state().tolist() for k in range(11, 5, -1)]
    assert got.poses[5:] == planned.poses and np.array_equal(got.actions[5:], planned.actions)
    for k in range(5):                   # each command takes the pose to the next one back, stop 0
        assert np.allclose(got.poses[k].apply(got.commands[k]).state(), got.poses[k + 1].state())
        assert got.actions[k][6] == 0.0


def test_a_changed_states_file_gives_a_new_round_not_a_stale_one(served_round, smoke_run, tmp_path):
    """The same spec over a states file re-recorded by another policy reruns the corrections;
    a second round keeps the first round's corrections as they were."""
    from bench.dagger import prepare_round_run
    root, _ = served_round
    run = tmp_path / "run"
    prepare_round_run(root / "run", run)
    before = {e["id"]: e["trajectory_sha256"] for e in _aggregated(root / "run")}
    keys = _round_keys(root / "run", 1)
    assert keys
    states = root / "states.json"
    fgeqa("eval", smoke_run, "--split", "train", "--policy", "random", "--seeds", "2", "--record-states",
          tmp_path / "r2.json", "--out", tmp_path / "eval", "--gif", "0", "--plots", "0", "--quiet")
    spec2 = _round_spec(tmp_path / "round2.yaml", states, tmp_path / "r2.json", final_s=2.0, retrace=True)
    r = fgeqa("run", spec2, "--out", run, "--workers", "2", "--quiet", check=False)
    assert r.returncode == 0, r.stdout + r.stderr
    agg = _aggregated(run)
    assert {e["id"]: e["trajectory_sha256"] for e in agg if e["round"] == 1} == before
    assert _round_keys(run, 1) == keys       # copied as written, not planned and rendered again
    assert {e["policy"] for e in agg if e["round"] == 2} == {"random"}
    # the states file of round 2 re-recorded in place by another policy: not silently kept
    fgeqa("eval", smoke_run, "--split", "train", "--policy", "stay,random", "--seeds", "1", "--record-states",
          tmp_path / "r2.json", "--out", tmp_path / "eval2", "--gif", "0", "--plots", "0", "--quiet")
    r = fgeqa("run", spec2, "--out", run, "--workers", "1", "--quiet")
    # the train target's unit runs again; the test target, whose flights no file holds, does not
    assert steps_done(r.stdout)["expert corrections"] == 1
    again = _aggregated(run)
    assert {e["id"]: e["trajectory_sha256"] for e in again if e["round"] == 1} == before
    assert {e["id"] for e in again if e["round"] == 2} != {e["id"] for e in agg if e["round"] == 2}
    assert _round_keys(run, 1) == keys


def test_aggregated_episodes_export_marked_and_train_from_label_from(served_round, tiny_checkpoint, tmp_path):
    import pyarrow.parquet as pq

    from train.data import ActionDataset, load_episodes
    from pipeline.manifest import load_manifest
    root, _ = served_round
    fgeqa("export", "lerobot", root / "run", tmp_path / "lerobot")
    t = pq.read_table(tmp_path / "lerobot" / "meta" / "episodes" / "chunk-000" / "file-000.parquet").to_pylist()
    marked = {r["episode_id"]: (r["source"], r["round"], r["label_from"]) for r in t}
    for e in _aggregated(root / "run"):
        assert marked[e["id"]] == ("aggregated", 1, e["label_from"])
    assert {v[0] for k, v in marked.items() if "/r1-" not in k} == {"planner"}
    m = load_manifest(root / "run")
    eps = load_episodes(m, "train")
    ds = ActionDataset(m, eps, (tiny_checkpoint / "tokenizer.json").read_text(), image_size=16, horizon=10,
                       max_question_tokens=8)
    for j, e in enumerate(eps):
        ks = ds.index[ds.index[:, 0] == j, 1]
        assert ks.min() == int(e.meta.get("label_from", 0)) and ks.max() == len(e.frames) - 1


def test_states_file_and_aggregate_spec_errors(tmp_path, smoke_run):
    from pipeline.spec import SpecError, load_spec
    from pipeline.visited import VisitedError, read_visited
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"format": "fgeqa-visited/1", "flights": [{"policy": "p", "episode": "e"}]}))
    with pytest.raises(VisitedError, match=r"bad.json: flights\[0\]: field 'poses' is missing"):
        read_visited(bad)
    bad.write_text(json.dumps({"format": "other/1"}))
    with pytest.raises(VisitedError, match="field 'format'"):
        read_visited(bad)
    with pytest.raises(SpecError, match=r"aggregate.states\[0\]: no such file"):
        load_spec(_round_spec(tmp_path / "s.yaml", tmp_path / "missing.json"))
    with pytest.raises(SpecError, match="aggregate.max_frames_share"):
        load_spec(_round_spec(tmp_path / "s.yaml", bad, max_frames_share=0.9))
    r = fgeqa("eval", smoke_run, "--policy", "stay", "--fresh-starts", "1", "--out", tmp_path / "e", check=False)
    assert r.returncode == 2 and "--fresh-starts" in r.stderr
    r = fgeqa("run", _round_spec(tmp_path / "s.yaml", bad), "--out", tmp_path / "never", check=False)
    assert r.returncode == 2 and "bad.json" in r.stderr and not (tmp_path / "never" / "manifest.json").exists()


def test_the_round_driver_resumes(smoke_run, tiny_checkpoint, tmp_path):
    """``bench.dagger``: round 0's and round 1's test flights, the table and plot; run again, it
    does nothing it has done."""
    import subprocess
    cfg = tmp_path / "dagger.yaml"
    (tmp_path / "train.yaml").write_text("train: {batch_size: 8, warmup_steps: 1, save_every: 2, threads: 1, "
                                         "init_trains: all, log_every: 1}\n")
    cfg.write_text(f"spec: {ROOT / 'manifests' / 'smoke.yaml'}\nrun: {smoke_run}\ninit: {tiny_checkpoint}\n"
                   f"train_config: train.yaml\nout: out\nrounds: 1\nsteps: 2\nfresh_starts: 0\ntest_seeds: 1\n"
                   f"workers: 1\n")
    cmd = [sys.executable, "-m", "bench.dagger", str(cfg), "--quiet"]
    r = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True)
    assert r.returncode == 0, r.stdout + r.stderr
    data = json.loads((tmp_path / "out" / "dagger.json").read_text())
    assert [row["round"] for row in data["rounds"]] == [0, 1]
    assert data["rounds"][1]["episodes_added"] >= 0 and (tmp_path / "out" / "dagger.png").is_file()
    first = (tmp_path / "out" / "commands.sh").read_text().splitlines()
    r = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True)
    assert r.returncode == 0, r.stdout + r.stderr
    again = (tmp_path / "out" / "commands.sh").read_text().splitlines()[len(first):]
    assert [c.split()[1] for c in again] == ["run"]       # only the (resumable, skipping) fgeqa run
