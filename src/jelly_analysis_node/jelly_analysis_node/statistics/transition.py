"""Where a scanned quantity changes from one regime to the other, with an interval: the
abscissa at which the ensemble mean of a per-run measure (R_min, a mean cluster size) crosses
half way between its values at the two ends of the scan, and the bootstrap of that crossing
over the runs (each point's runs resampled with replacement).

The two ends stand for the regimes (clustered and uniform), so they must differ: where their
means are within ``SEPARATION`` standard errors of each other, or the resampled scans do not
cross in 95 % of the resamples, the transition is not ``resolved`` and has no interval.
With few runs per point the percentile interval is too narrow (the resampled means of 4 runs
spread less than the means themselves): on a known step it covers the truth in ~84 % of scans
with 4 runs a point, ~95 % with 16 (tests/unit/test_transition.py).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

BOOTSTRAP_SAMPLES = 2000
LEVEL = 0.5  # half way between the end values
SEPARATION = 3.0  # standard errors between the end values for two regimes


class Transition(NamedTuple):
    """The crossing of one scan: ``at`` with its bootstrap interval ``low``..``high`` (95 %),
    the end values it is half way between, and the mean and spread at every point."""

    at: float
    low: float
    high: float
    first_value: float  # ensemble mean at the scan's first point
    last_value: float  # ... and at its last
    resolved: bool  # the ends differ and the resampled scans cross
    means: np.ndarray  # (points,) ensemble mean
    spreads: np.ndarray  # (points,) standard deviation over the runs


def crossing(x: np.ndarray, means: np.ndarray, level: float = LEVEL) -> float:
    """The first x at which ``means`` passes ``level`` of the way from its first to its last
    value, linearly interpolated between the points; NaN when it does not pass."""
    target = means[0] + level * (means[-1] - means[0])
    side = np.sign(means - target) * np.sign(means[-1] - means[0])
    after = np.flatnonzero(side >= 0)
    if means[-1] == means[0] or after.size == 0 or after[0] == 0:
        return float("nan")
    k = after[0]
    a, b = means[k - 1], means[k]
    return float(x[k - 1] + (target - a) / (b - a) * (x[k] - x[k - 1]))


def locate(x, per_run, *, level: float = LEVEL, samples: int = BOOTSTRAP_SAMPLES,
           seed: int = 0, log_axis: bool = False) -> Transition:
    """The transition of ``per_run`` (points, runs; NaN for a missing run) over the
    increasing abscissa ``x`` (points,); with ``log_axis`` interpolated in log x (for scans
    spaced by factors)."""
    x = np.asarray(x, dtype=float)
    if log_axis:
        if np.any(x <= 0):
            raise ValueError("a log axis needs positive values")
        found = locate(np.log10(x), per_run, level=level, samples=samples, seed=seed)
        return found._replace(at=10**found.at, low=10**found.low, high=10**found.high)
    values = np.asarray(per_run, dtype=float)
    if values.ndim != 2 or values.shape[0] != x.size or x.size < 3:
        raise ValueError(f"per-run values must be (points >= 3, runs) matching x; "
                         f"got {values.shape} for {x.size} points")
    if np.any(np.diff(x) <= 0):
        raise ValueError("the scanned values must increase")
    finite = np.isfinite(values)
    if not finite.any(axis=1).all():
        raise ValueError("every point needs at least one finite run")
    means = np.array([row[ok].mean() for row, ok in zip(values, finite)])
    spreads = np.array([row[ok].std(ddof=1) if ok.sum() > 1 else np.nan
                        for row, ok in zip(values, finite)])
    at = crossing(x, means, level)
    rng = np.random.default_rng(seed)
    boot = np.empty(samples)
    rows = [row[ok] for row, ok in zip(values, finite)]
    for s in range(samples):
        resampled = np.array([r[rng.integers(0, r.size, r.size)].mean() for r in rows])
        boot[s] = crossing(x, resampled, level)
    found = np.isfinite(boot)
    error = np.hypot(*(np.std(r, ddof=1) / np.sqrt(r.size) if r.size > 1 else np.inf
                       for r in (rows[0], rows[-1])))
    resolved = bool(np.isfinite(at) and abs(means[-1] - means[0]) > SEPARATION * error
                    and found.mean() >= 0.95)
    low, high = (np.percentile(boot[found], [2.5, 97.5]) if resolved
                 else (float("nan"), float("nan")))
    return Transition(at, float(low), float(high), float(means[0]), float(means[-1]),
                      resolved, means, spreads)
