"""An observed frame as the agents' state: positions from the frame, headings and turning
rates from the tracks' recent motion where they are known, the rest drawn from the model.

`ObservedMotion` keeps the last ``window`` seconds of observed frames by identity; an
animal's heading theta is the direction of its displacement over that window and its
turning rate (the model's angular noise L, dtheta/dt of a free swimmer) the change of that
heading between the two halves of the window over their time apart. `state_from_observed`
makes the (5, N) state the `Simulation` starts from.
"""

from __future__ import annotations

import math
from collections import deque
from typing import NamedTuple

import numpy as np
from scipy.spatial import cKDTree

from jelly_sim_node.params import Config
from jelly_sim_node.physics import model
from jelly_sim_node.physics.grid import Grid

#: Turning rates beyond this many standard deviations of L's stationary law are clipped:
#: a tracker's jitter over a short window reads as fast turning.
MAX_TURNING_SD = 4.0


def wrap_angle(a: np.ndarray) -> np.ndarray:
    """Angles to (-pi, pi]."""
    return np.pi - np.mod(np.pi - a, 2.0 * np.pi)


class Motion(NamedTuple):
    """Per identity of a frame: heading theta [rad] and turning rate [rad/s], NaN where the
    recent frames do not say."""

    theta: np.ndarray
    turning_rate: np.ndarray


class ObservedMotion:
    """The last ``window`` seconds [s] of observed frames, by identity."""

    def __init__(self, window: float = 1.0) -> None:
        if not (math.isfinite(window) and window > 0):
            raise ValueError(f"window must be a positive number of seconds, got {window!r}")
        self.window = float(window)
        self._frames: deque[tuple[float, dict[int, tuple[float, float]]]] = deque()

    def __len__(self) -> int:
        return len(self._frames)

    def clear(self) -> None:
        self._frames.clear()

    def add(self, t: float, ids: np.ndarray, positions: np.ndarray) -> None:
        """A frame stamped ``t`` [s]: ``positions`` (n, 2) of ``ids`` (NaN = not seen). A
        frame older than the newest starts the history again (a replay looped)."""
        if self._frames and t < self._frames[-1][0]:
            self._frames.clear()
        ok = np.isfinite(positions).all(axis=1)
        self._frames.append((float(t), {int(i): (float(p[0]), float(p[1]))
                                        for i, p in zip(ids[ok], positions[ok])}))
        while self._frames and self._frames[0][0] < t - self.window:
            self._frames.popleft()

    def motion(self, ids: np.ndarray) -> Motion:
        """Heading and turning rate of each of ``ids`` at the newest frame."""
        n = len(ids)
        theta, rate = np.full(n, np.nan), np.full(n, np.nan)
        if len(self._frames) < 2:
            return Motion(theta, rate)
        (t_old, old), (t_new, new) = self._frames[0], self._frames[-1]
        t_mid, mid = self._frames[len(self._frames) // 2]
        for k, i in enumerate(np.asarray(ids).tolist()):
            if i not in new or i not in old:
                continue
            theta[k] = _direction(old[i], new[i])
            if i in mid and t_old < t_mid < t_new:
                first, second = _direction(old[i], mid[i]), _direction(mid[i], new[i])
                turned = wrap_angle(np.array(second - first))
                rate[k] = float(turned) / (0.5 * (t_new - t_old))
        return Motion(theta, rate)


def _direction(a: tuple[float, float], b: tuple[float, float]) -> float:
    dx, dy = b[0] - a[0], b[1] - a[1]
    return math.atan2(dy, dx) if (dx or dy) else math.nan


def state_from_observed(positions: np.ndarray, theta: np.ndarray, turning_rate: np.ndarray,
                        grid: Grid, cfg: Config, rng: np.random.Generator,
                        bell_phase: np.ndarray | None = None) -> tuple[np.ndarray, str]:
    """The (5, N) agent state of an observed frame, and a one-line note of what was known.

    Agents without a finite position are skipped; those in walls or outside the tank go to
    the nearest fluid cell centre. Unknown headings and bell phases are drawn uniformly,
    unknown turning rates from L's stationary law N(0, D_theta / lambda_theta)."""
    positions = np.asarray(positions, dtype=np.float64)
    ok = np.isfinite(positions).all(axis=1)
    if not ok.any():
        raise ValueError("the observed frame has no agent with a finite position")
    p = positions[ok].copy()
    bad = grid.in_solid(p[:, 0], p[:, 1])
    if bad.any():
        jj, ii = np.nonzero(grid.fluid)
        centres = np.column_stack([grid.x_centres[ii], grid.y_centres[jj]])
        _, nearest = cKDTree(centres).query(p[bad])
        p[bad] = centres[nearest]
    n = p.shape[0]
    th = np.asarray(theta, dtype=np.float64)[ok]
    rate = np.asarray(turning_rate, dtype=np.float64)[ok]
    bell = (np.full(n, np.nan) if bell_phase is None
            else np.asarray(bell_phase, dtype=np.float64)[ok])
    sd = math.sqrt(cfg.noise.d_theta / cfg.noise.lambda_theta)
    known_theta, known_rate = np.isfinite(th), np.isfinite(rate)
    state = np.empty((model.N_VARS, n))
    state[model.X], state[model.Y] = p[:, 0], p[:, 1]
    state[model.THETA] = np.where(known_theta, th, rng.uniform(-np.pi, np.pi, n))
    state[model.NOISE] = np.where(known_rate, np.clip(rate, -MAX_TURNING_SD * sd,
                                                      MAX_TURNING_SD * sd),
                                  rng.normal(0.0, sd, n))
    state[model.BELL] = np.where(np.isfinite(bell), bell, rng.uniform(0.0, 2.0 * np.pi, n))
    note = (f"{n} agents ({int((~ok).sum())} lost tracks skipped, {int(bad.sum())} moved out "
            f"of walls; headings from motion {int(known_theta.sum())}, turning rates "
            f"{int(known_rate.sum())}, the rest drawn)")
    return state, note
