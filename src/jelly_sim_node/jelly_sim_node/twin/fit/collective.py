"""Collective parameters by simulation-based inference: ABC-SMC (pyabc) of the tracer coupling
(eps_phi0, S_phi2) or any model coefficient, against summary statistics of the tracks, with
the simulations on dask (the apps' LocalCluster by default, or a scheduler by address).

The forward model (`collective_model.CollectiveModel`) runs the base config with the sampled
parameters in the worker's process and reduces the positions to the same summaries as the
observation (`collective_model.swarm_summaries` by default). pyabc's ABC-SMC
(Toni et al. 2009; Klinger et al. 2018) then narrows uniform priors over the generations.
The summaries are many and only some inform a given parameter, so they are first mapped to
parameter estimates by a linear regression fitted on the prior sample (semi-automatic ABC,
Fearnhead & Prangle 2012); the distance is the Euclidean norm of those estimates, each
scaled by its median absolute deviation (AdaptivePNormDistance), epsilon the median
distance of the previous generation, the perturbation kernel multivariate normal.
Sampling is reproducible: `abc_sampler.SeededDaskSampler`.

    priors = parse_infer(["eps_phi0=0:0.64"])        # or DEFAULT_PRIORS
    fit = infer_collective(summaries_of(tracks, base), base, priors, fps=2, duration=60)
    fit.estimates["signaling.eps_phi0"].interval  # the 90 % interval
    fit.to_dataset().to_netcdf("report.nc")
"""

from __future__ import annotations

import contextlib
import logging
import math
import tempfile
import time as wallclock
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from jelly_analysis_node.tracking.tracks import Tracks
from jelly_sim_node import params
from jelly_sim_node.simulation import LIVE_SECTIONS, TimeInterval
from jelly_sim_node.twin.fit.collective_model import (
    CollectiveModel,
    Summaries,
    swarm_summaries,
    tank_of,
)

#: The tracer coupling the fit estimates unless told otherwise: S_phi2 over its validated
#: range, eps_phi0 (validated only >= 0) up to the largest value of the paper's scans.
DEFAULT_PRIORS: dict[str, tuple[float, float]] = {
    "signaling.eps_phi0": (0.0, 0.64),
    "signaling.s_phi2": (0.0, 0.5),
}
#: The posterior interval reported, as a probability.
INTERVAL = 0.9


class Estimate(NamedTuple):
    """One parameter's weighted posterior: median, mean and the central :data:`INTERVAL`."""

    median: float
    mean: float
    low: float
    high: float

    @property
    def interval(self) -> tuple[float, float]:
        return self.low, self.high


# ------------------------------------------------------------------------------ priors


def parse_infer(items: Sequence[str]) -> dict[str, tuple[float, float]]:
    """``["eps_phi0=0:0.64", ...]`` (the CLI's ``--infer KEY=LO:HI``) -> ``{dotted key: (lo,
    hi)}``; the ranges are checked by :func:`prior_ranges`."""
    out: dict[str, tuple[float, float]] = {}
    for item in items:
        key, sep, rng = item.partition("=")
        lo, colon, hi = rng.partition(":")
        try:
            if not (sep and colon):
                raise ValueError
            out[params.resolve_key(key.strip())] = (float(lo), float(hi))
        except params.ConfigError as err:
            raise ValueError(f"--infer '{item}': {err}") from None
        except ValueError:
            raise ValueError(f"--infer '{item}': expected KEY=LO:HI with numbers LO < HI, "
                             "e.g. eps_phi0=0:0.64") from None
    return out


def prior_ranges(priors: Mapping[str, tuple[float, float]],
                 base: params.Config) -> dict[str, tuple[float, float]]:
    """Check uniform prior ranges against the config schema: ``{dotted key: (lo, hi)}``.

    A key must name a float model coefficient (a section the simulation takes over live:
    bell, swimming, ..., tracer); LO < HI, both finite, inside the key's validated range,
    and ``base`` with either end must still be a valid config (e.g. the tracer diffusion's
    stability limit). ValueError, one line naming the key, otherwise."""
    if not priors:
        raise ValueError("no parameter to infer: give at least one KEY=LO:HI")
    table = params.parameter_table()
    out: dict[str, tuple[float, float]] = {}
    for name, bounds in priors.items():
        try:
            key = params.resolve_key(name)
        except params.ConfigError as err:
            raise ValueError(f"prior {name}: {err}") from None
        meta = table[key]
        if key.split(".")[0] not in LIVE_SECTIONS or meta["type"] is not float:
            raise ValueError(f"prior {key}: not a float model coefficient (sections "
                             f"{', '.join(LIVE_SECTIONS)})")
        try:
            lo, hi = (float(b) for b in bounds)
        except (TypeError, ValueError):
            raise ValueError(f"prior {key}: expected a range (LO, HI), got {bounds!r}") from None
        if not (math.isfinite(lo) and math.isfinite(hi)) or not lo < hi:
            raise ValueError(f"prior {key} = {lo:g}:{hi:g}: empty or inverted range (need "
                             "finite LO < HI)")
        b = meta["bounds"]
        if ("ge" in b and lo < b["ge"]) or ("gt" in b and lo <= b["gt"]) or (
                "le" in b and hi > b["le"]) or ("lt" in b and hi >= b["lt"]):
            raise ValueError(f"prior {key} = {lo:g}:{hi:g} leaves the validated range"
                             f"{params.describe_bounds(key)}")
        for end in (lo, hi):
            try:
                base.updated({key: end})
            except params.ConfigError as err:
                reason = " ".join(str(err).removeprefix("invalid config:").split())
                raise ValueError(f"prior {key} = {lo:g}:{hi:g}: at {end:g} the base config "
                                 f"is invalid: {reason}") from None
        out[key] = (lo, hi)
    return out


