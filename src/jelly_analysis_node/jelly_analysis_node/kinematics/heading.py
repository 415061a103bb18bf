"""Swimming speed and heading dynamics of tracked animals by maximum likelihood of a
state-space model (``HeadingDynamics``), per animal, pooled, with a bootstrap over animals.

The model (MODEL.md, "Agents", away from walls and others in still water, no tracer; frames
near walls and contacts must be cut out first, the repulsion's sideways jumps are not in
it and a single one pulls lambda_theta up)::

    dx/dt = V e(theta),  dtheta/dt = L,  dL = -lambda L dt + sqrt(2 D_theta) dW
    observed x_k = x(t_k) + N(0, sigma^2 I)   (the tracker's position noise)

Heading persistence: tau_p = lambda^2 / D_theta. The bell pulse makes V = V0 beta(varphi)
oscillate at 1.2 Hz; this estimator does not resolve it. Its speed is the mean speed <V>,
and the pulse's displacement about the mean-speed path (along the heading, periodic, near
a centimetre) enters as extra observation noise along the heading, sigma_a, fitted. A
random-walk speed state was the alternative; a periodic speed is not a random walk, and
the along-heading noise leaves the sideways motion, which carries the turning, to the
heading model. V0 = <V> / (e^-Jv I0(Jv)) with Jv given (default the base config's 1):
Jv and Omega are not identified here.

Filter: an extended Kalman filter over (x, y, theta, L) per segment (``segments``), one
prediction per frame interval dt (several across a bridged gap). The (theta, L) transition
is the exact one of the OU process and its integral (a joint Gaussian), not an Euler step;
the position moves by <V> dt along the mean heading of the interval. Each segment starts
with the position of its first frame and the heading of the chord to the frame
``init_seconds`` later; the log-likelihood is summed over the frames after that one (a
likelihood conditional on the segment's start), so no frame informs the start and the sum
twice. Parameters are fitted in logs with scipy's L-BFGS-B.

Intervals (95 %): a bootstrap over animals (resample animals with replacement, refit the
pooled likelihood from the pooled estimate), the interval in log space as estimate +- t
quantile x bootstrap standard deviation (few replicates give a stable spread where their
percentiles would not).

Known limitation: at 1 cm noise and 0.07 m/s the fit is biased by about as much as the
bootstrap interval of 24 animals over 5 min is wide (tau_p some 10 % short, D_theta high,
lambda_theta less so), the bias shrinking with the noise; the intervals hold sampling error
only.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numba as nb
import numpy as np
from scipy import optimize, special, stats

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
               "along_heading_noise")
_LOG_BOUNDS_LAMBDA = (math.log(1e-2), math.log(1e2))  # 1/s
_LOG_BOUNDS_PERSISTENCE = (math.log(0.1), math.log(1e5))  # s


@nb.njit(cache=True, fastmath=False)
def _segment_log_likelihoods(obs, offsets, dt, speed, lambda_theta, d_theta, sigma,
                             sigma_along, n_init, out):
    """Log-likelihood of each segment (``out`` (n_segments,)), obs (n_rows, 2) the segments
    one after another (NaN rows: missing), offsets (n_segments + 1,)."""
    a = math.exp(-lambda_theta * dt)
    b = (1.0 - a) / lambda_theta  # theta gained per unit L over dt
    c = (dt - b) / lambda_theta / dt  # mean-heading lag over dt per unit L
    q_ll = d_theta / lambda_theta * (1.0 - a * a)
    q_tl = d_theta / lambda_theta ** 2 * (1.0 - a) ** 2
    q_tt = 2.0 * d_theta / lambda_theta ** 2 * (
        dt - 2.0 * (1.0 - a) / lambda_theta + (1.0 - a * a) / (2.0 * lambda_theta))
    step = speed * dt
    var_l = d_theta / lambda_theta
    s2, sa2 = sigma * sigma, sigma_along * sigma_along
    m = np.empty(4)
    p = np.empty((4, 4))
    f = np.eye(4)
    fp = np.empty((4, 4))  # F P in the prediction, then the gain K in its first columns
    h0, h1 = np.empty(4), np.empty(4)
    for s in range(offsets.size - 1):
        j0, j1 = offsets[s], offsets[s + 1]
        r = j0 + n_init
        while r < j1 - 1 and not np.isfinite(obs[r, 0]):
            r += 1
        if r >= j1:
            r = j1 - 1
        dx, dy = obs[r, 0] - obs[j0, 0], obs[r, 1] - obs[j0, 1]
        chord = math.hypot(dx, dy)
        theta0 = math.atan2(dy, dx)
        var_theta = min(2.0 * (s2 + sa2) / max(chord * chord, 1e-300), 4.0) + (
            d_theta / lambda_theta ** 2 * (r - j0) * dt)
        m[0], m[1], m[2], m[3] = obs[j0, 0], obs[j0, 1], theta0, 0.0
        p[:, :] = 0.0
        ex, ey = math.cos(theta0), math.sin(theta0)
        p[0, 0], p[1, 1], p[0, 1] = s2 + sa2 * ex * ex, s2 + sa2 * ey * ey, sa2 * ex * ey
        p[1, 0] = p[0, 1]
        p[2, 2], p[3, 3] = var_theta, var_l
        total = 0.0
        for j in range(j0 + 1, j1):
            # predict
            mid = m[2] + c * m[3]
            # E cos(mid) = e^(-var/2) cos(mean) for a Gaussian mid: without this factor the
            # heading's uncertainty shortens the predicted step and biases the speed low
            shrink = math.exp(-0.5 * (p[2, 2] + 2.0 * c * p[2, 3] + c * c * p[3, 3]))
            cm, sm = shrink * math.cos(mid), shrink * math.sin(mid)
            m[0] += step * cm
            m[1] += step * sm
            m[2] += b * m[3]
            m[3] *= a
            f[0, 2], f[0, 3] = -step * sm, -step * c * sm
            f[1, 2], f[1, 3] = step * cm, step * c * cm
            f[2, 3], f[3, 3] = b, a
            for i in range(4):
                for k in range(4):
                    acc = 0.0
                    for q in range(4):
                        acc += f[i, q] * p[q, k]
                    fp[i, k] = acc
            for i in range(4):
                for k in range(i, 4):
                    acc = 0.0
                    for q in range(4):
                        acc += fp[i, q] * f[k, q]
                    p[i, k] = acc
                    p[k, i] = acc
            p[2, 2] += q_tt
            p[2, 3] += q_tl
            p[3, 2] += q_tl
            p[3, 3] += q_ll
            if not np.isfinite(obs[j, 0]):
                continue
            # update with the observed position
            ex, ey = math.cos(m[2]), math.sin(m[2])
            s00 = p[0, 0] + s2 + sa2 * ex * ex
            s11 = p[1, 1] + s2 + sa2 * ey * ey
            s01 = p[0, 1] + sa2 * ex * ey
            det = s00 * s11 - s01 * s01
            i00, i11, i01 = s11 / det, s00 / det, -s01 / det
            v0, v1 = obs[j, 0] - m[0], obs[j, 1] - m[1]
            if j > r:
                total += -0.5 * (v0 * (i00 * v0 + i01 * v1) + v1 * (i01 * v0 + i11 * v1)
                                 + math.log(det)) - math.log(2.0 * math.pi)
            for i in range(4):  # K = P H^T S^-1, H = [I 0]
                k0 = p[i, 0] * i00 + p[i, 1] * i01
                k1 = p[i, 0] * i01 + p[i, 1] * i11
                fp[i, 0], fp[i, 1] = k0, k1
            for i in range(4):
                m[i] += fp[i, 0] * v0 + fp[i, 1] * v1
            for k in range(4):  # P -= K H P, H P = the first two rows of P
                h0[k], h1[k] = p[0, k], p[1, k]
            for i in range(4):
                for k in range(i, 4):
                    p[i, k] -= fp[i, 0] * h0[k] + fp[i, 1] * h1[k]
                    p[k, i] = p[i, k]
        out[s] = total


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
    not_identified: tuple[str, ...] = ("jv", "omega")  # the pulse: see the pulse estimator
    notes: tuple[str, ...] = field(default_factory=tuple)

    def summary(self) -> dict[str, float | int | str]:
        """Flat values (estimate, low, high of each quantity, then the data used)."""
        out: dict[str, float | int | str] = {}
        for name in ("mean_speed", "swimming_speed", "lambda_theta", "d_theta",
                     "persistence_time", "position_noise", "along_heading_noise"):
            e = getattr(self, name)
            out[name], out[name + "_low"], out[name + "_high"] = e.value, e.low, e.high
        out.update(jv=self.jv, log_likelihood=self.log_likelihood,
                   converged=int(self.converged), bootstrap_replicates=self.bootstrap_replicates)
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

    def per_segment(self, z: np.ndarray) -> np.ndarray:
        speed, persistence, lam, sigma, sigma_along = np.exp(z)
        _segment_log_likelihoods(self.obs, self.offsets, self.dt, speed, lam,
                                 lam * lam / persistence, sigma, sigma_along, self.n_init,
                                 self._out)
        return self._out.copy()

    def objective(self, weights: np.ndarray, bounds: np.ndarray):
        """-log-likelihood (weights per segment) at log-parameters z; outside ``bounds``
        (5, 2) it is the value at the nearest bound plus a steep quadratic."""
        def minus_log_likelihood(z: np.ndarray) -> float:
            inside = np.clip(z, bounds[:, 0], bounds[:, 1])
            value = -float(weights @ self.per_segment(inside))
            value += 1e3 * float(weights @ self.frames) * float(np.sum((z - inside) ** 2))
            return value if math.isfinite(value) else 1e300
        return minus_log_likelihood

    def fit(self, z0: np.ndarray, weights: np.ndarray, bounds: np.ndarray,
            whitening: np.ndarray) -> tuple[np.ndarray, float, bool, str]:
        """(z, log-likelihood, converged, message) maximised from z0 in the coordinates u of
        z = z0 + whitening @ u (where the curvature is near one in every direction)."""
        f = self.objective(weights, bounds)
        res = optimize.minimize(lambda u: f(z0 + whitening @ u), np.zeros(z0.size),
                                method="L-BFGS-B",
                                options={"maxiter": 200, "ftol": 1e-13, "gtol": 1e-3,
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


def _frames_after_start(segment: Segment, n_init: int) -> int:
    obs = np.isfinite(segment.positions[:, 0])
    r = n_init
    while r < segment.n_frames - 1 and not obs[r]:
        r += 1
    return int(obs[min(r, segment.n_frames - 1) + 1:].sum())


def _start_values(segments: list[Segment], dt: float) -> np.ndarray:
    """Log-parameters to start from: speed from 1 s chords, noise from one-frame steps."""
    lag = max(1, round(1.0 / dt))
    chords, steps = [], []
    for s in segments:
        p = s.positions
        if p.shape[0] > lag:
            chords.append(np.hypot(*(p[lag:] - p[:-lag]).T) / (lag * dt))
        steps.append(np.sum((p[1:] - p[:-1]) ** 2, axis=1))
    speed = float(np.nanmedian(np.concatenate(chords))) if chords else 0.1
    msd1 = float(np.nanmean(np.concatenate(steps)))
    sigma = math.sqrt(max(msd1 - (speed * dt) ** 2, 1e-4 * msd1) / 4.0)
    speed = max(speed, 1e-3 * sigma / dt)
    return np.log([speed, 50.0, 1.0, sigma, 0.5 * sigma])


class HeadingDynamics(Estimator):
    """Mean speed, V0 and the heading dynamics (lambda_theta, D_theta, tau_p) of tracked
    animals: settings here, ``compute(tracks)`` fits and returns self, ``result`` holds the
    `HeadingFit`.

    - ``jv``: Jv of the bell's speed profile, for V0 = <V> / (e^-Jv I0(Jv)) (default 1.0).
    - ``n_bootstrap``: bootstrap replicates over animals for the intervals (default 20; more
      narrows the uncertainty of the interval itself). 0: no intervals.
    - ``per_animal``: also fit each animal alone (default True).
    - ``min_seconds``: shortest segment used, in observed time (default 3 s; shorter
      segments are counted in ``result.data``, not used).
    - ``max_gap_seconds``: longest gap bridged inside a segment (default 0.5 s).
    - ``init_seconds``: the chord that sets a segment's starting heading (default 1 s).
    - ``seed``: the bootstrap's random generator."""

    def __init__(self, *, jv: float = 1.0, n_bootstrap: int = 20, per_animal: bool = True,
                 min_seconds: float = 3.0, max_gap_seconds: float = 0.5,
                 init_seconds: float = 1.0, seed: int = 0) -> None:
        if not (jv >= 0 and math.isfinite(jv)):
            raise ValueError(f"jv must be finite and >= 0, got {jv}")
        if n_bootstrap < 0 or n_bootstrap == 1:
            raise ValueError(f"n_bootstrap must be 0 or >= 2, got {n_bootstrap}")
        if not init_seconds < min_seconds:
            raise ValueError(f"init_seconds ({init_seconds}) must be < min_seconds "
                             f"({min_seconds})")
        self.jv, self.n_bootstrap, self.per_animal = float(jv), int(n_bootstrap), per_animal
        self.min_seconds, self.max_gap_seconds = min_seconds, max_gap_seconds
        self.init_seconds, self.seed = init_seconds, seed

    def compute(self, tracks: Tracks) -> HeadingDynamics:
        """Fits ``tracks`` (positions in one length unit, a known frame rate). Raises
        ValueError, naming the problem, for tracks without usable segments."""
        segments, data = split_segments(
            tracks, min_observations=max(3, math.ceil(self.min_seconds * tracks.fps))
            if tracks.fps else 3,
            max_gap_frames=int(self.max_gap_seconds * tracks.fps) if tracks.fps else 0)
        dt = 1.0 / float(tracks.fps)
        n_init = max(1, round(self.init_seconds / dt))
        like = _Likelihood(segments, dt, n_init)
        z0 = _start_values(segments, dt)
        bounds = np.array([(z0[0] - 7.0, z0[0] + 5.0), _LOG_BOUNDS_PERSISTENCE,
                           _LOG_BOUNDS_LAMBDA, (z0[3] - 7.0, z0[3] + 4.0),
                           (z0[3] - 9.0, z0[3] + 4.0)])
        z = like.rough_fit(z0, bounds)
        whitening = like.whitening(z, bounds)
        ones = np.ones(len(segments))
        z, log_likelihood, converged, message = like.fit(z, ones, bounds, whitening)
        notes = []
        boot = []
        n_conv = 0
        animals = np.unique(like.animal)
        if self.n_bootstrap and animals.size < 2:
            notes.append("one animal: no bootstrap interval")
        elif self.n_bootstrap:
            rng = np.random.default_rng(self.seed)
            for _ in range(self.n_bootstrap):
                draw = rng.choice(animals, animals.size, replace=True)
                counts = np.bincount(np.searchsorted(animals, draw), minlength=animals.size)
                weights = counts[np.searchsorted(animals, like.animal)].astype(np.float64)
                z_b, _, ok, _ = like.fit(z, weights, bounds, whitening)
                n_conv += ok
                boot.append(z_b)
        per_animal = (self._per_animal(segments, like, tracks, z, bounds, whitening)
                      if self.per_animal else ())
        self._result = _assemble(
            z, np.array(boot).reshape(-1, len(_PARAMETERS)), self.jv, tracks.units, data,
            per_animal, (log_likelihood, converged, message), int(like.frames.sum()), n_conv,
            tuple(notes))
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
            speed, persistence, lam, sigma, _ = np.exp(z_a)
            fits.append(AnimalFit(
                animal=int(tracks.ids[a]), segments=int(mine.frames.size),
                observed_frames=int(mine.frames.sum()), mean_speed=float(speed),
                lambda_theta=float(lam), d_theta=float(lam * lam / persistence),
                persistence_time=float(persistence), position_noise=float(sigma),
                log_likelihood=log_likelihood, converged=ok))
        return tuple(fits)


