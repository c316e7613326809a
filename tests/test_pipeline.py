"""The five stages end to end on a small user scene: resume, determinism, filters, bad input."""
from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import yaml

from conftest import ROOT, STAGE_ROWS, fgeqa, steps_done
from depot_scene import make_depot, tree_digest


@pytest.fixture(scope="module")
def reference(depot, tmp_path_factory) -> Path:
    """One uninterrupted single-worker run: the reference every other run must equal."""
    out = tmp_path_factory.mktemp("ref") / "run"
    r = fgeqa("run", depot, "--out", out, "--workers", "1", "--quiet")
    assert "publish" in r.stdout
    return out


def load(run: Path) -> dict:
    return json.loads((run / "manifest.json").read_text())


def test_run_publishes_and_verifies(reference):
    m = load(reference)
    assert m["episodes"], "the depot run should keep the car's episodes"
    assert all(e["qa"] for e in m["episodes"])
    assert {e["split"] for e in m["episodes"]} <= {"train", "val", "test"}
    r = fgeqa("verify", reference)
    assert "OK" in r.stdout
    assert m["stats"]["observation.state"]["count"] > 0
    assert len(m["stats"]["action"]["mean"]) == 7


def test_two_workers_give_identical_bytes(depot, reference, tmp_path):
    out = tmp_path / "run2"
    fgeqa("run", depot, "--out", out, "--workers", "2", "--quiet")
    assert tree_digest(out) == tree_digest(reference)


def test_ray_gives_identical_bytes(depot, reference, tmp_path):
    pytest.importorskip("ray")
    out = tmp_path / "ray"
    fgeqa("run", depot, "--out", out, "--workers", "2", "--executor", "ray", "--quiet")
    assert tree_digest(out) == tree_digest(reference)