# ------------------------------------------------------------------------------ the result


@dataclass(frozen=True)
class CollectiveFit:
    """What :func:`infer_collective` found.

    ``samples`` (particles, parameters) and ``weights`` (particles,) are the last
    generation's weighted posterior sample (weights sum to 1); per generation ``epsilons``,
    ``acceptance_rates`` and ``simulations`` (those the generation kept, in sampling order);
    ``calibration_simulations`` sampled the prior once to scale the distance;
    ``discarded_simulations`` were submitted but not used (past a generation's last
    particle, or in a generation stopped by ``min_acceptance_rate``)."""

    keys: tuple[str, ...]
    prior: dict[str, tuple[float, float]]
    samples: np.ndarray
    weights: np.ndarray
    observed: dict[str, float]
    epsilons: np.ndarray
    acceptance_rates: np.ndarray
    simulations: np.ndarray
    calibration_simulations: int
    discarded_simulations: int
    wall_s: float
    settings: dict[str, Any] = field(default_factory=dict)
    estimates: dict[str, Estimate] = field(init=False)

    def __post_init__(self) -> None:
        from pyabc.weighted_statistics import weighted_quantile

        tail = (1.0 - INTERVAL) / 2
        est = {}
        for j, key in enumerate(self.keys):
            x = self.samples[:, j]
            median, low, high = (float(weighted_quantile(x, self.weights, alpha=q))
                                 for q in (0.5, tail, 1.0 - tail))
            est[key] = Estimate(median, float(np.sum(x * self.weights)), low, high)
        object.__setattr__(self, "estimates", est)

    @property
    def generations(self) -> int:
        return len(self.epsilons)

    @property
    def total_simulations(self) -> int:
        """Every simulation the fit used: the calibration sample and each generation's."""
        return self.calibration_simulations + int(np.sum(self.simulations))

    def to_dataset(self):
        """The fit as an ``xarray.Dataset`` (the fit report's NetCDF group): the posterior
        sample, its estimates and intervals, the priors, the per-generation diagnostics and
        the observed summaries; the method and settings as attributes."""
        import xarray as xr

        table = params.parameter_table()
        keys = list(self.keys)
        est = [self.estimates[k] for k in keys]
        level = f"{INTERVAL:.0%}"
        data = {
            "posterior_sample": (("particle", "parameter"), self.samples,
                                 {"long_name": "last generation's particles"}),
            "posterior_weight": (("particle",), self.weights, {"units": "1"}),
            "posterior_median": (("parameter",), [e.median for e in est]),
            "posterior_mean": (("parameter",), [e.mean for e in est]),
            "posterior_interval": (("parameter", "bound"), [e.interval for e in est],
                                   {"long_name": f"central {level} interval (weighted "
                                                 "quantiles)"}),
            "prior_range": (("parameter", "bound"), [self.prior[k] for k in keys],
                            {"long_name": "uniform prior"}),
            "parameter_unit": (("parameter",), np.array([table[k]["unit"] for k in keys],
                                                        dtype=object)),
            "epsilon": (("generation",), self.epsilons),
            "acceptance_rate": (("generation",), self.acceptance_rates, {"units": "1"}),
            "simulations": (("generation",), self.simulations.astype(np.int64)),
            "observed_summary": (("summary",), list(self.observed.values())),
        }
        attrs = {"method": METHOD, "interval": INTERVAL,
                 "total_simulations": self.total_simulations,
                 "calibration_simulations": self.calibration_simulations,
                 "discarded_simulations": self.discarded_simulations,
                 "wall_s": self.wall_s,
                 **{k: (v if isinstance(v, (int, float, str)) else str(v))
                    for k, v in self.settings.items()}}
        return xr.Dataset(data, coords={
            "parameter": np.array(keys, dtype=object), "bound": ["low", "high"],
            "generation": np.arange(self.generations),
            "summary": np.array(list(self.observed), dtype=object)}, attrs=attrs)


