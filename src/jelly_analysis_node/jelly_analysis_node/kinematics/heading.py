"""Swimming speed and heading dynamics of tracked animals by maximum likelihood of a
state-space model, corrected for the filter's bias (``HeadingDynamics``), pooled over animals,
with intervals from a bootstrap over animals.

The model (`state_space`; MODEL.md, "Agents", away from walls and others in still water, no
tracer; frames near walls and contacts must be cut out first, the repulsion's sideways jumps
are not in it and a single one pulls lambda_theta up)::

    dx/dt = (V + a) e(theta),  dtheta/dt = L,  dL = -lambda L dt + sqrt(2 D_theta) dW
    observed x_k = x(t_k) + N(0, sigma^2 I) + N(0, sigma_a^2) e(theta_k)

Heading persistence: tau_p = lambda^2 / D_theta. The bell pulse makes V = V0 beta(varphi)
oscillate at 1.2 Hz; this estimator does not resolve it. Its speed is the mean speed <V>;
the pulse's displacement about the mean-speed path (along the heading, periodic, near a
centimetre) enters as white noise along the heading, sigma_a, and the speed's fluctuations
as a random walk of the progress along the heading (diffusion D_a, the speed a's integral):
without it the progress along the heading would be fixed by <V> alone and the filter's small
errors there would pull <V> and the turning noise. V0 = <V> / (e^-Jv I0(Jv)) with Jv given
(default the base config's 1): Jv and Omega are not identified here.

Filter: an extended Kalman filter over (x, y, theta, L) per segment (``segments``), one
prediction per frame interval dt (several across a bridged gap), with the exact OU transition
of (theta, L); the log-likelihood is conditional on each segment's start (its first frame's
position and the heading of the chord to the frame ``init_seconds`` later). Parameters are
fitted in logs with scipy's L-BFGS-B, in coordinates where the log-likelihood's curvature is
near one.

Bias correction: at the tracker's noise of a centimetre against a step of millimetres the
filter's Gaussian approximation biases the maximum (tau_p short, lambda_theta and D_theta
high, <V> high by a fraction of a per cent: each more than its sampling error), however much
data there is. So the estimate is calibrated by a parametric bootstrap (indirect inference):
recordings simulated from the fitted model with the recording's own segments, gaps and frame
interval (`state_space.simulate`) are refitted, and the estimate is moved by the mean
difference between the refits and the parameters they were simulated at (in logs; optionally
repeated at the corrected parameters). The refits' log-likelihoods also test the model: a
recording far less likely than the model's own (``log_likelihood_excess`` below
-MISFIT_PER_FRAME) is not described by it, and nothing is identified (the fit stays in
``uncorrected``); nor are lambda_theta and D_theta when the fit ends at a bound of
lambda_theta's range (a turning rate faster than the tracks resolve).

Intervals (95 %), in log space, estimate +- t quantile x spread (few replicates give a
stable spread where their percentiles would not): the spread of a bootstrap over animals
(resample animals with replacement, refit the pooled likelihood) and that of the simulated
recordings' refits added, with the bias correction's Monte-Carlo error (see `_spread`: the
sum is an empirical calibration, as neither alone holds the truth often enough).
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass, field, replace

import numpy as np
from scipy import optimize, special, stats

from jelly_analysis_node.kinematics import state_space
from jelly_analysis_node.kinematics.segments import (
    CONFIDENCE,
    DataUsed,
    Estimator,
    Segment,
    split_segments,
)
from jelly_analysis_node.tracking.tracks import Tracks

# fitted in logs, in this order
_PARAMETERS = ("mean_speed", "persistence_time", "lambda_theta", "position_noise",
               "along_heading_noise", "speed_diffusion")
_LOG_BOUNDS_LAMBDA = (math.log(1e-2), math.log(1e2))  # 1/s
_LOG_BOUNDS_PERSISTENCE = (math.log(0.1), math.log(1e5))  # s
# the replicates' refits: this close to their maximum (in standard errors) is close enough,
# and a recording the model fits badly must not make each of them cost a full fit
_REPLICATE_FIT = {"tolerance": 1e-2, "max_iterations": 30}
# a recording whose log-likelihood per frame falls this far [nats] below that of the fitted
# model's own simulated recordings is not described by the model: nothing is identified
MISFIT_PER_FRAME = 0.1
# the reported quantities, in the order of `_derived`
_REPORTED = ("mean_speed", "persistence_time", "lambda_theta", "d_theta", "position_noise",
             "along_heading_noise", "speed_diffusion")


@dataclass(frozen=True)
class Estimate:
    """A point estimate and its 95 % interval (NaN when there is none)."""

    value: float
    low: float = math.nan
    high: float = math.nan

    def contains(self, x: float) -> bool:
        return self.low <= x <= self.high


@dataclass(frozen=True)
class AnimalFit:
    """The fit of one animal's segments alone (no interval)."""

    animal: int  # the tracker's id
    segments: int
    observed_frames: int
    mean_speed: float  # <V> [units/s]
    lambda_theta: float  # lambda [1/s]
    d_theta: float  # D_theta [rad^2/s^3]
    persistence_time: float  # tau_p [s]
    position_noise: float  # sigma [units]
    log_likelihood: float
    converged: bool


