"""Stochastic Heun for dX = f(X) dt + g dW with additive noise (g constant per state row).

The integrator knows nothing of jellyfish: it combines drifts the caller evaluates, one
component at a time, so that the stepper can fuse the scheme into its loop over agents. One step:
    predictor  X~ = X + f(X) dt + g dW
    corrector  X' = X + (f(X) + f(X~)) dt / 2 + g dW
with the same Wiener increment dW in both stages (Heun for Stratonovich/additive noise;
with additive noise it is also the Ito Heun scheme, weak order 2, strong order 1).
"""

from __future__ import annotations

import numba as nb
import numpy as np


def wiener_increments(rng: np.random.Generator, diffusion: np.ndarray, dt: float,
                      n_steps: int, n: int) -> tuple[np.ndarray, np.ndarray]:
    """g dW for ``n_steps`` steps of ``n`` particles: (rows, increments) with ``rows`` the
    state rows whose amplitude g is non-zero and ``increments`` (n_steps, len(rows), n).
    Drawn in one vectorised call, in a fixed order, so the stream depends only on the seed."""
    rows = np.flatnonzero(diffusion)
    dw = rng.standard_normal((n_steps, rows.size, n))
    dw *= (diffusion[rows] * np.sqrt(dt))[None, :, None]
    return rows, dw


@nb.njit(cache=True, error_model="numpy", inline="always")
def heun_predict(value, drift0, dt, noise):
    """X~ = X + f(X) dt + g dW, for one component (``noise`` = its g dW)."""
    return value + drift0 * dt + noise


@nb.njit(cache=True, error_model="numpy", inline="always")
def heun_correct(value, drift0, drift1, dt, noise):
    """X' = X + (f(X) + f(X~)) dt / 2 + g dW, for one component."""
    return value + (drift0 + drift1) * (0.5 * dt) + noise