METHOD = ("ABC-SMC (pyabc): uniform priors; summaries -> parameter estimates by a linear "
          "regression fitted on the prior sample (semi-automatic ABC); AdaptivePNormDistance "
          "(p = 2, each estimate scaled by its MAD); median epsilon; multivariate-normal "
          "transition; seeded dask sampling")


# ------------------------------------------------------------------------------ the fit


def summaries_of(tracks: Tracks, base: params.Config,
                 summaries: Summaries = swarm_summaries) -> dict[str, float]:
    """The observed summaries, as the fit compares them: ``summaries(tracks, tank of base)``."""
    return summaries(tracks, tank_of(base))


def infer_collective(observed: Mapping[str, float], base: params.Config,
                     priors: Mapping[str, tuple[float, float]] | None = None, *,
                     fps: float, duration: float, population_size: int = 100,
                     generations: int = 8, min_acceptance_rate: float = 0.02,
                     minimum_epsilon: float = 0.0, seed: int = 0,
                     summaries: Summaries = swarm_summaries, scheduler: str | None = None,
                     workers: int = 2, client=None, database: str | Path | None = None,
                     log: Callable[[str], None] | None = None) -> CollectiveFit:
    """ABC-SMC posterior of ``priors`` (default :data:`DEFAULT_PRIORS`) given ``observed``.

    Args:
        observed: the recording's summaries (:func:`summaries_of`), ``{name: value}``.
        base: the config every simulation starts from (N, tank, kinematics of the fit).
        priors: ``{key: (lo, hi)}`` uniform priors, checked by :func:`prior_ranges`.
        fps, duration: frame rate [1/s] and length [s] of each simulated recording, as the
            observation's; ``base.run.dt`` must divide 1/fps (`twin_runs.frame_step`).
        population_size: accepted particles per generation.
        generations: at most this many generations; the fit stops earlier when a
            generation's acceptance rate falls below ``min_acceptance_rate`` or epsilon
            reaches ``minimum_epsilon``.
        seed: the same seed, data and settings give the same posterior on any cluster.
        summaries: ``(tracks, tank) -> {name: value}``, a module-level function (it is
            pickled to the workers); its names must be those of ``observed``.
        scheduler: address of a dask scheduler; default a LocalCluster of ``workers``
            processes; ``client``: an existing ``distributed.Client`` (wins over both).
        database: pyabc's SQLite history file (kept); default a temporary one.
        log: receives pyabc's progress lines (one per generation).
    ValueError for bad priors, settings or summaries, naming the culprit; RuntimeError if
    the first generation already falls below ``min_acceptance_rate``."""
    import pyabc

    from jelly_sim_node.dask_cluster import dask_client
    from jelly_sim_node.twin.fit.abc_sampler import SeededDaskSampler

    ranges = prior_ranges(DEFAULT_PRIORS if priors is None else priors, base)
    observed = _checked_observed(observed)
    for name, value, ok in (("fps", fps, fps > 0), ("duration", duration, duration > 0),
                            ("population_size", population_size, population_size >= 2),
                            ("generations", generations, generations >= 1),
                            ("workers", workers, workers >= 1), ("seed", seed, seed >= 0),
                            ("min_acceptance_rate", min_acceptance_rate,
                             0 <= min_acceptance_rate < 1)):
        if not ok:
            raise ValueError(f"infer_collective: {name} = {value} is out of range")
    TimeInterval(1.0 / fps).steps(base.run.dt, "the frame interval 1/fps")
    model = CollectiveModel(base.to_json(), float(fps), float(duration), summaries)
    settings = {"fps": float(fps), "duration": float(duration),
                "population_size": int(population_size), "max_generations": int(generations),
                "min_acceptance_rate": float(min_acceptance_rate),
                "minimum_epsilon": float(minimum_epsilon), "seed": int(seed),
                "summaries": f"{summaries.__module__}.{summaries.__qualname__}",
                "pyabc": pyabc.__version__, "base_config": base.to_json()}
    started = wallclock.perf_counter()
    owned = own_client = None
    if client is None:
        client, owned = dask_client(scheduler, workers)
        own_client = client
    try:
        _check_summaries(client, model, ranges, observed)
        settings["workers"] = len(client.nthreads())
        sampler = SeededDaskSampler(client, seed)
        prior = pyabc.Distribution(**{k: pyabc.RV("uniform", lo, hi - lo)
                                      for k, (lo, hi) in ranges.items()})
        abc = pyabc.ABCSMC(model, prior, _distance(),
                           population_size=population_size, sampler=sampler)
        with tempfile.TemporaryDirectory(prefix="jelly-abc-") as tmp, _pyabc_log(log):
            path = Path(database) if database else Path(tmp) / "abc.db"
            abc.new(f"sqlite:///{path.resolve()}", observed)
            history = abc.run(max_nr_populations=generations,
                              min_acceptance_rate=min_acceptance_rate,
                              minimum_epsilon=minimum_epsilon)
            if history.max_t < 0:
                raise RuntimeError(
                    f"the fit stopped before its first generation: fewer than "
                    f"{min_acceptance_rate:g} of the proposals accepted (min_acceptance_rate)")
            frame, weights = history.get_distribution(m=0, t=history.max_t)
            populations = history.get_all_populations()
    finally:
        if own_client is not None:
            own_client.close()
        if owned is not None:
            owned.close()
    generation = populations[populations["t"] >= 0]
    calibration = populations[populations["t"] < 0]
    return CollectiveFit(
        keys=tuple(ranges), prior=ranges,
        samples=np.asarray(frame[list(ranges)].to_numpy(), dtype=np.float64),
        weights=np.asarray(weights, dtype=np.float64) / np.sum(weights), observed=observed,
        epsilons=generation["epsilon"].to_numpy(np.float64),
        acceptance_rates=(generation["particles"] / generation["samples"]).to_numpy(np.float64),
        simulations=generation["samples"].to_numpy(np.int64),
        calibration_simulations=int(calibration["samples"].sum()),
        discarded_simulations=sampler.submitted_ - int(populations["samples"].sum()),
        wall_s=wallclock.perf_counter() - started,
        settings=settings)