@dataclass(frozen=True)
class HeadingFit:
    """Pooled estimates with 95 % bootstrap intervals, the per-animal fits, the data used
    and the optimiser's diagnostics. Lengths are in the tracks' units (m once calibrated)."""

    mean_speed: Estimate  # <V> = V0 e^-Jv I0(Jv) [units/s]
    swimming_speed: Estimate  # V0, given Jv [units/s]
    lambda_theta: Estimate  # lambda [1/s]
    d_theta: Estimate  # D_theta [rad^2/s^3]
    persistence_time: Estimate  # tau_p = lambda^2 / D_theta [s]
    position_noise: Estimate  # sigma [units]
    along_heading_noise: Estimate  # sigma_a, the bell pulse's displacement [units]
    speed_diffusion: Estimate  # D_a, the along-heading displacement's diffusion [units^2/s]
    jv: float  # Jv used for V0 (given, not estimated)
    units: str
    data: DataUsed
    per_animal: tuple[AnimalFit, ...]
    log_likelihood: float
    log_likelihood_frames: int  # frames the log-likelihood sums over
    converged: bool
    message: str
    bootstrap_replicates: int
    bootstrap_converged: int
    calibration_replicates: int  # recordings simulated in the bias correction's last round
    calibration_converged: int
    uncorrected: dict[str, float]  # the filter's maximum-likelihood values, before correction
    # log-likelihood per frame over that of recordings simulated from the fit (NaN: none):
    # near 0 where the model describes the tracks, far below 0 where it does not
    log_likelihood_excess: float
    # the pulse (see the pulse estimator), and any heading quantity the tracks do not resolve
    not_identified: tuple[str, ...] = ("jv", "omega")
    notes: tuple[str, ...] = field(default_factory=tuple)

    def summary(self) -> dict[str, float | int | str]:
        """Flat values (estimate, low, high of each quantity, then the data used)."""
        out: dict[str, float | int | str] = {}
        for name in ("mean_speed", "swimming_speed", "lambda_theta", "d_theta",
                     "persistence_time", "position_noise", "along_heading_noise",
                     "speed_diffusion"):
            e = getattr(self, name)
            out[name], out[name + "_low"], out[name + "_high"] = e.value, e.low, e.high
        out.update(jv=self.jv, log_likelihood=self.log_likelihood,
                   converged=int(self.converged), bootstrap_replicates=self.bootstrap_replicates,
                   calibration_replicates=self.calibration_replicates,
                   log_likelihood_excess=self.log_likelihood_excess)
        out.update({"uncorrected_" + k: v for k, v in self.uncorrected.items()})
        out.update({"data_" + k: v for k, v in self.data.summary().items()})
        return out