@pytest.mark.parametrize("delay", [0.8, 2.0, 3.2])
def test_kill_at_any_moment_then_rerun_is_identical(depot, reference, tmp_path, delay):
    out = tmp_path / "killed"
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    proc = subprocess.Popen([sys.executable, "-m", "pipeline.cli", "run", str(depot), "--out", str(out),
                             "--workers", "2", "--quiet"], cwd=ROOT, env=env,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    time.sleep(delay)
    os.killpg(proc.pid, signal.SIGKILL)      # the workers die with it
    proc.wait()
    if (out / "manifest.json").exists():     # a manifest that exists lists only complete shards
        fgeqa("verify", out)
    fgeqa("run", depot, "--out", out, "--workers", "2", "--quiet")
    assert tree_digest(out) == tree_digest(reference)


def test_rerun_skips_everything(depot, reference, tmp_path):
    out = tmp_path / "again"
    shutil.copytree(reference, out)
    before = tree_digest(out)
    r = fgeqa("run", depot, "--out", out, "--workers", "1", "--quiet")
    rows = [l for l in r.stdout.splitlines() if l.startswith("| ") and "stage" not in l and "---" not in l]
    for row in rows[:5]:
        cells = [c.strip() for c in row.strip("|").split("|")]
        assert cells[1] == "0" and cells[2] == "2", row     # done 0, skipped 2
    assert tree_digest(out) == before


def test_changed_field_reruns_only_the_stages_after_it(depot, reference, tmp_path):
    out = tmp_path / "changed"
    shutil.copytree(reference, out)
    spec = yaml.safe_load(depot.read_text())
    spec["qa"] = {"max_per_endpoint": 1}
    changed = depot.parent / "spec_changed.yaml"
    changed.write_text(yaml.safe_dump(spec))
    mtimes = {p: p.stat().st_mtime_ns for p in (out / "stages").glob("[1-4]_*/*.json")}
    r = fgeqa("run", changed, "--out", out, "--workers", "1", "--quiet", "--rebuild")
    assert all(p.stat().st_mtime_ns == t for p, t in mtimes.items()), "stages 1-4 must not rerun"
    qa_row = next(l for l in r.stdout.splitlines() if l.startswith("| QA + filters |"))
    assert qa_row.split("|")[2].strip() == "2"               # both targets' stage 5 reran
    assert all(len(e["qa"]) <= 1 for e in load(out)["episodes"])


def _predicted(spec_path: Path, run: Path) -> dict[str, tuple[int, int]]:
    """What ``pipeline.spec_change`` says the spec would rebuild: step title -> (targets by the
    step's own key, through its inputs); publish as through its inputs (it rewrites nothing when
    the records it reads come out the same)."""
    from pipeline.runner import default_steps
    from pipeline.spec import load_spec
    from pipeline.spec_change import spec_change
    from pipeline.stage import units_of
    spec = load_spec(spec_path)
    change = spec_change(spec, run, default_steps(), units_of(spec))
    out = dict(change.stages)
    if change.publish:
        out["publish shards + manifest"] = (0, 1)
    return out


# (field, new value, steps that must rerun, steps that must not)
READS = [
    ("output.episodes_per_shard", 3, ["publish shards + manifest"], STAGE_ROWS[:5]),
    # the endpoints' selection weighs what the start views show; their renders are reused
    ("starts.min_clearance_m", 1.3, ["initial views", "visibility filter", "endpoints + review"], []),
    ("visibility.keep", ["fully"], ["visibility filter"], ["initial views", "endpoints + review"]),
    ("endpoints.min_completeness", 0.9, ["endpoints + review"], ["initial views", "visibility filter"]),
    ("perturbation.share", 0.6, ["trajectories", "QA + filters"], STAGE_ROWS[:3]),
]


@pytest.mark.parametrize("field,value,rerun,kept", READS, ids=[r[0] for r in READS])
def test_a_field_reruns_the_steps_that_read_it(depot, reference, tmp_path, field, value, rerun, kept):
    out = tmp_path / "changed"
    shutil.copytree(reference, out)
    spec = yaml.safe_load(depot.read_text())
    section, name = field.split(".")
    spec.setdefault(section, {})[name] = value
    changed = depot.parent / f"spec_{section}_{name}.yaml"
    changed.write_text(yaml.safe_dump(spec))
    renders = {p: p.stat().st_mtime_ns for p in (out / "stages" / "3_endpoints").rglob("*.jpg")}
    predicted = _predicted(changed, out)
    done = steps_done(fgeqa("run", changed, "--out", out, "--workers", "1", "--quiet", "--rebuild").stdout)
    assert all(done[s] > 0 for s in rerun), done
    assert all(done[s] == 0 for s in kept), done
    # the check before the run named what reran: every step it says reruns by its own key did,
    # the others it names rerun where their inputs changed, and no step it left out reran
    assert {s for s, (own, _) in predicted.items() if own} <= {s for s, n in done.items() if n}, (predicted, done)
    assert {s for s, n in done.items() if n} <= set(predicted), (predicted, done)
    assert all(p.stat().st_mtime_ns == t for p, t in renders.items()), "no field here changes a candidate's render"
    if field == "endpoints.min_completeness":     # the automated review follows the new threshold
        for rec in records(out, "3_endpoints").values():
            for c in rec["candidates"]:
                ev = c["evidence"]
                assert c["auto"] == (not c["blocked"] and ev["unoccluded"] >= 0.95
                                     and ev["completeness"] >= value and len(c["legible"]) >= 1)


def test_second_run_on_same_folder_is_refused(depot, tmp_path):
    out = tmp_path / "locked"
    out.mkdir()
    import fcntl
    with open(out / ".lock", "w") as f:
        fcntl.flock(f, fcntl.LOCK_EX)
        r = fgeqa("run", depot, "--out", out, "--quiet", check=False)
    assert r.returncode == 2 and "another fgeqa run" in r.stderr


def test_verify_names_truncated_and_altered_shards(reference, tmp_path):
    out = tmp_path / "damaged"
    shutil.copytree(reference, out)
    shards = sorted((out / "shards").glob("shard-*.mcap"))
    data = shards[0].read_bytes()
    shards[0].write_bytes(data[: len(data) // 2])
    if len(shards) > 1:
        b = bytearray(shards[1].read_bytes())
        b[len(b) // 2] ^= 0xFF
        shards[1].write_bytes(bytes(b))
    r = fgeqa("verify", out, check=False)
    assert r.returncode != 0
    assert shards[0].name in r.stderr
    if len(shards) > 1:
        assert shards[1].name in r.stderr


# -- the filters, each on the run's real records ---------------------------------------------

def records(run: Path, stage: str) -> dict[str, dict]:
    return {p.stem: json.loads(p.read_text()) for p in sorted((run / "stages" / stage).glob("*.json"))}


def test_visibility_filter_drops_invisible_views(depot, tmp_path):
    # the car boxed in by a ring wall, starts below its top: every view of the car is hidden
    folder = tmp_path / "boxed"
    spec_path = make_depot(folder)
    scene = yaml.safe_load((folder / "depot.yaml").read_text())
    wall = folder / "meshes" / "ring.stl"
    import trimesh
    ring = trimesh.creation.annulus(r_min=5.0, r_max=5.4, height=6.0)
    ring.apply_translation((0, 0, 3.0))
    ring.export(wall)
    scene["bodies"].append({"id": "ring", "mesh": "meshes/ring.stl", "kind": "wall", "position": [0, 0, 0]})
    (folder / "depot.yaml").write_text(yaml.safe_dump(scene))
    spec = yaml.safe_load(spec_path.read_text())
    spec["starts"]["altitude_m"] = [1.5, 2.5]
    spec_path.write_text(yaml.safe_dump(spec))
    out = tmp_path / "run"
    fgeqa("run", spec_path, "--out", out, "--workers", "1", "--stage", "2", "--quiet")
    vis = records(out, "2_visibility")["depot-000__t0"]
    assert vis["views"] and all(v["label"] == "invisible" and not v["kept"] for v in vis["views"])
    assert vis["summary"]["dropped"] == {"invisible": len(vis["views"])}


def test_endpoint_decisions_follow_the_thresholds(reference):
    from pipeline.spec import EndpointSpec
    ep = EndpointSpec()   # the depot spec keeps the default thresholds
    for rec in records(reference, "3_endpoints").values():
        for c in rec["candidates"]:
            ev = c["evidence"]
            good = (not c["blocked"] and ev["unoccluded"] >= ep.min_unoccluded
                    and ev["completeness"] >= ep.min_completeness and len(c["legible"]) >= 1)
            assert c["accepted"] == good and c["reviewer"] == "auto"
        assert all(rec["candidates"][i]["accepted"] for i in rec["selected"])


def test_published_trajectories_are_collision_free_and_within_limits(depot, reference):
    from pipeline.shards import ShardReader
    from pipeline.spec import UAVSpec, load_spec
    from pipeline.world import build_scene
    from pipeline.world.simulator import World
    m = load(reference)
    spec = load_spec(depot)
    world = World(build_scene(spec.scene_plans()[0], spec))
    uav = UAVSpec()
    for s in m["shards"]:
        with ShardReader(reference / s["path"]) as r:
            for ep in r.episodes(images=False):
                pos = ep.states[:, :3]
                steps = np.linalg.norm(np.diff(pos, axis=0), axis=1)
                perturbed_at = ep.meta.get("perturbed_at", -1)
                if perturbed_at >= 0:
                    steps = np.delete(steps, perturbed_at - 1)   # the jolt is not flown
                assert steps.max() <= uav.max_speed_mps / 10.0 + 1e-6
                yaw = np.unwrap(np.arctan2(ep.states[:, 3], ep.states[:, 4]))
                dyaw = np.abs(np.diff(yaw))
                if perturbed_at >= 0:
                    dyaw = np.delete(dyaw, perturbed_at - 1)
                assert np.degrees(dyaw.max()) <= uav.max_yaw_rate_dps / 10.0 + 1e-6
                dpitch = np.abs(np.diff(ep.states[:, 5]))
                if perturbed_at >= 0:
                    dpitch = np.delete(dpitch, perturbed_at - 1)
                assert np.degrees(dpitch.max()) <= uav.max_gimbal_rate_dps / 10.0 + 1e-6
                assert ep.actions[-1, 6] == 1.0 and ep.actions[0, 6] == 0.0
                assert world.first_collision(pos, radius=uav.radius_m) is None
    world.close()


def test_counterfactual_drops_qa_answerable_from_the_initial_view(reference):
    qa = records(reference, "5_qa")
    starts = {v["id"]: v for rec in records(reference, "1_initial_views").values() for v in rec["views"]}
    eps = {e["id"]: e for rec in records(reference, "4_trajectories").values() for e in rec["episodes"]}
    dropped = kept = 0
    for rec in qa.values():
        for eid, kept_qa in rec["qa"].items():
            start = starts[eps[eid]["start"]]
            legible = set(start["evidence"]["legible_parts"] if "legible_parts" in start["evidence"] else
                          [n for n, p in start["evidence"]["parts"].items() if p["legible"]])
            passed = [g for g in rec["generated"] if g["endpoint"] == eps[eid]["endpoint"]
                      and g["filters"]["self_consistency"]["ok"]]
            for g in passed:
                part = g["id"].split("#")[-1]
                is_kept = any(q["id"] == g["id"] for q in kept_qa)
                assert is_kept == (part not in legible), (eid, g["id"])
                dropped += not is_kept
                kept += is_kept
    assert dropped > 0 and kept > 0    # the billboard's big sign is dropped, the car's plate kept


# -- bad input ---------------------------------------------------------------------------------

BAD = [
    ({"nosuch": 1}, "nosuch: unknown field"),
    ({"seed": "x"}, "seed: expected an integer"),
    ({"starts": {"per_target": 0}}, "starts.per_target"),
    ({"perturbation": {"share": 1.5}}, "perturbation.share"),
    ({"trajectory": {"altitude": "low"}}, "trajectory.altitude"),
    ({"trajectory": {"first": "lift7"}}, "trajectory.first"),
    ({"trajectory": {"clearance_m": -1}}, "trajectory.clearance_m"),
    ({"trajectory": {"look_ahead_deg": 40}}, "trajectory.look_ahead_deg"),
    ({"camera": {"renderer": "vulkan"}}, "camera.renderer"),
    ({"environments": [{"name": "moon"}]}, "environments[0].name"),
    ({"environments": [{"name": "x", "scene_file": "missing.yaml"}]}, "environments[0].scene_file"),
    ({"annotators": {"visibility": {"backend": "vlm"}}}, "annotators.visibility.model"),
    ({"hemisphere": {"elevations_deg": [95]}}, "hemisphere.elevations_deg"),
    ({"splits": {"test": -0.5}}, "splits.test: must be at least 0 and below 1"),
    ({"splits": {"val": 1.5}}, "splits.val: must be at least 0 and below 1"),
    ({"splits": {"val": 0.5, "test": 0.6}}, "splits: val + test must be below 1"),
]


@pytest.mark.parametrize("patch,needle", BAD)
def test_invalid_spec_exits_naming_the_field_and_writes_nothing(tmp_path, patch, needle):
    spec = tmp_path / "bad.yaml"
    spec.write_text(yaml.safe_dump({"name": "bad", **patch}))
    out = tmp_path / "out"
    r = fgeqa("run", spec, "--out", out, check=False)
    assert r.returncode == 2
    assert str(spec) in r.stderr and needle in r.stderr, r.stderr
    assert not out.exists()


def test_spec_schema_page_is_up_to_date():
    from pipeline.spec import schema_markdown
    assert (ROOT / "manifests" / "README.md").read_text() == schema_markdown(), \
        "regenerate manifests/README.md (see its header)"


def test_splits_are_stratified_by_category():
    """Held-out targets spread over the categories; a category of two or more keeps one in train."""
    from pipeline.publish import assign_splits
    from pipeline.spec import spec_from_dict
    sizes = {"car": 12, "bench": 8, "bicycle": 5, "tent": 3, "cabin": 2, "pier": 2}
    targets = {f"{c}-{i:02d}/t0": c for c, n in sizes.items() for i in range(n)}
    for seed in range(20):
        spec = spec_from_dict({"name": "s", "seed": seed, "environments": [{"name": "beach"}]})
        splits = assign_splits(targets, spec)
        assert assign_splits(dict(reversed(list(targets.items()))), spec) == splits   # order-free
        counts = {s: sum(1 for v in splits.values() if v == s) for s in ("train", "val", "test")}
        assert counts == {"train": 23, "val": 3, "test": 6}
        for c, n in sizes.items():
            held = sum(1 for t, v in splits.items() if targets[t] == c and v != "train")
            assert held < n, (seed, c)                       # one of its kind in training
            assert abs(held - 0.3 * n) < 1.5, (seed, c, held)   # about its share held out


def test_bad_scene_file_is_one_line_and_leaves_nothing(depot, tmp_path):
    folder = tmp_path / "bad"
    spec_path = make_depot(folder)
    scene = yaml.safe_load((folder / "depot.yaml").read_text())
    scene["bodies"][2]["mesh"] = "meshes/missing.stl"
    (folder / "depot.yaml").write_text(yaml.safe_dump(scene))
    out = tmp_path / "run"
    r = fgeqa("run", spec_path, "--out", out, "--quiet", check=False)
    assert r.returncode == 2, r.stderr
    assert "Traceback" not in r.stderr and len(r.stderr.strip().splitlines()) == 1, r.stderr
    assert "depot.yaml: bodies[2].mesh" in r.stderr
    assert not out.exists()


def test_copies_of_a_user_scene_share_one_split(tmp_path):
    """A scene_file with scenes: 3 is one physical target three times: all copies land in one split."""
    spec_path = make_depot(tmp_path / "copies")
    spec = yaml.safe_load(spec_path.read_text())
    spec["environments"][0]["scenes"] = 3
    spec["starts"]["yaw_offsets_deg"] = [0]
    spec["splits"] = {"val": 0.0, "test": 0.4}
    spec_path.write_text(yaml.safe_dump(spec))
    out = tmp_path / "run"
    fgeqa("run", spec_path, "--out", out, "--workers", "2", "--quiet")
    m = load(out)
    by_target = {}
    for e in m["episodes"]:
        by_target.setdefault(e["target"].split("/", 1)[1], set()).add(e["split"])
        assert m["splits"][e["target"]] == e["split"]
    assert by_target and all(len(s) == 1 for s in by_target.values()), by_target
    groups = m["split_groups"]
    assert groups and all(len({m["splits"][u] for u in us}) == 1 for us in groups.values())
    assert set(groups) <= {"depot/t0", "depot/t1"}
