"""Datasets, normalisation, deterministic order and the tokenizer."""
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

sys.path.insert(0, str(Path(__file__).parent))
from synthetic_run import make_run  # noqa: E402

from pipeline.manifest import load_manifest  # noqa: E402
from pipeline.shards import ShardReader  # noqa: E402
from train.data import ActionDataset, LanguageDataset, Normalizer, StepBatches, load_vqa  # noqa: E402
from train.tokenizer import TextTokenizer, manifest_texts, train_tokenizer  # noqa: E402


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    m = load_manifest(make_run(tmp_path_factory.mktemp("data") / "run"))
    vqa = load_vqa(m)
    return m, vqa, train_tokenizer(manifest_texts(m, vqa), 300)


def test_tokenizer_round_trips_and_is_deterministic(run):
    m, vqa, tok = run
    again = train_tokenizer(manifest_texts(m, vqa), 300)
    assert again.to_json() == tok.to_json()
    held_out = {q["answer"] for e in m["episodes"] if e["split"] != "train" for q in e["qa"]}
    train_text = {q["answer"] for e in m["episodes"] if e["split"] == "train" for q in e["qa"]}
    assert held_out - train_text and not (held_out - train_text) & set(manifest_texts(m, vqa))
    for text in ("abc123", "What is shown on item 3?", "a never-seen wörd 42"):
        assert tok.decode(tok.encode(text)) == text.lower()
    ids, mask = tok.question("What is shown on item 3?", 24)
    assert len(ids) == 24 and ids[sum(mask) - 1] == tok.sep_id
    a_in, a_tgt, a_mask = tok.answer("red", 12)
    assert a_in[0] == tok.bos_id and a_tgt[sum(a_mask) - 1] == tok.eos_id
    assert TextTokenizer.from_json(tok.to_json()).encode("red") == tok.encode("red")


def test_action_samples(run):
    m, _, tok = run
    ds = ActionDataset(m, "train", tok.to_json(), 48, 10, 24)
    train_eps = [e for e in m["episodes"] if e["split"] == "train"]
    assert len(ds) == sum(e["frames"] for e in train_eps)
    ep = train_eps[0]
    last = ds[ep["frames"] - 3]       # three frames before the end: 3 real steps, 7 padded
    assert last["image"].shape == (3, 48, 48) and last["image"].dtype == torch.uint8
    assert last["action_mask"].tolist() == [True] * 3 + [False] * 7
    assert torch.all(last["actions"][3:] == 0)
    with ShardReader(Path(m["_root"]) / ep["shard"]) as r:
        e = r.episode(ep["id"])
    norm = Normalizer(m["stats"]["action"])
    np.testing.assert_allclose(last["actions"][:3].numpy(), norm(e.actions[-3:]), rtol=1e-6)
    np.testing.assert_allclose(Normalizer(m["stats"]["observation.state"]).inverse(last["state"].numpy()),
                               e.states[-3], rtol=1e-5, atol=1e-5)
    assert torch.equal(ds[0]["initial"], ds[5]["initial"])      # frame 0 of the same episode
    assert not torch.equal(ds[0]["image"], ds[5]["image"])
    q = Normalizer(m["stats"]["action"], "quantile")
    np.testing.assert_allclose(q.inverse(q(e.actions)), e.actions, atol=1e-6)


def test_language_samples_include_terminal_views_and_vqa(run):
    m, vqa, tok = run
    ds = LanguageDataset(m, "train", tok.to_json(), 48, 24, 12, vqa)
    n_qa = sum(len(e["qa"]) for e in m["episodes"] if e["split"] == "train")
    assert len(ds) == n_qa + len(vqa)
    s = ds[len(ds) - 1]               # the last generic VQA sample: a cyan image, answer "cyan"
    assert tok.decode(s["answer_target"][s["answer_mask"]].tolist()) == vqa[-1]["answer"]
    assert s["image"][0].float().mean() < 10 and s["image"][1].float().mean() > 240


def test_step_batches_are_a_function_of_the_step():
    full = list(StepBatches(50, 8, seed=3, start=0, stop=20))
    tail = list(StepBatches(50, 8, seed=3, start=13, stop=20))
    assert full[13:] == tail
    keys = [k for b in full[:6] for k in b]         # first 48 keys: no repeats within an epoch
    assert len(set(k % 50 for k in keys)) == 48
    ranks = [list(StepBatches(50, 4, 3, 0, 20, rank=r, world=2)) for r in (0, 1)]
    assert [a + b for a, b in zip(*ranks)][:6] == [list(x) for x in
                                                   (k for k in (full[i] for i in range(6)))]


