"""``fgeqa export lerobot`` checked against the LeRobot v3.0 format with pyarrow, pandas and PyAV
alone (lerobot itself cannot be installed beside the project's torch)."""
from __future__ import annotations

import json
import os
import shutil
from pathlib import Path

import av
import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from conftest import fgeqa
from pipeline.cli import main
from pipeline.geometry import ACTION_NAMES, STATE_NAMES
from pipeline.manifest import load_manifest, resolve
from pipeline.shards import ShardReader, decode_jpeg
from test_export_common import RUN_KINDS, export_run, get_run, synthetic_run

VIDEO_KEYS = ("observation.images.fpv", "observation.images.initial")
STATS = ("min", "max", "mean", "std", "count", "q01", "q10", "q50", "q90", "q99")
INFO_KEYS = {"codebase_version", "robot_type", "total_episodes", "total_frames", "total_tasks", "chunks_size",
             "data_files_size_in_mb", "video_files_size_in_mb", "fps", "splits", "data_path", "video_path",
             "features"}
TOLERANCE_S = 1e-4          # lerobot's default tolerance_s
MIN_PSNR_DB = 32.0          # h264 at the default crf 20, against the shard's JPEG frames


@pytest.fixture(scope="module", params=RUN_KINDS)
def kind(request):
    return request.param


@pytest.fixture(scope="module")
def run(request, kind):
    return get_run(request, kind)


@pytest.fixture(scope="module")
def ds(tmp_path_factory, kind, run):
    return export_run(tmp_path_factory, kind, run)


def _info(ds: Path) -> dict:
    return json.loads((ds / "meta/info.json").read_text())


def _episodes(ds: Path) -> pd.DataFrame:
    paths = sorted((ds / "meta/episodes").glob("*/*.parquet"))
    return pa.concat_tables([pq.read_table(p) for p in paths]).to_pandas()


def _data(ds: Path) -> pa.Table:
    paths = sorted((ds / "data").glob("*/*.parquet"))
    return pa.concat_tables([pq.read_table(p) for p in paths])


def _manifest_order(run: Path) -> list[dict]:
    m = load_manifest(run)
    return [e for s in ("train", "val", "test") for e in m["episodes"] if e["split"] == s]


def test_layout_files(ds):
    info = _info(ds)
    for rel in ("meta/info.json", "meta/stats.json", "meta/tasks.parquet"):
        assert (ds / rel).is_file(), rel
    assert sorted((ds / "meta/episodes").glob("*/*.parquet")), "no episodes parquet"
    eps = _episodes(ds)
    for _, e in eps.iterrows():
        data = ds / info["data_path"].format(chunk_index=e["data/chunk_index"], file_index=e["data/file_index"])
        assert data.is_file(), data
        for key in VIDEO_KEYS:
            v = ds / info["video_path"].format(video_key=key, chunk_index=e[f"videos/{key}/chunk_index"],
                                               file_index=e[f"videos/{key}/file_index"])
            assert v.is_file(), v
    assert not list(ds.parent.glob(ds.name + ".tmp-*")), "temporary export folder left behind"


def test_info_keys_and_features(ds, run):
    info = _info(ds)
    assert INFO_KEYS <= set(info)
    assert info["codebase_version"] == "v3.0"
    m = load_manifest(run)
    eps = _manifest_order(run)
    assert info["total_episodes"] == len(eps)
    assert info["total_frames"] == sum(e["frames"] for e in eps)
    assert info["fps"] == m["fps"] == 10
    assert info["chunks_size"] == 1000
    feats = info["features"]
    assert all("/" not in name for name in feats)
    for name, dtype in (("timestamp", "float32"), ("frame_index", "int64"), ("episode_index", "int64"),
                        ("index", "int64"), ("task_index", "int64")):
        assert feats[name]["dtype"] == dtype and feats[name]["shape"] == [1]
    assert feats["observation.state"] == {"dtype": "float32", "shape": [6], "names": STATE_NAMES}
    assert feats["action"] == {"dtype": "float32", "shape": [7], "names": ACTION_NAMES}
    cam = m["camera"]
    for key in VIDEO_KEYS:
        f = feats[key]
        assert f["dtype"] == "video" and f["shape"] == [cam["height"], cam["width"], 3]
        assert f["names"] == ["height", "width", "channels"]
        vi = f["info"]
        assert vi["video.codec"] == "h264" and vi["video.pix_fmt"] == "yuv420p" and vi["video.fps"] == 10
        assert vi["video.height"] == cam["height"] and vi["video.width"] == cam["width"]
        assert vi["video.channels"] == 3 and vi["video.is_depth_map"] is False and vi["has_audio"] is False
    # splits: contiguous episode ranges, train then val then test, covering every episode
    ranges = [tuple(map(int, r.split(":"))) for r in info["splits"].values()]
    assert ranges[0][0] == 0 and ranges[-1][1] == len(eps)
    assert all(a[1] == b[0] for a, b in zip(ranges, ranges[1:]))


