"""MCAP shards: the interchange format between stages 4-5, the exporter and the trainer.

A shard holds many episodes back to back on one timeline. Every message's log time is the
episode's start ``t0_ns`` plus ``frame * 1e9 / fps``; episodes are separated by a one-second gap,
so a shard opened in Foxglove plays one episode after another.

Topics (Foxglove schemas where one exists, JSON Schema otherwise):

=========================  ==============================  =============================
topic                      schema                          when
=========================  ==============================  =============================
``/camera/image``          foxglove.CompressedImage (JPEG)  every frame
``/camera/calibration``    foxglove.CameraCalibration       every frame (Foxglove pairs them)
``/tf``                    foxglove.FrameTransforms         every frame: world->uav->camera
``/uav/pose``              foxglove.PoseInFrame             every frame
``/uav/trajectory``        foxglove.PosesInFrame            once, at the episode start
``/fgeqa/episode``         fgeqa.Episode (JSON)             once, at the episode start
``/fgeqa/qa``              fgeqa.QA (JSON)                  once, at the episode start
``/fgeqa/state``           fgeqa.State (JSON)               every frame
``/fgeqa/action``          fgeqa.Action (JSON)              every frame
=========================  ==============================  =============================

The index of episodes (id -> t0, frame count) is also written as MCAP metadata ``fgeqa.episodes``
so a reader finds an episode through the summary and reads only its chunks.

Generic-VQA shards use ``/vqa/image`` (CompressedImage) and ``/vqa/sample`` (JSON) at one
message pair per millisecond, with metadata ``fgeqa.vqa`` giving the sample count.

Writers write to ``PATH.tmp`` and rename on close, so a shard that exists is complete.
"""
from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np
from google.protobuf import descriptor_pb2
from mcap.reader import make_reader
from mcap.writer import CompressionType, Writer

from foxglove_schemas_protobuf.CameraCalibration_pb2 import CameraCalibration
from foxglove_schemas_protobuf.CompressedImage_pb2 import CompressedImage
from foxglove_schemas_protobuf.FrameTransforms_pb2 import FrameTransforms
from foxglove_schemas_protobuf.PoseInFrame_pb2 import PoseInFrame
from foxglove_schemas_protobuf.PosesInFrame_pb2 import PosesInFrame

from .geometry import ACTION_NAMES, COMMAND_NAMES, STATE_NAMES, Camera, Pose

JPEG_QUALITY = 90
EPISODE_GAP_S = 1.0
SHARD_PROFILE = "fgeqa"

TOPIC_IMAGE = "/camera/image"
TOPIC_CALIB = "/camera/calibration"
TOPIC_TF = "/tf"
TOPIC_POSE = "/uav/pose"
TOPIC_TRAJ = "/uav/trajectory"
TOPIC_EPISODE = "/fgeqa/episode"
TOPIC_QA = "/fgeqa/qa"
TOPIC_STATE = "/fgeqa/state"
TOPIC_ACTION = "/fgeqa/action"
TOPIC_VQA_IMAGE = "/vqa/image"
TOPIC_VQA_SAMPLE = "/vqa/sample"

_JSON_SCHEMAS = {
    "fgeqa.Episode": {"type": "object", "properties": {
        "id": {"type": "string"}, "scene": {"type": "string"}, "environment": {"type": "string"},
        "target": {"type": "string"}, "target_category": {"type": "string"},
        "frames": {"type": "integer"}, "fps": {"type": "number"}, "t0_ns": {"type": "integer"}}},
    "fgeqa.QA": {"type": "object", "properties": {
        "episode": {"type": "string"},
        "qa": {"type": "array", "items": {"type": "object", "properties": {
            "id": {"type": "string"}, "category": {"type": "string"}, "question": {"type": "string"},
            "answer": {"type": "string"}, "reasoning": {"type": "string"}}}}}},
    "fgeqa.State": {"type": "object", "properties": {
        "episode": {"type": "string"}, "frame": {"type": "integer"},
        **{n: {"type": "number"} for n in STATE_NAMES}}},
    "fgeqa.Action": {"type": "object", "properties": {
        "episode": {"type": "string"}, "frame": {"type": "integer"},
        "command": {"type": "object", "properties": {n: {"type": "number"} for n in COMMAND_NAMES}},
        **{n: {"type": "number"} for n in ACTION_NAMES}}},
    "fgeqa.VQASample": {"type": "object", "properties": {
        "id": {"type": "string"}, "question": {"type": "string"}, "answer": {"type": "string"},
        "source": {"type": "string"}}},
}


