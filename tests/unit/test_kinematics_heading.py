"""The heading estimator recovers the simulator's swimming speed and heading noise from
noisy, gappy tracks with id switches, its 95 % intervals hold the truth; the state-space
model it corrects its bias with moves as the theory says; naive finite differences cannot;
bad input is named.

Ground truth: the project's simulator in a 30 m grid-1 tank, still water, no tracer coupling
(eps_phi0 = 0), a few agents far apart (repulsion rarely acts). Wall turning is kept out of
the data by discarding every frame within ``WALL_MARGIN`` of the tank's edge (the wall term
acts within about 1.1 m: the ring of solid cells plus the four-nearest-centres rule), and
contacts by discarding the frames of an agent within ``CONTACT_MARGIN`` of another (one
repulsive encounter, a sideways jump the heading model does not have, moves the pooled
fit); the discarded frames are gaps that split segments. Then 1 cm position noise, 5 % of
frames missing at random and two ids swapped (`jelly_sim_node.twin.fit.synthetic`).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import special

from jelly_analysis_node.kinematics import state_space
from jelly_analysis_node.kinematics.heading import HeadingDynamics
from jelly_analysis_node.kinematics.segments import split_segments
from jelly_analysis_node.tracking.tracks import QAReport, Tracks
from jelly_sim_node import load_config
from jelly_sim_node.twin.fit.kinematics_fit import free_swimming
from jelly_sim_node.twin.fit.synthetic import tracked
from jelly_sim_node.twin.fit.twin_runs import frame_step
from jelly_sim_node.twin.fit.twin_runs import simulate_tracks as twin_run

NOISE = 0.01  # m, per axis
MISSING = 0.05
WALL_MARGIN = 2.0  # m
CONTACT_MARGIN = 0.5  # m, beyond the repulsion's reach (interaction_radius 0.15 m)
TANK = 30.0


def simulate_tracks(*, v0: float, lambda_theta: float, d_theta: float, fps: float,
                    duration: float, n: int = 24, seed: int = 4) -> Tracks:
    cfg = load_config(overrides={
        "agents.n": n, "agents.init_box": 20.0, "tank.size": TANK, "tank.cells": 41,
        "run.dt": frame_step(fps), "swimming.v0": v0, "noise.lambda_theta": lambda_theta,
        "noise.d_theta": d_theta, "signaling.eps_phi0": 0.0, "flow.kind": "none"})
    true = free_swimming(twin_run(cfg, fps, duration, seed=seed), WALL_MARGIN, CONTACT_MARGIN,
                         TANK)
    return tracked(true, noise=NOISE, missing=MISSING, swaps=2, seed=seed)


def make_tracks(pos: np.ndarray, fps: float | None) -> Tracks:
    frames = np.arange(pos.shape[0])
    return Tracks(frames=frames, time=frames / fps if fps else np.full(pos.shape[0], np.nan),
                  ids=np.arange(pos.shape[1]), positions=pos, fps=fps, units="m",
                  format="synthetic", source="synthetic", qa=QAReport("synthetic", "synthetic"))


def mean_speed(v0: float) -> float:
    """<V> = V0 e^-Jv I0(Jv), Jv = 1 (the base config)."""
    return v0 * float(special.i0e(1.0))


# (name, V0 [m/s], lambda_theta [1/s], D_theta [rad^2/s^3], fps, duration [s])
CASES = {
    "turning_2_at_10fps": (0.15, 2.0, 0.05, 10.0, 300.0),
    "turning_2_at_40fps": (0.15, 2.0, 0.05, 40.0, 200.0),
    "slow_turning_at_10fps": (0.2, 0.5, 0.005, 10.0, 300.0),
}


@pytest.fixture(scope="module")
def tracks():
    return {name: simulate_tracks(v0=v0, lambda_theta=lam, d_theta=d, fps=fps,
                                  duration=duration)
            for name, (v0, lam, d, fps, duration) in CASES.items()}


@pytest.fixture(scope="module")
def fits(tracks):
    return {name: HeadingDynamics(n_bootstrap=8, n_calibration=6,
                                  per_animal=name == "turning_2_at_10fps")
            .compute(t).result for name, t in tracks.items()}


@pytest.mark.parametrize("name", CASES)
def test_the_intervals_hold_the_truth(fits, name):
    v0, lam, d, _, _ = CASES[name]
    fit = fits[name]
    assert fit.converged and fit.bootstrap_converged == fit.bootstrap_replicates
    assert fit.calibration_converged == fit.calibration_replicates
    truths = {"swimming_speed": v0, "mean_speed": mean_speed(v0), "lambda_theta": lam,
              "d_theta": d, "persistence_time": lam ** 2 / d}
    for quantity, truth in truths.items():
        estimate = getattr(fit, quantity)
        assert estimate.contains(truth), f"{quantity}: {estimate} misses {truth}"
    assert fit.swimming_speed.value == pytest.approx(v0, rel=0.10)
    assert fit.persistence_time.value == pytest.approx(lam ** 2 / d, rel=0.25)
    assert fit.position_noise.value == pytest.approx(NOISE, rel=0.05)


def test_the_state_space_simulation_moves_as_the_theory_says():
    """Noise-free tracks of the model the bias correction simulates: one frame's step is
    <V> dt, the heading spreads as the OU turning rate's integral, the along-heading random
    walk spreads the progress as 2 D_a T, and the tracker's noise is white."""
    speed, lam, d, dt = 0.07, 2.0, 0.05, 0.1
    segments, frames = 400, 500
    offsets = np.arange(segments + 1) * frames
    observed = np.ones(segments * frames, bool)
    clean = state_space.simulate(observed, offsets, dt, [speed, lam, d, 0.0, 0.0, 0.0], 1)
    step = np.diff(clean.reshape(segments, frames, 2), axis=1)
    assert np.hypot(step[..., 0], step[..., 1]).mean() == pytest.approx(speed * dt, rel=1e-3)
    heading = np.unwrap(np.arctan2(step[..., 1], step[..., 0]), axis=1)
    for lag in (10, 200):
        t = lag * dt
        theory = 2 * d / lam ** 2 * (t - (1 - math.exp(-lam * t)) / lam)
        spread = np.var(heading[:, lag:] - heading[:, :-lag])
        assert spread == pytest.approx(theory, rel=0.15)
    d_along = 1e-4
    straight = state_space.simulate(observed, offsets, dt, [speed, lam, 1e-12, 0.0, 0.0,
                                                            d_along], 2)
    chord = np.linalg.norm(straight.reshape(segments, frames, 2)[:, 100]
                           - straight.reshape(segments, frames, 2)[:, 0], axis=1)
    assert np.var(chord) == pytest.approx(2 * d_along * 100 * dt, rel=0.2)
    noisy = state_space.simulate(observed, offsets, dt, [speed, lam, d, 0.01, 0.0, 0.0], 3)
    second = np.diff(noisy.reshape(segments, frames, 2), n=2, axis=1)
    assert np.var(second) == pytest.approx(6 * 0.01 ** 2, rel=0.02)  # white: 1, -2, 1