def test_data_columns(ds, run):
    info = _info(ds)
    t = _data(ds)
    non_video = [k for k, f in info["features"].items() if f["dtype"] != "video"]
    assert sorted(t.column_names) == sorted(non_video)
    assert t.schema.field("observation.state").type == pa.list_(pa.float32(), 6)
    assert t.schema.field("action").type == pa.list_(pa.float32(), 7)
    for name in ("timestamp",):
        assert t.schema.field(name).type == pa.float32()
    for name in ("frame_index", "episode_index", "index", "task_index"):
        assert t.schema.field(name).type == pa.int64()
    d = t.to_pandas()
    assert (d["index"].to_numpy() == np.arange(len(d))).all()
    np.testing.assert_allclose(d["timestamp"].to_numpy(), d["frame_index"].to_numpy() / info["fps"], atol=1e-6)
    # state and action equal the shard's, episode by episode, in the exported order
    m = load_manifest(run)
    states = np.stack(d["observation.state"].to_numpy())
    actions = np.stack(d["action"].to_numpy())
    row = 0
    for i, e in enumerate(_manifest_order(run)):
        with ShardReader(resolve(m, e["shard"])) as r:
            ep = r.episode(e["id"], images=False)
        n = e["frames"]
        assert (d["episode_index"].to_numpy()[row:row + n] == i).all()
        assert (d["frame_index"].to_numpy()[row:row + n] == np.arange(n)).all()
        np.testing.assert_allclose(states[row:row + n], ep.states, rtol=1e-6, atol=1e-6)
        np.testing.assert_allclose(actions[row:row + n], ep.actions, rtol=1e-6, atol=1e-6)
        row += n
    assert row == len(d)


def test_episode_rows(ds, run):
    info = _info(ds)
    eps = _episodes(ds)
    man = _manifest_order(run)
    assert list(eps["episode_index"]) == list(range(len(man)))
    tasks = pd.read_parquet(ds / "meta/tasks.parquet")
    d = _data(ds).to_pandas()
    start = 0
    for (_, e), me in zip(eps.iterrows(), man):
        n = me["frames"]
        assert e["length"] == n
        assert (e["dataset_from_index"], e["dataset_to_index"]) == (start, start + n)
        rows = d.iloc[start:start + n]
        assert (rows["episode_index"] == e["episode_index"]).all()
        question = me["qa"][0]["question"]
        assert list(e["tasks"]) == [question]
        assert (rows["task_index"] == tasks.loc[question, "task_index"]).all()
        for key in VIDEO_KEYS:
            assert e[f"videos/{key}/to_timestamp"] == pytest.approx(e[f"videos/{key}/from_timestamp"] + n / info["fps"])
        assert e["episode_id"] == me["id"] and e["split"] == me["split"]
        for k in ("environment", "scene", "target", "target_category"):
            assert e[k] == me[k]
        assert [q["question"] for q in e["qa"]] == [q["question"] for q in me["qa"]]
        assert [q["answer"] for q in e["qa"]] == [q["answer"] for q in me["qa"]]
        assert e["path_length_m"] == pytest.approx(me["path_length_m"])
        start += n
    assert start == info["total_frames"]
    # back to back in each video file: an episode starts where the previous one in that file ended
    for key in VIDEO_KEYS:
        prev = {}
        for _, e in eps.iterrows():
            f = (e[f"videos/{key}/chunk_index"], e[f"videos/{key}/file_index"])
            assert e[f"videos/{key}/from_timestamp"] == pytest.approx(prev.get(f, 0.0))
            prev[f] = e[f"videos/{key}/to_timestamp"]