class ShardError(Exception):
    """A shard that cannot be read or is not a complete FG-EQA shard."""


MCAP_MAGIC = b"\x89MCAP0\r\n"   # an MCAP file starts and ends with these 8 bytes


def check_mcap_file(path: str | os.PathLike) -> None:
    """ShardError unless ``path`` starts and ends with the MCAP magic. A file cut short (a copy
    interrupted, a writer killed) loses its closing magic and footer: it is named truncated here,
    before the reader misreads its last bytes as a record."""
    path = Path(path)
    size = path.stat().st_size
    with open(path, "rb") as f:
        head = f.read(len(MCAP_MAGIC))
        f.seek(max(0, size - len(MCAP_MAGIC)))
        tail = f.read()
    if size == 0:
        raise ShardError(f"{path}: empty file (0 bytes), not an MCAP shard")
    if not MCAP_MAGIC.startswith(head[:len(MCAP_MAGIC)]):
        raise ShardError(f"{path}: not an MCAP file (no MCAP magic at its start)")
    if size < 2 * len(MCAP_MAGIC) or tail != MCAP_MAGIC:
        raise ShardError(f"{path}: truncated MCAP file ({size} bytes, its end is missing: the copy or the "
                         f"writer was cut short)")


def encode_jpeg(rgb: np.ndarray, quality: int = JPEG_QUALITY) -> bytes:
    ok, buf = cv2.imencode(".jpg", cv2.cvtColor(np.ascontiguousarray(rgb), cv2.COLOR_RGB2BGR),
                           [int(cv2.IMWRITE_JPEG_QUALITY), quality])
    if not ok:
        raise ValueError("JPEG encoding failed")
    return buf.tobytes()


def decode_jpeg(data: bytes) -> np.ndarray:
    """JPEG bytes -> (H, W, 3) uint8 RGB."""
    bgr = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_COLOR)
    if bgr is None:
        raise ShardError("undecodable JPEG frame")
    return cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)


def _descriptor_set(message_class) -> bytes:
    fds = descriptor_pb2.FileDescriptorSet()
    seen: set[str] = set()

    def add(fd):
        if fd.name in seen:
            return
        for dep in fd.dependencies:
            add(dep)
        seen.add(fd.name)
        fd.CopyToProto(fds.file.add())

    add(message_class.DESCRIPTOR.file)
    return fds.SerializeToString()


def _quat_yaw_pitch(yaw: float, pitch: float) -> tuple[float, float, float, float]:
    """Quaternion (x, y, z, w) of a rotation by yaw about z then pitch about the new -y
    (a camera pitched up by ``pitch``), in the x-forward convention of Foxglove frames."""
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    cp, sp = math.cos(-pitch / 2), math.sin(-pitch / 2)
    # q = q_yaw(z) * q_pitch(y)
    return (-sy * sp, cy * sp, sy * cp, cy * cp)


def _ns(seconds: float) -> int:
    return int(round(seconds * 1e9))


def _fill_time(msg_timestamp, t_ns: int) -> None:
    msg_timestamp.seconds = t_ns // 1_000_000_000
    msg_timestamp.nanos = t_ns % 1_000_000_000


def _json(obj) -> bytes:
    return json.dumps(obj, sort_keys=True, separators=(",", ":")).encode()


