"""Wind: Dryden turbulence (MIL-F-8785C, low altitude) pushing the UAV off the pose it commands.

``uav.wind`` (``WindSpec``) gives the range of the wind speed at 20 ft, ``W20``; each flight
draws its speed and direction (``Gusts``, seeded by the flight). The gust velocity in the
wind's axes (u along the mean wind, v across it, w vertical) is white noise shaped by the
Dryden filters, with length scales and intensities from the height h (feet, 10 < h < 1000):

    L_w = h,  L_u = L_v = h / (0.177 + 0.000823 h)^1.2
    sigma_w = 0.1 W20,  sigma_u = sigma_v = sigma_w / (0.177 + 0.000823 h)^0.4
    H_u(s) ~ 1 / (1 + (L_u/V) s),   H_v,w(s) ~ (1 + sqrt(3) (L/V) s) / (1 + (L/V) s)^2

V is the speed of the air past the UAV: the mean wind (Taylor's frozen turbulence carried past
a UAV that flies slowly), at least 1 m/s. Each filter is discretised exactly at the control rate
(the transition matrix and Van Loan's process-noise integral) and scaled so that its stationary
standard deviation is the table's sigma, so the spectrum and the variance are both Dryden's.

How a gust moves the UAV: its velocity loop (time constant ``response_s``) rejects the gust
over that time, so the ground velocity's error is the gust minus its low-passed self, and the
displacement it adds over a step is ``response_s`` times the change of the low-passed gust
(exact for a first-order loop). ``Gusts.push`` adds it to the pose a command flies to: the
executed pose. The same model flies stage 4's expert (whose next command corrects toward the
plan, so the recorded states are the poses flown and the labels the corrections) and the
evaluation's policy (``train.eval.rollout.Flight``).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import scipy.linalg

from .geometry import Pose

FT = 0.3048
MIN_HEIGHT_FT = 10.0         # the low-altitude model's floor
MAX_HEIGHT_FT = 1000.0
MIN_AIRSPEED = 1.0           # m/s
HEIGHT_STEP_M = 0.25         # filters are cached per this much height


@dataclass(frozen=True)
class WindSpec:
    """``uav.wind``: the wind speed at 20 ft (6.1 m) drawn per flight, ``[0, 0]`` for still air;
    its direction is drawn uniformly."""
    speed_mps: tuple[float, float] = (0.0, 0.0)   # W20, the mean wind at 20 ft (m/s); sets the gusts' intensity
    response_s: float = 0.5                       # the UAV's velocity-loop time constant: how long a gust pushes it

    def __post_init__(self):
        lo, hi = self.speed_mps
        if not 0.0 <= lo <= hi <= 40.0:
            raise ValueError(f"speed_mps: must be within 0..40 m/s with min <= max, got {list(self.speed_mps)}")
        if not 0.01 <= self.response_s <= 10.0:
            raise ValueError(f"response_s: must be within 0.01..10 s, got {self.response_s}")

    @property
    def enabled(self) -> bool:
        return self.speed_mps[1] > 0


def dryden_scales(height_m: float, w20: float) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
    """((L_u, L_v, L_w) in m, (sigma_u, sigma_v, sigma_w) in m/s) at ``height_m`` for ``w20``."""
    h = min(max(height_m / FT, MIN_HEIGHT_FT), MAX_HEIGHT_FT)
    k = 0.177 + 0.000823 * h
    lu = h / k ** 1.2
    sw = 0.1 * w20
    su = sw / k ** 0.4
    return (lu * FT, lu * FT, h * FT), (su, su, sw)


def _filter(order: int, a: float, sigma: float, dt: float):
    """(Phi, chol(Qd), C) of a Dryden filter with time constant ``a = L / V`` at step ``dt``,
    scaled to a stationary standard deviation ``sigma``."""
    if order == 1:
        A = np.array([[-1.0 / a]])
        B = np.array([[1.0]])
        C = np.array([1.0])
    else:
        A = np.array([[0.0, 1.0], [-1.0 / a ** 2, -2.0 / a]])
        B = np.array([[0.0], [1.0]])
        C = np.array([1.0, math.sqrt(3.0) * a]) / a ** 2
    n = len(A)
    M = np.zeros((2 * n, 2 * n))
    M[:n, :n], M[:n, n:], M[n:, n:] = -A, B @ B.T, A.T
    F = scipy.linalg.expm(M * dt)
    phi = F[n:, n:].T
    qd = phi @ F[:n, n:]
    qd = 0.5 * (qd + qd.T)
    P = scipy.linalg.solve_discrete_lyapunov(phi, qd)
    C = C * (sigma / math.sqrt(float(C @ P @ C)))
    L = np.linalg.cholesky(qd + 1e-18 * np.eye(n))
    return phi, L, C, P


class Gusts:
    """One flight's turbulence, a control step at a time."""

    def __init__(self, spec: WindSpec, seed: int, fps: float):
        self.spec = spec
        self.rng = np.random.default_rng(seed)
        self.w20 = float(self.rng.uniform(*spec.speed_mps))
        self.direction = float(self.rng.uniform(-math.pi, math.pi))    # where the wind blows toward
        self.dt = 1.0 / fps
        self.airspeed = max(self.w20, MIN_AIRSPEED)
        self._cache: dict = {}
        self._x = None          # filter states (u, v, w)
        self._lowpassed = None  # the gust as the velocity loop has followed it (world frame)

    def record(self) -> dict:
        return {"w20_mps": round(self.w20, 6), "direction_deg": round(math.degrees(self.direction), 6)}

    def _filters(self, height_m: float):
        key = round(height_m / HEIGHT_STEP_M)
        if key not in self._cache:
            lengths, sigmas = dryden_scales(key * HEIGHT_STEP_M, self.w20)
            self._cache[key] = [_filter(1 if i == 0 else 2, lengths[i] / self.airspeed, sigmas[i], self.dt)
                                for i in range(3)]
        return self._cache[key]

    def gust(self, height_m: float) -> np.ndarray:
        """The next gust velocity (world frame, m/s) at ``height_m``."""
        filt = self._filters(height_m)
        if self._x is None:      # the flight begins in stationary turbulence
            self._x = [np.linalg.cholesky(P + 1e-18 * np.eye(len(P))) @ self.rng.standard_normal(len(P))
                       for _, _, _, P in filt]
        else:
            self._x = [phi @ x + L @ self.rng.standard_normal(len(x)) for (phi, L, _, _), x in zip(filt, self._x)]
        u, v, w = (float(C @ x) for (_, _, C, _), x in zip(filt, self._x))
        c, s = math.cos(self.direction), math.sin(self.direction)
        return np.array([c * u - s * v, s * u + c * v, w])

    def push(self, pose: Pose) -> Pose:
        """The pose a command flying to ``pose`` ends at: displaced by what this step's gust
        leaves after the velocity loop's rejection (the module docstring)."""
        g = self.gust(max(pose.z, 0.0))
        tau = self.spec.response_s
        if self._lowpassed is None:
            self._lowpassed = g
            return pose
        before = self._lowpassed
        self._lowpassed = before + (1.0 - math.exp(-self.dt / tau)) * (g - before)
        d = tau * (self._lowpassed - before)
        return Pose(pose.x + d[0], pose.y + d[1], pose.z + d[2], pose.yaw, pose.pitch)


def gusts_for(spec: WindSpec, seed: int, fps: float) -> Gusts | None:
    """A flight's gusts, or None in still air."""
    return Gusts(spec, seed, fps) if spec.enabled else None