class _Likelihood:
    """The segments packed for the compiled filter; ``per_segment(z)`` at log-parameters z."""

    def __init__(self, segments: list[Segment], dt: float, n_init: int) -> None:
        self.obs = np.concatenate([s.positions for s in segments])
        self.offsets = np.cumsum([0] + [s.n_frames for s in segments]).astype(np.int64)
        self.dt, self.n_init = dt, n_init
        self.animal = np.array([s.animal for s in segments])
        self.frames = np.array([_frames_after_start(s, n_init) for s in segments])
        self._out = np.empty(len(segments))

    def with_positions(self, obs: np.ndarray) -> _Likelihood:
        """The same segments with other positions (n_rows, 2), e.g. simulated ones."""
        other = copy.copy(self)
        other.obs, other._out = obs, np.empty_like(self._out)
        return other

    def per_segment(self, z: np.ndarray) -> np.ndarray:
        return state_space.log_likelihoods(self.obs, self.offsets, self.dt,
                                           model_parameters(z), self.n_init, self._out).copy()

    def objective(self, weights: np.ndarray, bounds: np.ndarray):
        """-log-likelihood (weights per segment) at log-parameters z; outside ``bounds``
        (6, 2) it is the value at the nearest bound plus a steep quadratic."""
        def minus_log_likelihood(z: np.ndarray) -> float:
            inside = np.clip(z, bounds[:, 0], bounds[:, 1])
            used = weights > 0  # a segment left out must not count, even if impossible
            value = -float(weights[used] @ self.per_segment(inside)[used])
            value += 1e3 * float(weights @ self.frames) * float(np.sum((z - inside) ** 2))
            return value if math.isfinite(value) else 1e300
        return minus_log_likelihood

    def fit(self, z0: np.ndarray, weights: np.ndarray, bounds: np.ndarray,
            whitening: np.ndarray, tolerance: float = 1e-3, max_iterations: int = 200
            ) -> tuple[np.ndarray, float, bool, str]:
        """(z, log-likelihood, converged, message) maximised from z0 in the coordinates u of
        z = z0 + whitening @ u (where the curvature is near one in every direction, so that
        u's units are standard errors): it stops when the gradient in u is below
        ``tolerance`` or a step gains less than tolerance^2 in log-likelihood, or after
        ``max_iterations``."""
        f = self.objective(weights, bounds)
        ftol = tolerance ** 2 / max(abs(f(z0)), 1.0)
        res = optimize.minimize(lambda u: f(z0 + whitening @ u), np.zeros(z0.size),
                                method="L-BFGS-B",
                                options={"maxiter": max_iterations, "ftol": ftol, "gtol": tolerance,
                                         "eps": 1e-4})
        return z0 + whitening @ res.x, -float(res.fun), bool(res.success), str(res.message)

    def rough_fit(self, z0: np.ndarray, bounds: np.ndarray) -> np.ndarray:
        """A first maximum from the start values, per frame (poorly scaled, loose)."""
        f = self.objective(np.ones(self.frames.size), bounds)
        n = float(self.frames.sum())
        res = optimize.minimize(lambda z: f(z) / n, z0, method="L-BFGS-B",
                                bounds=list(map(tuple, bounds)), options={"ftol": 1e-9})
        return res.x

    def whitening(self, z: np.ndarray, bounds: np.ndarray, h: float = 1e-3) -> np.ndarray:
        """W with W^T H W = I for the Hessian H of the -log-likelihood at z (central
        differences; directions it barely curves get a log-spread of 3)."""
        f = self.objective(np.ones(self.frames.size), bounds)
        n = z.size
        f0 = f(z)
        e = np.eye(n) * h
        hess = np.empty((n, n))
        for i in range(n):
            hess[i, i] = (f(z + e[i]) - 2 * f0 + f(z - e[i])) / h ** 2
            for j in range(i):
                hess[i, j] = hess[j, i] = (f(z + e[i] + e[j]) - f(z + e[i] - e[j])
                                           - f(z - e[i] + e[j]) + f(z - e[i] - e[j])) / (4 * h * h)
        w, v = np.linalg.eigh(hess)
        return v / np.sqrt(np.maximum(w, 1.0 / 9.0))


def model_parameters(z: np.ndarray) -> np.ndarray:
    """`state_space.PARAMETERS` from the fitted log-parameters z (`_PARAMETERS`)."""
    speed, persistence, lam, sigma, sigma_along, speed_diffusion = np.exp(z)
    return np.array([speed, lam, lam * lam / persistence, sigma, sigma_along, speed_diffusion])


def _frames_after_start(segment: Segment, n_init: int) -> int:
    obs = np.isfinite(segment.positions[:, 0])
    r = n_init
    while r < segment.n_frames - 1 and not obs[r]:
        r += 1
    return int(obs[min(r, segment.n_frames - 1) + 1:].sum())


