"""twin.assimilation: headings and turning rates from observed motion, exactly on arcs, and
the state an observed frame gives."""

from __future__ import annotations

import numpy as np
import pytest

from jelly_sim_node import Simulation, load_config
from jelly_sim_node.physics import model
from jelly_sim_node.twin.assimilation import ObservedMotion, state_from_observed


def arcs(t: float, start, heading, turning, speed):
    angle = heading + turning * t
    return start + speed / turning[:, None] * np.column_stack(
        [np.sin(angle) - np.sin(heading), np.cos(heading) - np.cos(angle)])


def test_headings_and_turning_rates_of_circular_arcs_are_exact():
    rng = np.random.default_rng(1)
    n = 12
    start, heading = rng.uniform(5, 25, (n, 2)), rng.uniform(-3, 3, n)
    turning = rng.choice([-1, 1], n) * rng.uniform(0.05, 1.0, n)
    motion = ObservedMotion(window=1.0)
    ids = np.arange(100, 100 + n)
    for k in range(21):  # 2 s at 10 Hz: the window keeps the last second
        motion.add(0.1 * k, ids, arcs(0.1 * k, start, heading, turning, 0.3))
    got = motion.motion(ids[::-1])  # by identity, in any order
    chord = heading + turning * 1.5  # the last second's chord, from 1 s to 2 s
    np.testing.assert_allclose(np.angle(np.exp(1j * (got.theta[::-1] - chord))), 0, atol=1e-9)
    np.testing.assert_allclose(got.turning_rate[::-1], turning, rtol=1e-6)


def test_unknown_identities_gaps_and_a_looped_replay_give_nan():
    motion = ObservedMotion(window=1.0)
    ids = np.array([1, 2])
    for k in range(5):
        xy = np.array([[0.1 * k, 0.0], [np.nan, np.nan] if k == 4 else [0.0, 0.1 * k]])
        motion.add(0.1 * k, ids, xy)
    got = motion.motion(np.array([1, 2, 3]))
    assert got.theta[0] == pytest.approx(0.0) and got.turning_rate[0] == pytest.approx(0.0)
    assert np.isnan(got.theta[1:]).all()  # 2 is lost in the newest frame, 3 never seen
    motion.add(0.0, ids, np.zeros((2, 2)))  # a replay that starts over: no motion yet
    assert np.isnan(motion.motion(ids).theta).all()
    with pytest.raises(ValueError, match="window"):
        ObservedMotion(window=0.0)


def test_the_state_keeps_what_is_known_and_draws_the_rest():
    sim = Simulation(load_config("config/grid1_quiescent.yaml"))
    cfg, g = sim.cfg, sim.grid
    xy = np.array([[10.0, 10.0], [np.nan, 3.0], [0.1, 15.0], [20.0, 20.0]])
    theta = np.array([0.5, 0.0, np.nan, -1.0])
    rate = np.array([0.1, 0.0, np.nan, 50.0])  # 50 rad/s: tracker jitter, clipped
    state, note = state_from_observed(xy, theta, rate, g, cfg, np.random.default_rng(0))
    assert state.shape == (model.N_VARS, 3)
    assert not g.in_solid(state[model.X], state[model.Y]).any()
    assert state[model.THETA][[0, 2]].tolist() == [0.5, -1.0]
    sd = np.sqrt(cfg.noise.d_theta / cfg.noise.lambda_theta)
    assert state[model.NOISE][0] == 0.1 and state[model.NOISE][2] == pytest.approx(4 * sd)
    assert "1 lost tracks skipped, 1 moved out of walls" in note
    assert "headings from motion 2, turning rates 2" in note
    with pytest.raises(ValueError, match="no agent with a finite position"):
        state_from_observed(np.full((2, 2), np.nan), theta[:2], rate[:2], g, cfg,
                            np.random.default_rng(0))
