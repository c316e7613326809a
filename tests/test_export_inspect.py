"""``fgeqa inspect SHARD`` and the shipped Foxglove layout."""
from __future__ import annotations

import json

import pytest
from mcap.reader import make_reader

from conftest import fgeqa
from pipeline.cli import main
from pipeline.export import FOXGLOVE_LAYOUT
from pipeline.export.inspect import inspect_shard
from pipeline.manifest import load_manifest, resolve
from pipeline.shards import (TOPIC_ACTION, ShardError, ShardReader, TOPIC_CALIB, TOPIC_IMAGE, TOPIC_POSE, TOPIC_QA, TOPIC_STATE,
                             TOPIC_TF, TOPIC_TRAJ)
from test_export_common import RUN_KINDS, get_run


@pytest.fixture(scope="module", params=RUN_KINDS)
def run(request):
    return get_run(request, request.param)


def _true_counts(path):
    counts = {}
    with open(path, "rb") as f:
        for _s, ch, _m in make_reader(f).iter_messages():
            counts[ch.topic] = counts.get(ch.topic, 0) + 1
    return counts


def test_inspect_lists_topics_counts_and_episodes(run, capsys):
    m = load_manifest(run)
    for shard in m["shards"]:
        path = resolve(m, shard["path"])
        info = inspect_shard(path)
        counts = {t["topic"]: t["messages"] for t in info["topics"]}
        assert counts == _true_counts(path)
        eps = [e for e in m["episodes"] if e["shard"] == shard["path"]]
        frames = sum(e["frames"] for e in eps)
        assert counts[TOPIC_IMAGE] == counts[TOPIC_STATE] == counts[TOPIC_ACTION] == frames
        assert counts[TOPIC_TRAJ] == counts[TOPIC_QA] == len(eps)
        by_topic = {t["topic"]: t for t in info["topics"]}
        assert by_topic[TOPIC_IMAGE]["schema"] == "foxglove.CompressedImage"
        assert by_topic[TOPIC_IMAGE]["encoding"] == "protobuf"
        assert by_topic[TOPIC_STATE]["encoding"] == "json"
        got = {e["id"]: e for e in info["episodes"]}
        assert set(got) == {e["id"] for e in eps}
        for e in eps:
            g = got[e["id"]]
            assert (g["environment"], g["target"], g["frames"]) == (e["environment"], e["target"], e["frames"])
            assert g["qa"] == len(e["qa"])
            assert g["duration_s"] == pytest.approx(e["frames"] / m["fps"])
        assert main(["inspect", str(path)]) == 0
        out = capsys.readouterr().out
        assert TOPIC_CALIB in out and eps[0]["id"] in out and f"episodes: {len(eps)}, {frames} frames" in out
        assert main(["inspect", str(path), "--json", "--no-episodes"]) == 0
        js = json.loads(capsys.readouterr().out)
        assert js["messages"] == sum(counts.values()) and js["episodes"][0]["qa"] is None


def test_inspect_vqa_shard(run):
    m = load_manifest(run)
    if not m.get("generic_vqa"):
        pytest.skip("run has no generic VQA shard")
    info = inspect_shard(resolve(m, m["generic_vqa"]["path"]))
    assert info["vqa_samples"] == m["generic_vqa"]["samples"]
    assert {t["topic"]: t["messages"] for t in info["topics"]} == {"/vqa/image": info["vqa_samples"],
                                                                  "/vqa/sample": info["vqa_samples"]}


def test_inspect_bad_input(tmp_path, capsys):
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(b"not an mcap file at all")
    assert main(["inspect", str(junk)]) == 2
    err = capsys.readouterr().err.strip()
    assert str(junk) in err and err.count("\n") == 0
    assert main(["inspect", str(tmp_path / "missing.mcap")]) == 2