class _McapFile:
    """An MCAP file written to PATH.tmp and renamed into place by ``close``."""

    def __init__(self, path: str | os.PathLike, chunk_size: int = 4 * 1024 * 1024):
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.tmp = self.path.with_name(self.path.name + ".tmp")
        self._f = open(self.tmp, "wb")
        self.writer = Writer(self._f, chunk_size=chunk_size, compression=CompressionType.ZSTD)
        self.writer.start(profile=SHARD_PROFILE, library="fgeqa")
        self._schemas: dict[str, int] = {}
        self._channels: dict[str, int] = {}
        self._seq: dict[int, int] = {}

    def channel(self, topic: str, schema_name: str) -> int:
        if topic in self._channels:
            return self._channels[topic]
        if schema_name not in self._schemas:
            if schema_name.startswith("fgeqa."):
                sid = self.writer.register_schema(schema_name, "jsonschema",
                                                  _json(_JSON_SCHEMAS[schema_name]))
            else:
                cls = _PROTO[schema_name]
                sid = self.writer.register_schema(schema_name, "protobuf", _descriptor_set(cls))
            self._schemas[schema_name] = sid
        enc = "json" if schema_name.startswith("fgeqa.") else "protobuf"
        cid = self.writer.register_channel(topic, enc, self._schemas[schema_name])
        self._channels[topic] = cid
        return cid

    def write(self, topic: str, schema_name: str, t_ns: int, data: bytes) -> None:
        cid = self.channel(topic, schema_name)
        seq = self._seq.get(cid, 0)
        self._seq[cid] = seq + 1
        self.writer.add_message(cid, log_time=t_ns, publish_time=t_ns, data=data, sequence=seq)

    def close(self, metadata: dict[str, dict[str, str]]) -> None:
        for name, md in metadata.items():
            self.writer.add_metadata(name, md)
        self.writer.finish()
        self._f.flush()
        os.fsync(self._f.fileno())
        self._f.close()
        os.replace(self.tmp, self.path)

    def abort(self) -> None:
        try:
            self._f.close()
        finally:
            self.tmp.unlink(missing_ok=True)


_PROTO = {
    "foxglove.CompressedImage": CompressedImage,
    "foxglove.CameraCalibration": CameraCalibration,
    "foxglove.FrameTransforms": FrameTransforms,
    "foxglove.PoseInFrame": PoseInFrame,
    "foxglove.PosesInFrame": PosesInFrame,
}


@dataclass
class Episode:
    """One episode as stored in a shard.

    ``frames`` are JPEG bytes (already encoded) or RGB arrays; ``states`` (N, 6),
    ``commands`` (N, 5) and ``actions`` (N, 7) are per frame; ``meta`` is the episode metadata
    (at least ``id``); ``qa`` the kept QA pairs."""

    meta: dict
    frames: list
    states: np.ndarray
    commands: np.ndarray
    actions: np.ndarray
    qa: list[dict] = field(default_factory=list)

    @property
    def id(self) -> str:
        return self.meta["id"]

    def __len__(self) -> int:
        return len(self.frames)

    def rgb(self, k: int) -> np.ndarray:
        f = self.frames[k]
        return decode_jpeg(f) if isinstance(f, (bytes, bytearray)) else f

    def poses(self) -> list[Pose]:
        return [Pose.from_state(s) for s in self.states]


