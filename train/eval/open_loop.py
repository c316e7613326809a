"""Open-loop action error: a checkpoint's chunk on recorded observations against the recorded actions.

For frames of a split's episodes the policy is given exactly what the recording saw (the frame,
the episode's first frame, the state, the question) and its chunk is compared, step by step of
the chunk, with the commands the episode recorded from that frame: both are integrated from the
recorded pose (``Pose.apply``), so the position error at chunk step h is in metres, what flying
the chunk open loop would miss by. Padded steps past an episode's end are not counted.

This separates a model that cannot fit its data (large error already open loop) from a closed
loop that drifts (small open-loop error, large terminal error).
"""
from __future__ import annotations

import math

import numpy as np

from pipeline.geometry import Pose, decode_action, wrap_angle
from pipeline.spec import derive_seed


def chunk_poses(start: Pose, commands) -> list[Pose]:
    out, pose = [], start
    for u in commands:
        pose = pose.apply(u)
        out.append(pose)
    return out


def open_loop_errors(policy, episodes: list, frames_per_episode: int = 8, seed: int = 0) -> dict:
    """``policy``: a ``train.policy.Policy``; ``episodes``: from ``train.data.load_episodes``.
    Frames are spread evenly over each episode (its first and last included)."""
    H = policy.cfg.model.action_horizon
    pos = [[] for _ in range(H)]
    yaw = [[] for _ in range(H)]
    stop = [[] for _ in range(H)]
    frames = 0
    for e in episodes:
        n = len(e.states)
        question = e.qa[0]["question"] if e.qa else ""
        initial = e.rgb(0)
        for k in sorted({int(round(x)) for x in np.linspace(0, n - 1, frames_per_episode)}):
            obs = {"rgb": e.rgb(k), "initial_rgb": initial, "state": e.states[k],
                   "initial_state": e.states[0], "question": question}
            out = policy.act(obs, seed=derive_seed(seed, "open_loop", e.id, k) & 0x7FFF_FFFF)
            rec = [decode_action(a) for a in e.actions[k:k + H]]
            start = Pose.from_state(e.states[k])
            truth = chunk_poses(start, [u for u, _ in rec])
            pred = chunk_poses(start, out["commands"][:len(rec)])
            for h, (t, p) in enumerate(zip(truth, pred)):
                pos[h].append(float(np.linalg.norm(t.position - p.position)))
                yaw[h].append(abs(math.degrees(wrap_angle(t.yaw - p.yaw))))
                stop[h].append(abs(float(out["stop"][h]) - rec[h][1]))
            frames += 1
    per_step = [{"step": h + 1, "position_m": float(np.mean(pos[h])), "yaw_deg": float(np.mean(yaw[h])),
                 "stop_abs": float(np.mean(stop[h])), "n": len(pos[h])} for h in range(H) if pos[h]]
    return {"frames": frames, "episodes": len(episodes), "per_step": per_step}
