"""The policy protocol: openpi's websocket exchange, with FG-EQA's observation and action.

Transport (openpi's): a websocket. On connect the server sends one binary message, its
*metadata* (a msgpack map). Then each request is a binary msgpack map and each reply is one
binary msgpack map; a *text* reply is an error, its text the server's message (openpi's client
raises it). numpy arrays travel as openpi's ``msgpack_numpy`` packs them: a map
``{"__ndarray__": True, "data": bytes, "dtype": "<f8", "shape": [...]}`` (keys as bytes), numpy
scalars as ``{"__npgeneric__": True, "data": value, "dtype": ...}``.

**The observation** (a request; every key required but ``step`` and ``target_state``)::

    fpv            (H, W, 3) uint8   the current view at the dataset's image size, through the
                                     same JPEG round trip as the training frames
    initial        (H, W, 3) uint8   the episode's first view (its first recorded frame)
    state          (6,) float64      s_t = [x, y, z, sin yaw, cos yaw, gimbal_pitch] (world frame)
    initial_state  (6,) float64      s_0, the episode's start state (for state relative to it)
    target_state   (6,) float64      optional: the target's pose [x, y, z, sin yaw, cos yaw, 0]
                                     (its centre and heading; privileged, for a model whose state
                                     is relative to the target); sent where the run knows it
    prompt         str               the question
    seed           int               this re-plan's seed, 0 <= seed < 2**31: draw any sampling
                                     noise from it, so the same seeds give the same flights
    step           int               steps flown so far in the episode; 0 starts an episode (a
                                     server with per-episode state resets there)

**The reply**: ``actions``, shape (H, 7), one row per 10 Hz step, in the dataset's action
encoding (``pipeline.geometry.ACTION_NAMES``)::

    [dx, dy, dz, sin dyaw, cos dyaw, dgimbal_pitch, stop]

translation in the UAV body frame (+x forward, +y left, +z up) in metres per step, yaw and
gimbal pitch changes in radians per step, ``stop`` in [0, 1]. The evaluation decodes each row
with ``pipeline.geometry.decode_action`` (yaw by atan2), flies the chunk one step at a time
within the spec's UAV limits, stops after the step whose ``stop`` exceeds 0.85, and re-plans
after the chunk. Other keys of the reply are ignored.

**The answer** is asked in a *second request*, after the flight, only of a server whose
metadata says ``"answers": true``: ``{"request": "answer", "prompt": str, "fpv": (H, W, 3)
uint8}`` (the terminal view; no ``fpv`` asks for an answer from the question alone), replied
``{"answer": str}`` (the evaluation keeps at most 32 characters). Other servers' flights are
answered by the run's shared answerer from the terminal view, as for any navigation-only policy.

**The metadata** this project's servers send: ``protocol`` (``PROTOCOL``), ``policy`` (a name),
``answers``, ``horizon``, ``action_dim`` (7), ``action_names``, ``observation_keys``. A client
needs none of them but ``answers``; a server of another stack may send any map.

Only numpy and msgpack here: the LeRobot server imports this module from a venv of its own.
"""
from __future__ import annotations

import numpy as np

PROTOCOL = "fgeqa-policy/1"
STATE_DIM = 6
ACTION_DIM = 7
ACTION_NAMES = ("dx", "dy", "dz", "sin_dyaw", "cos_dyaw", "dgimbal_pitch", "stop")
OBSERVATION_KEYS = ("fpv", "initial", "state", "initial_state", "prompt", "seed", "step", "target_state")
OPTIONAL_KEYS = ("step", "target_state")
ANSWER_REQUEST = "answer"
MAX_MESSAGE_BYTES = 8 * 2 ** 20     # a 224x224 observation is about 0.3 MB; 8 MB admits 1024x1024


class ProtocolError(ValueError):
    """A message that breaks the protocol; its text names the key."""


# -- packing (openpi's msgpack_numpy layout) -----------------------------------------------------

def _pack(obj):
    if isinstance(obj, (np.ndarray, np.generic)) and obj.dtype.kind in "VOc":
        raise ProtocolError(f"cannot send an array of dtype {obj.dtype}")
    if isinstance(obj, np.ndarray):
        return {b"__ndarray__": True, b"data": np.ascontiguousarray(obj).tobytes(), b"dtype": obj.dtype.str,
                b"shape": list(obj.shape)}
    if isinstance(obj, np.generic):
        return {b"__npgeneric__": True, b"data": obj.item(), b"dtype": obj.dtype.str}
    raise TypeError(f"cannot pack {type(obj).__name__}")


