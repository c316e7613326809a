"""Export a run as a LeRobot v3.0 dataset that ``LeRobotDataset("local/NAME", root=OUT)`` loads
from disk.

lerobot itself is not a dependency (it pins an older torch), so the format is written directly
with pyarrow, pandas and PyAV, following the facts in the project's LEROBOT_V3 notes:

- ``data/chunk-CCC/file-FFF.parquet``: one row per frame, columns exactly the non-video features.
- ``videos/<key>/chunk-CCC/file-FFF.mp4``: episodes back to back at constant frame rate; frame k
  of a file has pts k/fps, and an episode's rows start at its ``from_timestamp`` in the file.
- ``meta/episodes/chunk-000/file-000.parquet``: one row per episode with its data and video
  locations, per-episode stats, and FG-EQA's own columns (``episode_id``, ``split``,
  ``environment``, ``scene``, ``target``, ``target_category``, ``perturbed``, ``path_length_m``,
  ``source`` ("planner", or "aggregated" for an expert correction of a state a policy visited,
  with its ``round``; its frames before ``label_from`` are the flight's start, not labelled),
  ``qa``: the kept QA pairs as a list of structs).
- ``meta/tasks.parquet`` (pandas index = task string), ``meta/stats.json``, ``meta/info.json``.

Each episode's task is the question of its first kept QA pair: the policy is asked to fly to
where that question can be answered.
"""
from __future__ import annotations

import json
import math
import os
import shutil
import tempfile
import time
from dataclasses import dataclass, field
from fractions import Fraction
from pathlib import Path

import numpy as np

from ..files import sha256_file
from . import ExportError

CODEBASE_VERSION = "v3.0"
VIDEO_KEYS = ("observation.images.fpv", "observation.images.initial")
STAT_NAMES = ("min", "max", "mean", "std", "count", "q01", "q10", "q50", "q90", "q99")
QUANTILES = {"q01": 0.01, "q10": 0.10, "q50": 0.50, "q90": 0.90, "q99": 0.99}
SPLITS = ("train", "val", "test")
DATA_PATH = "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
VIDEO_PATH = "videos/{video_key}/chunk-{chunk_index:03d}/file-{file_index:03d}.mp4"
EPISODES_PATH = "meta/episodes/chunk-000/file-000.parquet"
# Codec choice -> (encoders to try in order, codec name recorded in info.json).
CODECS = {"h264": (("libx264",), "h264"), "av1": (("libsvtav1", "libaom-av1"), "av1")}
DEFAULT_CRF = {"h264": 20, "av1": 30}


@dataclass(frozen=True)
class ExportConfig:
    """Options of ``fgeqa export lerobot``."""

    split: str = "all"              # train | val | test | all
    codec: str = "h264"             # h264 | av1
    name: str | None = None         # dataset name (README card); default: run name [+ split]
    crf: int | None = None          # constant rate factor; default DEFAULT_CRF[codec]
    gop: int = 2                    # keyframe interval; lerobot's choice, cheap random access
    robot_type: str = "fgeqa_uav"
    chunks_size: int = 1000
    data_files_size_in_mb: int = 100
    video_files_size_in_mb: int = 200
    overwrite: bool = False
    progress: bool = True


@dataclass
class ExportResult:
    path: Path
    episodes: int
    frames: int
    tasks: int
    seconds: float
    encoder: str
    files: list[str] = field(default_factory=list)
    run_failures: dict = field(default_factory=dict)   # stage -> items the run lost (its manifest says)

    @property
    def frames_per_s(self) -> float:
        return self.frames / self.seconds if self.seconds > 0 else float("nan")


def select_encoder(codec: str) -> str:
    """The PyAV encoder for ``codec``, or ExportError saying what this PyAV build offers."""
    import av

    if codec not in CODECS:
        raise ExportError(f"--codec: {codec!r} is not one of {sorted(CODECS)}")
    encoders, _ = CODECS[codec]
    available = av.codecs_available
    for enc in encoders:
        if enc in available:
            return enc
    raise ExportError(f"--codec {codec}: this PyAV build has none of the encoders {list(encoders)} "
                      f"(it has: {sorted(c for c in available if c.startswith('lib'))})")


# ----------------------------------------------------------------------------------------- stats