def test_data_used_counts_every_frame_and_the_id_switch(tracks, fits):
    data = fits["turning_2_at_40fps"].data
    assert data.observed_frames + data.observed_frames_too_short == (
        data.observed_frames_in_table)
    assert data.observed_frames_in_table == int(
        np.isfinite(tracks["turning_2_at_40fps"].positions[..., 0]).sum())
    assert data.splits_at_switches >= 2  # each swap: one step of each of its two ids
    assert data.animals == data.animals_in_table == 24
    assert data.segments > 24  # the wall margin and the swap split tracks


def test_per_animal_fits_scatter_about_the_pooled_one(fits):
    fit = fits["turning_2_at_10fps"]
    assert len(fit.per_animal) == 24
    assert all(a.converged for a in fit.per_animal)
    speeds = np.array([a.mean_speed for a in fit.per_animal])
    assert np.median(speeds) == pytest.approx(fit.mean_speed.value, rel=0.02)
    assert sum(a.observed_frames for a in fit.per_animal) == fit.log_likelihood_frames


def test_one_animal_gets_the_models_own_spread_and_a_subset_is_stated(tracks):
    v0, lam, d, _, _ = CASES["slow_turning_at_10fps"]
    full = tracks["slow_turning_at_10fps"]
    one = HeadingDynamics(n_bootstrap=4, n_calibration=4, per_animal=False, max_animals=1,
                          seed=2).compute(full).result
    assert one.data.animals == one.data.animals_in_table == 1
    assert any("1 of the 24 animals" in note for note in one.notes)
    assert any("one animal" in note for note in one.notes)
    assert one.bootstrap_replicates == 0 and one.calibration_replicates == 4
    assert one.persistence_time.contains(lam ** 2 / d)
    assert one.swimming_speed.contains(v0)