def _start_values(segments: list[Segment], dt: float) -> np.ndarray:
    """Log-parameters to start from, by moments: sigma from second differences, <V> and D_a
    from the median and the spread of 1 s chords (beyond the noise's), tau_p from how the
    chords' headings decorrelate over 5 s (<cos> = e^(-var/2), var = 2 T / tau_p, less the
    noise's), robust spreads (MAD) throughout."""
    lag = max(1, round(1.0 / dt))
    far = 5 * lag
    second, chords, cosines = [], [], []
    for s in segments:
        p = s.positions
        second.append(np.diff(p, n=2, axis=0).ravel())
        if p.shape[0] > lag:
            chord = p[lag:] - p[:-lag]
            chords.append(np.hypot(chord[:, 0], chord[:, 1]))
            heading = np.arctan2(chord[:, 1], chord[:, 0])
            cosines.append(np.cos(heading[far:] - heading[:-far]))
    second = _finite(np.concatenate(second))
    sigma = max(_robust_spread(second) / math.sqrt(6.0), 1e-9)  # var x'' = 6 sigma^2
    chord = _finite(np.concatenate(chords)) if chords else np.zeros(0)
    if chord.size == 0:
        return np.log([sigma / dt, 50.0, 1.0, sigma, 0.5 * sigma, sigma ** 2 / dt])
    length = float(np.median(chord))
    speed = max(length, 1e-3 * sigma) / (lag * dt)
    along = max(_robust_spread(chord) ** 2 - 2.0 * sigma ** 2, 1e-2 * sigma ** 2)
    cosines = _finite(np.concatenate(cosines))
    persistence = 10.0 * far * dt
    if cosines.size:
        var = -2.0 * math.log(min(max(float(np.mean(cosines)), 0.05), 0.999))
        var -= 4.0 * sigma ** 2 / max(length, sigma) ** 2  # two chords' heading noise
        persistence = min(2.0 * far * dt / max(var, 0.01), persistence)
    return np.log([speed, persistence, 1.0, sigma, 0.5 * sigma, along / (2.0 * lag * dt)])


def _finite(x: np.ndarray) -> np.ndarray:
    return x[np.isfinite(x)]


def _robust_spread(x: np.ndarray) -> float:
    """The standard deviation of x's bulk: 1.4826 x the median absolute deviation."""
    return float(1.4826 * np.median(np.abs(x - np.median(x))))