def _decode(path: Path) -> list[tuple[float, np.ndarray]]:
    with av.open(str(path)) as c:
        s = c.streams.video[0]
        assert s.codec_context.name in ("h264", "av1", "libdav1d", "libaom-av1")
        return [(float(f.pts * f.time_base), f.to_ndarray(format="rgb24")) for f in c.decode(s)]


def _psnr(a: np.ndarray, b: np.ndarray) -> float:
    mse = np.mean((a.astype(np.float64) - b.astype(np.float64)) ** 2)
    return float("inf") if mse == 0 else 10 * np.log10(255.0 ** 2 / mse)


def _check_videos(ds: Path, run: Path, min_psnr: float) -> list[float]:
    """Every video decodes to exactly its episodes' frames at the timestamps lerobot asks for."""
    info = _info(ds)
    eps = _episodes(ds)
    d = _data(ds).to_pandas()
    m = load_manifest(run)
    by_id = {e["id"]: e for e in m["episodes"]}
    man = [by_id[i] for i in eps["episode_id"]]
    psnrs = []
    for key in VIDEO_KEYS:
        decoded: dict[str, list] = {}
        used: dict[str, int] = {}
        for (_, e), me in zip(eps.iterrows(), man):
            rel = info["video_path"].format(video_key=key, chunk_index=e[f"videos/{key}/chunk_index"],
                                            file_index=e[f"videos/{key}/file_index"])
            if rel not in decoded:
                decoded[rel] = _decode(ds / rel)
                pts = np.array([p for p, _ in decoded[rel]])
                # constant frame rate: frame k at k / fps from 0
                np.testing.assert_allclose(pts, np.arange(len(pts)) / info["fps"], atol=1e-9)
            frames = decoded[rel]
            pts = np.array([p for p, _ in frames])
            with ShardReader(resolve(m, me["shard"])) as r:
                src = r.episode(me["id"]).frames
            rows = d.iloc[e["dataset_from_index"]:e["dataset_to_index"]]
            for ts, k in zip(rows["timestamp"].to_numpy(), rows["frame_index"].to_numpy()):
                q = e[f"videos/{key}/from_timestamp"] + float(ts)   # what the loader queries
                j = int(np.argmin(np.abs(pts - q)))
                assert abs(pts[j] - q) < TOLERANCE_S, (key, me["id"], k, pts[j], q)
                want = decode_jpeg(src[k if key == "observation.images.fpv" else 0])
                p = _psnr(frames[j][1], want)
                assert p >= min_psnr, (key, me["id"], k, p)
                psnrs.append(p)
            used[rel] = used.get(rel, 0) + len(rows)
        for rel, frames in decoded.items():
            assert len(frames) == used[rel], f"{rel}: {len(frames)} frames decoded, episodes use {used[rel]}"
    return psnrs


def test_videos_decode_to_the_episodes_frames(ds, run):
    psnrs = _check_videos(ds, run, MIN_PSNR_DB)
    assert psnrs and min(psnrs) >= MIN_PSNR_DB


def test_stats(ds):
    info = _info(ds)
    stats = json.loads((ds / "meta/stats.json").read_text())
    d = _data(ds).to_pandas()
    for key in VIDEO_KEYS:
        for s in STATS:
            a = np.array(stats[key][s])
            if s == "count":
                assert a.tolist() == [info["total_frames"]]
                continue
            assert a.shape == (3, 1, 1), (key, s)
            assert ((a >= 0) & (a <= 1)).all(), (key, s)
        st = {s: np.array(stats[key][s]).ravel() for s in STATS}
        assert (st["min"] <= st["q01"]).all() and (st["q01"] <= st["q10"]).all() and (st["q10"] <= st["q50"]).all()
        assert (st["q50"] <= st["q90"]).all() and (st["q90"] <= st["q99"]).all() and (st["q99"] <= st["max"]).all()
        assert (st["min"] <= st["mean"]).all() and (st["mean"] <= st["max"]).all()
    for key, dim in (("observation.state", 6), ("action", 7)):
        x = np.stack(d[key].to_numpy()).astype(np.float64)
        for s in STATS:
            assert np.array(stats[key][s]).shape == ((1,) if s == "count" else (dim,)), (key, s)
        np.testing.assert_allclose(stats[key]["mean"], x.mean(0), rtol=1e-6, atol=1e-7)
        np.testing.assert_allclose(stats[key]["std"], x.std(0), rtol=1e-6, atol=1e-7)
        np.testing.assert_allclose(stats[key]["q01"], np.quantile(x, 0.01, axis=0), rtol=1e-6, atol=1e-7)
        np.testing.assert_allclose(stats[key]["q99"], np.quantile(x, 0.99, axis=0), rtol=1e-6, atol=1e-7)
        assert stats[key]["count"] == [len(x)]
    for key in ("timestamp", "frame_index", "episode_index", "index", "task_index"):
        assert np.array(stats[key]["max"]).shape == (1,)
    # per-episode stats columns exist for every feature and stat
    cols = set(pq.read_schema(sorted((ds / "meta/episodes").glob("*/*.parquet"))[0]).names)
    for key in (*VIDEO_KEYS, "observation.state", "action"):
        assert {f"stats/{key}/{s}" for s in STATS} <= cols


