"""The heading noise: Philox4x32-10 against Random123's known answers, the compiled draw
against the plain-NumPy one, and the numbers against the normal law."""

from __future__ import annotations

import numba as nb
import numpy as np
import numpy_step
import pytest
from scipy import stats

from jelly_sim_node.physics import philox
from jelly_sim_node.physics.integrator import draw_increments


@nb.njit(cache=True, fastmath=False)
def _philox(c0, c1, c2, c3, k0, k1):
    return philox.philox4x32(c0, c1, c2, c3, k0, k1)


# Random123 1.14, tests/kat_vectors, the three "philox4x32 10" lines: counter, key, output.
KNOWN_ANSWERS = [
    ((0, 0, 0, 0), (0, 0), (0x6627E8D5, 0xE169C58D, 0xBC57AC4C, 0x9B00DBD8)),
    ((0xFFFFFFFF,) * 4, (0xFFFFFFFF,) * 2, (0x408F276D, 0x41C83B0E, 0xA20BC7C6, 0x6D5451FD)),
    ((0x243F6A88, 0x85A308D3, 0x13198A2E, 0x03707344), (0xA4093822, 0x299F31D0),
     (0xD16CFE09, 0x94FDCCEB, 0x5001E420, 0x24126EA1)),
]


@pytest.mark.parametrize("counter, key, expected", KNOWN_ANSWERS)
def test_philox4x32_10_gives_random123s_known_answers(counter, key, expected):
    got = _philox(*(np.uint64(w) for w in counter + key))
    assert [int(w) for w in got] == list(expected)


def draw(key, step, n, slot_agent=None, amplitude=1.0):
    out, ahead = np.zeros((1, n)), np.zeros((1, n))
    slot_agent = np.arange(n) if slot_agent is None else slot_agent
    draw_increments(key, step, np.array([amplitude]), out, slot_agent, ahead, 0, n)
    return out[0], ahead[0]


def test_compiled_draw_equals_the_numpy_reference_at_even_and_odd_steps():
    key = philox.key(11)
    for step in (0, 1, 2, 3, 2**33 + 4, 2**33 + 5):
        now, ahead = draw(key, step, 5000, amplitude=0.5)
        np.testing.assert_allclose(now, 0.5 * numpy_step.heading_noise(key, step, 5000),
                                   rtol=1e-13, atol=1e-15)
        if step % 2 == 0:  # the next step's, drawn ahead, are the odd step's own
            assert np.array_equal(ahead, draw(key, step + 1, 5000, amplitude=0.5)[0])


def test_an_agents_noise_does_not_depend_on_its_storage_slot():
    key = philox.key(2)
    order = np.random.default_rng(0).permutation(1000)
    assert np.array_equal(draw(key, 6, 1000, slot_agent=order)[0], draw(key, 6, 1000)[0][order])


def test_the_numbers_are_standard_normal_and_uncorrelated():
    key = philox.key(5)
    n = 400_000
    even, odd = draw(key, 40, n)
    later, _ = draw(key, 42, n)
    z = np.concatenate([even, odd, later])
    assert abs(z.mean()) < 5 / np.sqrt(z.size)
    assert abs(z.var() - 1.0) < 5 * np.sqrt(2 / z.size)
    assert abs(stats.skew(z)) < 5 * np.sqrt(6 / z.size)
    assert abs(stats.kurtosis(z)) < 5 * np.sqrt(24 / z.size)
    assert stats.kstest(z, "norm").pvalue > 1e-3
    # the tails, where a poor uniform-to-normal map shows first: P(|z| > 4) = 6.3e-5
    assert abs((np.abs(z) > 4).mean() / (2 * stats.norm.sf(4)) - 1) < 0.25
    # the two halves of a Box-Muller pair (steps 40, 41), consecutive pairs (40, 42) and
    # neighbouring agents are independent
    for a, b in ((even, odd), (even, later), (even[:-1], even[1:])):
        assert abs(np.corrcoef(a, b)[0, 1]) < 5 / np.sqrt(n)
        assert abs(np.corrcoef(a * a, b * b)[0, 1]) < 5 / np.sqrt(n)


def test_different_seeds_give_different_noise():
    assert not np.array_equal(philox.key(1), philox.key(2))
    a, _ = draw(philox.key(1), 0, 1000)
    b, _ = draw(philox.key(2), 0, 1000)
    assert abs(np.corrcoef(a, b)[0, 1]) < 0.2
