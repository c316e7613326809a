"""The closed loop: a policy flies an episode in the simulator, in receding horizon.

Each episode starts at its recorded initial pose. The policy is asked for a chunk of commands
(10 at 10 Hz for the compact model); the chunk is executed one command at a time, each clipped to
the UAV limits of the run's spec (speed, yaw rate, gimbal rate, gimbal range — the limits the
generated trajectories respect), each 10 Hz segment checked as a swept capsule of the UAV's radius
against the scene. Then the policy re-plans from where the chunk left it.

An episode ends when

- ``stop``: a command is executed whose stop score exceeds ``STOP_THRESHOLD`` (0.85). The score
  is read *after* its command runs: in the training labels the score crosses 0.85 on the step that
  arrives at the endpoint, so that step is still flown;
- ``collision``: a segment touches scene geometry; the UAV stays at the last free pose, which is
  the terminal pose, and the collision is counted;
- ``step_cap``: the step budget is spent (default three times the expert's frame count).

Only what the policy needs is rendered: the current view at each re-plan for an image policy,
nothing for a policy that declares ``needs_image = False``. The terminal view is rendered once by
the evaluation (``train.eval.evaluate``).

Plug-in points: subclass ``EvalPolicy`` (importable as ``train.eval.EvalPolicy``) and pass
``--policy my_module:MyPolicy`` to ``fgeqa eval`` (see the class docstring), or serve the policy
over openpi's websocket protocol and pass ``--policy NAME=ws://HOST:PORT`` (``train.serving``).
``Flight`` is the loop a step at a time; ``fly`` and the Gymnasium environment both drive it.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from pipeline.geometry import STOP_THRESHOLD, Camera, Pose, wrap_angle
from pipeline.shards import decode_jpeg, encode_jpeg
from pipeline.spec import UAVSpec, derive_seed
from pipeline.wind import gusts_for
from pipeline.world.sensor import SensorSpec, Shot

CHUNK = 10                  # the paper's action horizon


@dataclass(frozen=True)
class EpisodeInfo:
    """What an evaluation episode is: handed to ``EvalPolicy.reset``.

    ``expert_states`` is the recorded expert trajectory (privileged: the ``expert`` baseline
    replays it; a fair policy ignores it)."""

    id: str
    scene: str
    target: str                  # the unit id "<scene_id>/t<k>"
    target_category: str
    start: Pose
    expert_states: np.ndarray    # (N, 6)
    expert_path_length_m: float
    camera: Camera
    uav: UAVSpec
    fps: float
    target_state: np.ndarray | None = None   # (6,) the target's pose (``Scene.target_state``)
    sensor: SensorSpec | None = None          # the camera model the flight's views go through (None: as rendered)

    @property
    def expert_frames(self) -> int:
        return len(self.expert_states)


class EvalPolicy:
    """Base class of every policy ``fgeqa eval`` runs (baselines, checkpoints, your own).

    Override ``act`` (and ``reset`` when the policy keeps per-episode state). Class attributes:

    - ``needs_image``: render the current view for ``act`` (False: ``observation["rgb"]`` is None);
    - ``navigates``: False for passive question answerers, whose navigation metrics are reported
      as not applicable (the paper's "--");
    - ``blind``: the shared answerer answers without an image (a VLM from language priors; the
      offline oracle says "unknown");
    - ``answers``: True when ``answer`` gives the policy's own answer (a language head); else the
      shared answerer of the run's spec answers from the terminal view (the paper's protocol for
      navigation-only policies).

    ``act(observation)`` gets ``rgb`` (current view, (H, W, 3) uint8, JPEG round-tripped like the
    training frames, or None), ``initial_rgb`` (the episode's first recorded frame), ``state``
    ((6,) s_t), ``initial_state`` ((6,) s_0, the episode's start state), ``target_state`` ((6,) the
    target's centre and yaw, or None; privileged, as a detector or an operator would give it),
    ``question``, ``step`` (steps flown so far) and ``seed`` (an int for this re-plan:
    derive any randomness from it, never from a global RNG). It returns a dict with ``commands``
    ((H, 5) body-frame u_t at 10 Hz) and ``stop`` ((H,) scores in [0, 1]); like ``Policy.act`` it
    may also carry ``actions`` (H, 7). A replaying policy may return ``poses`` (a list of Pose)
    instead of commands: they are flown as given (collision-checked, not clipped).
    """

    name = "policy"
    needs_image = True
    navigates = True
    blind = False
    answers = False

    def reset(self, episode: EpisodeInfo, question: str, seed: int = 0) -> None:
        """Called before each episode (and each seed of it)."""

    def plan_flights(self, flights: int) -> None:
        """Told once, before the first flight, how many flights this evaluation asks of the policy
        (a remote policy's messages say how far it got)."""

    def act(self, observation: dict) -> dict:
        raise NotImplementedError

    def answer(self, rgb: np.ndarray | None, question: str) -> str:
        """The policy's own short answer about the terminal view (only when ``answers``). ``rgb`` is
        None for the no-image column of Table 3: answer from the question alone."""
        raise NotImplementedError


@dataclass
class Rollout:
    poses: list[Pose]            # from the initial pose to the terminal pose, one per step flown
    end: str                     # "stop" | "collision" | "step_cap"
    renders: int = 0             # views rendered for the policy
    chunks: int = 0
    blocked: Pose | None = None  # after a collision: the pose the colliding command was flying to
    chunk_starts: list[int] = field(default_factory=list)   # the steps at which the policy re-planned

    @property
    def terminal(self) -> Pose:
        return self.poses[-1]

    @property
    def steps(self) -> int:
        return len(self.poses) - 1

    @property
    def collided(self) -> bool:
        return self.end == "collision"

    def path_length(self) -> float:
        if len(self.poses) < 2:
            return 0.0
        p = np.array([q.position for q in self.poses])
        return float(np.linalg.norm(np.diff(p, axis=0), axis=1).sum())


@dataclass(frozen=True)
class Limits:
    """Per-step bounds at the control rate, from the spec's UAV limits."""

    step_m: float
    yaw_rad: float
    gimbal_rad: float
    gimbal_lo: float
    gimbal_hi: float

    @staticmethod
    def from_uav(uav: UAVSpec, fps: float) -> "Limits":
        return Limits(uav.max_speed_mps / fps, math.radians(uav.max_yaw_rate_dps) / fps,
                      math.radians(uav.max_gimbal_rate_dps) / fps,
                      math.radians(uav.gimbal_range_deg[0]), math.radians(uav.gimbal_range_deg[1]))

    def apply(self, pose: Pose, command) -> Pose:
        """Execute ``command`` from ``pose`` within the limits (translation scaled, not cut per axis,
        so the direction is kept)."""
        u = np.asarray(command, dtype=np.float64)
        if not np.all(np.isfinite(u)):
            u = np.zeros(5)
        t = u[:3]
        n = float(np.linalg.norm(t))
        if n > self.step_m:
            t = t * (self.step_m / n)
        dpsi = float(np.clip(wrap_angle(u[3]), -self.yaw_rad, self.yaw_rad))
        dth = float(np.clip(u[4], -self.gimbal_rad, self.gimbal_rad))
        nxt = pose.apply([t[0], t[1], t[2], dpsi, dth])
        pitch = min(max(nxt.pitch, self.gimbal_lo), self.gimbal_hi)
        return Pose(nxt.x, nxt.y, nxt.z, nxt.yaw, pitch)


def observe(rgb: np.ndarray) -> np.ndarray:
    """What the policy sees: the render through the same JPEG round trip as the training frames."""
    return decode_jpeg(encode_jpeg(rgb))


def chunk_seed(seed: int, chunk: int) -> int:
    """The seed a policy gets for the ``chunk``-th re-plan (0-based) of a flight seeded ``seed``."""
    from pipeline.spec import derive_seed
    return derive_seed(seed, "chunk", str(chunk)) & 0x7FFF_FFFF


class Flight:
    """One episode in flight, a step at a time: the loop of ``fly`` opened up, for a caller that
    hands it each command itself (``fly``, and the Gymnasium environment ``train.eval.gym_env``).

    ``observation`` is what a policy re-planning here sees; ``step`` flies one command (or goes to
    one pose) within the limits and says whether the flight has ended; ``rollout`` is the flight
    so far (its ``end`` is final once ``done``)."""

    def __init__(self, episode: EpisodeInfo, question: str, world, initial_rgb: np.ndarray | None,
                 seed: int, max_steps: int):
        self.episode, self.question, self.world = episode, question, world
        self.initial_rgb, self.seed, self.max_steps = initial_rgb, seed, max_steps
        self.limits = Limits.from_uav(episode.uav, episode.fps)
        # the air and the camera of this flight (``uav.wind``, ``camera.sensor``), seeded by it
        self.gusts = gusts_for(episode.uav.wind, derive_seed(seed, "wind"), episode.fps)
        self.camera_draw = (episode.sensor.draw(np.random.default_rng(derive_seed(seed, "sensor")))
                            if episode.sensor is not None else None)
        self.pose = episode.start
        self.rollout = Rollout([self.pose], "step_cap")
        self.done = self.rollout.steps >= max_steps

    def observation(self, image: bool = True) -> dict:
        """The observation dict of ``EvalPolicy.act`` at the current pose (the current view is
        rendered only when ``image``; the first is the episode's initial frame)."""
        out = self.rollout
        rgb = None
        if image:
            rgb = self.initial_rgb if out.steps == 0 else observe(
                self.world.render(self.pose, self.episode.camera, self.shot()).rgb)
            out.renders += out.steps > 0
        return {"rgb": rgb, "initial_rgb": self.initial_rgb, "state": self.pose.state(),
                "initial_state": self.episode.start.state(), "target_state": self.episode.target_state,
                "question": self.question,
                "step": out.steps, "seed": chunk_seed(self.seed, out.chunks)}

    def step(self, command=None, stop: float = 0.0, pose: Pose | None = None) -> bool:
        """Fly ``command`` (5,) clipped to the limits, or go to ``pose`` as given; the stop score
        is read after its command runs. True when the flight has ended."""
        nxt = pose if pose is not None else self.limits.apply(self.pose, command)
        if self.gusts is not None:          # the wind pushes the pose flown to (pipeline.wind)
            nxt = self.gusts.push(nxt)
        if self.world.segment_collides(self.pose.position, nxt.position):
            self.rollout.blocked = nxt
            return self.end("collision")
        self.pose = nxt
        self.rollout.poses.append(nxt)
        if stop > STOP_THRESHOLD:
            return self.end("stop")
        if self.rollout.steps >= self.max_steps:
            return self.end("step_cap")
        return False

    def shot(self) -> Shot | None:
        """The current view's exposure through the flight's camera (motion since the last step)."""
        if self.camera_draw is None:
            return None
        poses = self.rollout.poses
        return Shot(self.camera_draw, derive_seed(self.seed, "sensor-noise", len(poses)),
                    poses[-2] if len(poses) > 1 else None, 1.0 / self.episode.fps)

    def end(self, reason: str) -> bool:
        self.rollout.end, self.done = reason, True
        return True


def fly(policy: EvalPolicy, episode: EpisodeInfo, question: str, world, initial_rgb: np.ndarray,
        seed: int, max_steps: int) -> Rollout:
    """Fly one episode closed-loop (see the module docstring); ``seed`` is this (seed, episode)'s."""
    policy.reset(episode, question, seed)
    flight = Flight(episode, question, world, initial_rgb, seed, max_steps)
    while not flight.done:
        flight.rollout.chunk_starts.append(flight.rollout.steps)
        chunk = policy.act(flight.observation(policy.needs_image))
        flight.rollout.chunks += 1
        stops = np.asarray(chunk.get("stop", []), dtype=np.float64).reshape(-1)
        if "poses" in chunk:
            targets = list(chunk["poses"])
            steps = [None] * len(targets)
        else:
            steps = list(np.asarray(chunk["commands"], dtype=np.float64).reshape(-1, 5))
            targets = [None] * len(steps)
        if not steps:
            flight.end("stop")        # an empty chunk: nothing more to do
            break
        for k, (u, target) in enumerate(zip(steps, targets)):
            if flight.step(u, stops[k] if k < len(stops) else 0.0, pose=target):
                break
    return flight.rollout