def test_image_stats_match_the_frames(ds, run):
    """Pixel stats of the fpv video (per channel, in [0, 1]) equal those of the shard's frames."""
    stats = json.loads((ds / "meta/stats.json").read_text())
    m = load_manifest(run)
    px = []
    for e in _manifest_order(run):
        with ShardReader(resolve(m, e["shard"])) as r:
            px.extend(decode_jpeg(f).reshape(-1, 3) for f in r.episode(e["id"]).frames)
    px = np.concatenate(px)                       # (pixels, 3) uint8
    n = len(px)
    st = stats["observation.images.fpv"]
    v = np.arange(256)
    for c in range(3):
        h = np.bincount(px[:, c], minlength=256)
        mean = (h * v).sum() / n
        std = np.sqrt((h * (v - mean) ** 2).sum() / n)
        assert np.ravel(st["mean"])[c] == pytest.approx(mean / 255, abs=1e-9)
        assert np.ravel(st["std"])[c] == pytest.approx(std / 255, abs=1e-9)
        assert np.ravel(st["min"])[c] == pytest.approx(px[:, c].min() / 255)
        assert np.ravel(st["max"])[c] == pytest.approx(px[:, c].max() / 255)
        for name, q in (("q01", 0.01), ("q10", 0.1), ("q50", 0.5), ("q90", 0.9), ("q99", 0.99)):
            # a q-quantile x: at most a share q of the pixels lie below x, at least q at or below it
            x = int(round(np.ravel(st[name])[c] * 255))
            assert h[:x].sum() / n <= q <= h[:x + 1].sum() / n, (c, name, x)


def test_tasks_round_trip_through_pandas(ds, run):
    tasks = pd.read_parquet(ds / "meta/tasks.parquet")
    assert list(tasks.columns) == ["task_index"]
    assert list(tasks["task_index"]) == list(range(len(tasks)))
    assert all(isinstance(t, str) for t in tasks.index)
    questions = {e["qa"][0]["question"] for e in _manifest_order(run)}
    assert set(tasks.index) == questions
    assert _info(ds)["total_tasks"] == len(tasks)
    # the loader's lookups: task string by index and index by task string
    for t, row in tasks.iterrows():
        assert tasks.iloc[row["task_index"]].name == t
        assert tasks.loc[t].task_index == row["task_index"]


def test_split_export(tmp_path_factory, kind, run):
    """One split alone: the smallest split the run has (the smoke run may lack val and test)."""
    eps = load_manifest(run)["episodes"]
    if len({e["split"] for e in eps}) == 1:
        pytest.skip(f"the {kind} run has a single split: --split would export exactly what 'all' does")
    split = min({e["split"] for e in eps}, key=lambda s: (sum(e["split"] == s for e in eps), s))
    want = [e for e in eps if e["split"] == split]
    ds = export_run(tmp_path_factory, kind, run, "--split", split)
    info = _info(ds)
    assert info["total_episodes"] == len(want)
    assert info["total_frames"] == sum(e["frames"] for e in want)
    assert info["splits"] == {split: f"0:{len(want)}"}
    assert list(_episodes(ds)["episode_id"]) == [e["id"] for e in want]
    assert set(_episodes(ds)["split"]) == {split}
    _check_videos(ds, run, MIN_PSNR_DB)


