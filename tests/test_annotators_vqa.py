"""Generic VQA from a LLaVA-Instruct-150K-layout file: filter counts and the shard it writes."""
from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from annotators.generic_vqa import build_vqa_shard, is_objective, is_self_contained
from pipeline.shards import read_vqa_shard

FIXTURE = Path(__file__).resolve().parents[1] / "annotators" / "fixtures" / "llava_mini"
JSON = FIXTURE / "llava_instruct_mini.json"
IMAGES = FIXTURE / "images"


def test_fixture_filter_counts_and_shard(tmp_path):
    out = tmp_path / "vqa.mcap"
    info = build_vqa_shard(JSON, IMAGES, out)
    assert info["records"] == 20
    assert info["samples"] == 13
    assert info["dropped"] == {"answer_too_long": 2, "context_dependent": 1, "empty": 1,
                               "malformed_record": 3, "missing_image": 2, "not_objective": 5}
    samples = read_vqa_shard(out)
    assert len(samples) == 13 and not (tmp_path / "vqa.mcap.tmp").exists()
    by_id = {s["id"]: s for s in samples}
    assert by_id["000000000001"]["question"] == "What color is the circle?"
    assert by_id["000000000001"]["answer"] == "Red"
    assert set(by_id) >= {"200000000001-t0", "200000000001-t1", "200000000002-t2"}
    assert "200000000001-t2" not in by_id             # "What color is it?" needs the dialogue
    assert all(len(s["answer"]) <= 32 and "<image>" not in s["question"] and s["source"] == "llava_instruct_150k"
               for s in samples)
    # the answers are true of the images: the circle of 000000000001 is red (BGR)
    img = cv2.imdecode(np.frombuffer(by_id["000000000001"]["image"], np.uint8), cv2.IMREAD_COLOR)
    b, g, r = img[80, 80].astype(int)
    assert r > 180 and g < 60 and b < 60
    # deterministic bytes
    again = build_vqa_shard(JSON, IMAGES, tmp_path / "again.mcap")
    assert again["sha256"] == info["sha256"]


def test_max_samples_and_bad_input(tmp_path):
    info = build_vqa_shard(JSON, IMAGES, tmp_path / "few.mcap", max_samples=5)
    assert info["samples"] == 5 and info["dropped"]["over_max_samples"] == 8
    bad = tmp_path / "bad.json"
    bad.write_text('{"not": "a list"}')
    with pytest.raises(ValueError, match="bad.json"):
        build_vqa_shard(bad, IMAGES, tmp_path / "x.mcap")
    bad.write_text("[{")
    with pytest.raises(ValueError, match="bad.json"):
        build_vqa_shard(bad, IMAGES, tmp_path / "x.mcap")
    with pytest.raises(ValueError, match="image folder"):
        build_vqa_shard(JSON, tmp_path / "nowhere", tmp_path / "x.mcap")
    assert not (tmp_path / "x.mcap").exists()


def test_png_images_are_reencoded(tmp_path):
    img = np.zeros((32, 32, 3), np.uint8)
    img[:] = (0, 200, 0)
    cv2.imwrite(str(tmp_path / "a.png"), img)
    (tmp_path / "d.json").write_text(json.dumps([{"id": "1", "image": "a.png", "conversations": [
        {"from": "human", "value": "<image>\nWhat color is the image?"}, {"from": "gpt", "value": "Green"}]}]))
    build_vqa_shard(tmp_path / "d.json", tmp_path, tmp_path / "v.mcap")
    (s,) = read_vqa_shard(tmp_path / "v.mcap")
    assert s["image"][:3] == b"\xff\xd8\xff"


@pytest.mark.parametrize("q,objective", [
    ("What color is the bus?", True), ("How many people are in the image?", True),
    ("Is there a dog on the bench?", True), ("Which side of the road is the car on?", True),
    ("Describe the scene.", False), ("Why is the man holding an umbrella?", False),
    ("What might be the purpose of this gathering?", False), ("How would you improve the room?", False),
    ("What are the potential dangers here?", False), ("Can you elaborate on the elements of the picture?", False)])
def test_objective_rule(q, objective):
    assert is_objective(q) == objective


def test_self_contained_rule():
    assert is_self_contained("How many cars are there in the street?")
    assert not is_self_contained("What color is it?")
    assert not is_self_contained("Are they wearing helmets?")