def _vector_stats(x: np.ndarray) -> dict:
    """Stats of an (N, D) array, each of shape (D,); count is [N]."""
    x = np.asarray(x, dtype=np.float64)
    out = {"min": x.min(0), "max": x.max(0), "mean": x.mean(0), "std": x.std(0),
           "count": np.array([len(x)], dtype=np.int64)}
    qs = np.quantile(x, list(QUANTILES.values()), axis=0)
    for name, q in zip(QUANTILES, qs):
        out[name] = q
    return out


def _hist_stats(hist: np.ndarray, frames: int) -> dict:
    """Per-channel image stats in [0, 1] from (3, 256) pixel histograms, each of shape (3, 1, 1).

    Pixels are uint8, so a histogram gives exact min, max, mean, std and quantiles."""
    v = np.arange(256, dtype=np.float64) / 255.0
    out: dict[str, np.ndarray] = {k: np.zeros((3, 1, 1)) for k in STAT_NAMES if k != "count"}
    for c in range(3):
        h = hist[c].astype(np.float64)
        n = h.sum()
        nz = np.nonzero(h)[0]
        mean = (h * v).sum() / n
        out["min"][c] = v[nz[0]]
        out["max"][c] = v[nz[-1]]
        out["mean"][c] = mean
        out["std"][c] = math.sqrt(max(0.0, (h * (v - mean) ** 2).sum() / n))
        cdf = np.cumsum(h) / n
        for name, q in QUANTILES.items():
            out[name][c] = v[min(255, int(np.searchsorted(cdf, q - 1e-12)))]
    out["count"] = np.array([frames], dtype=np.int64)
    return out


def _histogram(frames: list[np.ndarray]) -> np.ndarray:
    """(3, 256) per-channel pixel counts of RGB uint8 frames."""
    import cv2

    hist = np.zeros((3, 256), np.int64)
    for img in frames:  # per frame: calcHist counts in float32, exact only below 2**24
        img = np.ascontiguousarray(img)
        for c in range(3):
            hist[c] += cv2.calcHist([img], [c], None, [256], [0, 256]).ravel().round().astype(np.int64)
    return hist


def _jsonable(stats: dict) -> dict:
    return {feat: {k: np.asarray(v).tolist() for k, v in s.items()} for feat, s in stats.items()}


# ----------------------------------------------------------------------------------------- files

class _Location:
    """chunk/file indices that roll over when a file passes its size limit."""

    def __init__(self, chunks_size: int):
        self.chunks_size = chunks_size
        self.chunk = 0
        self.file = 0

    def advance(self) -> None:
        self.file += 1
        if self.file >= self.chunks_size:
            self.chunk, self.file = self.chunk + 1, 0


def _keep_time_sharing() -> None:
    """SVT-AV1, run as root, turns the encoding thread and its own workers to SCHED_FIFO 99 and
    leaves them so. With the kernel's real-time throttling off, that process and every child it
    starts can then starve the machine: put every thread of this process back to time sharing."""
    for task in Path("/proc/self/task").iterdir():
        try:
            tid = int(task.name)
            if os.sched_getscheduler(tid) in (os.SCHED_FIFO, os.SCHED_RR):
                os.sched_setscheduler(tid, os.SCHED_OTHER, os.sched_param(0))
        except (OSError, ValueError):
            pass                         # a thread that ended meanwhile