@pytest.mark.parametrize("setting", [{"n_calibration": 1}, {"calibration_rounds": 0},
                                     {"max_animals": 0}, {"n_bootstrap": -1}])
def test_bad_settings_are_named(setting):
    with pytest.raises(ValueError, match=next(iter(setting))):
        HeadingDynamics(**setting)


def test_naive_finite_differences_are_dominated_by_noise_at_40fps(tracks, fits):
    v0, lam, d, fps, _ = CASES["turning_2_at_40fps"]
    pos = tracks["turning_2_at_40fps"].positions
    step = np.diff(pos, axis=0)
    naive_speed = np.nanmean(np.hypot(step[..., 0], step[..., 1])) * fps
    heading = np.arctan2(step[..., 1], step[..., 0])
    turning = np.angle(np.exp(1j * np.diff(heading, axis=0))) * fps
    naive_turning_variance = np.nanvar(turning)  # the model's: D_theta / lambda_theta
    assert naive_speed > 5 * mean_speed(v0)
    assert naive_turning_variance > 1e4 * d / lam
    fit = fits["turning_2_at_40fps"]
    assert fit.d_theta.value / fit.lambda_theta.value == pytest.approx(d / lam, rel=0.5)


def test_an_animal_of_three_frames_is_named():
    pos = np.full((50, 1, 2), np.nan)
    pos[10:13, 0] = [[1.0, 1.0], [1.001, 1.0], [1.002, 1.0]]
    with pytest.raises(ValueError, match="no segment of at least .* longest id has 3"):
        HeadingDynamics().compute(make_tracks(pos, 10.0))


def test_all_missing_positions_are_named():
    with pytest.raises(ValueError, match="no finite positions"):
        HeadingDynamics().compute(make_tracks(np.full((50, 3, 2), np.nan), 10.0))


def test_an_unknown_frame_rate_is_named():
    pos = np.random.default_rng(0).normal(size=(50, 2, 2))
    with pytest.raises(ValueError, match="frame rate is unknown"):
        HeadingDynamics().compute(make_tracks(pos, None))


def test_segments_split_at_long_gaps_and_count_short_ones():
    t = np.arange(200)[:, None]
    pos = np.concatenate([0.01 * t, 0.0 * t], axis=1)[:, None, :].repeat(2, axis=1)
    pos[:, 1, 1] = 5.0
    pos[50:53, 0] = np.nan  # bridged (3 <= max_gap_frames)
    pos[100:120, 0] = np.nan  # splits
    pos[120:125, 1] = np.nan  # bridged
    pos[190:, 1] = np.nan
    pos[185:188, 1] = np.nan
    segments, data = split_segments(make_tracks(pos, 10.0), min_observations=5,
                                    max_gap_frames=5)
    assert [(s.animal, s.start, s.stop) for s in segments] == [(0, 0, 100), (0, 120, 200),
                                                               (1, 0, 190)]
    assert data.splits_at_gaps == 1 and data.splits_at_switches == 0
    assert data.bridged_missing_frames == 3 + 5 + 3
    assert data.segments_too_short == 0


def test_the_result_is_read_after_compute():
    with pytest.raises(RuntimeError, match="compute"):
        _ = HeadingDynamics().result