class ShardWriter:
    """Writes episodes into one MCAP shard; use as a context manager."""

    def __init__(self, path: str | os.PathLike, camera: Camera, fps: float = 10.0):
        self.file = _McapFile(path)
        self.camera = camera
        self.fps = float(fps)
        self._t = _ns(1.0)
        self.index: list[dict] = []

    def __enter__(self):
        return self

    def __exit__(self, exc_type, exc, tb):
        if exc_type is None:
            self.close()
        else:
            self.file.abort()

    def write_episode(self, ep: Episode) -> dict:
        n = len(ep.frames)
        if not (len(ep.states) == len(ep.commands) == len(ep.actions) == n) or n == 0:
            raise ValueError(f"episode {ep.id}: frames, states, commands and actions differ in length")
        t0 = self._t
        dt = 1e9 / self.fps
        meta = dict(ep.meta, frames=n, fps=self.fps, t0_ns=t0)
        f = self.file
        f.write(TOPIC_EPISODE, "fgeqa.Episode", t0, _json(meta))
        f.write(TOPIC_QA, "fgeqa.QA", t0, _json({"episode": ep.id, "qa": ep.qa}))
        traj = PosesInFrame(frame_id="world")
        _fill_time(traj.timestamp, t0)
        for s in ep.states:
            p = traj.poses.add()
            p.position.x, p.position.y, p.position.z = float(s[0]), float(s[1]), float(s[2])
            qx, qy, qz, qw = _quat_yaw_pitch(math.atan2(s[3], s[4]), 0.0)
            p.orientation.x, p.orientation.y, p.orientation.z, p.orientation.w = qx, qy, qz, qw
        f.write(TOPIC_TRAJ, "foxglove.PosesInFrame", t0, traj.SerializeToString())
        calib = self._calibration()
        for k in range(n):
            t = t0 + int(round(k * dt))
            s = ep.states[k]
            yaw, pitch = math.atan2(s[3], s[4]), float(s[5])
            data = ep.frames[k]
            if not isinstance(data, (bytes, bytearray)):
                data = encode_jpeg(data)
            img = CompressedImage(frame_id="camera", format="jpeg", data=bytes(data))
            _fill_time(img.timestamp, t)
            f.write(TOPIC_IMAGE, "foxglove.CompressedImage", t, img.SerializeToString())
            _fill_time(calib.timestamp, t)
            f.write(TOPIC_CALIB, "foxglove.CameraCalibration", t, calib.SerializeToString())
            f.write(TOPIC_TF, "foxglove.FrameTransforms", t, self._tf(t, s, yaw, pitch))
            pose = PoseInFrame(frame_id="world")
            _fill_time(pose.timestamp, t)
            pose.pose.position.x, pose.pose.position.y, pose.pose.position.z = (float(v) for v in s[:3])
            qx, qy, qz, qw = _quat_yaw_pitch(yaw, pitch)
            pose.pose.orientation.x, pose.pose.orientation.y = qx, qy
            pose.pose.orientation.z, pose.pose.orientation.w = qz, qw
            f.write(TOPIC_POSE, "foxglove.PoseInFrame", t, pose.SerializeToString())
            f.write(TOPIC_STATE, "fgeqa.State", t, _json(
                {"episode": ep.id, "frame": k, **{nm: float(v) for nm, v in zip(STATE_NAMES, s)}}))
            a = ep.actions[k]
            f.write(TOPIC_ACTION, "fgeqa.Action", t, _json(
                {"episode": ep.id, "frame": k,
                 "command": {nm: float(v) for nm, v in zip(COMMAND_NAMES, ep.commands[k])},
                 **{nm: float(v) for nm, v in zip(ACTION_NAMES, a)}}))
        self._t = t0 + int(round(n * dt)) + _ns(EPISODE_GAP_S)
        entry = {"id": ep.id, "t0_ns": t0, "frames": n}
        self.index.append(entry)
        return entry

    def _calibration(self) -> CameraCalibration:
        c = self.camera
        k = c.intrinsics()
        calib = CameraCalibration(frame_id="camera_optical", width=c.width, height=c.height,
                                  distortion_model="plumb_bob")
        calib.D.extend([0.0] * 5)
        calib.K.extend([float(v) for v in k.ravel()])
        calib.R.extend([1.0, 0, 0, 0, 1.0, 0, 0, 0, 1.0])
        calib.P.extend([k[0, 0], 0.0, k[0, 2], 0.0, 0.0, k[1, 1], k[1, 2], 0.0, 0.0, 0.0, 1.0, 0.0])
        return calib

    @staticmethod
    def _tf(t: int, s, yaw: float, pitch: float) -> bytes:
        msg = FrameTransforms()
        body = msg.transforms.add()
        _fill_time(body.timestamp, t)
        body.parent_frame_id, body.child_frame_id = "world", "uav"
        body.translation.x, body.translation.y, body.translation.z = (float(v) for v in s[:3])
        qx, qy, qz, qw = _quat_yaw_pitch(yaw, 0.0)
        body.rotation.x, body.rotation.y, body.rotation.z, body.rotation.w = qx, qy, qz, qw
        cam = msg.transforms.add()
        _fill_time(cam.timestamp, t)
        cam.parent_frame_id, cam.child_frame_id = "uav", "camera"
        qx, qy, qz, qw = _quat_yaw_pitch(0.0, pitch)
        cam.rotation.x, cam.rotation.y, cam.rotation.z, cam.rotation.w = qx, qy, qz, qw
        # camera_optical: z forward, x right, y down (the image convention Foxglove projects with)
        opt = msg.transforms.add()
        _fill_time(opt.timestamp, t)
        opt.parent_frame_id, opt.child_frame_id = "camera", "camera_optical"
        opt.rotation.x, opt.rotation.y, opt.rotation.z, opt.rotation.w = -0.5, 0.5, -0.5, 0.5
        return msg.SerializeToString()

    def close(self) -> None:
        self.file.close({"fgeqa.episodes": {"index": json.dumps(self.index, separators=(",", ":")),
                                            "fps": repr(self.fps),
                                            "camera": json.dumps([self.camera.width, self.camera.height,
                                                                  self.camera.fov_deg])}})