class _VideoSeries:
    """One video key's mp4 files: episodes appended back to back at constant frame rate."""

    def __init__(self, root: Path, key: str, encoder: str, fps: float, width: int, height: int,
                 crf: int, gop: int, limit_bytes: float, chunks_size: int):
        self.root, self.key, self.encoder = root, key, encoder
        self.rate = Fraction(fps).limit_denominator(1000)
        self.width, self.height = width, height
        self.options = {"crf": str(crf), "g": str(gop), "bf": "0"}
        if encoder == "libx264":
            self.options.update(threads="1", preset="veryfast")  # fixed threads: same bytes out
        if encoder == "libsvtav1":
            os.environ.setdefault("SVT_LOG", "1")  # errors only; its banner is noise on stderr
        self.limit = limit_bytes
        self.loc = _Location(chunks_size)
        self.paths: list[str] = []
        self._container = None
        self._stream = None
        self._frames = 0
        self._bytes = 0

    def _open(self) -> None:
        import av

        rel = VIDEO_PATH.format(video_key=self.key, chunk_index=self.loc.chunk, file_index=self.loc.file)
        path = self.root / rel
        path.parent.mkdir(parents=True, exist_ok=True)
        self._container = av.open(str(path), "w", format="mp4")
        s = self._container.add_stream(self.encoder, rate=self.rate, options=dict(self.options))
        s.width, s.height, s.pix_fmt = self.width, self.height, "yuv420p"
        self._stream = s
        self._frames = 0
        self._bytes = 0
        self.paths.append(rel)

    def begin_episode(self) -> tuple[int, int, float]:
        """(chunk, file, from_timestamp) for the next episode, starting a new file if needed."""
        if self._container is not None and self._bytes >= self.limit:
            self._close()
            self.loc.advance()
        if self._container is None:
            self._open()
        return self.loc.chunk, self.loc.file, self._frames / float(self.rate)

    def write(self, rgb: np.ndarray) -> None:
        import av

        frame = av.VideoFrame.from_ndarray(rgb, format="rgb24")
        frame.pts = self._frames
        frame.time_base = 1 / self.rate
        self._mux(self._stream.encode(frame))
        if self._frames == 0 and self.encoder == "libsvtav1":
            _keep_time_sharing()         # the encoder starts its threads with the first frame
        self._frames += 1

    def timestamp(self) -> float:
        return self._frames / float(self.rate)

    def _mux(self, packets) -> None:
        for p in packets:
            self._bytes += p.size
            self._container.mux(p)

    def _close(self) -> None:
        if self._container is not None:
            self._mux(self._stream.encode(None))
            self._container.close()
            self._container = None
            if self.encoder == "libsvtav1":
                _keep_time_sharing()

    def close(self) -> None:
        self._close()

    def abort(self) -> None:
        if self._container is not None:
            try:
                self._container.close()
            except Exception:
                pass
            self._container = None


class _DataSeries:
    """The frame table, written as parquet files of at most ``limit`` bytes (estimated)."""

    def __init__(self, root: Path, schema, limit_bytes: float, chunks_size: int):
        self.root, self.schema, self.limit = root, schema, limit_bytes
        self.loc = _Location(chunks_size)
        self.tables: list = []
        self.bytes = 0
        self.paths: list[str] = []

    def begin_episode(self) -> tuple[int, int]:
        if self.tables and self.bytes >= self.limit:
            self._flush()
            self.loc.advance()
        return self.loc.chunk, self.loc.file

    def append(self, table) -> None:
        self.tables.append(table)
        self.bytes += table.nbytes

    def _flush(self) -> None:
        import pyarrow as pa
        import pyarrow.parquet as pq

        if not self.tables:
            return
        rel = DATA_PATH.format(chunk_index=self.loc.chunk, file_index=self.loc.file)
        path = self.root / rel
        path.parent.mkdir(parents=True, exist_ok=True)
        pq.write_table(pa.concat_tables(self.tables), path)
        self.paths.append(rel)
        self.tables, self.bytes = [], 0

    def close(self) -> None:
        self._flush()


# ---------------------------------------------------------------------------------------- export

def _features(camera: dict, fps: float, codec_name: str) -> dict:
    from pipeline.geometry import ACTION_NAMES, STATE_NAMES

    h, w = int(camera["height"]), int(camera["width"])
    video = {"dtype": "video", "shape": [h, w, 3], "names": ["height", "width", "channels"],
             "info": {"video.height": h, "video.width": w, "video.codec": codec_name,
                      "video.pix_fmt": "yuv420p", "video.is_depth_map": False, "video.fps": fps,
                      "video.channels": 3, "has_audio": False}}
    return {
        "observation.images.fpv": video,
        "observation.images.initial": json.loads(json.dumps(video)),
        "observation.state": {"dtype": "float32", "shape": [len(STATE_NAMES)], "names": list(STATE_NAMES)},
        "action": {"dtype": "float32", "shape": [len(ACTION_NAMES)], "names": list(ACTION_NAMES)},
        "timestamp": {"dtype": "float32", "shape": [1], "names": None},
        "frame_index": {"dtype": "int64", "shape": [1], "names": None},
        "episode_index": {"dtype": "int64", "shape": [1], "names": None},
        "index": {"dtype": "int64", "shape": [1], "names": None},
        "task_index": {"dtype": "int64", "shape": [1], "names": None},
    }


