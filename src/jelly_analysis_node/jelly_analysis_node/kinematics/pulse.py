"""The bell pulse from tracked animals: its angular frequency Omega and the pulse shape J_v.

Model (MODEL.md "Agents"): the swimming speed is V = V0 beta(varphi), beta = exp(J_v (cos
varphi - 1)), d varphi/dt = Omega, so V = V0 e^-J_v (I0(J_v) + 2 sum_n I_n(J_v) cos(n varphi)):
a mean and harmonics of Omega whose first one relative to the mean is 2 I1(J_v)/I0(J_v),
a ratio that rises monotonically from 0 (J_v = 0) to 2 (J_v -> inf) and so identifies J_v.

Estimator (:class:`BellPulse`):

1. Per animal, segments between id switches and long gaps (`segments.split_segments`); short gaps
   stay inside a segment as missing frames.
2. The swimming velocity along the heading: u_k = (x_{k+1} - x_k) / dt . e_k, where e_k is
   the direction of the displacement over ``heading_window`` around the step, from frames
   that share no position with the step (so its noise does not bias u_k). A velocity from
   one frame's displacement is the speed's mean over that frame: harmonic n reaches u
   multiplied by sinc(n Omega dt / 2), which step 5 divides out.
3. Windows of ``window`` s, each with its own mean and its own pulse phase (every animal's
   phase is its own; a real animal's drifts). A pooled periodogram P(f) = sum over windows
   of the variance a sinusoid at f explains beyond the window mean (least squares on the
   observed samples, so missing frames need no filling).
4. Significance: P(f) over its local background B(f), a power law fitted beside f (the
   noise is not white: finite differences of tracker noise rise as f^2, a wandering
   heading falls with f). With W windows and no pulse, P/B is near chi^2_2W / 2W; the peak
   is a pulse if it exceeds that law's 1 - ``false_alarm`` / M quantile, M being the number
   of independent frequencies scanned, and MIN_PEAK_TO_BACKGROUND. Otherwise nothing is
   identified (a fish's constant speed, or a pulse too weak for the noise). The scan stops
   below the Nyquist frequency: a pulse above it would show at its alias, which no
   spectrum of the frames tells from a slower pulse (jellyfish bells pulse below 2 Hz).
5. Omega = 2 pi f at the refined peak. J_v from rho = |a1| / (mean sinc(Omega dt / 2)),
   pooled over windows as sqrt(sum n_w Re(a1_w' a1_w''*) / sum n_w mean_w' mean_w''), where
   ' and '' are the window's two halves fitted apart with one time origin: their noise is
   independent, so the cross products carry no noise bias (|a1|^2 of one fit would), and a
   heading error that shrinks the speed along it shrinks mean and a1 alike. J_v solves 2 I1(J_v) / I0(J_v) = rho. Not identified when the second harmonic would lie
   above the Nyquist frequency or rho is outside (0, 2).

Intervals: 95 %, percentile bootstrap over animals (all windows of an animal resampled
together, since an animal's windows share its pulse phase and speed).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy import optimize, special, stats

from jelly_analysis_node.kinematics.segments import (
    Estimator,
    Segment,
    heading_window_segments,
    percentile_interval,
    position_noise,
)
from jelly_analysis_node.tracking import Tracks

#: Highest pulse frequency searched by default [Hz]: jellyfish bells pulse below about 2 Hz.
DEFAULT_MAX_FREQUENCY = 5.0
#: The least peak-to-background ratio taken as a pulse whatever the chi^2 test says: the test
#: assumes independent, stationary noise, and a wandering heading's spectrum (tracks of
#: constant speed) reaches 1.3 to 1.9 where its 1 % level is 1.26.
MIN_PEAK_TO_BACKGROUND = 3.0


@dataclass(frozen=True)
class PulseEstimate:
    """The bell pulse fitted to a recording; NaN estimates and intervals when not identified."""

    omega: float  # Omega [rad/s]
    omega_interval: tuple[float, float]
    omega_identified: bool
    jv: float  # J_v [1]
    jv_interval: tuple[float, float]
    jv_identified: bool
    first_harmonic_ratio: float  # rho = 2 I1(J_v)/I0(J_v), frame averaging removed
    peak_to_background: float  # P/B at the peak
    detection_threshold: float  # P/B a pulse must exceed
    frame_interval: float  # dt [s]
    position_noise: float  # sigma of the tracker's position noise, from second differences [m]
    n_animals: int  # animals with at least one window used
    n_segments: int
    n_windows: int
    n_samples: int  # velocity samples in the windows
    duration_used: float  # sum of window lengths [s]
    reason: str = ""  # why something is not identified
    notes: tuple[str, ...] = field(default_factory=tuple)


def _sinc(x: float) -> float:
    return 1.0 if x == 0 else math.sin(x) / x


def harmonic_ratio(jv: float) -> float:
    """rho(J_v) = 2 I1(J_v) / I0(J_v): first speed harmonic over the mean speed."""
    return float(2.0 * special.i1e(jv) / special.i0e(jv))


def jv_from_ratio(rho: float) -> float:
    """The J_v with 2 I1(J_v)/I0(J_v) = rho; NaN outside (0, 2)."""
    if not (0.0 < rho < 2.0):
        return math.nan
    hi = 1.0
    while harmonic_ratio(hi) < rho:
        hi *= 2.0
        if hi > 1e6:
            return math.nan
    return float(optimize.brentq(lambda j: harmonic_ratio(j) - rho, 0.0, hi, xtol=1e-10))


@dataclass
class _Window:
    animal: int
    time: np.ndarray  # (n,) sample times [s]
    speed: np.ndarray  # (n,) velocity along the heading [m/s]


class BellPulse(Estimator):
    """Omega and J_v of the bell pulse from tracks (see the module doc for the estimator).

    Args:
        window: length of the windows with their own mean and pulse phase [s] (default 20).
        heading_window: span of the displacement that gives the heading [s] (default 2).
        min_frequency: lowest pulse frequency searched [Hz] (default 0.2).
        max_frequency: highest [Hz] (default DEFAULT_MAX_FREQUENCY or 0.95 of the Nyquist
            frequency, whichever is lower).
        max_gap: longest run of missing frames kept inside a segment [s] (default 1).
        false_alarm: chance that noise alone is reported as a pulse (default 0.01).
        n_bootstrap: bootstrap resamples over animals (default 300).
        seed: of the bootstrap.

    Example::

        pulse = BellPulse().compute(tracks)
        pulse.result.omega, pulse.result.omega_interval, pulse.result.jv_identified
    """

    def __init__(self, *, window: float = 20.0, heading_window: float = 2.0,
                 min_frequency: float = 0.2, max_frequency: float | None = None,
                 max_gap: float = 1.0, false_alarm: float = 0.01, n_bootstrap: int = 300,
                 seed: int = 0) -> None:
        if not (window > 0 and heading_window > 0 and min_frequency > 0 and max_gap >= 0):
            raise ValueError("window, heading_window and min_frequency must be positive and "
                             "max_gap >= 0")
        if not 0 < false_alarm < 1:
            raise ValueError(f"false_alarm must be in (0, 1), got {false_alarm}")
        self.window = float(window)
        self.heading_window = float(heading_window)
        self.min_frequency = float(min_frequency)
        self.max_frequency = None if max_frequency is None else float(max_frequency)
        self.max_gap = float(max_gap)
        self.false_alarm = float(false_alarm)
        self.n_bootstrap = int(n_bootstrap)
        self.seed = int(seed)

    def compute(self, tracks: Tracks) -> BellPulse:
        """Fits the pulse to ``tracks`` (calibrated to metres, with a frame rate)."""
        dt, half, segments = heading_window_segments(
            tracks, "the bell-pulse fit", self.heading_window, self.max_gap, 2, 3)
        sigma = position_noise(tracks)
        windows = self._windows(tracks, segments, half, dt, sigma)
        nyquist = 0.5 / dt
        f_max = self.max_frequency or min(0.95 * nyquist, DEFAULT_MAX_FREQUENCY)
        empty = {"frame_interval": dt, "position_noise": sigma, "n_segments": len(segments)}
        if not windows:
            self._result = _not_identified(
                "no window of usable heading-aligned velocities (tracks too short, too "
                "gappy or animals not moving)", **empty)
            return self
        step = 1.0 / (4.0 * self.window)
        # The scan reaches below the searched band, so the background at its low end is
        # fitted on both sides.
        freqs = np.arange(self.min_frequency / 2, f_max + step / 2, step)
        power = _periodograms(windows, freqs)  # (W, F)
        total = power.sum(axis=0)
        ratio = total / _local_background(freqs, total, exclude=3.0 / self.window)
        ratio[freqs < self.min_frequency] = np.nan
        n_windows = len(windows)
        independent = max(1.0, (freqs[-1] - self.min_frequency) * self.window)
        dof = 2 * n_windows
        # The background is a mean of log P: exp(E log X) of X ~ chi^2_dof / dof.
        log_mean = math.exp(special.digamma(dof / 2) - math.log(dof / 2))
        threshold = max(MIN_PEAK_TO_BACKGROUND,
                        float(stats.chi2.isf(self.false_alarm / independent, dof) / dof
                              / log_mean))
        peak = int(np.nanargmax(ratio))
        animals = np.array([w.animal for w in windows])
        used = {"frame_interval": dt, "position_noise": sigma, "n_segments": len(segments),
                "n_animals": int(np.unique(animals).size), "n_windows": n_windows,
                "n_samples": int(sum(w.time.size for w in windows)),
                "duration_used": float(sum(w.time[-1] - w.time[0] + dt for w in windows)),
                "peak_to_background": float(ratio[peak]), "detection_threshold": threshold}
        if not ratio[peak] > threshold:
            self._result = _not_identified(
                f"no significant peak in the speed spectrum between {self.min_frequency:.3g} and "
                f"{freqs[-1]:.3g} Hz (peak/background {ratio[peak]:.3g}, threshold "
                f"{threshold:.3g}): no pulse the frame rate resolves", **used)
            return self
        fine = np.linspace(freqs[peak] - 2 * step, freqs[peak] + 2 * step, 41)
        fine_power = _periodograms(windows, fine)
        rng = np.random.default_rng(self.seed)
        ids = np.unique(animals)
        member = [np.nonzero(animals == a)[0] for a in ids]

        f0 = _parabolic_peak(fine, fine_power.sum(axis=0))

        def estimate(sel: np.ndarray) -> tuple[float, float]:
            # rho of a replicate at the whole recording's Omega: the fits stay linear.
            f = _parabolic_peak(fine, fine_power[sel].sum(axis=0))
            return f, self._ratio(windows, sel, 2 * math.pi * f0, dt)

        everything = np.arange(n_windows)
        rho = self._ratio(windows, everything, 2 * math.pi * f0, dt)
        boot = np.empty((self.n_bootstrap, 2))
        for b in range(self.n_bootstrap):
            pick = rng.integers(0, ids.size, ids.size)
            boot[b] = estimate(np.concatenate([member[p] for p in pick]))
        omega = 2 * math.pi * f0
        omega_interval = tuple(2 * math.pi * v for v in percentile_interval(boot[:, 0]))
        jv_ok = 2.0 * f0 < nyquist
        reason = ""
        jv = math.nan
        jv_interval = (math.nan, math.nan)
        if not jv_ok:
            reason = (f"J_v not identified: the second harmonic {2 * f0:.3g} Hz is above the "
                      f"Nyquist frequency {nyquist:.3g} Hz")
        else:
            jv = jv_from_ratio(rho)
            lo, hi = percentile_interval(boot[:, 1])
            jv_interval = (jv_from_ratio(lo) if lo > 0 else 0.0,
                           jv_from_ratio(hi) if hi < 2 else math.inf)
            jv_ok = math.isfinite(jv)
            if not jv_ok:
                reason = f"J_v not identified: harmonic ratio {rho:.3g} outside (0, 2)"
        self._result = PulseEstimate(
            omega=omega, omega_interval=omega_interval, omega_identified=True,
            jv=jv, jv_interval=jv_interval, jv_identified=bool(jv_ok),
            first_harmonic_ratio=rho, reason=reason, **used)
        return self

    def _windows(self, tracks: Tracks, segments: list[Segment], half: int, dt: float,
                 sigma: float) -> list[_Window]:
        out = []
        per_window = max(4, round(self.window / dt))
        # The heading's displacement must stand well above the noise of its two ends.
        min_shift = 4.0 * math.sqrt(2.0) * sigma if math.isfinite(sigma) else 0.0
        for seg in segments:
            p = tracks.positions[seg.start:seg.stop, seg.animal]
            n = p.shape[0]
            ok = np.isfinite(p[:, 0])
            k = np.arange(n)
            filled = np.column_stack([np.interp(k, k[ok], p[ok, c]) for c in range(2)])
            step = (p[1:] - p[:-1]) / dt  # (n-1, 2); NaN unless both frames observed
            j = np.arange(n - 1)
            before, after = j - half, j + 1 + half
            inside = (before >= 0) & (after < n)
            j, before, after = j[inside], before[inside], after[inside]
            shift = filled[after] - filled[before]
            length = np.hypot(shift[:, 0], shift[:, 1])
            good = np.isfinite(step[j, 0]) & (length > max(min_shift, 1e-12))
            j, shift, length = j[good], shift[good], length[good]
            speed = (step[j] * shift).sum(axis=1) / length
            time = (seg.start + j + 0.5) * dt
            for start in range(0, n, per_window):
                sel = (j >= start) & (j < start + per_window)
                if sel.sum() >= per_window // 2:
                    out.append(_Window(seg.animal, time[sel], speed[sel]))
        return out

    def _ratio(self, windows: list[_Window], sel: np.ndarray, omega: float,
               dt: float) -> float:
        """rho pooled over the windows ``sel`` (repeats allowed) at ``omega``: |a1|^2 and
        the mean^2 as cross products of the window's two halves, fitted apart with one time
        origin, so that their independent noise adds nothing on average."""
        num = den = 0.0
        for w in sel:
            win = windows[w]
            t = win.time - win.time[0]
            halves = t < 0.5 * (t[-1] + dt)
            fits = []
            for half in (halves, ~halves):
                th = t[half]
                design = np.column_stack([np.ones_like(th), np.cos(omega * th),
                                          np.sin(omega * th), np.cos(2 * omega * th),
                                          np.sin(2 * omega * th)])
                fits.append(np.linalg.lstsq(design, win.speed[half], rcond=None)[0])
            (a, b) = fits
            n = t.size
            num += n * (a[1] * b[1] + a[2] * b[2])
            den += n * a[0] * b[0]
        if den <= 0:
            return math.nan
        return math.sqrt(max(num, 0.0) / den) / _sinc(omega * dt / 2.0)


def _periodograms(windows: list[_Window], freqs: np.ndarray) -> np.ndarray:
    """(W, F): per window and frequency, the sum of squares a sinusoid explains beyond
    the window's mean (about n |a|^2 / 2 for a fitted amplitude a)."""
    power = np.empty((len(windows), freqs.size))
    for w, win in enumerate(windows):
        t = win.time - win.time.mean()
        y = win.speed - win.speed.mean()
        for lo in range(0, freqs.size, 256):
            phase = 2 * math.pi * np.outer(freqs[lo:lo + 256], t)
            c, s = np.cos(phase), np.sin(phase)
            c -= c.mean(axis=1, keepdims=True)
            s -= s.mean(axis=1, keepdims=True)
            cc, ss, cs = (c * c).sum(1), (s * s).sum(1), (c * s).sum(1)
            yc, ys = c @ y, s @ y
            det = cc * ss - cs * cs
            a = (ss * yc - cs * ys) / det
            b = (cc * ys - cs * yc) / det
            power[w, lo:lo + 256] = a * yc + b * ys
    return power


