"""The cluster-size distribution (CSD) as a discrete log-normal, fitted by maximum likelihood,
and the summaries of its tail.

The model: P(K) = exp(-(ln K - mu)^2 / (2 sigma^2)) / (K Z(mu, sigma)) on the sizes
K = 1..K_max, Z the sum of the numerator over them. K_max is the largest cluster possible, the
number of agents N, so no size the swarm can form is left out of the normalisation. mu and
sigma are in ln units; in log10 units they are divided by ln 10.

Two weightings of one set of clusters:

- per cluster: rho_c(K), the fraction of clusters of size K (the paper's CSD, Fig. 4c);
- per agent: the distribution of the size of the cluster a randomly picked agent is in,
  K rho_c(K) / sum_K K rho_c(K), whose mean is sum K^2 rho_c / sum K rho_c (in one frame
  the mean_cluster_size_per_agent of the metrics; over a window it is the ratio of window
  means, not the window mean of the per-frame ratios).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from scipy.optimize import minimize
from scipy.special import logsumexp

from jelly_analysis_node import timeseries as ts

#: The paper's log-normal of Fig. 4c: "standard deviation 0.45 and mean 0.3", read in ln
#: units of K (the reading the figures draw); the log10 reading is in PAPER_READINGS.
PAPER_LOGNORMAL = (0.3, 0.45)
#: The readings of the paper's numbers compared with fits: name -> (mu, sigma) in ln units.
PAPER_READINGS = {"ln": PAPER_LOGNORMAL,
                  "log10": (0.3 * math.log(10), 0.45 * math.log(10))}
WEIGHTINGS = ("cluster", "agent")
#: Bounds of the fit [ln units]: mu far below 0 means all clusters are solitary agents.
MU_RANGE = (-10.0, 10.0)
SIGMA_RANGE = (0.02, 20.0)


class SizeDistributionError(ValueError):
    """A distribution that cannot be fitted (negative, empty, longer than K_max)."""


@dataclass(frozen=True)
class LognormalFit:
    """Maximum-likelihood discrete log-normal: ``mu``, ``sigma`` [ln units],
    ``log_likelihood`` the mean log-likelihood per unit weight of the data, ``at_bound``
    when a parameter stopped at MU_RANGE or SIGMA_RANGE (the data are no log-normal)."""

    mu: float
    sigma: float
    log_likelihood: float
    at_bound: bool = False

    @property
    def mu_log10(self) -> float:
        return self.mu / math.log(10)

    @property
    def sigma_log10(self) -> float:
        return self.sigma / math.log(10)


def lognormal_pmf(mu: float, sigma: float, k_max: int) -> np.ndarray:
    """(k_max,) P(K) of the discrete log-normal on K = 1..k_max, summing to 1."""
    log_k = np.log(np.arange(1, int(k_max) + 1, dtype=np.float64))
    z = -(log_k - mu) ** 2 / (2 * sigma ** 2) - log_k
    return np.exp(z - logsumexp(z))


def agent_weighted(rho: np.ndarray) -> np.ndarray:
    """Per-cluster rho_c(K) on K = 1.. -> the per-agent distribution K rho_c / sum K rho_c."""
    rho = np.asarray(rho, dtype=np.float64)
    agents = rho * np.arange(1, rho.size + 1)
    total = agents.sum()
    return agents / total if total > 0 else np.full(rho.size, np.nan)


def weighted(rho: np.ndarray, weighting: str) -> np.ndarray:
    """rho_c(K) in the given weighting ('cluster': as it is, 'agent': agent_weighted)."""
    if weighting not in WEIGHTINGS:
        raise SizeDistributionError(f"weighting {weighting!r}: expected one of {WEIGHTINGS}")
    return agent_weighted(rho) if weighting == "agent" else np.asarray(rho, dtype=np.float64)


def _clean(weights: np.ndarray, k_max: int | None) -> tuple[np.ndarray, int]:
    w = np.asarray(weights, dtype=np.float64).ravel()
    if not np.isfinite(w).all() or (w < 0).any():
        raise SizeDistributionError("cluster-size weights must be finite and >= 0")
    if w.sum() <= 0:
        raise SizeDistributionError("cluster-size weights are all zero: no clusters")
    k_max = int(k_max if k_max is not None else w.size)
    if np.flatnonzero(w).max() + 1 > k_max:
        raise SizeDistributionError(f"a cluster of size {np.flatnonzero(w).max() + 1} "
                                    f"exceeds K_max = {k_max}")
    return w[:k_max] / w.sum(), k_max


def mean_log_likelihood(weights: np.ndarray, mu: float, sigma: float,
                        k_max: int | None = None) -> float:
    """sum_K w_K ln P(K) / sum_K w_K for weights (counts or fractions) on K = 1..len."""
    w, k_max = _clean(weights, k_max)
    p = lognormal_pmf(mu, sigma, k_max)[:w.size]
    with np.errstate(divide="ignore"):
        return float(np.sum(w[w > 0] * np.log(p[w > 0])))


def fit_lognormal(weights: np.ndarray, k_max: int | None = None) -> LognormalFit:
    """Maximum-likelihood (mu, sigma) of the discrete log-normal on K = 1..k_max.

    ``weights`` (K,) on K = 1..len: the number of clusters (per cluster) or of agents (per
    agent) of each size, or their fractions: the estimate depends on their proportions
    alone (fractions averaged over frames give the estimate of the pooled frames). k_max
    defaults to len(weights); pass N."""
    w, k_max = _clean(weights, k_max)
    log_k = np.log(np.arange(1, k_max + 1, dtype=np.float64))
    data_log_k = log_k[:w.size]

    def cost(params):
        mu, log_sigma = params
        s2 = math.exp(2 * log_sigma)
        d = log_k - mu
        z = -d ** 2 / (2 * s2) - log_k
        log_z = logsumexp(z)
        p = np.exp(z - log_z)
        dd = d[:w.size]
        value = -(w @ z[:w.size]) + log_z
        # d/dmu and d/dln(sigma) of -mean ln P: data moments minus model moments
        grad_mu = -(w @ dd) / s2 + (p @ d) / s2
        grad_ls = -(w @ dd ** 2) / s2 + (p @ d ** 2) / s2
        return value, np.array([grad_mu, grad_ls])

    mean = float(w @ data_log_k)
    spread = math.sqrt(max(float(w @ (data_log_k - mean) ** 2), SIGMA_RANGE[0] ** 2))
    bounds = [MU_RANGE, (math.log(SIGMA_RANGE[0]), math.log(SIGMA_RANGE[1]))]
    start = [min(max(mean, MU_RANGE[0]), MU_RANGE[1]), min(math.log(spread), bounds[1][1])]
    # TNC: L-BFGS-B costs ten times more here for the same optimum
    result = minimize(cost, start, jac=True, method="TNC", bounds=bounds,
                      options={"ftol": 1e-14, "xtol": 1e-10, "gtol": 1e-10, "maxfun": 400})
    mu, log_sigma = (float(v) for v in result.x)
    edge = any(abs(v - b) < 1e-6 for v, pair in zip(result.x, bounds) for b in pair)
    return LognormalFit(mu, math.exp(log_sigma), -float(result.fun), edge)


def sample_sizes(mu: float, sigma: float, k_max: int, n: int,
                 rng: np.random.Generator) -> np.ndarray:
    """n cluster sizes drawn from the discrete log-normal: (k_max,) counts on K = 1..k_max."""
    drawn = rng.choice(np.arange(1, k_max + 1), size=n, p=lognormal_pmf(mu, sigma, k_max))
    return np.bincount(drawn, minlength=k_max + 1)[1:]


def mean_size(rho: np.ndarray) -> float:
    """sum K rho(K) / sum rho(K) over K = 1..len."""
    rho = np.asarray(rho, dtype=np.float64)
    total = rho.sum()
    return float(rho @ np.arange(1, rho.size + 1) / total) if total > 0 else np.nan


def percentile_size(rho: np.ndarray, q: float = 0.95) -> float:
    """Our K95: the smallest K with at least a fraction q of the weight at sizes <= K (the
    rule of ``Clusters.size_p95``, on a distribution)."""
    rho = np.asarray(rho, dtype=np.float64)
    total = rho.sum()
    if not total > 0:
        return np.nan
    cumulative = np.cumsum(rho) / total
    return float(np.searchsorted(cumulative, q * (1 - 1e-12), side="left") + 1)


def tail_mean_size(rho: np.ndarray, q: float = 0.95) -> float:
    """The paper's "average cluster size in the 95 % percentile" (Fig. 9e) read as the mean
    size of the largest clusters that make up the top 1 - q of the weight: sizes are taken
    from the largest down, the size at the boundary only with the part of its weight that
    completes the top 1 - q."""
    rho = np.asarray(rho, dtype=np.float64)
    total = rho.sum()
    if not total > 0:
        return np.nan
    top = (1 - q) * total
    from_largest = np.cumsum(rho[::-1])
    taken = np.minimum(rho[::-1], np.maximum(top - (from_largest - rho[::-1]), 0.0))
    return float(taken @ np.arange(rho.size, 0, -1) / top)


#: The numbers a fitted row reports, in this order (see :func:`summarise`).
SUMMARY = ("mu", "sigma", "mu_log10", "sigma_log10", "mean_size", "k95", "tail_mean_95",
           "log_likelihood", "paper_ln_log_likelihood", "paper_log10_log_likelihood")


def summarise(rho: np.ndarray, weighting: str, k_max: int) -> np.ndarray:
    """The SUMMARY numbers of rho_c(K) (per cluster, K = 1..len) in one weighting: the
    maximum-likelihood fit, the mean size, K95, the tail mean, and the mean log-likelihood
    of the data under the fit and under each of the paper's readings (PAPER_READINGS)."""
    dist = weighted(rho, weighting)
    if not np.isfinite(dist).all() or dist.sum() <= 0:
        return np.full(len(SUMMARY), np.nan)
    fit = fit_lognormal(dist, k_max)
    paper = [mean_log_likelihood(dist, mu, sigma, k_max) for mu, sigma in
             PAPER_READINGS.values()]
    return np.array([fit.mu, fit.sigma, fit.mu_log10, fit.sigma_log10, mean_size(dist),
                     percentile_size(dist), tail_mean_size(dist), fit.log_likelihood, *paper])