def _data_schema():
    import pyarrow as pa

    from pipeline.geometry import ACTION_NAMES, STATE_NAMES

    return pa.schema([
        ("observation.state", pa.list_(pa.float32(), len(STATE_NAMES))),
        ("action", pa.list_(pa.float32(), len(ACTION_NAMES))),
        ("timestamp", pa.float32()),
        ("frame_index", pa.int64()),
        ("episode_index", pa.int64()),
        ("index", pa.int64()),
        ("task_index", pa.int64()),
    ])


def _task_of(entry: dict) -> str:
    for qa in entry.get("qa") or []:
        q = str(qa.get("question", "")).strip()
        if q:
            return q
    raise ExportError(f"manifest.json: episodes[{entry.get('id')!r}].qa: no kept QA pair, so the episode has no task")


def _qa_rows(qa_list: list[dict]) -> list[dict]:
    keys = ("id", "category", "question", "answer", "reasoning", "evidence", "reviewer")
    rows = []
    for qa in qa_list or []:
        row = {}
        for k in keys:
            v = qa.get(k)
            row[k] = v if isinstance(v, str) or v is None else json.dumps(v, sort_keys=True)
        rows.append(row)
    return rows




def _select_episodes(manifest: dict, split: str, manifest_path: str) -> list[dict]:
    if split != "all" and split not in SPLITS:
        raise ExportError(f"--split: {split!r} is not one of {list(SPLITS) + ['all']}")
    eps = manifest["episodes"]
    for i, e in enumerate(eps):
        for key in ("id", "shard", "split", "frames"):
            if key not in e:
                raise ExportError(f"{manifest_path}: episodes[{i}]: missing field '{key}'")
        if e["split"] not in SPLITS:
            raise ExportError(f"{manifest_path}: episodes[{i}].split: {e['split']!r} is not one of {list(SPLITS)}")
    if split == "all":
        # Grouped by split so that info.json's "splits" ranges are contiguous.
        return [e for s in SPLITS for e in eps if e["split"] == s]
    return [e for e in eps if e["split"] == split]


def is_lerobot_dataset(path: Path) -> bool:
    """Whether ``path`` is a folder holding a LeRobot dataset: ``meta/info.json`` is a JSON object
    with a ``codebase_version`` string ("v2.1", "v3.0", ...), ``features`` and ``total_episodes``.
    Only such a folder may be replaced by ``--overwrite``."""
    try:
        info = json.loads((Path(path) / "meta" / "info.json").read_text())
    except (OSError, ValueError):
        return False
    return (isinstance(info, dict) and isinstance(info.get("codebase_version"), str)
            and info["codebase_version"].startswith("v") and isinstance(info.get("features"), dict)
            and isinstance(info.get("total_episodes"), int))


def check_output(run_root: Path, out: Path, overwrite: bool) -> None:
    """Refuse an OUT whose writing or replacing could destroy what the export did not create:
    the run folder itself, a folder holding it or one inside it, and (whatever ``overwrite``
    says) anything existing that is not a LeRobot dataset. ``--overwrite`` replaces only a
    previous export."""
    run_root, target = Path(run_root).resolve(), Path(out).resolve()
    if target == run_root:
        raise ExportError(f"{out}: is the run folder itself; choose an OUT outside {run_root}")
    if target in run_root.parents:
        raise ExportError(f"{out}: contains the run folder {run_root}; choose an OUT outside it")
    if run_root in target.parents:
        raise ExportError(f"{out}: lies inside the run folder {run_root}; choose an OUT outside it")
    if not (out.exists() or out.is_symlink()):
        return
    if not is_lerobot_dataset(out):
        raise ExportError(f"{out}: already exists and is not a LeRobot dataset (no meta/info.json with a "
                          f"codebase_version); --overwrite only replaces a previous export")
    if not overwrite:
        raise ExportError(f"{out}: already exists (pass --overwrite to replace this LeRobot dataset)")