def _distance():
    """Semi-automatic ABC (Fearnhead & Prangle 2012): a linear regression of the parameters
    on the summaries, fitted on the calibration sample from the prior, turns the summaries
    into one estimate per parameter, and the distance is the Euclidean norm of those
    estimates each scaled by its median absolute deviation (rescaled every generation).
    Summaries that say nothing about the parameters then add no noise to the distance."""
    import pyabc

    return pyabc.AdaptivePNormDistance(
        p=2, sumstat=pyabc.PredictorSumstat(pyabc.LinearPredictor(), fit_ixs={0}))


def _checked_observed(observed: Mapping[str, float]) -> dict[str, float]:
    if not observed:
        raise ValueError("infer_collective: no observed summaries")
    out = {}
    for name, value in observed.items():
        value = float(value)
        if not math.isfinite(value):
            raise ValueError(f"observed summary {name} = {value}: not finite")
        out[str(name)] = value
    return out


def _check_summaries(client, model: CollectiveModel, ranges: dict[str, tuple[float, float]],
                     observed: dict[str, float]) -> None:
    """One simulation per worker at the priors' centre: the workers load the kernels before
    the fit starts, and the summaries' names must match the observation's."""
    centre = {k: (lo + hi) / 2 for k, (lo, hi) in ranges.items()}
    futures = [client.submit(model, centre, workers=[address], pure=False)
               for address in client.nthreads()]
    simulated = futures[0].result()
    client.gather(futures)
    unsimulated = sorted(set(observed) - set(simulated))
    unobserved = sorted(set(simulated) - set(observed))
    if unsimulated or unobserved:
        raise ValueError(f"the simulated summaries do not match the observed ones: observed "
                         f"only: {', '.join(unsimulated) or 'none'}; simulated only: "
                         f"{', '.join(unobserved) or 'none'}")


class _Forward(logging.Handler):
    def __init__(self, log: Callable[[str], None]) -> None:
        super().__init__(logging.INFO)
        self.log = log

    def emit(self, record: logging.LogRecord) -> None:
        self.log(record.getMessage())


@contextlib.contextmanager
def _pyabc_log(log: Callable[[str], None] | None):
    """pyabc's INFO lines (logger 'ABC', one per generation) go to ``log`` or nowhere; its
    own stderr handler shows warnings only. Restored afterwards."""
    logger = logging.getLogger("ABC")
    saved = logger.level, [(h, h.level) for h in logger.handlers]
    for h in logger.handlers:
        h.setLevel(max(h.level, logging.WARNING))
    forward = _Forward(log) if log else None
    if forward:
        logger.addHandler(forward)
    logger.setLevel(logging.INFO)
    try:
        yield
    finally:
        if forward:
            logger.removeHandler(forward)
        logger.setLevel(saved[0])
        for h, level in saved[1]:
            h.setLevel(level)
