"""Statistics over time and over runs (paper "Statistical Analysis"; MODEL.md "Statistics").

The paper's chain for a plotted series q(t), as implemented by ``jelly_analysis_node.analyze``:

1. per run, R and Hex are divided by their value near t = 0 (:func:`normalise_by_initial`);
2. the runs are averaged (:func:`ensemble`), with the spread between runs alongside;
3. the ensemble mean is smoothed with a Gaussian kernel of 20 s (:func:`gaussian_smooth`);
4. the extremes R_min, Hex_max, Phi_max and their times tau* are read off the smoothed
   ensemble mean (:func:`extreme`).

The cluster-size distribution is averaged over a time window (default 30-200 s, the paper's
"maintenance of clusters" phase) with :func:`windowed_distribution` and over the time bins of
:func:`time_bins` for rho_c(K, t); density maps with :func:`time_average`. All functions take
plain arrays; times are in seconds.
"""

from __future__ import annotations

import warnings

import numpy as np
from scipy.ndimage import convolve1d

SMOOTHING_WINDOW = 20.0  # [s], the paper's kernel smoother
NORMALISATION_SPAN = 5.0  # [s], "the value near t = 0": mean over the first 5 s
CSD_WINDOW = (30.0, 200.0)  # [s], the paper's cluster-maintenance window
CSD_TIME_BINS = 200  # about this many time bins for rho_c(K, t) (paper Fig. 4b)
KERNEL_TRUNCATE = 4.0  # Gaussian cut at 4 standard deviations (weight < 3.4e-4)


def gaussian_smooth(values: np.ndarray, times: np.ndarray, window: float = SMOOTHING_WINDOW,
                    axis: int = -1) -> np.ndarray:
    """Gaussian kernel smoother (Nadaraya-Watson) along ``axis``.

    q_s(t) = sum_k w(t - t_k) q(t_k) / sum_k w(t - t_k), w(s) = exp(-s^2 / (2 window^2)).

    ``window`` [s] is the kernel's standard deviation: the paper cites Hastie et al. (2009),
    where for the Gaussian kernel "the standard deviation plays the role of the window size".
    Being a weighted average it does not sag at the ends of the series, and NaN samples
    (undefined frames) are skipped rather than spread. The kernel is cut at 4 window
    widths. Uniform sampling is convolved; irregular sampling is summed directly.
    ``window`` <= 0 returns a copy.

    Args:
        values: (..., T, ...) samples; T along ``axis``.
        times: (T,) increasing sample times [s].
    """
    values = np.asarray(values, dtype=np.float64)
    times = np.asarray(times, dtype=np.float64)
    if values.shape[axis] != times.size:
        raise ValueError(f"{times.size} times for {values.shape[axis]} samples")
    if window <= 0 or times.size < 2:
        return values.copy()
    finite = np.isfinite(values)
    filled = np.where(finite, values, 0.0)
    steps = np.diff(times)
    if np.all(steps > 0) and np.ptp(steps) <= 1e-6 * steps.mean():
        sigma = window / steps.mean()
        half = int(np.ceil(KERNEL_TRUNCATE * sigma))
        kernel = np.exp(-0.5 * (np.arange(-half, half + 1) / sigma) ** 2)
        weighted = convolve1d(filled, kernel, axis=axis, mode="constant", cval=0.0)
        weight = convolve1d(finite.astype(np.float64), kernel, axis=axis, mode="constant",
                            cval=0.0)
    else:
        moved_v = np.moveaxis(filled, axis, -1)
        moved_f = np.moveaxis(finite.astype(np.float64), axis, -1)
        weighted = np.empty_like(moved_v)
        weight = np.empty_like(moved_v)
        reach = KERNEL_TRUNCATE * window
        rows = 256
        for start in range(0, times.size, rows):
            t_out = times[start:start + rows]
            lo = np.searchsorted(times, t_out[0] - reach, side="left")
            hi = np.searchsorted(times, t_out[-1] + reach, side="right")
            kernel = np.exp(-0.5 * ((t_out[:, None] - times[None, lo:hi]) / window) ** 2)
            kernel[np.abs(t_out[:, None] - times[None, lo:hi]) > reach] = 0.0  # as uniform
            weighted[..., start:start + rows] = moved_v[..., lo:hi] @ kernel.T
            weight[..., start:start + rows] = moved_f[..., lo:hi] @ kernel.T
        weighted = np.moveaxis(weighted, -1, axis)
        weight = np.moveaxis(weight, -1, axis)
    # No finite sample within the kernel's reach (4 sigma): undefined, not zero.
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(weight > 1e-9, weighted / weight, np.nan)


def normalise_by_initial(values: np.ndarray, times: np.ndarray,
                         span: float = NORMALISATION_SPAN) -> tuple[np.ndarray, np.ndarray]:
    """Divide each series by its value near t = 0.

    The reference is the mean of the finite samples with t <= t_0 + ``span`` (t_0 the first
    sample time): a few frames average out frame noise while the swarm is still in its
    initial state. If none is finite there, the first finite sample is used.

    Args:
        values: (..., T) series along the last axis.
        times: (T,) sample times [s].
    Returns:
        (normalised (..., T), reference (...)).
    """
    values = np.asarray(values, dtype=np.float64)
    times = np.asarray(times, dtype=np.float64)
    early = values[..., times <= times[0] + span]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        reference = np.nanmean(early, axis=-1)
    missing = ~np.isfinite(reference)
    if np.any(missing):
        finite = np.isfinite(values)
        first = np.argmax(finite, axis=-1)
        fallback = np.take_along_axis(values, first[..., None], axis=-1)[..., 0]
        reference = np.where(missing & finite.any(axis=-1), fallback, reference)
    with np.errstate(invalid="ignore", divide="ignore"):
        normalised = values / reference[..., None]
    return normalised, reference