class HeadingDynamics(Estimator):
    """Mean speed, V0 and the heading dynamics (lambda_theta, D_theta, tau_p) of tracked
    animals: settings here, ``compute(tracks)`` fits and returns self, ``result`` holds the
    `HeadingFit`.

    - ``jv``: Jv of the bell's speed profile, for V0 = <V> / (e^-Jv I0(Jv)) (default 1.0).
    - ``n_bootstrap``: bootstrap replicates over animals for the intervals (default 20; more
      narrows the uncertainty of the interval itself). 0: no intervals.
    - ``n_calibration``: recordings simulated from the fitted model per round of the bias
      correction (default 10). 0: no correction (the filter's own estimates).
    - ``calibration_rounds``: rounds of the bias correction (default 1; each further one
      simulates at the corrected parameters, where the bias is nearer the truth's).
    - ``max_animals``: fit at most this many animals, drawn at random (default 100, None:
      all); the fit's cost grows with the frames, and a few hundred animals pin the pooled
      parameters down. The draw is stated in ``result.notes``, ``result.data`` counts it.
    - ``per_animal``: also fit each animal alone (default True; not bias-corrected).
    - ``min_seconds``: shortest segment used, in observed time (default 3 s; shorter
      segments are counted in ``result.data``, not used).
    - ``max_gap_seconds``: longest gap bridged inside a segment (default 0.5 s).
    - ``init_seconds``: the chord that sets a segment's starting heading (default 1 s).
    - ``seed``: the random generator of both bootstraps."""

    def __init__(self, *, jv: float = 1.0, n_bootstrap: int = 20, n_calibration: int = 10,
                 calibration_rounds: int = 1, max_animals: int | None = 100,
                 per_animal: bool = True,
                 min_seconds: float = 3.0, max_gap_seconds: float = 0.5,
                 init_seconds: float = 1.0, seed: int = 0) -> None:
        if not (jv >= 0 and math.isfinite(jv)):
            raise ValueError(f"jv must be finite and >= 0, got {jv}")
        if n_bootstrap < 0 or n_bootstrap == 1:
            raise ValueError(f"n_bootstrap must be 0 or >= 2, got {n_bootstrap}")
        if n_calibration < 0 or n_calibration == 1:
            raise ValueError(f"n_calibration must be 0 or >= 2, got {n_calibration}")
        if max_animals is not None and max_animals < 1:
            raise ValueError(f"max_animals must be None or >= 1, got {max_animals}")
        if calibration_rounds < 1:
            raise ValueError(f"calibration_rounds must be >= 1, got {calibration_rounds}")
        if not init_seconds < min_seconds:
            raise ValueError(f"init_seconds ({init_seconds}) must be < min_seconds "
                             f"({min_seconds})")
        self.jv, self.n_bootstrap, self.per_animal = float(jv), int(n_bootstrap), per_animal
        self.n_calibration, self.calibration_rounds = int(n_calibration), calibration_rounds
        self.max_animals = max_animals
        self.min_seconds, self.max_gap_seconds = min_seconds, max_gap_seconds
        self.init_seconds, self.seed = init_seconds, seed

    def compute(self, tracks: Tracks) -> HeadingDynamics:
        """Fits ``tracks`` (positions in one length unit, a known frame rate). Raises
        ValueError, naming the problem, for tracks without usable segments."""
        rng = np.random.default_rng(self.seed)
        notes = []
        if self.max_animals is not None and tracks.n_ids > self.max_animals:
            keep = np.sort(rng.choice(tracks.n_ids, self.max_animals, replace=False))
            notes.append(f"{self.max_animals} of the {tracks.n_ids} animals, drawn at random "
                         "(max_animals)")
            tracks = replace(tracks, ids=tracks.ids[keep],
                            positions=tracks.positions[:, keep])
        segments, data = split_segments(
            tracks, min_observations=max(3, math.ceil(self.min_seconds * tracks.fps))
            if tracks.fps else 3,
            max_gap_frames=int(self.max_gap_seconds * tracks.fps) if tracks.fps else 0)
        dt = 1.0 / float(tracks.fps)
        like = _Likelihood(segments, dt, max(1, round(self.init_seconds / dt)))
        z0 = _start_values(segments, dt)
        bounds = np.array([(z0[0] - 7.0, z0[0] + 5.0), _LOG_BOUNDS_PERSISTENCE,
                           _LOG_BOUNDS_LAMBDA, (z0[3] - 7.0, z0[3] + 4.0),
                           (z0[3] - 9.0, z0[3] + 4.0), (z0[5] - 12.0, z0[5] + 5.0)])
        z = like.rough_fit(z0, bounds)
        whitening = like.whitening(z, bounds)
        ones = np.ones(len(segments))
        z, log_likelihood, converged, message = like.fit(z, ones, bounds, whitening)
        unresolved = _unresolved(z, bounds)
        if unresolved:
            notes.append(f"{' and '.join(unresolved)} not identified: the likelihood rises to "
                         "the end of the range searched (a turning rate that decorrelates "
                         "faster, or a heading that keeps longer, than the tracks resolve)")
        corrected, simulated, n_sim_conv, excess = z, np.empty((0, z.size)), 0, math.nan
        if self.n_calibration:
            corrected, simulated, n_sim_conv, own = _calibrate(
                like, z, bounds, whitening, self.n_calibration, self.calibration_rounds, rng)
            excess = (log_likelihood - float(np.mean(own))) / float(like.frames.sum())
        if excess < -MISFIT_PER_FRAME:
            unresolved = _REPORTED
            notes.append(f"not identified: the model does not describe these tracks, their "
                         f"log-likelihood is {-excess:.3g} nats per frame below that of "
                         "recordings simulated from its fit (turns, stops or speed changes "
                         "it lacks); its fit is in `uncorrected`")
        boot, n_boot_conv = [], 0
        animals = np.unique(like.animal)
        if self.n_bootstrap and animals.size < 2:
            notes.append("one animal: no bootstrap over animals, the simulated recordings' "
                         "spread stands in for it")
        elif self.n_bootstrap and unresolved != _REPORTED:
            for _ in range(self.n_bootstrap):
                draw = rng.choice(animals, animals.size, replace=True)
                counts = np.bincount(np.searchsorted(animals, draw), minlength=animals.size)
                weights = counts[np.searchsorted(animals, like.animal)].astype(np.float64)
                z_b, _, ok, _ = like.fit(z, weights, bounds, whitening, **_REPLICATE_FIT)
                n_boot_conv += ok
                boot.append(z_b)
        per_animal = (self._per_animal(segments, like, tracks, z, bounds, whitening)
                      if self.per_animal else ())
        self._result = _assemble(
            z, corrected, np.array(boot).reshape(-1, z.size), simulated,
            self.n_bootstrap > 0, self.jv, tracks.units, data, per_animal,
            (log_likelihood, converged, message), int(like.frames.sum()),
            (n_boot_conv, n_sim_conv), excess, unresolved, tuple(notes))
        return self

    def _per_animal(self, segments: list[Segment], like: _Likelihood, tracks: Tracks,
                    z: np.ndarray, bounds: np.ndarray,
                    whitening: np.ndarray) -> tuple[AnimalFit, ...]:
        fits = []
        for a in np.unique(like.animal):
            mine = _Likelihood([s for s in segments if s.animal == a], like.dt, like.n_init)
            share = float(like.frames.sum()) / max(float(mine.frames.sum()), 1.0)
            z_a, log_likelihood, ok, _ = mine.fit(z, np.ones(mine.frames.size), bounds,
                                                  whitening * math.sqrt(share))
            speed, persistence, lam, sigma, _, _ = np.exp(z_a)
            fits.append(AnimalFit(
                animal=int(tracks.ids[a]), segments=int(mine.frames.size),
                observed_frames=int(mine.frames.sum()), mean_speed=float(speed),
                lambda_theta=float(lam), d_theta=float(lam * lam / persistence),
                persistence_time=float(persistence), position_noise=float(sigma),
                log_likelihood=log_likelihood, converged=ok))
        return tuple(fits)


