"""Counter-based normal numbers: Philox4x32-10 and the Box-Muller transform, for SIMD loops.

Philox4x32-10 (Salmon, Moraes, Dror and Shaw, "Parallel random numbers: as easy as 1, 2, 3",
SC'11; the generator of Random123, cuRAND and JAX) maps a 128-bit counter and a 64-bit key to
128 random bits by ten rounds of multiplications and xors; it passes TestU01's BigCrush. A
number is a pure function of (key, counter), so the noise of agent a at step k needs no stream
to advance: it is the same in whichever order, storage slot or call it is drawn, and a loop
over agents of it has no dependence from one iteration to the next, which LLVM compiles to
SIMD (the 32 x 32 -> 64 bit products are AVX2's vpmuludq). numba's numpy Generator instead
calls the bit generator through a function pointer, one number at a time.

All integers are uint64 holding 32-bit words: numba would turn a mix with signed ones into
float64.
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

from jelly_sim_node.physics import elementary

_M0 = np.uint64(0xD2511F53)  # Random123's PHILOX_M4x32_0, _1 and the Weyl key increments
_M1 = np.uint64(0xCD9E8D57)
_W0 = np.uint64(0x9E3779B9)
_W1 = np.uint64(0xBB67AE85)
_WORD = np.uint64(0xFFFFFFFF)
_32 = np.uint64(32)
_12 = np.uint64(12)
_ONE_BITS = np.uint64(0x3FF0000000000000)
ROUNDS = 10


def key(seed: int) -> np.ndarray:
    """The key (2,) uint64 words of a seed: numpy's SeedSequence of it, spawned once, so that
    the noise does not share numbers with the seed's other uses (numpy's SFC64 of the initial
    state)."""
    return np.random.SeedSequence(seed).spawn(1)[0].generate_state(2, np.uint32).astype(np.uint64)


@nb.njit(cache=True, error_model="numpy", inline="always")
def philox4x32(c0, c1, c2, c3, k0, k1):
    """The four 32-bit output words of Philox4x32-10 for counter (c0, c1, c2, c3), key (k0, k1)."""
    for _ in range(ROUNDS):
        p0 = _M0 * c0
        p1 = _M1 * c2
        c0, c1, c2, c3 = (p1 >> _32) ^ c1 ^ k0, p1 & _WORD, (p0 >> _32) ^ c3 ^ k1, p0 & _WORD
        k0 = (k0 + _W0) & _WORD
        k1 = (k1 + _W1) & _WORD
    return c0, c1, c2, c3


@nb.njit(cache=True, error_model="numpy", inline="always")
def words(value):
    """A uint64 as its two 32-bit counter words (low, high)."""
    return value & _WORD, value >> _32


@nb.njit(cache=True, error_model="numpy", inline="always")
def _unit(hi, lo):
    """A float64 in [1, 2) from the top 52 of the 64 bits (hi, lo), by its mantissa bits (AVX2
    has no vector conversion from 64-bit integers)."""
    return elementary.from_bits((((hi << _32) | lo) >> _12) | _ONE_BITS)


@nb.njit(cache=True, error_model="numpy", fastmath=elementary.FMA, inline="always")
def normal_pair(c0, c1, c2, c3, k0, k1):
    """Two independent standard normal numbers for counter (c0, c1, c2, c3) under key
    (k0, k1): Box-Muller, sqrt(-2 ln u1) (cos, sin)(2 pi u2), of u1 in (0, 1] and u2 in [0, 1)
    (52 bits each, so |z| is at most 8.5)."""
    w0, w1, w2, w3 = philox4x32(c0, c1, c2, c3, k0, k1)
    u1 = 2.0 - _unit(w0, w1)
    u2 = _unit(w2, w3) - 1.0
    radius = math.sqrt(-2.0 * elementary.log(u1))
    sin_a, cos_a = elementary.sincos(2.0 * math.pi * u2)
    return radius * cos_a, radius * sin_a
