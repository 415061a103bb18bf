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
        # (stamp, ids sorted, their positions): the seen animals of each frame
        self._frames: deque[tuple[float, np.ndarray, np.ndarray]] = deque()

    def __len__(self) -> int:
        return len(self._frames)

    def clear(self) -> None:
        self._frames.clear()

    def add(self, t: float, ids: np.ndarray, positions: np.ndarray) -> None:
        """A frame stamped ``t`` [s]: ``positions`` (n, 2) of ``ids`` (NaN = not seen). A
        frame older than the newest starts the history again (a replay looped)."""
        if self._frames and t < self._frames[-1][0]:
            self._frames.clear()
        ids, positions = np.asarray(ids, dtype=np.int64), np.asarray(positions, np.float64)
        ok = np.isfinite(positions).all(axis=1)
        order = np.argsort(ids[ok], kind="stable")
        self._frames.append((float(t), ids[ok][order], positions[ok][order]))
        while self._frames and self._frames[0][0] < t - self.window:
            self._frames.popleft()

    def motion(self, ids: np.ndarray) -> Motion:
        """Heading and turning rate of each of ``ids`` at the newest frame."""
        ids = np.asarray(ids, dtype=np.int64)
        theta, rate = np.full(ids.size, np.nan), np.full(ids.size, np.nan)
        if len(self._frames) < 2:
            return Motion(theta, rate)
        (t_old, *old), (t_mid, *mid), (t_new, *new) = (
            self._frames[0], self._frames[len(self._frames) // 2], self._frames[-1])
        at_old, at_mid, at_new = _at(old, ids), _at(mid, ids), _at(new, ids)
        theta = _direction(at_old, at_new)
        if t_old < t_mid < t_new:
            turned = wrap_angle(_direction(at_mid, at_new) - _direction(at_old, at_mid))
            rate = turned / (0.5 * (t_new - t_old))
        return Motion(theta, rate)


def _at(frame: list[np.ndarray], ids: np.ndarray) -> np.ndarray:
    """(n, 2) positions of ``ids`` in a frame (sorted ids, positions), NaN where unseen."""
    seen, positions = frame
    out = np.full((ids.size, 2), np.nan)
    if seen.size:
        k = np.minimum(np.searchsorted(seen, ids), seen.size - 1)
        hit = seen[k] == ids
        out[hit] = positions[k[hit]]
    return out


def _direction(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Direction [rad] from a to b per row; NaN where either is unknown or they coincide."""
    d = b - a
    with np.errstate(invalid="ignore"):
        return np.where((d != 0).any(axis=1), np.arctan2(d[:, 1], d[:, 0]), np.nan)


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