def _calibrate(like: _Likelihood, z: np.ndarray, bounds: np.ndarray, whitening: np.ndarray,
               n: int, rounds: int, rng: np.random.Generator
               ) -> tuple[np.ndarray, np.ndarray, int, np.ndarray]:
    """The bias-corrected log-parameters: z_c such that the filter's estimate from recordings
    simulated at z_c (the recording's segments, gaps and frame interval) averages z, by the
    fixed-point iteration z_c <- z_c + z - mean(refits at z_c), from z_c = z; every round
    reuses the same ``n`` simulation seeds, so that the rounds differ by the parameters and
    not by the draw. Returns z_c, the last round's refits (n, 6), how many converged and
    their log-likelihoods (n,)."""
    seeds = rng.integers(0, 2 ** 31 - 1, size=n)
    observed = np.isfinite(like.obs[:, 0])
    ones = np.ones(like.frames.size)
    target = z.copy()
    refits = np.tile(z, (n, 1))  # where each refit starts: last round's, moved with target
    log_likelihoods = np.empty(n)
    for _ in range(rounds):
        parameters = model_parameters(target)
        n_conv = 0
        for i, seed in enumerate(seeds):
            simulated = like.with_positions(state_space.simulate(
                observed, like.offsets, like.dt, parameters, int(seed)))
            refits[i], log_likelihoods[i], ok, _ = simulated.fit(
                refits[i], ones, bounds, whitening, **_REPLICATE_FIT)
            n_conv += ok
        step = z - refits.mean(axis=0)
        target = target + step
        refits += step
    return target, refits - step, n_conv, log_likelihoods


def _unresolved(z: np.ndarray, bounds: np.ndarray, margin: float = 0.05) -> tuple[str, ...]:
    """The heading quantities whose fit ends at a bound of its range (in logs): lambda_theta
    there leaves lambda_theta and D_theta unidentified (tau_p, along the likelihood's ridge,
    stays), tau_p there all three."""
    def at_bound(i: int) -> bool:
        return bool(min(z[i] - bounds[i, 0], bounds[i, 1] - z[i]) < margin)
    if at_bound(1):
        return ("persistence_time", "lambda_theta", "d_theta")
    if at_bound(2):
        return ("lambda_theta", "d_theta")
    return ()