def _unpack(obj: dict):
    if b"__ndarray__" in obj:
        return np.ndarray(buffer=obj[b"data"], dtype=np.dtype(obj[b"dtype"]), shape=tuple(obj[b"shape"]))
    if b"__npgeneric__" in obj:
        return np.dtype(obj[b"dtype"]).type(obj[b"data"])
    return obj


def packb(obj) -> bytes:
    import msgpack
    return msgpack.packb(obj, default=_pack)


def unpackb(data: bytes):
    import msgpack
    try:
        return msgpack.unpackb(data, object_hook=_unpack)
    except (ValueError, TypeError, msgpack.ExtraData, msgpack.FormatError, msgpack.StackError) as e:
        raise ProtocolError(f"not a msgpack message ({e})") from None


# -- the observation -----------------------------------------------------------------------------

def observation_message(obs: dict) -> dict:
    """The wire observation from the evaluation's observation dict (``train.eval.rollout.fly``:
    rgb, initial_rgb, state, initial_state, question, seed, step)."""
    msg = {"fpv": np.asarray(obs["rgb"], np.uint8), "initial": np.asarray(obs["initial_rgb"], np.uint8),
           "state": np.asarray(obs["state"], np.float64), "initial_state": np.asarray(obs["initial_state"], np.float64),
           "prompt": str(obs["question"]), "seed": int(obs["seed"]), "step": int(obs.get("step", 0))}
    if obs.get("target_state") is not None:
        msg["target_state"] = np.asarray(obs["target_state"], np.float64)
    return msg


def _image(msg: dict, key: str) -> np.ndarray:
    a = msg.get(key)
    if not isinstance(a, np.ndarray) or a.ndim != 3 or a.shape[2] != 3 or a.dtype != np.uint8:
        got = f"{a.shape} {a.dtype}" if isinstance(a, np.ndarray) else type(a).__name__
        raise ProtocolError(f"observation key {key!r}: expected an (H, W, 3) uint8 array, got {got}")
    if a.shape[0] == 0 or a.shape[1] == 0:
        raise ProtocolError(f"observation key {key!r}: an empty image ({a.shape[0]}x{a.shape[1]} pixels); "
                            f"expected at least 1x1")
    return a


def _vector(msg: dict, key: str, n: int) -> np.ndarray:
    a = msg.get(key)
    if not isinstance(a, np.ndarray) or a.shape != (n,) or a.dtype.kind != "f" or not np.all(np.isfinite(a)):
        got = f"{a.shape} {a.dtype}" if isinstance(a, np.ndarray) else type(a).__name__
        raise ProtocolError(f"observation key {key!r}: expected a finite ({n},) float array, got {got}")
    return a.astype(np.float64)


def _int(msg: dict, key: str, default=None) -> int:
    v = msg.get(key, default)
    if isinstance(v, np.integer):
        v = int(v)
    if not isinstance(v, int) or isinstance(v, bool) or not 0 <= v < 2 ** 31:
        raise ProtocolError(f"observation key {key!r}: expected an int in [0, 2**31), got {v!r}")
    return v


def _text(msg: dict, key: str) -> str:
    v = msg.get(key)
    if not isinstance(v, str):
        raise ProtocolError(f"observation key {key!r}: expected a string, got {type(v).__name__}")
    return v


def read_observation(msg) -> dict:
    """A wire observation checked key by key, as the evaluation's observation dict (rgb,
    initial_rgb, state, initial_state, question, seed, step); ``ProtocolError`` names the key."""
    if not isinstance(msg, dict):
        raise ProtocolError(f"expected a map, got {type(msg).__name__}")
    missing = [k for k in OBSERVATION_KEYS if k not in OPTIONAL_KEYS and k not in msg]
    if missing:
        raise ProtocolError(f"observation: missing key(s) {', '.join(map(repr, missing))}; "
                            f"expected {', '.join(OBSERVATION_KEYS)}")
    fpv, initial = _image(msg, "fpv"), _image(msg, "initial")
    if fpv.shape != initial.shape:
        raise ProtocolError(f"observation keys 'fpv' and 'initial': shapes differ ({fpv.shape} vs {initial.shape})")
    # copies: unpacked arrays are read-only views of the message
    return {"rgb": np.array(fpv), "initial_rgb": np.array(initial), "state": _vector(msg, "state", STATE_DIM),
            "initial_state": _vector(msg, "initial_state", STATE_DIM), "question": _text(msg, "prompt"),
            "seed": _int(msg, "seed"), "step": _int(msg, "step", 0),
            "target_state": _vector(msg, "target_state", STATE_DIM) if "target_state" in msg else None}


