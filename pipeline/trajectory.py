"""Kinematic interpolation from a start pose to an endpoint at 10 Hz, the camera tracking the target.

The path goes around the target rather than through it: position is interpolated in cylindrical
coordinates about the target's vertical axis (distance, bearing, height), each with a
minimum-jerk profile, so the UAV closes in while circling to the endpoint's bearing (a held
altitude, ``TrajectorySpec.altitude``, keeps the height of the higher end until late). The flight
time is the shortest that keeps speed, yaw rate and gimbal rate within the UAV limits. Yaw and
gimbal pitch look at the target centre; a start's yaw offset decays to zero over the first part
of the flight (the camera re-centres the target). With a look-ahead (``TrajectorySpec.look_ahead_deg``)
the camera turns from the target toward the way the UAV is going through the middle of the flight,
the target kept in view, and is back on it before the arrival.

A perturbation is a sudden jolt of position and attitude at one instant mid-flight (a gust), after
which the rest of the flight is re-planned from the disturbed pose: the recovery. The command
recorded at the jolt is the one the UAV *commanded*, not the disturbance, so a policy learns to
recover, not to jolt.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING

import numpy as np

from .geometry import Pose, command_between, encode_action, wrap_angle
from .variants import VARIANTS, Variant

if TYPE_CHECKING:
    from .spec import PerturbationSpec, UAVSpec

# sigma_stop labelling: 0 while flying, a linear ramp over the last STOP_RAMP_FRAMES of the
# approach and the turn onto the endpoint's aim, reaching 1 on arrival, then HOVER_FRAMES at the
# endpoint with zero command and stop 1.
STOP_RAMP_FRAMES = 10
HOVER_FRAMES = 3
YAW_RECENTER_SHARE = 0.4   # the start's yaw offset is gone after this share of the flight
MIN_JERK_PEAK = 1.875      # the peak rate of a min-jerk profile, as a multiple of its mean
HELD_POWER = 3             # a held altitude climbs over the first and descends over the last part as (1 - s)^3, s^3
LOOK_BACK_SHARE = 0.3      # a look-ahead is gone over this last share of the approach (the camera back on the target)


def min_jerk(tau: np.ndarray) -> np.ndarray:
    return tau ** 3 * (10 - 15 * tau + 6 * tau ** 2)


@dataclass
class Flight:
    poses: list[Pose]
    commands: np.ndarray       # (N, 5) body-frame commands, u_t takes pose t to pose t+1 (as commanded)
    actions: np.ndarray        # (N, 7) model actions with sigma_stop
    perturbed_at: int = -1     # frame index right after the jolt, -1 if none
    variant: "Variant" = None

    @property
    def positions(self) -> np.ndarray:
        return np.array([p.position for p in self.poses])

    def path_length(self) -> float:
        return float(np.linalg.norm(np.diff(self.positions, axis=0), axis=1).sum())


def _geometric_path(p0: np.ndarray, p1: np.ndarray, centre: np.ndarray, s: np.ndarray, variant: Variant):
    """Positions along the path at shares ``s`` in [0, 1] (already time-warped)."""
    if variant.lift_m > 0:
        top = max(p0[2], p1[2]) + variant.lift_m
        c1 = np.array([p0[0], p0[1], top])
        c2 = np.array([p1[0], p1[1], top])
        t = s[:, None]
        return ((1 - t) ** 3) * p0 + 3 * ((1 - t) ** 2) * t * c1 + 3 * (1 - t) * t ** 2 * c2 + t ** 3 * p1
    d0, d1 = p0[:2] - centre[:2], p1[:2] - centre[:2]
    r0, r1 = np.hypot(*d0), np.hypot(*d1)
    a0, a1 = math.atan2(d0[1], d0[0]), math.atan2(d1[1], d1[0])
    da = wrap_angle(a1 - a0)
    if variant.long_way:
        da = da - math.copysign(2 * math.pi, da) if da else 2 * math.pi
    r = r0 + (r1 - r0) * s
    a = a0 + da * s
    if variant.held:
        top = max(p0[2], p1[2])
        z = top - (top - p0[2]) * (1 - s) ** HELD_POWER - (top - p1[2]) * s ** HELD_POWER
    else:
        z = p0[2] + (p1[2] - p0[2]) * s
    z = z + variant.arc_m * np.sin(math.pi * s)
    return np.stack([centre[0] + r * np.cos(a), centre[1] + r * np.sin(a), z], axis=1)


def _look(pos: np.ndarray, centre: np.ndarray, uav: UAVSpec) -> tuple[float, float]:
    d = centre - pos
    yaw = math.atan2(d[1], d[0])
    pitch = math.atan2(d[2], math.hypot(d[0], d[1]))
    lo, hi = (math.radians(v) for v in uav.gimbal_range_deg)
    return yaw, min(max(pitch, lo), hi)


def _attitudes(pts: np.ndarray, tau: np.ndarray, start: Pose, centre: np.ndarray, uav: UAVSpec,
               yaw_offset: float, look_ahead_deg: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """Yaw and gimbal pitch along positions ``pts`` at times ``tau``: the camera tracks the target's
    centre, converging from the start's attitude over the first ``YAW_RECENTER_SHARE`` of the
    flight. A look-ahead turns the yaw from the target toward the way the UAV is going by
    ``look_ahead_deg`` times the sine of the angle between them (none flying straight at the
    target or away from it, all of it flying across), coming in as the start's offset leaves and
    gone over the last ``LOOK_BACK_SHARE``, so the target is never more than that far off the axis
    and the arrival looks at it as without it."""
    look = [_look(p, centre, uav) for p in pts]
    bearings = np.array([y for y, _ in look])
    yaws = np.unwrap(bearings)
    pitches = np.array([p for _, p in look])
    leave = 1 - min_jerk(np.clip(tau / YAW_RECENTER_SHARE, 0, 1))
    if look_ahead_deg:
        way = np.gradient(pts[:, :2], axis=0)
        across = np.sin(np.arctan2(way[:, 1], way[:, 0]) - bearings) * (np.hypot(way[:, 0], way[:, 1]) > 1e-9)
        back = min_jerk(np.clip((tau - (1 - LOOK_BACK_SHARE)) / LOOK_BACK_SHARE, 0, 1))
        yaws = yaws + math.radians(look_ahead_deg) * across * (1 - leave) * (1 - back)
    lo, hi = (math.radians(v) for v in uav.gimbal_range_deg)
    return yaws + yaw_offset * leave, np.clip(pitches + (start.pitch - pitches[0]) * leave, lo, hi)


def _turn(at: Pose, end: Pose, uav: UAVSpec, fps: float) -> list[Pose]:
    """Turning in place from ``at`` onto the endpoint's own aim (at its evidence part, not the
    target's centre), min-jerk within the yaw and gimbal rates: the poses after ``at``, the last
    one ``end``. In place, so the body-frame commands of the turn are pure rotations."""
    dyaw, dpitch = wrap_angle(end.yaw - at.yaw), end.pitch - at.pitch
    need = max(math.degrees(abs(dyaw)) / uav.max_yaw_rate_dps, math.degrees(abs(dpitch)) / uav.max_gimbal_rate_dps)
    if need * fps < 1e-6:
        return [end]
    n = max(1, int(math.ceil(need * fps * MIN_JERK_PEAK)))
    while True:         # the peak step of a sampled min-jerk can exceed the continuous bound's share
        s = min_jerk(np.linspace(0.0, 1.0, n + 1))
        if np.abs(np.diff(s)).max() * need * fps <= 1.0 + 1e-9:
            break
        n += 1
    poses = [Pose(end.x, end.y, end.z, wrap_angle(at.yaw + dyaw * float(v)), at.pitch + dpitch * float(v))
             for v in s[1:-1]]
    return poses + [end]


def _plan(start: Pose, end: Pose, centre: np.ndarray, uav: UAVSpec, fps: float,
          variant: Variant, yaw_offset: float) -> list[Pose]:
    """Sample a flight from ``start`` (whose yaw is off the line of sight by ``yaw_offset``) to the
    pose ``end``: the approach to its position with the camera on the target's centre, then the
    turn onto its aim."""
    p0, p1 = start.position, end.position
    # Duration from the limits: the peak rate of each channel over the min-jerk timing.
    fine = np.linspace(0.0, 1.0, 401)
    pts = _geometric_path(p0, p1, centre, min_jerk(fine), variant)
    yaws, pitches = _attitudes(pts, fine, start, centre, uav, yaw_offset, variant.look_ahead_deg)
    dtau = fine[1] - fine[0]
    speed = np.linalg.norm(np.diff(pts, axis=0), axis=1).max() / dtau
    yaw_rate = np.abs(np.diff(yaws)).max() / dtau
    pitch_rate = np.abs(np.diff(pitches)).max() / dtau
    duration = max(uav.min_duration_s, speed / uav.max_speed_mps,
                   math.degrees(yaw_rate) / uav.max_yaw_rate_dps,
                   math.degrees(pitch_rate) / uav.max_gimbal_rate_dps)
    n = int(math.ceil(duration * fps)) + 1
    tau = np.linspace(0.0, 1.0, n)
    pts = _geometric_path(p0, p1, centre, min_jerk(tau), variant)
    yaws, pitches = _attitudes(pts, tau, start, centre, uav, yaw_offset, variant.look_ahead_deg)
    poses = [start] + [Pose(float(p[0]), float(p[1]), float(p[2]), wrap_angle(float(y)), float(th))
                       for p, y, th in zip(pts[1:], yaws[1:], pitches[1:])]
    arrived = Pose(end.x, end.y, end.z, poses[-1].yaw, poses[-1].pitch)
    return poses[:-1] + [arrived] + _turn(arrived, end, uav, fps)


def label_stop(poses: list[Pose], perturbed_at: int = -1, commanded: dict | None = None) -> tuple[np.ndarray, np.ndarray]:
    poses = poses + [poses[-1]] * HOVER_FRAMES
    n = len(poses)
    arrive = n - 1 - HOVER_FRAMES
    cmds, acts = [], []
    for k in range(n):
        if commanded and k in commanded:
            u = commanded[k]
        else:
            u = command_between(poses[k], poses[k + 1]) if k + 1 < n else np.zeros(5)
        stop = 1.0 if k >= arrive else max(0.0, 1.0 - (arrive - k) / STOP_RAMP_FRAMES)
        cmds.append(u)
        acts.append(encode_action(u, stop))
    return np.array(cmds), np.array(acts)


def plan_flight(start: Pose, end: Pose, centre, uav: UAVSpec, fps: float = 10.0,
                variant: Variant = VARIANTS[0], yaw_offset: float = 0.0) -> Flight:
    centre = np.asarray(centre, dtype=np.float64)
    poses = _plan(start, end, centre, uav, fps, variant, yaw_offset)
    cmds, acts = label_stop(poses)
    return Flight(poses + [end] * HOVER_FRAMES, cmds, acts, variant=variant)


def perturb_flight(flight: Flight, end: Pose, centre, uav: UAVSpec, spec: PerturbationSpec,
                   rng: np.random.Generator, fps: float = 10.0) -> Flight:
    """Jolt the flight at a random instant and re-plan the recovery from the disturbed pose."""
    flying = len(flight.poses) - HOVER_FRAMES
    k = int(round(rng.uniform(*spec.at) * (flying - 1)))
    k = min(max(k, 1), flying - 3)
    before = flight.poses[: k + 1]
    p = before[-1]
    direction = rng.normal(size=3)
    direction[2] *= 0.5
    direction /= np.linalg.norm(direction)
    jolt = direction * rng.uniform(*spec.position_m)
    dyaw = math.radians(rng.uniform(*spec.yaw_deg)) * rng.choice([-1.0, 1.0])
    dpitch = math.radians(rng.uniform(*spec.pitch_deg)) * rng.choice([-1.0, 1.0])
    lo, hi = (math.radians(v) for v in uav.gimbal_range_deg)
    disturbed = Pose(p.x + jolt[0], p.y + jolt[1], max(p.z + jolt[2], uav.radius_m + 0.3),
                     wrap_angle(p.yaw + dyaw), min(max(p.pitch + dpitch, lo), hi))
    look_yaw, _ = _look(disturbed.position, np.asarray(centre, float), uav)
    # the recovery keeps the flight's way round, arcing no higher than what is left of its arc
    left = math.sin(math.pi * k / (flying - 1))
    rest = replace(flight.variant, long_way=False, arc_m=flight.variant.arc_m * left,
                   lift_m=flight.variant.lift_m * left)
    recovery = _plan(disturbed, end, np.asarray(centre, float), uav, fps, rest,
                     yaw_offset=wrap_angle(disturbed.yaw - look_yaw))
    poses = before + recovery
    # at frame k the UAV commanded the step to where the unperturbed flight was going
    commanded = {k: command_between(p, flight.poses[k + 1])}
    cmds, acts = label_stop(poses, k + 1, commanded)
    return Flight(poses + [end] * HOVER_FRAMES, cmds, acts, perturbed_at=k + 1, variant=flight.variant)


def fly_through(flight: Flight, gusts) -> Flight:
    """The flight as flown in wind (``pipeline.wind.Gusts``): each command aims from the pose
    actually reached at the next planned pose, and the gusts push where it ends. The states are
    the poses flown, the commands those corrections (at a perturbation's jolt, the command as
    commanded), the stop scores the plan's."""
    planned = flight.poses
    flown = [planned[0]]
    cmds, acts = [], []
    for k in range(len(planned)):
        if k + 1 < len(planned):
            u = (flight.commands[k] if k + 1 == flight.perturbed_at
                 else command_between(flown[k], planned[k + 1]))
            flown.append(gusts.push(planned[k + 1]))     # where the correction flies to, pushed
        else:
            u = np.zeros(5)
        cmds.append(u)
        acts.append(encode_action(u, float(flight.actions[k][6])))
    return Flight(flown, np.array(cmds), np.array(acts), perturbed_at=flight.perturbed_at, variant=flight.variant)
