"""Ensemble forecasts and their scores: the fair CRPS against closed forms, the skill
arithmetic, the forecast metrics as one function for members and observed frames, and the
skill on a synthetic truth, a tank that is itself a simulation of known parameters: the twin
with the truth's parameters forecasts it better than the twin with the base's."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import stats

from jelly_analysis_node.statistics import SwarmStatistics, TankGeometry
from jelly_sim_node import load_config
from jelly_sim_node.twin.assimilation import ObservedMotion
from jelly_sim_node.twin.fit.synthetic import tracked
from jelly_sim_node.twin.fit.twin_runs import simulate_tracks
from jelly_sim_node.twin.forecast import (
    METRICS,
    ensemble_forecast,
    uncalibrated_config,
)
from jelly_sim_node.twin.scores import (
    SCORED,
    aggregate_skill,
    crps_ensemble,
    density_score,
    score_forecast,
    skill,
)


def gaussian_crps(mu: float, sigma: float, y: float) -> float:
    """CRPS of N(mu, sigma^2) for the outcome y (Gneiting & Raftery 2007, eq. 5)."""
    z = (y - mu) / sigma
    return sigma * (z * (2 * stats.norm.cdf(z) - 1) + 2 * stats.norm.pdf(z) - 1 / math.sqrt(math.pi))


def test_the_crps_of_one_member_is_its_absolute_error():
    assert crps_ensemble(0.3, [1.0]) == pytest.approx(0.7)
    assert crps_ensemble(np.array([0.0, 2.0]), np.array([[1.0, 1.5]])).tolist() == [1.0, 0.5]


def test_the_fair_crps_equals_its_definition_and_a_large_gaussian_ensemble_the_closed_form():
    rng = np.random.default_rng(3)
    x, y = rng.normal(size=7), 0.4
    pairs = np.abs(x[:, None] - x[None, :]).sum()
    assert crps_ensemble(y, x) == pytest.approx(np.abs(x - y).mean() - pairs / (2 * 7 * 6))
    members = rng.normal(1.0, 2.0, 200_000)
    for outcome in (1.0, -2.5, 6.0):
        assert crps_ensemble(outcome, members) == pytest.approx(
            gaussian_crps(1.0, 2.0, outcome), rel=5e-3)
    # along a grid of cells at once, as the density score takes it
    cells = rng.normal(size=(5, 3, 4))
    observed = rng.normal(size=(3, 4))
    each = [[crps_ensemble(observed[j, i], cells[:, j, i]) for i in range(4)] for j in range(3)]
    assert crps_ensemble(observed, cells) == pytest.approx(np.array(each))
    assert math.isnan(crps_ensemble(math.nan, x))


def test_the_density_score_of_one_map_is_the_total_variation_distance():
    walls = np.full((4, 4), np.nan)
    a, b = walls.copy(), walls.copy()
    a[1:3, 1:3] = [[4.0, 0.0], [0.0, 0.0]]  # every agent in one cell
    b[1:3, 1:3] = [[1.0, 1.0], [1.0, 1.0]]  # spread evenly
    assert density_score(a, b[None]) == pytest.approx(0.75)  # 1/2 (3/4 + 3 x 1/4)
    assert density_score(a, (2 * a)[None]) == 0.0  # shares, not counts
    assert density_score(a, np.array([a, b])) < density_score(a, b[None])


def test_skill_is_one_minus_the_score_ratio_and_undefined_against_a_perfect_reference():
    assert skill(1.0, 4.0) == 0.75
    assert skill(2.0, 1.0) == -1.0
    assert skill(0.0, 0.5) == 1.0
    assert math.isnan(skill(0.0, 0.0)) and math.isnan(skill(1.0, 0.0))
    assert math.isnan(skill(math.nan, 1.0)) and math.isnan(skill(1.0, math.inf))
    cases = [{f"{m}_crps{r}": v for m in SCORED
              for r, v in (("", a), ("_persistence", b), ("_uncalibrated", c))}
             for a, b, c in ((1.0, 2.0, 4.0), (3.0, 2.0, 4.0), (math.nan, 1.0, 1.0))]
    total = aggregate_skill(cases)
    assert total["R_crps"] == 2.0 and total["R_skill_persistence"] == 0.0
    assert total["density_skill_uncalibrated"] == 0.5


def small_tank(**overrides):
    """The base config of the synthetic tanks: 60 agents in a 10 m tank, no tracer
    attraction (the swarm's spread is the dynamics forecast)."""
    return load_config(overrides={"agents.n": 60, "agents.init_box": 2.0, "tank.size": 10.0,
                                  "tank.cells": 21, "signaling.eps_phi0": 0.0,
                                  "flow.kind": "none", **overrides})


def test_members_and_observed_frames_share_one_metrics_function_and_seeds_reproduce():
    cfg = small_tank()
    rng = np.random.default_rng(0)
    positions = rng.uniform(4.0, 6.0, (60, 2))
    positions[5] = np.nan  # a lost track
    theta = np.full(60, np.nan)
    run = lambda: ensemble_forecast(cfg, cfg, positions, theta, theta, horizon=1.0, members=3,
                                    seed=7, cluster_radius=0.3, t0=12.0)
    forecast = run()
    assert forecast.n_agents == 59 and forecast.valid_at == 13.0
    assert forecast.calibrated.seeds == (7, 8, 9)
    for name in METRICS:  # the same config and seeds: the same members
        assert forecast.calibrated.values[name].tolist() == \
            forecast.uncalibrated.values[name].tolist() == run().calibrated.values[name].tolist()
    observed = forecast.metrics_of(positions)
    assert observed.values == forecast.persistence.values
    tank = TankGeometry.walled(10.0, 21)
    library = SwarmStatistics(tank, cluster_radius=0.3).compute(positions)
    assert observed.values == {"R": library.R, "hex": library.hex,
                               "mean_nearest_distance": library.mean_nearest_distance,
                               "mean_cluster_size": library.mean_cluster_size}
    assert np.isnan(observed.density[tank.solid]).all()
    assert np.nansum(observed.density) * tank.dx ** 2 == pytest.approx(59)
    published = forecast.published()
    assert [k for k in published if not k.startswith(METRICS)] == \
        ["t0", "horizon", "members", "cluster_radius"]
    assert published["members"] == 3 and published["t0"] == 12.0
    for name in METRICS:
        assert published[f"{name}_lo"] <= published[name] <= published[f"{name}_hi"]
        assert published[f"{name}_spread"] >= 0
    scores = score_forecast(forecast, observed)
    assert set(scores) == {f"{m}_{s}" for m in SCORED for s in (
        "crps", "crps_persistence", "crps_uncalibrated", "skill_persistence",
        "skill_uncalibrated")}
    assert scores["R_crps_persistence"] == 0.0 and math.isnan(scores["R_skill_persistence"])
    with pytest.raises(ValueError, match="horizon"):
        ensemble_forecast(cfg, cfg, positions, theta, theta, horizon=0.0, members=3, seed=0)
    with pytest.raises(ValueError, match="no agent with a finite position"):
        ensemble_forecast(cfg, cfg, positions * np.nan, theta, theta, horizon=1.0, members=1,
                          seed=0)


def test_the_uncalibrated_twin_has_the_bases_coefficients_in_the_calibrated_tank():
    calibrated = small_tank(**{"swimming.v0": 0.3, "noise.d_theta": 2.5})
    base = load_config()
    twin = uncalibrated_config(calibrated, base)
    assert (twin.swimming, twin.noise, twin.signaling) == (base.swimming, base.noise,
                                                           base.signaling)
    assert (twin.tank, twin.agents, twin.run) == (calibrated.tank, calibrated.agents,
                                                  calibrated.run)


FPS, HORIZON = 10.0, 6.0
T0S = (2.0, 5.0, 8.0, 11.0, 14.0, 17.0)


@pytest.fixture(scope="module")
def synthetic_skill():
    """Forecasts of a synthetic tank (V0 0.3 m/s, D_theta 2.5 rad^2/s^3 where the base has
    0.15 and 0.1; 80 agents spreading from a 2 m box in a 10 m tank, observed at 10 fps with
    1 cm noise and 2 % of the points lost) from six frames, 6 s ahead, 6 members each."""
    base = small_tank(**{"agents.n": 80})
    truth = base.updated({"swimming.v0": 0.3, "noise.d_theta": 2.5})
    observed = tracked(simulate_tracks(truth, FPS, T0S[-1] + HORIZON + 0.5, seed=11),
                       noise=0.01, missing=0.02, swaps=0, seed=11)
    scored = []
    for t0 in T0S:
        k0 = round(t0 * FPS)
        motion = ObservedMotion(1.0)
        for k in range(k0 - 10, k0 + 1):
            motion.add(observed.time[k], observed.ids, observed.positions[k])
        theta, rate = motion.motion(observed.ids)
        forecast = ensemble_forecast(truth, uncalibrated_config(truth, base),
                                     observed.positions[k0], theta, rate, horizon=HORIZON,
                                     members=6, seed=100, t0=t0)
        later = observed.positions[round((t0 + HORIZON) * FPS)]
        scored.append(score_forecast(forecast, forecast.metrics_of(later)))
    return scored


@pytest.mark.parametrize("metric", ["R", "mean_nearest_distance", "density"])
def test_the_calibrated_twin_forecasts_a_synthetic_truth_better_than_the_uncalibrated(
        synthetic_skill, metric):
    total = aggregate_skill(synthetic_skill)
    assert total[f"{metric}_skill_uncalibrated"] > 0.2
    assert total[f"{metric}_skill_persistence"] > 0.2  # the swarm spreads: dynamics matter


def test_every_forecast_of_the_synthetic_truth_places_the_swarm_better_calibrated(
        synthetic_skill):
    each = [s["density_skill_uncalibrated"] for s in synthetic_skill]
    assert np.mean(each) > 0.2 and min(each) > 0