# -- the reply -----------------------------------------------------------------------------------

def actions_reply(actions) -> dict:
    return {"actions": np.asarray(actions, np.float64)}


def read_actions(reply, where: str = "reply") -> np.ndarray:
    """The (H, 7) float64 action chunk of a reply; ``ProtocolError`` says what is wrong. A NaN or
    infinite value is refused: decoded, it would fly as a hover and score as an ordinary flight."""
    if not isinstance(reply, dict) or "actions" not in reply:
        keys = sorted(map(str, reply)) if isinstance(reply, dict) else type(reply).__name__
        raise ProtocolError(f"{where}: no 'actions' key (got {keys}); expected actions of shape (H, {ACTION_DIM})")
    a = reply["actions"]
    a = np.asarray(a) if isinstance(a, (np.ndarray, list)) else a
    if not isinstance(a, np.ndarray) or a.ndim != 2 or a.shape[1] != ACTION_DIM or a.dtype.kind not in "fiu":
        got = f"{a.shape} {a.dtype}" if isinstance(a, np.ndarray) else type(a).__name__
        raise ProtocolError(f"{where}: 'actions' has {got}; expected shape (H, {ACTION_DIM}) numbers: "
                            f"[{', '.join(ACTION_NAMES)}] per step")
    a = a.astype(np.float64)
    bad = np.argwhere(~np.isfinite(a))
    if len(bad):
        row, col = (int(v) for v in bad[0])
        raise ProtocolError(f"{where}: 'actions' row {row} ({ACTION_NAMES[col]}) is {a[row, col]}: "
                            f"{len(bad)} value(s) not finite in the chunk of {a.shape[0]}")
    return a


def decode_chunk(actions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(H, 7) actions as (H, 5) commands and (H,) stop scores (``pipeline.geometry.decode_action``)."""
    from pipeline.geometry import decode_action
    decoded = [decode_action(a) for a in actions]
    return (np.stack([c for c, _ in decoded]) if decoded else np.zeros((0, 5)),
            np.array([s for _, s in decoded], dtype=np.float64))


def chunk_actions(chunk: dict) -> np.ndarray:
    """An ``EvalPolicy`` chunk as (H, 7) actions: its ``actions`` when it carries them, else its
    ``commands`` and ``stop`` encoded (``pipeline.geometry.encode_action``)."""
    if "actions" in chunk:
        return np.asarray(chunk["actions"], np.float64).reshape(-1, ACTION_DIM)
    from pipeline.geometry import encode_action
    commands = np.asarray(chunk["commands"], np.float64).reshape(-1, 5)
    stop = np.asarray(chunk.get("stop", np.zeros(len(commands))), np.float64).reshape(-1)
    if not len(commands):
        return np.zeros((0, ACTION_DIM))
    return np.stack([encode_action(c, stop[k] if k < len(stop) else 0.0) for k, c in enumerate(commands)])


# -- the answer (a second request) ---------------------------------------------------------------

def answer_message(rgb, question: str) -> dict:
    msg = {"request": ANSWER_REQUEST, "prompt": str(question)}
    if rgb is not None:
        msg["fpv"] = np.asarray(rgb, np.uint8)
    return msg


def read_answer_request(msg: dict) -> tuple[np.ndarray | None, str]:
    return (_image(msg, "fpv") if "fpv" in msg else None), _text(msg, "prompt")


def read_answer(reply, where: str = "reply") -> str:
    if not isinstance(reply, dict) or not isinstance(reply.get("answer"), str):
        raise ProtocolError(f"{where}: expected {{'answer': str}} for an answer request")
    return reply["answer"]


def metadata(policy: str, answers: bool, horizon: int | None = None, **extra) -> dict:
    return {"protocol": PROTOCOL, "policy": policy, "answers": bool(answers), "horizon": horizon,
            "action_dim": ACTION_DIM, "action_names": list(ACTION_NAMES),
            "observation_keys": list(OBSERVATION_KEYS), **extra}