def test_empty_split_is_refused(tmp_path_factory, tmp_path, capsys):
    run = tmp_path / "run"
    shutil.copytree(synthetic_run(tmp_path_factory), run)
    m = json.loads((run / "manifest.json").read_text())
    m["episodes"] = [e for e in m["episodes"] if e["split"] != "val"]
    (run / "manifest.json").write_text(json.dumps(m))
    assert main(["export", "lerobot", str(run), str(tmp_path / "out"), "--quiet", "--split", "val"]) == 2
    assert "none in split 'val'" in capsys.readouterr().err
    assert not (tmp_path / "out").exists()


def test_export_is_deterministic(tmp_path_factory, tmp_path):
    run = synthetic_run(tmp_path_factory)
    a = export_run(tmp_path_factory, "synthetic", run, "--split", "test")
    b = tmp_path / "again"
    assert main(["export", "lerobot", str(run), str(b), "--quiet", "--split", "test"]) == 0
    files = sorted(p.relative_to(a) for p in a.rglob("*") if p.is_file())
    assert files == sorted(p.relative_to(b) for p in b.rglob("*") if p.is_file())
    for f in files:
        assert (a / f).read_bytes() == (b / f).read_bytes(), f


def _real_time_threads() -> list[int]:
    found = []
    for task in Path("/proc/self/task").iterdir():
        try:
            if os.sched_getscheduler(int(task.name)) in (os.SCHED_FIFO, os.SCHED_RR):
                found.append(int(task.name))
        except OSError:
            pass
    return found


def test_av1(tmp_path_factory, tmp_path):
    if not ({"libsvtav1", "libaom-av1"} & set(av.codecs_available)):
        pytest.skip("this PyAV build has no AV1 encoder")
    run = synthetic_run(tmp_path_factory)
    out = tmp_path / "av1"
    assert main(["export", "lerobot", str(run), str(out), "--quiet", "--codec", "av1", "--split", "val"]) == 0
    # SVT-AV1 as root makes its threads real-time; none of this process's may stay so
    assert _real_time_threads() == []
    info = _info(out)
    assert info["features"]["observation.images.fpv"]["info"]["video.codec"] == "av1"
    with av.open(str(out / "videos/observation.images.fpv/chunk-000/file-000.mp4")) as c:
        assert c.streams.video[0].codec_context.name in ("av1", "libdav1d", "libaom-av1")
    _check_videos(out, run, 28.0)


def test_video_files_roll_over(tmp_path_factory, tmp_path):
    """With a tiny size limit each episode starts a new mp4; the layout still resolves."""
    from pipeline.export.lerobot import ExportConfig, export_lerobot

    run = synthetic_run(tmp_path_factory)
    out = tmp_path / "rolled"
    export_lerobot(run, out, ExportConfig(split="train", video_files_size_in_mb=0.001,
                                          data_files_size_in_mb=0.001, chunks_size=2, progress=False))
    eps = _episodes(out)
    assert len(eps) >= 3
    files = {(e["videos/observation.images.fpv/chunk_index"], e["videos/observation.images.fpv/file_index"])
             for _, e in eps.iterrows()}
    assert len(files) == len(eps) and (1, 0) in files
    assert (eps["videos/observation.images.fpv/from_timestamp"] == 0).all()
    assert len(sorted((out / "data").glob("*/*.parquet"))) == len(eps)
    _check_videos(out, run, MIN_PSNR_DB)
    test_layout_files(out)


def _corrupt_second_shard(run: Path, dst: Path, keep_sha: bool) -> Path:
    shutil.copytree(run, dst)
    m = json.loads((dst / "manifest.json").read_text())
    shard = dst / m["shards"][1]["path"]
    data = bytearray(shard.read_bytes())
    mid = len(data) // 2
    data[mid:mid + 4096] = bytes(4096)    # zero a block in the middle of the chunk data
    shard.write_bytes(bytes(data))
    if not keep_sha:
        m["shards"][1]["sha256"] = ""     # get past the checksum: the reader must fail cleanly
        (dst / "manifest.json").write_text(json.dumps(m))
    return shard