@pytest.mark.parametrize("keep", [0.5, 0.9, 0.999, 12], ids=["half", "most", "all-but-the-end", "12-bytes"])
def test_inspect_truncated_shard_says_truncated(run, tmp_path, keep):
    """A shard cut short (an interrupted copy) is named truncated, not misread as a bad record."""
    m = load_manifest(run)
    data = resolve(m, m["shards"][0]["path"]).read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[:keep if isinstance(keep, int) else int(len(data) * keep)])
    r = fgeqa("inspect", cut, check=False)
    assert r.returncode == 2, r.stdout
    err = r.stderr.strip()
    assert err.startswith(f"fgeqa: error: {cut}: truncated MCAP file") and err.count("\n") == 0, err
    assert r.stdout == ""
    with pytest.raises(ShardError, match="truncated"):   # every reader of shards says the same
        ShardReader(cut)


def _panels(node):
    if isinstance(node, str):
        return [node]
    assert set(node) >= {"first", "second", "direction"} and node["direction"] in ("row", "column")
    assert 0 < node.get("splitPercentage", 50) < 100
    return _panels(node["first"]) + _panels(node["second"])


def test_foxglove_layout():
    lay = json.loads(FOXGLOVE_LAYOUT.read_text())
    panels = _panels(lay["layout"])
    assert sorted(panels) == sorted(lay["configById"]), "every panel in the tree is configured, and only those"
    by_type: dict[str, list[dict]] = {}
    for pid in panels:
        by_type.setdefault(pid.split("!")[0], []).append(lay["configById"][pid])
    (img,) = by_type["Image"]
    assert img["imageMode"]["imageTopic"] == TOPIC_IMAGE and img["imageMode"]["calibrationTopic"] == TOPIC_CALIB
    (three,) = by_type["3D"]
    assert three["followTf"] == "uav"
    assert {TOPIC_POSE, TOPIC_TRAJ} <= {t for t, c in three["topics"].items() if c["visible"]}
    frames = {k.split(":", 1)[1] for k, c in three["transforms"].items() if c["visible"]}
    assert frames == {"world", "uav", "camera", "camera_optical"}
    plotted = {p["value"] for cfg in by_type["Plot"] for p in cfg["paths"]}
    assert {f"{TOPIC_STATE}.{f}" for f in ("x", "y", "z", "gimbal_pitch")} <= plotted
    assert {f"{TOPIC_ACTION}.{f}" for f in ("dx", "dy", "dz", "stop")} <= plotted
    (raw,) = by_type["RawMessages"]
    assert raw["topicPath"] == TOPIC_QA
    # the plotted fields are fields the shards' JSON schemas declare
    from pipeline.shards import _JSON_SCHEMAS
    declared = {"/fgeqa/state": set(_JSON_SCHEMAS["fgeqa.State"]["properties"]),
                "/fgeqa/action": set(_JSON_SCHEMAS["fgeqa.Action"]["properties"])}
    for path in plotted:
        topic, fld = path.rsplit(".", 1)
        assert fld in declared[topic], path


def test_foxglove_layout_topics_are_in_the_shards(run):
    lay = json.loads(FOXGLOVE_LAYOUT.read_text())
    named = set()
    for pid, cfg in lay["configById"].items():
        kind = pid.split("!")[0]
        if kind == "Image":
            named |= {cfg["imageMode"]["imageTopic"], cfg["imageMode"]["calibrationTopic"]}
        elif kind == "3D":
            named |= set(cfg["topics"])
        elif kind == "Plot":
            named |= {p["value"].rsplit(".", 1)[0] for p in cfg["paths"]}
        elif kind == "RawMessages":
            named.add(cfg["topicPath"])
    m = load_manifest(run)
    topics = {t["topic"] for t in inspect_shard(resolve(m, m["shards"][0]["path"]), episodes=False)["topics"]}
    assert named <= topics, named - topics
    assert TOPIC_TF in topics  # the frames the 3D panel draws come from /tf