def run_window_distributions(runs: list[tuple[np.ndarray, np.ndarray]],
                             window: tuple[float, float]) -> tuple[np.ndarray, np.ndarray]:
    """Each run's rho_c(K) over a time window, as ``csd_run`` is made: runs given as
    ((T, K_max + 1) cluster counts by size, (T,) frame times [s]) -> ((R, K) rho_c on
    K = 1.., zero for a run without clusters in the window, (R,) its frames with clusters)."""
    width = max(counts.shape[1] for counts, _ in runs)
    rho = np.zeros((len(runs), width - 1))
    frames = np.zeros(len(runs))
    for k, (counts, times) in enumerate(runs):
        has = ts.in_window(times, window) & (np.asarray(counts).sum(axis=1) > 0)
        frames[k] = np.count_nonzero(has)
        if frames[k]:
            rho[k, :counts.shape[1] - 1] = ts.windowed_distribution(counts, times, window)[1:]
    return rho, frames


def pooled(per_run: np.ndarray, run_weights: np.ndarray) -> np.ndarray:
    """The ensemble distribution: the per-run distributions (R, K) averaged with the run
    weights (R,) (frames with clusters in the window), as ``csd`` pools ``csd_run``."""
    per_run = np.asarray(per_run, dtype=np.float64)
    weights = np.asarray(run_weights, dtype=np.float64)
    keep = (weights > 0) & np.isfinite(per_run).all(axis=1)
    if not keep.any():
        return np.full(per_run.shape[1], np.nan)
    return weights[keep] @ per_run[keep] / weights[keep].sum()


def bootstrap_runs(per_run: np.ndarray, run_weights: np.ndarray,
                   statistic: Callable[[np.ndarray], np.ndarray], n_boot: int = 200,
                   level: float = 0.95, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Percentile interval of ``statistic(pooled distribution)`` over the runs resampled
    with replacement: (low, high) arrays, NaN with fewer than two runs."""
    per_run = np.asarray(per_run, dtype=np.float64)
    weights = np.asarray(run_weights, dtype=np.float64)
    usable = np.flatnonzero((weights > 0) & np.isfinite(per_run).all(axis=1))
    size = len(np.atleast_1d(statistic(pooled(per_run, weights))))
    if usable.size < 2 or n_boot < 1:
        return np.full(size, np.nan), np.full(size, np.nan)
    rng = np.random.default_rng(seed)
    values = np.empty((n_boot, size))
    for b in range(n_boot):
        pick = rng.choice(usable, size=usable.size, replace=True)
        values[b] = statistic(pooled(per_run[pick], weights[pick]))
    tail = (1 - level) / 2 * 100
    return (np.nanpercentile(values, tail, axis=0),
            np.nanpercentile(values, 100 - tail, axis=0))