def _assemble(z: np.ndarray, boot: np.ndarray, jv: float, units: str, data: DataUsed,
              per_animal: tuple[AnimalFit, ...], pooled: tuple[float, bool, str],
              frames: int, n_conv: int, notes: tuple[str, ...]) -> HeadingFit:
    # log-parameter rows: speed, tau_p, lambda, sigma, sigma_a; D_theta = 2 log lambda - log tau
    def derived(v):
        return np.stack([v[..., 0], v[..., 1], v[..., 2], 2 * v[..., 2] - v[..., 1],
                         v[..., 3], v[..., 4]], axis=-1)

    point = derived(z)
    if boot.shape[0] >= 2:
        spread = derived(boot).std(axis=0, ddof=1)
        t = stats.t.ppf(0.5 + CONFIDENCE / 2, boot.shape[0] - 1)
    else:
        spread, t = np.full(point.shape, np.nan), math.nan

    def estimate(i: int, factor: float = 1.0) -> Estimate:
        return Estimate(float(factor * math.exp(point[i])),
                        float(factor * math.exp(point[i] - t * spread[i])),
                        float(factor * math.exp(point[i] + t * spread[i])))

    profile_mean = float(special.i0e(jv))  # e^-Jv I0(Jv): the time mean of beta
    return HeadingFit(
        mean_speed=estimate(0), swimming_speed=estimate(0, 1.0 / profile_mean),
        lambda_theta=estimate(2), d_theta=estimate(3), persistence_time=estimate(1),
        position_noise=estimate(4), along_heading_noise=estimate(5), jv=jv, units=units,
        data=data, per_animal=per_animal, log_likelihood=pooled[0],
        log_likelihood_frames=frames, converged=pooled[1], message=pooled[2],
        bootstrap_replicates=int(boot.shape[0]),
        bootstrap_converged=n_conv, notes=notes)