class ShardReader:
    """Reads episodes from a shard by id, touching only that episode's chunks."""

    def __init__(self, path: str | os.PathLike):
        self.path = Path(path)
        if not self.path.is_file():
            raise ShardError(f"{self.path}: no such shard")
        check_mcap_file(self.path)
        self._f = open(self.path, "rb")
        try:
            self._reader = make_reader(self._f)
            self.index: dict[str, dict] = {}
            self.fps = 10.0
            md = {m.name: m.metadata for m in self._reader.iter_metadata()}
        except Exception as e:  # mcap raises several types for damaged files
            self._f.close()
            raise ShardError(f"{self.path}: not a readable MCAP file ({e})") from e
        if "fgeqa.episodes" not in md:
            self._f.close()
            raise ShardError(f"{self.path}: missing fgeqa.episodes metadata (incomplete shard?)")
        info = md["fgeqa.episodes"]
        self.fps = float(info["fps"])
        for e in json.loads(info["index"]):
            self.index[e["id"]] = e

    def close(self) -> None:
        self._f.close()

    def __enter__(self):
        return self

    def __exit__(self, *a):
        self.close()

    def episode_ids(self) -> list[str]:
        return list(self.index)

    def episode(self, episode_id: str, images: bool = True) -> Episode:
        e = self.index[episode_id]
        n, t0 = e["frames"], e["t0_ns"]
        dt = 1e9 / self.fps
        end = t0 + int(round((n - 1) * dt)) + 1
        topics = [TOPIC_EPISODE, TOPIC_QA, TOPIC_STATE, TOPIC_ACTION] + ([TOPIC_IMAGE] if images else [])
        frames: list = [None] * n
        states = np.zeros((n, 6))
        commands = np.zeros((n, 5))
        actions = np.zeros((n, 7))
        meta, qa = None, []
        for _schema, channel, msg in self._reader.iter_messages(topics=topics, starting_at=t0, ending_before=end):
            topic = channel.topic
            if topic == TOPIC_IMAGE:
                k = int(round((msg.log_time - t0) / dt))
                frames[k] = CompressedImage.FromString(msg.data).data
                continue
            d = json.loads(msg.data)
            if topic == TOPIC_STATE:
                states[d["frame"]] = [d[nm] for nm in STATE_NAMES]
            elif topic == TOPIC_ACTION:
                actions[d["frame"]] = [d[nm] for nm in ACTION_NAMES]
                commands[d["frame"]] = [d["command"][nm] for nm in COMMAND_NAMES]
            elif topic == TOPIC_EPISODE:
                meta = d
            elif topic == TOPIC_QA:
                qa = d["qa"]
        if meta is None or (images and any(f is None for f in frames)):
            raise ShardError(f"{self.path}: episode {episode_id} is incomplete")
        return Episode(meta=meta, frames=frames if images else [], states=states, commands=commands,
                       actions=actions, qa=qa)

    def episodes(self, images: bool = True):
        for eid in self.index:
            yield self.episode(eid, images=images)


def write_vqa_shard(path: str | os.PathLike, samples: list[dict]) -> None:
    """Generic VQA samples ``{"id", "question", "answer", "source", "image": JPEG bytes}``."""
    f = _McapFile(path)
    try:
        for i, s in enumerate(samples):
            t = _ns(1.0) + i * 1_000_000
            img = CompressedImage(frame_id="vqa", format="jpeg", data=bytes(s["image"]))
            _fill_time(img.timestamp, t)
            f.write(TOPIC_VQA_IMAGE, "foxglove.CompressedImage", t, img.SerializeToString())
            f.write(TOPIC_VQA_SAMPLE, "fgeqa.VQASample", t, _json({k: s[k] for k in ("id", "question", "answer", "source")}))
    except BaseException:
        f.abort()
        raise
    f.close({"fgeqa.vqa": {"samples": str(len(samples))}})


def read_vqa_shard(path: str | os.PathLike) -> list[dict]:
    """All samples of a generic-VQA shard, each with its JPEG bytes under ``image``."""
    out: dict[int, dict] = {}
    with open(path, "rb") as fh:
        for _s, channel, msg in make_reader(fh).iter_messages(topics=[TOPIC_VQA_IMAGE, TOPIC_VQA_SAMPLE]):
            rec = out.setdefault(msg.log_time, {})
            if channel.topic == TOPIC_VQA_IMAGE:
                rec["image"] = CompressedImage.FromString(msg.data).data
            else:
                rec.update(json.loads(msg.data))
    return [out[t] for t in sorted(out)]