def test_start_frame_states_are_invariant_to_where_the_scene_lies():
    from pipeline.geometry import Pose, relative_state
    start, later = Pose(3.0, -2.0, 5.0, 0.7, -0.3), Pose(4.0, -1.0, 4.5, 1.0, -0.5)
    rel = relative_state(later.state(), start.state())
    # the same two poses moved and turned together give the same relative state
    c, s = np.cos(1.2), np.sin(1.2)
    move = lambda p: Pose(c * p.x - s * p.y + 10, s * p.x + c * p.y - 4, p.z + 1, p.yaw + 1.2, p.pitch)
    np.testing.assert_allclose(relative_state(move(later).state(), move(start).state()), rel, atol=1e-9)
    np.testing.assert_allclose(relative_state(start.state(), start.state()), [0, 0, 0, 0, 1, -0.3], atol=1e-12)
    # +x is the start's forward: one metre along its heading
    ahead = Pose(start.x + np.cos(0.7), start.y + np.sin(0.7), 5.0, 0.7, -0.3)
    np.testing.assert_allclose(relative_state(ahead.state(), start.state())[:3], [1, 0, 0], atol=1e-12)


def test_target_frame_states_are_about_the_target_axes():
    from pipeline.geometry import Pose, relative_state
    from pipeline.spec import load_spec
    from pipeline.world import build_scene, target_states
    spec = load_spec(Path(__file__).resolve().parents[1] / "manifests" / "smoke.yaml")
    plan = spec.scene_plans()[0]
    scene = build_scene(plan, spec)
    t = scene.targets[0]
    origin = scene.target_state(t.id)
    yaw = float(np.arctan2(origin[3], origin[4]))
    np.testing.assert_allclose(origin[:3], t.centre)
    assert abs(yaw - scene.body(t.body_id).yaw) < 1e-12 and origin[5] == 0
    # 3 m behind the target along its own axis, 2 m above its centre, facing the way it faces
    behind = Pose(t.centre[0] - 3 * np.cos(yaw), t.centre[1] - 3 * np.sin(yaw), t.centre[2] + 2, yaw, -0.5)
    np.testing.assert_allclose(relative_state(behind.state(), origin), [-3, 0, 2, 0, 1, -0.5], atol=1e-9)
    np.testing.assert_array_equal(target_states(spec, [plan.id])[t.id], origin)
    with pytest.raises(KeyError):
        target_states(spec, ["nowhere-000"])


def test_start_frame_dataset_and_batches(run):
    from train.data import FrameCache, episode_states, load_episodes, state_stats, target_subset
    m, _, tok = run
    eps = load_episodes(m, "train")
    stats = state_stats(eps, "start")
    ds = ActionDataset(m, eps, tok.to_json(), 48, 10, 24, state_frame="start",
                       stats={"observation.state": stats, "action": m["stats"]["action"]})
    assert np.allclose(ds[0]["state"].numpy(), Normalizer(stats)(episode_states(eps[0], "start")[0]), atol=1e-6)
    keys = [5, 0, 17, 3]
    b = ds.batch(keys)
    for i, k in enumerate(keys):   # a batch is its samples, gathered at once
        assert all(torch.equal(b[name][i], ds[k][name]) for name in b)
    # the frame cache holds each frame resized once
    cache = FrameCache(eps, 48)
    assert cache.images.shape == (sum(len(e.frames) for e in eps), 3, 48, 48)
    # a smaller share of targets is inside a larger one
    small = {e.meta["target"] for e in target_subset(eps, 0.34, 0)}
    assert small and small <= {e.meta["target"] for e in target_subset(eps, 0.67, 0)}


def test_detour_flights_repeat_in_the_epoch(run):
    """``data.detour_repeat``: a flight that is not the direct path gives its samples that many times
    an epoch, the same samples; the direct flights once."""
    from train.config import DataConfig
    from train.data import detour_repeats, load_episodes
    m, _, tok = run
    eps = load_episodes(m, "train")
    eps[0].meta["variant"], eps[1].meta["variant"] = "lift6", "direct"
    reps = detour_repeats(eps, 3)
    assert reps[:2] == [3, 1] and set(reps[2:]) <= {1, 3}
    once = ActionDataset(m, eps, tok.to_json(), 48, 10, 24)
    ds = ActionDataset(m, eps, tok.to_json(), 48, 10, 24, repeats=reps)
    n0 = len(eps[0].frames)
    assert len(ds) == len(once) + sum((r - 1) * len(e.frames) for r, e in zip(reps, eps))
    for k in (0, n0 - 1):
        for copy in (1, 2):
            a, b = once.batch([k]), ds.batch([copy * n0 + k])
            assert all(torch.equal(a[f], b[f]) for f in ("image", "initial", "state", "actions", "action_mask"))
    assert torch.equal(ds.batch([3 * n0])["image"], once.batch([n0])["image"])   # then the next flight
    with pytest.raises(ValueError, match="detour_repeat"):
        DataConfig(detour_repeat=0)