def _derived(v: np.ndarray) -> np.ndarray:
    """Log-parameter rows (speed, tau_p, lambda, sigma, sigma_a, D_a) -> the reported ones
    (speed, tau_p, lambda, D_theta, sigma, sigma_a, D_a); D_theta = 2 log lambda - log tau."""
    return np.stack([v[..., 0], v[..., 1], v[..., 2], 2 * v[..., 2] - v[..., 1],
                     v[..., 3], v[..., 4], v[..., 5]], axis=-1)


def _spread(boot: np.ndarray, simulated: np.ndarray, intervals: bool
            ) -> tuple[np.ndarray, float]:
    """The standard deviation of the corrected log-estimates and its t quantile, degrees of
    freedom by Welch-Satterthwaite. Three terms: the spread of the bootstrap over animals,
    that of the refits of the simulated recordings (the model's own sampling error at the
    recording's layout), and the bias's Monte-Carlo error (the refits' spread / sqrt(n)).
    The first two estimate much the same sampling error, but across recordings of the full
    simulator the estimates scatter wider than either says: part of the error is shared by
    all animals of a recording (fits of two halves of the animals err together), which
    resampling animals cannot see and the model's own recordings do not have. Their sum, an
    empirical calibration, is wide enough for it in the coverage benchmark."""
    nan = np.full(7, np.nan)
    if not intervals or simulated.shape[0] < 2 and boot.shape[0] < 2:
        return nan, math.nan
    terms = []
    if simulated.shape[0] >= 2:
        n = simulated.shape[0]
        model = _derived(simulated).var(axis=0, ddof=1)
        terms.append((model * (1.0 + 1.0 / n), n - 1))
    if boot.shape[0] >= 2:
        terms.append((_derived(boot).var(axis=0, ddof=1), boot.shape[0] - 1))
    else:  # one animal: the model's spread stands in for the animals'
        terms.append((model, n - 1))
    total = sum(v for v, _ in terms)
    with np.errstate(invalid="ignore", divide="ignore"):
        dof = total ** 2 / sum(v ** 2 / k for v, k in terms)
    dof = float(np.min(np.where(np.isfinite(dof), dof, min(k for _, k in terms))))
    return np.sqrt(total), float(stats.t.ppf(0.5 + CONFIDENCE / 2, dof))


def _assemble(z: np.ndarray, corrected: np.ndarray, boot: np.ndarray, simulated: np.ndarray,
              intervals: bool, jv: float, units: str, data: DataUsed,
              per_animal: tuple[AnimalFit, ...], pooled: tuple[float, bool, str],
              frames: int, converged: tuple[int, int], excess: float,
              unresolved: tuple[str, ...], notes: tuple[str, ...]) -> HeadingFit:
    point, raw = _derived(corrected), _derived(z)
    spread, t = _spread(boot, simulated, intervals)
    names = _REPORTED

    def estimate(i: int, factor: float = 1.0) -> Estimate:
        if names[i] in unresolved:
            return Estimate(math.nan)
        return Estimate(float(factor * math.exp(point[i])),
                        float(factor * math.exp(point[i] - t * spread[i])),
                        float(factor * math.exp(point[i] + t * spread[i])))

    profile_mean = float(special.i0e(jv))  # e^-Jv I0(Jv): the time mean of beta
    return HeadingFit(
        mean_speed=estimate(0), swimming_speed=estimate(0, 1.0 / profile_mean),
        lambda_theta=estimate(2), d_theta=estimate(3), persistence_time=estimate(1),
        position_noise=estimate(4), along_heading_noise=estimate(5),
        speed_diffusion=estimate(6), jv=jv, units=units,
        data=data, per_animal=per_animal, log_likelihood=pooled[0],
        log_likelihood_frames=frames, converged=pooled[1], message=pooled[2],
        bootstrap_replicates=int(boot.shape[0]), bootstrap_converged=converged[0],
        calibration_replicates=int(simulated.shape[0]), calibration_converged=converged[1],
        uncorrected={k: float(math.exp(v)) for k, v in zip(names, raw, strict=True)},
        log_likelihood_excess=excess, not_identified=("jv", "omega", *unresolved),
        notes=notes)