@pytest.mark.parametrize("keep_sha", [True, False], ids=["checksum", "damaged-chunk"])
def test_failed_export_leaves_nothing(tmp_path_factory, tmp_path, capsys, keep_sha):
    run = synthetic_run(tmp_path_factory)
    bad = tmp_path / "bad-run"
    shard = _corrupt_second_shard(run, bad, keep_sha)
    out = tmp_path / "out" / "ds"
    assert main(["export", "lerobot", str(bad), str(out), "--quiet"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and shard.name in err, err
    assert not out.exists()
    assert list((tmp_path / "out").iterdir()) == []


def test_existing_output_is_refused_then_replaced(tmp_path_factory, tmp_path, capsys):
    """An existing folder that is not a LeRobot dataset is refused, --overwrite or not; a previous
    export is replaced with --overwrite only, and nothing is left beside it."""
    run = synthetic_run(tmp_path_factory)
    out = tmp_path / "ds"
    out.mkdir()
    (out / "keep.txt").write_text("mine")
    for extra in ([], ["--overwrite"]):
        assert main(["export", "lerobot", str(run), str(out), "--quiet", "--split", "val", *extra]) == 2
        err = capsys.readouterr().err.strip()
        assert f"{out}: already exists and is not a LeRobot dataset" in err and err.count("\n") == 0, err
        assert (out / "keep.txt").read_text() == "mine"
    shutil.rmtree(out)
    assert main(["export", "lerobot", str(run), str(out), "--quiet", "--split", "val"]) == 0
    (out / "meta" / "old-marker").write_text("from the first export")
    assert main(["export", "lerobot", str(run), str(out), "--quiet", "--split", "val"]) == 2
    assert "already exists (pass --overwrite" in capsys.readouterr().err
    assert (out / "meta" / "old-marker").is_file()
    assert main(["export", "lerobot", str(run), str(out), "--quiet", "--split", "val", "--overwrite"]) == 0
    assert not (out / "meta" / "old-marker").exists() and (out / "meta/info.json").is_file()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ds"]


def test_failed_overwrite_keeps_the_previous_export(tmp_path_factory, tmp_path, capsys):
    """--overwrite swaps only a complete export in: when the new one fails the old one stays."""
    run = synthetic_run(tmp_path_factory)
    out = tmp_path / "ds"
    assert main(["export", "lerobot", str(run), str(out), "--quiet", "--split", "val"]) == 0
    before = {p.relative_to(out): p.read_bytes() for p in out.rglob("*") if p.is_file()}
    bad = tmp_path / "bad-run"
    _corrupt_second_shard(run, bad, keep_sha=True)
    assert main(["export", "lerobot", str(bad), str(out), "--quiet", "--overwrite"]) == 2
    assert "sha256" in capsys.readouterr().err
    assert {p.relative_to(out): p.read_bytes() for p in out.rglob("*") if p.is_file()} == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bad-run", "ds"]


def test_export_never_replaces_or_deletes_the_run(smoke_run, tmp_path):
    """OUT = RUN, a folder above RUN, or one inside it is refused whatever --overwrite says: the
    run still verifies and an unrelated file beside it survives (issue 14: `fgeqa export lerobot
    demo/run demo --overwrite` used to delete demo/)."""
    demo = tmp_path / "demo"
    run = demo / "run"
    shutil.copytree(smoke_run, run)
    (run / ".lock").unlink(missing_ok=True)
    (demo / "notes.txt").write_text("my notes")
    files = sorted(p.relative_to(tmp_path) for p in tmp_path.rglob("*"))
    cases = [(run, run, "is the run folder itself"),
             (run / "manifest.json", run, "is the run folder itself"),
             (run, demo, f"contains the run folder {run}"),
             (run, tmp_path, f"contains the run folder {run}"),
             (run, run / "shards", f"lies inside the run folder {run}"),
             (run, run / "lerobot", f"lies inside the run folder {run}")]
    for src, out, why in cases:
        for extra in ([], ["--overwrite"]):
            r = fgeqa("export", "lerobot", src, out, "--quiet", *extra, check=False)
            assert r.returncode == 2, (src, out, extra, r.stdout, r.stderr)
            err = r.stderr.strip()
            assert err == f"fgeqa: error: {out}: {why}" + err.split(why, 1)[1] and err.count("\n") == 0, err
    assert sorted(p.relative_to(tmp_path) for p in tmp_path.rglob("*")) == files
    assert (demo / "notes.txt").read_text() == "my notes"
    r = fgeqa("verify", run, check=False)
    assert r.returncode == 0, r.stdout + r.stderr


def test_bad_input_one_line(tmp_path, capsys):
    assert main(["export", "lerobot", str(tmp_path / "nope"), str(tmp_path / "out"), "--quiet"]) == 2
    err = capsys.readouterr().err.strip()
    assert "manifest" in err and err.count("\n") == 0
    assert not (tmp_path / "out").exists()