def ensemble(values: np.ndarray, axis: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Mean over runs (the paper's overbar), spread and number of runs with a value.

    NaN entries (a run without that frame, an undefined measure) are left out. The spread is
    the sample standard deviation between runs (ddof = 1), NaN with fewer than two runs.

    Returns:
        (mean, spread, count), each ``values`` without ``axis``.
    """
    values = np.asarray(values, dtype=np.float64)
    count = np.isfinite(values).sum(axis=axis)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        mean = np.nanmean(values, axis=axis)
        spread = np.nanstd(values, axis=axis, ddof=1)
    spread = np.where(count >= 2, spread, np.nan)
    return mean, spread, count


def extreme(times: np.ndarray, series: np.ndarray, kind: str,
            window: tuple[float, float] | None = None) -> tuple[float, float]:
    """The minimum (``kind="min"``) or maximum (``"max"``) of a series and its time.

    Used on the smoothed ensemble mean: R_min = R(tau*_R), Hex_max, Phi_max = Phi(tau*_Phi).
    ``window`` = (t0, t1) [s] restricts the search (inclusive). (NaN, NaN) if no sample is
    finite."""
    if kind not in ("min", "max"):
        raise ValueError(f"kind must be 'min' or 'max', got {kind!r}")
    times = np.asarray(times, dtype=np.float64)
    series = np.asarray(series, dtype=np.float64)
    usable = np.isfinite(series)
    if window is not None:
        usable &= (times >= window[0]) & (times <= window[1])
    if not usable.any():
        return np.nan, np.nan
    candidates = np.where(usable, series, np.inf if kind == "min" else -np.inf)
    k = int(np.argmin(candidates) if kind == "min" else np.argmax(candidates))
    return float(series[k]), float(times[k])


def in_window(times: np.ndarray, window: tuple[float, float] | None) -> np.ndarray:
    """(T,) bool: samples with t0 <= t <= t1 (all of them for ``window`` None)."""
    times = np.asarray(times, dtype=np.float64)
    if window is None:
        return np.ones(times.size, dtype=bool)
    t0, t1 = window
    if t1 < t0:
        raise ValueError(f"window end {t1} s is before its start {t0} s")
    return (times >= t0) & (times <= t1)


def windowed_distribution(size_counts: np.ndarray, times: np.ndarray,
                          window: tuple[float, float] | None = CSD_WINDOW) -> np.ndarray:
    """Cluster-size distribution rho_c(K) averaged over a time window (and runs).

    Each frame's counts are first made a distribution over clusters (fraction of clusters of
    size K), then the frames in the window are averaged, every frame (of every run) weighted
    equally; frames without clusters are skipped.

    Args:
        size_counts: (..., T, K) number of clusters of size K (index K) per frame; leading
            axes (runs) are averaged too.
        times: (T,) frame times [s].
    Returns:
        (K,) rho_c(K); NaN if the window holds no frame with clusters.
    """
    counts = np.asarray(size_counts, dtype=np.float64)
    counts = counts[..., in_window(times, window), :]
    counts = counts.reshape(-1, counts.shape[-1])
    clusters = counts.sum(axis=-1)
    frames = counts[clusters > 0] / clusters[clusters > 0, None]
    if frames.shape[0] == 0:
        return np.full(counts.shape[-1], np.nan)
    return frames.mean(axis=0)


def time_bins(times: np.ndarray, n_bins: int = CSD_TIME_BINS
              ) -> tuple[np.ndarray, np.ndarray, float]:
    """Consecutive time bins of a whole number m of frames, m dt about (t_end - t0) / n_bins.

    A bin spans [t0 - dt/2 + k w, t0 - dt/2 + (k + 1) w), w = m dt (dt the median frame
    interval, w >= dt), so each frame lies mid-bin (no edge rounding) and bins that start at
    a window's first frame and end at its last hold exactly the window's frames.

    Returns:
        (bin index of each frame (T,), bin centres (B,) [s], bin width w [s]).
    """
    times = np.asarray(times, dtype=np.float64)
    if times.size == 0:
        return np.empty(0, dtype=np.intp), np.empty(0), 1.0
    dt = float(np.median(np.diff(times))) if times.size > 1 else 1.0
    span = float(times[-1] - times[0])
    width = dt * max(1, round(span / n_bins / dt))
    start = times[0] - dt / 2
    index = np.floor((times - start) / width).astype(np.intp)
    centres = start + (np.arange(index[-1] + 1) + 0.5) * width
    return index, centres, width


def windowed_mean(values: np.ndarray, times: np.ndarray,
                  window: tuple[float, float] | None = CSD_WINDOW) -> tuple[float, float]:
    """Mean and standard deviation over the frames (and runs) in a time window, e.g. the
    paper's average cluster size N-bar and its sigma-bar over 30-200 s.

    Args:
        values: (..., T) series; leading axes (runs) are pooled.
    """
    picked = np.asarray(values, dtype=np.float64)[..., in_window(times, window)]
    picked = picked[np.isfinite(picked)]
    if picked.size == 0:
        return np.nan, np.nan
    return float(picked.mean()), float(picked.std())


def time_average(frames: np.ndarray, times: np.ndarray,
                 window: tuple[float, float] | None = None) -> np.ndarray:
    """Average of per-frame maps over a time window, e.g. the density map rho-bar(x).

    Args:
        frames: (T, ...) one map per frame.
    Returns:
        (...) the mean over the frames in the window (NaN if there is none).
    """
    picked = np.asarray(frames, dtype=np.float64)[in_window(times, window)]
    if picked.shape[0] == 0:
        return np.full(picked.shape[1:], np.nan)
    return picked.mean(axis=0)
