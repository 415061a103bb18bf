"""Stochastic Heun for dX = f(X) dt + g dW with additive noise (g constant per state row).

The integrator knows nothing of jellyfish: it combines drifts the caller evaluates, row by row
of a state array (SIMD loops). The caller evaluates f for the leading rows only; the rest are
affine, f_v = a_v X_v + b_v with constants (``affine`` (2, n_rows): a, b), which the
integrator evaluates itself: no drift rows to write and read back for them. One step:
    predictor  X~ = X + f(X) dt + g dW
    corrector  X' = X + (f(X) + f(X~)) dt / 2 + g dW
with the same Wiener increment dW in both stages (Heun for Stratonovich/additive noise;
with additive noise it is also the Ito Heun scheme, weak order 2, strong order 1).
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

from jelly_sim_node.physics.elementary import FMA
from jelly_sim_node.physics.philox import normal_pair, words


def noise_rows(diffusion: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """The state rows with a non-zero amplitude g, and their g sqrt(dt)."""
    rows = np.flatnonzero(diffusion)
    return rows, diffusion[rows] * math.sqrt(dt)


@nb.njit(cache=True, error_model="numpy", fastmath=FMA)
def draw_increments(key, step, amplitude, out, slot_agent, ahead, lo, hi):
    """g dW of step number ``step`` into slots [lo, hi) of ``out`` (k, N): ``amplitude`` (k,)
    times standard normal numbers, that of agent a, row r stored in its slot s
    (``slot_agent[s]`` = a).

    The numbers are counter-based (philox.py): a function of the key (2,) and (a, r, step)
    alone, so each agent's noise does not depend on where it is stored, how a run is cut
    into calls, or the order of the draws. One Philox block gives two normals: the block of
    (a, r, m) serves steps 2m (its cosine) and 2m + 1 (its sine). An even ``step`` also writes
    the next step's into ``ahead`` (k, N); an odd one draws its own."""
    k0, k1 = key[0], key[1]
    low, high = words(np.uint64(step >> 1))
    even = step % 2 == 0
    agent = slot_agent[lo:hi]
    for r in range(out.shape[0]):
        o, a, g = out[r, lo:hi], ahead[r, lo:hi], amplitude[r]
        row = np.uint64(r)
        if even:
            for s in range(o.shape[0]):
                z_now, z_next = normal_pair(np.uint64(agent[s]), row, low, high, k0, k1)
                o[s] = g * z_now
                a[s] = g * z_next
        else:
            for s in range(o.shape[0]):
                o[s] = g * normal_pair(np.uint64(agent[s]), row, low, high, k0, k1)[1]


@nb.njit(cache=True, error_model="numpy", inline="always")
def _add_increments(rows, increments, out, lo, hi):
    """out[rows[r]] += increments[r] in columns [lo, hi): the g dW of the noisy state rows."""
    for r in range(rows.shape[0]):
        o, dw = out[rows[r], lo:hi], increments[r, lo:hi]
        for j in range(o.shape[0]):
            o[j] += dw[j]


@nb.njit(cache=True, error_model="numpy", fastmath=False)
def predict(state, drift0, affine, dt, rows, increments, out, lo, hi):
    """X~ = X + f(X) dt + g dW of agents [lo, hi) into ``out``: f is ``drift0`` for its rows
    (the leading ones), affine for the rest; ``increments`` (k, N) drive the state ``rows``."""
    for v in range(drift0.shape[0]):
        x, f, o = state[v, lo:hi], drift0[v, lo:hi], out[v, lo:hi]
        for j in range(x.shape[0]):
            o[j] = x[j] + f[j] * dt
    for v in range(drift0.shape[0], state.shape[0]):
        x, o, a, b = state[v, lo:hi], out[v, lo:hi], affine[0, v], affine[1, v]
        for j in range(x.shape[0]):
            o[j] = x[j] + (a * x[j] + b) * dt
    _add_increments(rows, increments, out, lo, hi)


@nb.njit(cache=True, error_model="numpy", fastmath=False)
def correct(state, drift0, drift1, predicted, affine, dt, rows, increments, out, lo, hi):
    """X' = X + (f(X) + f(X~)) dt / 2 + g dW of agents [lo, hi) into ``out``, with the
    predictor's increments; f(X~) is ``drift1`` for its rows, affine in the ``predicted`` X~
    for the rest. ``out`` may be ``predicted`` or ``state`` (each element is read before it is
    written)."""
    half_dt = 0.5 * dt
    for v in range(drift0.shape[0]):
        x, f0, f1, o = state[v, lo:hi], drift0[v, lo:hi], drift1[v, lo:hi], out[v, lo:hi]
        for j in range(x.shape[0]):
            o[j] = x[j] + (f0[j] + f1[j]) * half_dt
    for v in range(drift0.shape[0], state.shape[0]):
        x, xp, o = state[v, lo:hi], predicted[v, lo:hi], out[v, lo:hi]
        a, b = affine[0, v], affine[1, v]
        for j in range(x.shape[0]):
            o[j] = x[j] + ((a * x[j] + b) + (a * xp[j] + b)) * half_dt
    _add_increments(rows, increments, out, lo, hi)
