"""Scores of a forecast against what the tank did: CRPS of the ensembles, the absolute error
of persistence, and skill against either reference.

CRPS. The continuous ranked probability score of a forecast distribution F for the outcome
y, CRPS(F, y) = E|X - y| - E|X - X'| / 2 (X, X' independent draws from F; Gneiting &
Raftery 2007, eq. 21), in the unit of the metric; lower is better, 0 a sure hit. An
ensemble x_1..x_M is scored by the *fair* estimator (Ferro 2014, Meteorol. Appl. 21:4; the
"fair" estimator of the scoringrules package):

    CRPS = 1/M sum_i |x_i - y| - 1/(2 M (M - 1)) sum_i sum_j |x_i - x_j|,

the unbiased estimate of the CRPS of the distribution the members are drawn from: an
ensemble is not penalised for having few members, so ensembles of different sizes and the
point forecast compare fairly. A single member (M = 1) is a point forecast, whose CRPS is
its absolute error |x - y| (what persistence gets). The pair sum is computed from the sorted
members, sum_i sum_j |x_i - x_j| = 2 sum_i (2 i - M - 1) x_(i) (i = 1..M).
(scoringrules itself is not used: with numba installed its import compiles its kernels,
seconds in every process.)

Density. The density maps are turned into the share of the agents in each fluid cell (so a
frame that lost tracks is not read as a thinning swarm), and the score is half the sum over
the fluid cells of the CRPS of each cell's share: for a point forecast, half the sum of
|p_c - q_c|, the total-variation distance between the two distributions of the agents over
the tank (0: the same, 1: disjoint); for an ensemble its fair-CRPS generalisation.

Skill. 1 - score / reference score: 1 a perfect forecast, 0 no better than the reference,
negative worse; NaN where the reference scored 0 (nothing to improve on) or either score is
undefined. One forecast's skill is a ratio of two noisy numbers, which a reference that
happens to hit sends far below 0; over many forecasts the skill score is that of the mean
scores, 1 - <CRPS> / <CRPS_ref> (`aggregate_skill`; Hersbach 2000, Weather Forecast. 15:5).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from jelly_sim_node.twin.forecast import METRICS, Forecast, ForecastMetrics

#: The scored quantities: the scalar metrics and the density map.
SCORED = (*METRICS, "density")


def crps_ensemble(observed: float | np.ndarray, members: np.ndarray) -> float | np.ndarray:
    """The fair CRPS of an ensemble (see the module doc): ``members`` (M, ...) against
    ``observed`` (...); M = 1 gives the absolute error. NaN where an input is NaN."""
    x = np.asarray(members, dtype=np.float64)
    if x.ndim == 0 or x.shape[0] == 0:
        raise ValueError(f"an ensemble needs at least one member, got shape {x.shape}")
    y = np.asarray(observed, dtype=np.float64)
    m = x.shape[0]
    error = np.abs(x - y).mean(axis=0)
    if m == 1:
        return _scalar(error)
    rank = (2.0 * np.arange(1, m + 1) - m - 1).reshape((m,) + (1,) * (x.ndim - 1))
    pairs = 2.0 * (rank * np.sort(x, axis=0)).sum(axis=0)  # sum_i sum_j |x_i - x_j|
    return _scalar(error - pairs / (2.0 * m * (m - 1)))


def absolute_error(observed: float, forecast: float) -> float:
    """|forecast - observed|: the CRPS of a point forecast."""
    return abs(float(forecast) - float(observed))


def skill(score: float, reference: float) -> float:
    """1 - score / reference; NaN when the reference is 0 or either is not finite."""
    if not (math.isfinite(score) and math.isfinite(reference)) or reference == 0:
        return math.nan
    return 1.0 - score / reference


def density_shares(density: np.ndarray) -> np.ndarray:
    """(..., ny, nx) density maps (NaN in wall cells) as the share of the agents in each
    fluid cell, (..., n_fluid), each summing to 1 (NaN for a map without agents)."""
    density = np.asarray(density, dtype=np.float64)
    fluid = np.isfinite(density.reshape(-1, *density.shape[-2:])[0])
    cells = density[..., fluid]
    total = cells.sum(axis=-1, keepdims=True)
    with np.errstate(invalid="ignore", divide="ignore"):
        return cells / total


def density_score(observed: np.ndarray, members: np.ndarray) -> float:
    """Half the sum over fluid cells of the fair CRPS of each cell's share of the agents:
    ``members`` (M, ny, nx) against ``observed`` (ny, nx); for one member the
    total-variation distance of the two maps."""
    return 0.5 * float(np.sum(crps_ensemble(density_shares(observed),
                                            density_shares(members))))


def score_forecast(forecast: Forecast, observed: ForecastMetrics) -> dict[str, float]:
    """The scores of ``forecast`` against ``observed`` (`Forecast.metrics_of` the frame at
    t0 + horizon): for each of `SCORED`, ``<m>_crps`` (the calibrated ensemble),
    ``<m>_crps_persistence``, ``<m>_crps_uncalibrated``, ``<m>_skill_persistence`` and
    ``<m>_skill_uncalibrated`` (the calibrated ensemble's skill against each)."""
    out: dict[str, float] = {}
    for name in SCORED:
        if name == "density":
            score = density_score(observed.density, forecast.calibrated.density)
            persistence = density_score(observed.density, forecast.persistence.density[None])
            uncalibrated = density_score(observed.density, forecast.uncalibrated.density)
        else:
            y = observed.values[name]
            score = crps_ensemble(y, forecast.calibrated.values[name])
            persistence = absolute_error(y, forecast.persistence.values[name])
            uncalibrated = crps_ensemble(y, forecast.uncalibrated.values[name])
        out |= {f"{name}_crps": score, f"{name}_crps_persistence": persistence,
                f"{name}_crps_uncalibrated": uncalibrated,
                f"{name}_skill_persistence": skill(score, persistence),
                f"{name}_skill_uncalibrated": skill(score, uncalibrated)}
    return out


def aggregate_skill(scored: Sequence[dict[str, float]]) -> dict[str, float]:
    """Over forecasts scored by `score_forecast`: the mean of each score (``<m>_crps``,
    ``<m>_crps_persistence``, ``<m>_crps_uncalibrated``, over the forecasts where all three
    are defined) and the skill of the mean scores (``<m>_skill_persistence``,
    ``<m>_skill_uncalibrated``)."""
    out: dict[str, float] = {}
    for name in SCORED:
        keys = [f"{name}_crps{ref}" for ref in ("", "_persistence", "_uncalibrated")]
        table = np.array([[s[k] for k in keys] for s in scored], dtype=np.float64)
        table = table.reshape(-1, 3)[np.isfinite(table.reshape(-1, 3)).all(axis=1)]
        means = table.mean(axis=0) if table.size else np.full(3, np.nan)
        out |= {k: float(v) for k, v in zip(keys, means)}
        out[f"{name}_skill_persistence"] = skill(means[0], means[1])
        out[f"{name}_skill_uncalibrated"] = skill(means[0], means[2])
    return out


def _scalar(a: np.ndarray) -> float | np.ndarray:
    return float(a) if a.ndim == 0 else a
