"""The heading estimator recovers the simulator's swimming speed and heading noise from
noisy, gappy tracks with id switches; naive finite differences cannot; bad input is named.

Ground truth: the project's simulator in a 30 m grid-1 tank, still water, no tracer coupling
(eps_phi0 = 0), a few agents far apart (repulsion rarely acts). Wall turning is kept out of
the data by discarding every frame within ``WALL_MARGIN`` of the tank's edge (the wall term
acts within about 1.1 m: the ring of solid cells plus the four-nearest-centres rule), and
contacts by discarding the frames of an agent within ``CONTACT_MARGIN`` of another (one
repulsive encounter, a sideways jump the heading model does not have, moves the pooled
fit); the discarded frames are gaps that split segments. Then 1 cm position noise, 5 % of frames
missing at random and two ids swapped once.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import special

from jelly_analysis_node.kinematics.heading import HeadingDynamics
from jelly_analysis_node.kinematics.segments import split_segments
from jelly_analysis_node.tracking.tracks import QAReport, Tracks
from jelly_sim_node import Simulation, load_config
from jelly_sim_node.physics import model
from jelly_sim_node.simulation import TimeInterval

NOISE = 0.01  # m, per axis
MISSING = 0.05
WALL_MARGIN = 2.0  # m
CONTACT_MARGIN = 0.5  # m, beyond the repulsion's reach (interaction_radius 0.15 m)
TANK = 30.0


def simulate_tracks(*, v0: float, lambda_theta: float, d_theta: float, fps: float,
                    duration: float, n: int = 24, seed: int = 4) -> Tracks:
    cfg = load_config(overrides={
        "agents.n": n, "agents.init_box": 20.0, "tank.size": TANK, "tank.cells": 41,
        "run.dt": frame_step(fps), "run.seed": seed, "swimming.v0": v0, "noise.lambda_theta": lambda_theta,
        "noise.d_theta": d_theta, "signaling.eps_phi0": 0.0, "flow.kind": "none"})
    sim = Simulation(cfg)
    frames = []
    sim.add_callback(lambda s: frames.append(s.state[[model.X, model.Y]].T.copy()),
                     TimeInterval(1.0 / fps), name="record")
    sim.run_until(duration)
    true = np.array(frames)  # (n_frames, n, 2)
    rng = np.random.default_rng(seed)
    near_wall = ((true < WALL_MARGIN) | (true > TANK - WALL_MARGIN)).any(axis=2)
    apart = np.linalg.norm(true[:, :, None] - true[:, None], axis=3)
    apart[:, np.arange(n), np.arange(n)] = np.inf
    near_other = apart.min(axis=2) < CONTACT_MARGIN
    pos = true + rng.normal(0.0, NOISE, true.shape)
    pos[near_wall | near_other | (rng.random(near_wall.shape) < MISSING)] = np.nan
    swap_ids(pos, pos.shape[0] // 2)
    return make_tracks(pos, fps)


def frame_step(fps: float) -> float:
    """The largest simulator step of at most 0.01 s (the paper's) that divides 1/fps."""
    return 1.0 / fps / math.ceil(1.0 / fps / 0.01 - 1e-9)


def make_tracks(pos: np.ndarray, fps: float | None) -> Tracks:
    frames = np.arange(pos.shape[0])
    return Tracks(frames=frames, time=frames / fps if fps else np.full(pos.shape[0], np.nan),
                  ids=np.arange(pos.shape[1]), positions=pos, fps=fps, units="m",
                  format="synthetic", source="synthetic", qa=QAReport("synthetic", "synthetic"))


def swap_ids(pos: np.ndarray, frame: int) -> None:
    """Two ids observed at ``frame`` and the one before swap identities from there on."""
    seen = np.isfinite(pos[frame - 1:frame + 1, :, 0]).all(axis=0)
    a, b = np.nonzero(seen)[0][:2]
    pos[frame:, [a, b]] = pos[frame:, [b, a]]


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
    return {name: HeadingDynamics(n_bootstrap=10, per_animal=name == "turning_2_at_10fps")
            .compute(t).result for name, t in tracks.items()}



@pytest.mark.parametrize("name", CASES)
def test_speed_and_persistence_time_are_recovered(fits, name):
    v0, lam, d, _, _ = CASES[name]
    fit = fits[name]
    assert fit.converged and fit.bootstrap_converged == fit.bootstrap_replicates
    assert fit.position_noise.value == pytest.approx(NOISE, rel=0.05)
    assert fit.lambda_theta.value == pytest.approx(lam, rel=0.3)
    assert fit.d_theta.value == pytest.approx(d, rel=0.7)
    assert fit.persistence_time.low < lam ** 2 / d * 1.25
    assert fit.persistence_time.high > lam ** 2 / d * 0.75
    assert fit.swimming_speed.value == pytest.approx(v0, rel=0.10)
    assert fit.persistence_time.value == pytest.approx(lam ** 2 / d, rel=0.25)
    # the filter's approximations leave a bias far below the 10 %, but larger than
    # the bootstrap interval of V0, which holds sampling error alone
    assert fit.mean_speed.value == pytest.approx(mean_speed(v0), rel=0.005)


def test_data_used_counts_every_frame_and_the_id_switch(tracks, fits):
    data = fits["turning_2_at_40fps"].data
    assert data.observed_frames + data.observed_frames_too_short == (
        data.observed_frames_in_table)
    assert data.observed_frames_in_table == int(
        np.isfinite(tracks["turning_2_at_40fps"].positions[..., 0]).sum())
    assert data.splits_at_switches >= 2  # the swap: one step of each of the two ids
    assert data.animals == data.animals_in_table == 24
    assert data.segments > 24  # the wall margin and the swap split tracks


def test_per_animal_fits_scatter_about_the_pooled_one(fits):
    fit = fits["turning_2_at_10fps"]
    assert len(fit.per_animal) == 24
    assert all(a.converged for a in fit.per_animal)
    speeds = np.array([a.mean_speed for a in fit.per_animal])
    assert np.median(speeds) == pytest.approx(fit.mean_speed.value, rel=0.02)
    assert sum(a.observed_frames for a in fit.per_animal) == fit.log_likelihood_frames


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
