"""Stochastic Heun for dX = f(X) dt + g dW with additive noise (g constant per state row).

The integrator knows nothing of jellyfish: it combines drifts the caller evaluates, row by row
of a state array (SIMD loops). One step:
    predictor  X~ = X + f(X) dt + g dW
    corrector  X' = X + (f(X) + f(X~)) dt / 2 + g dW
with the same Wiener increment dW in both stages (Heun for Stratonovich/additive noise;
with additive noise it is also the Ito Heun scheme, weak order 2, strong order 1).
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np


def noise_rows(diffusion: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """The state rows with a non-zero amplitude g, and their g sqrt(dt)."""
    rows = np.flatnonzero(diffusion)
    return rows, diffusion[rows] * math.sqrt(dt)


@nb.njit(cache=True)
def draw_increments(rng, amplitude, out, column):
    """g dW of one step into ``out`` (k, N): ``amplitude`` (k,) times standard normals of the
    numpy Generator ``rng``, row by row, agent by agent, agent a's into column
    ``column[a]``. numba's Generator gives the numbers numpy's would, in this order, at a
    third of the cost: the stream depends only on the seed, and each agent's noise does not
    depend on where it is stored."""
    for r in range(out.shape[0]):
        o = out[r]
        for a in range(o.shape[0]):
            o[column[a]] = rng.standard_normal() * amplitude[r]


@nb.njit(cache=True, error_model="numpy", inline="always")
def _add_increments(rows, increments, out):
    """out[rows[r]] += increments[r]: the g dW of the noisy state rows."""
    for r in range(rows.shape[0]):
        o, dw = out[rows[r]], increments[r]
        for j in range(o.shape[0]):
            o[j] += dw[j]


@nb.njit(cache=True, error_model="numpy")
def predict(state, drift0, dt, rows, increments, out):
    """X~ = X + f(X) dt + g dW into ``out``; ``increments`` (k, N) drive the state ``rows``."""
    for v in range(state.shape[0]):
        x, f, o = state[v], drift0[v], out[v]
        for j in range(x.shape[0]):
            o[j] = x[j] + f[j] * dt
    _add_increments(rows, increments, out)


@nb.njit(cache=True, error_model="numpy")
def correct(state, drift0, drift1, dt, rows, increments, out):
    """X' = X + (f(X) + f(X~)) dt / 2 + g dW into ``out``, with the predictor's increments."""
    half_dt = 0.5 * dt
    for v in range(state.shape[0]):
        x, f0, f1, o = state[v], drift0[v], drift1[v], out[v]
        for j in range(x.shape[0]):
            o[j] = x[j] + (f0[j] + f1[j]) * half_dt
    _add_increments(rows, increments, out)