def export_lerobot(run: str | os.PathLike, out: str | os.PathLike, config: ExportConfig = ExportConfig()) -> ExportResult:
    """Write the run's episodes (``config.split``) as a LeRobot v3.0 dataset at ``out``.

    ``out`` must not be the run folder, hold it or lie inside it, and an existing ``out`` must be a
    LeRobot dataset (``check_output``), replaced only with ``config.overwrite``. The dataset is
    built in ``OUT.tmp-XXXX`` beside ``out``; only when it is complete is a previous export moved
    aside (``OUT.old-XXXX``), the new one renamed into place and the old one removed. On any
    failure the temporary folder is removed and ``out`` is untouched."""
    from pipeline.errors import manifest_failures
    from pipeline.manifest import ManifestError, load_manifest

    t_start = time.perf_counter()
    try:
        manifest = load_manifest(run)
    except ManifestError as e:
        raise ExportError(str(e)) from None
    mpath = str(Path(manifest["_root"]) / "manifest.json")
    out = Path(out).absolute()
    check_output(Path(manifest["_root"]), out, config.overwrite)
    encoder = select_encoder(config.codec)
    episodes = _select_episodes(manifest, config.split, mpath)
    if not episodes:
        raise ExportError(f"{mpath}: episodes: none in split {config.split!r}")
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=out.name + ".tmp-", dir=out.parent))
    try:
        result = _write(manifest, mpath, episodes, tmp, config, encoder)
        os.chmod(tmp, 0o755)
        _swap_into_place(tmp, out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    result.path = out
    result.seconds = time.perf_counter() - t_start
    result.run_failures = manifest_failures(manifest)
    return result


def _swap_into_place(tmp: Path, out: Path) -> None:
    """Rename the complete export ``tmp`` to ``out``; a previous export at ``out`` is moved aside
    first and removed only once the new one is in place (put back should the rename fail)."""
    if not out.exists():
        os.replace(tmp, out)
        return
    old = Path(tempfile.mkdtemp(prefix=out.name + ".old-", dir=out.parent))
    os.replace(out, old / out.name)
    try:
        os.replace(tmp, out)
    except BaseException:
        os.replace(old / out.name, out)
        old.rmdir()
        raise
    shutil.rmtree(old, ignore_errors=True)


def _write(manifest: dict, mpath: str, episodes: list[dict], root: Path, config: ExportConfig,
           encoder: str) -> ExportResult:
    import pandas as pd
    import pyarrow as pa
    import pyarrow.parquet as pq
    from tqdm import tqdm

    from pipeline.manifest import resolve
    from pipeline.shards import ShardError, ShardReader, decode_jpeg

    fps = float(manifest.get("fps", 10.0))
    fps = int(fps) if fps.is_integer() else fps  # lerobot writes an integer fps
    camera = manifest.get("camera") or {"width": 224, "height": 224}
    h, w = int(camera["height"]), int(camera["width"])
    codec_name = CODECS[config.codec][1]
    crf = config.crf if config.crf is not None else DEFAULT_CRF[config.codec]
    features = _features(camera, fps, codec_name)
    schema = _data_schema()
    shard_meta = {s["path"]: s for s in manifest["shards"]}

    videos = {key: _VideoSeries(root, key, encoder, fps, w, h, crf, config.gop,
                                config.video_files_size_in_mb * 1e6, config.chunks_size)
              for key in VIDEO_KEYS}
    data = _DataSeries(root, schema, config.data_files_size_in_mb * 1e6, config.chunks_size)
    readers: dict[str, ShardReader] = {}
    tasks: dict[str, int] = {}
    ep_rows: list[dict] = []
    all_state, all_action, all_scalars = [], [], []
    hist = {key: np.zeros((3, 256), np.int64) for key in VIDEO_KEYS}
    index = 0
    total = sum(int(e["frames"]) for e in episodes)
    bar = tqdm(total=total, unit="frame", desc="export lerobot", disable=not config.progress)

    def reader(rel: str) -> ShardReader:
        if rel not in readers:
            path = resolve(manifest, rel)
            if not path.is_file():
                raise ExportError(f"{mpath}: shard {rel!r}: no such file {path}")
            want = (shard_meta.get(rel) or {}).get("sha256")
            if want and sha256_file(path) != want:
                raise ExportError(f"{path}: sha256 differs from the manifest's (shard changed or damaged)")
            try:
                readers[rel] = ShardReader(path)
            except ShardError as e:
                raise ExportError(str(e)) from None
        return readers[rel]

    try:
        for ep_index, entry in enumerate(episodes):
            rel = entry["shard"]
            r = reader(rel)
            if entry["id"] not in r.index:
                raise ExportError(f"{resolve(manifest, rel)}: episode {entry['id']!r} (listed in the manifest) is not in the shard")
            try:
                ep = r.episode(entry["id"])
                rgb = [decode_jpeg(f) for f in ep.frames]
            except ShardError as e:
                raise ExportError(str(e)) from None
            except Exception as e:  # a damaged chunk surfaces as a decompression or parse error
                raise ExportError(f"{resolve(manifest, rel)}: episode {entry['id']!r} cannot be read ({type(e).__name__}: {e})") from None
            n = len(rgb)
            if n != int(entry["frames"]):
                raise ExportError(f"{mpath}: episodes[{entry['id']!r}].frames is {entry['frames']}, the shard holds {n}")
            if rgb[0].shape != (h, w, 3):
                raise ExportError(f"{resolve(manifest, rel)}: episode {entry['id']!r}: frames are {rgb[0].shape}, the manifest's camera is {(h, w, 3)}")
            task = _task_of(entry if entry.get("qa") else {"id": entry["id"], "qa": ep.qa})
            task_index = tasks.setdefault(task, len(tasks))

            row: dict = {"episode_index": ep_index, "tasks": [task], "length": n}
            d_chunk, d_file = data.begin_episode()
            row["data/chunk_index"], row["data/file_index"] = d_chunk, d_file
            row["dataset_from_index"], row["dataset_to_index"] = index, index + n
            for key in VIDEO_KEYS:
                v_chunk, v_file, from_ts = videos[key].begin_episode()
                src = rgb if key == "observation.images.fpv" else [rgb[0]] * n
                for img in src:
                    videos[key].write(img)
                row[f"videos/{key}/chunk_index"], row[f"videos/{key}/file_index"] = v_chunk, v_file
                row[f"videos/{key}/from_timestamp"] = from_ts
                row[f"videos/{key}/to_timestamp"] = videos[key].timestamp()
            row["meta/episodes/chunk_index"], row["meta/episodes/file_index"] = 0, 0

            states = ep.states.astype(np.float32)
            actions = ep.actions.astype(np.float32)
            frame_index = np.arange(n, dtype=np.int64)
            scalars = {
                "timestamp": (frame_index / fps).astype(np.float32),
                "frame_index": frame_index,
                "episode_index": np.full(n, ep_index, np.int64),
                "index": np.arange(index, index + n, dtype=np.int64),
                "task_index": np.full(n, task_index, np.int64),
            }
            data.append(pa.Table.from_arrays(
                [pa.FixedSizeListArray.from_arrays(pa.array(states.ravel(), pa.float32()), states.shape[1]),
                 pa.FixedSizeListArray.from_arrays(pa.array(actions.ravel(), pa.float32()), actions.shape[1]),
                 *(pa.array(scalars[k]) for k in ("timestamp", "frame_index", "episode_index", "index", "task_index"))],
                schema=schema))

            ep_hist = {"observation.images.fpv": _histogram(rgb),
                       "observation.images.initial": _histogram([rgb[0]]) * n}
            ep_stats = {key: _hist_stats(ep_hist[key], n) for key in VIDEO_KEYS}
            ep_stats["observation.state"] = _vector_stats(states)
            ep_stats["action"] = _vector_stats(actions)
            for k, v in scalars.items():
                ep_stats[k] = _vector_stats(v[:, None])
            for feat, st in ep_stats.items():
                for sname in STAT_NAMES:
                    row[f"stats/{feat}/{sname}"] = np.asarray(st[sname]).tolist()
            for key in VIDEO_KEYS:
                hist[key] += ep_hist[key]
            all_state.append(states)
            all_action.append(actions)
            all_scalars.append(np.stack([scalars[k].astype(np.float64) for k in scalars], 1))

            meta = ep.meta
            row["episode_id"] = entry["id"]
            row["split"] = entry["split"]
            for key in ("environment", "scene", "target", "target_category"):
                row[key] = str(entry.get(key, meta.get(key, "")))
            row["perturbed"] = bool(entry.get("perturbed", False))
            # "planner" (stage 4), or "aggregated": an expert correction of a state a policy visited
            row["source"] = str(entry.get("source", "planner"))
            row["round"] = int(entry.get("round", 0))
            row["label_from"] = int(entry.get("label_from", 0))
            row["path_length_m"] = float(entry.get("path_length_m", float("nan")))
            row["qa"] = _qa_rows(entry.get("qa") or ep.qa)
            ep_rows.append(row)
            index += n
            bar.update(n)
    except BaseException:
        for v in videos.values():
            v.abort()
        raise
    finally:
        bar.close()
        for r in readers.values():
            r.close()

    for v in videos.values():
        v.close()
    data.close()

    meta_dir = root / "meta"
    meta_dir.mkdir(parents=True, exist_ok=True)
    ep_table = pa.Table.from_pylist(ep_rows)
    (root / EPISODES_PATH).parent.mkdir(parents=True, exist_ok=True)
    pq.write_table(ep_table, root / EPISODES_PATH)

    tasks_df = pd.DataFrame({"task_index": list(tasks.values())}, index=pd.Index(list(tasks), name="task"))
    tasks_df.to_parquet(meta_dir / "tasks.parquet")

    stats = {key: _hist_stats(hist[key], index) for key in VIDEO_KEYS}
    stats["observation.state"] = _vector_stats(np.concatenate(all_state))
    stats["action"] = _vector_stats(np.concatenate(all_action))
    sc = np.concatenate(all_scalars)
    for j, k in enumerate(("timestamp", "frame_index", "episode_index", "index", "task_index")):
        stats[k] = _vector_stats(sc[:, j:j + 1])
    (meta_dir / "stats.json").write_text(json.dumps(_jsonable(stats), indent=2))

    splits: dict[str, str] = {}
    start = 0
    for s in SPLITS:
        count = sum(1 for e in episodes if e["split"] == s)
        if count:
            splits[s] = f"{start}:{start + count}"
            start += count
    info = {
        "codebase_version": CODEBASE_VERSION,
        "robot_type": config.robot_type,
        "total_episodes": len(episodes),
        "total_frames": index,
        "total_tasks": len(tasks),
        "chunks_size": config.chunks_size,
        "data_files_size_in_mb": config.data_files_size_in_mb,
        "video_files_size_in_mb": config.video_files_size_in_mb,
        "fps": fps,
        "splits": splits,
        "data_path": DATA_PATH,
        "video_path": VIDEO_PATH,
        "features": features,
    }
    (meta_dir / "info.json").write_text(json.dumps(info, indent=4))
    name = config.name or (manifest.get("name", "fgeqa") + ("" if config.split == "all" else f"-{config.split}"))
    (root / "README.md").write_text(_card(name, manifest, info, config, encoder, crf))

    files = sorted(str(p.relative_to(root)) for p in root.rglob("*") if p.is_file())
    return ExportResult(path=root, episodes=len(episodes), frames=index, tasks=len(tasks),
                        seconds=0.0, encoder=encoder, files=files)


def _card(name: str, manifest: dict, info: dict, config: ExportConfig, encoder: str, crf: int) -> str:
    splits = ", ".join(f"{k} episodes {v}" for k, v in info["splits"].items())
    return (
        f"# {name}\n\n"
        f"FG-EQA run `{manifest.get('name', '')}` (spec hash `{manifest.get('spec_hash', '')[:12]}`) exported "
        f"as a LeRobot {CODEBASE_VERSION} dataset: {info['total_episodes']} episodes, {info['total_frames']} "
        f"frames at {info['fps']:g} fps, {info['total_tasks']} tasks; split `{config.split}` ({splits}).\n\n"
        f"- `observation.images.fpv`: the UAV camera; `observation.images.initial`: the episode's first "
        f"view, repeated each frame ({encoder}, crf {crf}, yuv420p).\n"
        f"- `observation.state` (6): x, y, z, sin yaw, cos yaw, gimbal pitch; `action` (7): body-frame "
        f"dx, dy, dz, sin dyaw, cos dyaw, dgimbal_pitch, stop.\n"
        f"- task: the question of the episode's first kept QA pair; all QA pairs, the split, environment, "
        f"scene and target are columns (`qa`, `split`, `environment`, `scene`, `target`, ...) of `{EPISODES_PATH}`.\n\n"
        f"```python\nfrom lerobot.datasets.lerobot_dataset import LeRobotDataset\n"
        f"ds = LeRobotDataset(\"local/{name}\", root=\"PATH/TO/THIS/FOLDER\")\n```\n")