def _local_background(freqs: np.ndarray, values: np.ndarray, exclude: float) -> np.ndarray:
    """The smooth level of a spectrum at each f: a parabola in log-log fitted to
    ``values`` over |f' - f| <= max(f/3, 4 exclude), leaving out |f' - f| < exclude, so that
    the slope and the bend of the noise (white position noise rises as f^2, a wandering
    heading falls) are followed but a narrow line is not."""
    logf, logv = np.log(freqs), np.log(np.maximum(values, 1e-300))
    out = np.empty_like(values)
    for k, f in enumerate(freqs):
        offset = np.abs(freqs - f)
        sel = (offset <= max(f / 3.0, 4.0 * exclude)) & (offset >= exclude)
        if sel.sum() < 4:
            out[k] = np.median(values)
            continue
        out[k] = math.exp(np.polyfit(logf[sel] - logf[k], logv[sel], 2)[-1])
    return out


def _parabolic_peak(freqs: np.ndarray, values: np.ndarray) -> float:
    k = int(np.argmax(values))
    if k == 0 or k == freqs.size - 1:
        return float(freqs[k])
    y0, y1, y2 = values[k - 1], values[k], values[k + 1]
    denom = y0 - 2 * y1 + y2
    shift = 0.5 * (y0 - y2) / denom if denom < 0 else 0.0
    return float(freqs[k] + shift * (freqs[1] - freqs[0]))


def _not_identified(reason: str, **used) -> PulseEstimate:
    nan2 = (math.nan, math.nan)
    fields = {"n_animals": 0, "n_windows": 0, "n_samples": 0, "duration_used": 0.0,
              "peak_to_background": math.nan, "detection_threshold": math.nan}
    fields.update(used)
    return PulseEstimate(omega=math.nan, omega_interval=nan2, omega_identified=False,
                         jv=math.nan, jv_interval=nan2, jv_identified=False,
                         first_harmonic_ratio=math.nan, reason=reason, **fields)
