"""The bell pulse, the interaction radius and the wall turning recovered from tracks the
simulator made with known, changed parameters (kinematics.pulse, .contacts, .walls): twin
runs of grid-1 configs (`jelly_sim_node.twin.fit.twin_runs`) sampled at 10 and 40 fps, with
1 cm position noise, 5 % of the frames missing and three id switches, as a tracker delivers
them (`jelly_sim_node.twin.fit.synthetic.tracked`)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from jelly_analysis_node.kinematics.contacts import InteractionRadius
from jelly_analysis_node.kinematics.pulse import BellPulse, harmonic_ratio, jv_from_ratio
from jelly_analysis_node.kinematics.walls import WallTurning, wall_distances
from jelly_analysis_node.statistics import TankGeometry
from jelly_analysis_node.tracking import QAReport, Tracks
from jelly_sim_node import load_config
from jelly_sim_node.twin.fit import synthetic
from jelly_sim_node.twin.fit.twin_runs import frame_step, simulate_tracks

NOISE = 0.01  # m, per axis
MISSING = 0.05
SWAPS = 3


def simulated(overrides: dict, fps: float, duration: float, skip: float = 0.0) -> Tracks:
    """Tracks of the default config (grid 1, still water) with ``overrides``, without tracer
    coupling (the kinematics are an animal's own), at ``fps`` for ``duration`` s from ``skip``
    s on, as a tracker delivers them."""
    cfg = load_config(None, {"run.dt": frame_step(fps), "signaling.eps_phi0": 0.0,
                             **overrides})
    truth = simulate_tracks(cfg, fps, duration, seed=3)
    first = round(skip * fps)
    truth = dataclasses.replace(truth, frames=truth.frames[first:] - first,
                                time=truth.time[first:] - truth.time[first],
                                positions=truth.positions[first:])
    return tracked(truth)


def tracked(truth: Tracks, seed: int = 0) -> Tracks:
    return synthetic.tracked(truth, noise=NOISE, missing=MISSING, swaps=SWAPS, seed=seed)


def from_positions(positions: np.ndarray, fps: float) -> Tracks:
    frames = np.arange(positions.shape[0])
    return Tracks(frames=frames, time=frames / fps, ids=np.arange(positions.shape[1]),
                  positions=positions, fps=fps, units="m", format="synthetic",
                  source="synthetic", qa=QAReport("synthetic", "synthetic"))


def inside(interval: tuple[float, float], truth: float) -> bool:
    return interval[0] <= truth <= interval[1]


def constant_speed_tracks(fps: float, seed: int) -> np.ndarray:
    """Positions (frames, 40, 2) of fish without a bell: constant speed, a wandering
    heading, 100 s."""
    rng = np.random.default_rng(seed)
    n_frames, n = round(100 * fps) + 1, 40
    heading = rng.uniform(0, 2 * math.pi, n) + np.cumsum(
        rng.normal(0.0, 0.3 / math.sqrt(fps), (n_frames, n)), axis=0)
    step = 0.07 / fps * np.stack([np.cos(heading), np.sin(heading)], axis=-1)
    return 5.0 + np.cumsum(step, axis=0)


def fish(fps: float, seed: int, offset: float = 0.0) -> Tracks:
    return tracked(from_positions(constant_speed_tracks(fps, seed) + offset, fps), seed=seed)


# ---------------------------------------------------------------- the bell pulse

# (fps, Omega [rad/s], J_v): the paper's pulse (grid 1) and a slower, sharper one; 20 agents
# in the grid-1 tank for 60 s.
PULSES = {"paper_40fps": (40, 7.54, 1.0), "paper_10fps": (10, 7.54, 1.0),
          "changed_40fps": (40, 5.0, 1.5), "changed_10fps": (10, 5.0, 1.5)}


def pulse_tracks(fps: float, omega: float, jv: float) -> Tracks:
    return simulated({"agents.n": 20, "agents.init_box": 20.0, "bell.omega": omega,
                      "swimming.jv": jv}, fps, 60.0)


def test_harmonic_ratio_inverts():
    for jv in (0.2, 1.0, 1.5, 4.0):
        assert jv_from_ratio(harmonic_ratio(jv)) == pytest.approx(jv, rel=1e-8)
    assert math.isnan(jv_from_ratio(2.5))


@pytest.mark.parametrize("case", PULSES)
def test_pulse_frequency_and_shape_are_recovered(case):
    fps, omega, jv = PULSES[case]
    result = BellPulse(n_bootstrap=100).compute(pulse_tracks(fps, omega, jv)).result
    print(f"{case}: {result}")
    # 10 fps resolves a 1.2 Hz pulse and its harmonic: identified there too.
    assert result.omega_identified and result.jv_identified
    assert inside(result.omega_interval, omega)
    assert inside(result.jv_interval, jv)
    assert result.n_animals == 20 and result.n_windows >= 50


def test_a_pulse_the_frame_rate_does_not_resolve_leaves_its_shape_not_identified():
    # 3 Hz at 10 fps: the pulse's harmonic (6 Hz) lies above the Nyquist frequency, so J_v
    # cannot be measured and is not reported; Omega itself still is.
    result = BellPulse(n_bootstrap=50).compute(pulse_tracks(10, 6 * math.pi, 1.0)).result
    assert result.omega_identified and not result.jv_identified
    assert math.isnan(result.jv) and "Nyquist" in result.reason
    assert result.omega == pytest.approx(6 * math.pi, rel=0.01)


@pytest.mark.parametrize("fps", [10, 40])
def test_constant_speed_has_no_pulse(fps):
    result = BellPulse(n_bootstrap=20).compute(fish(fps, 1)).result
    assert not result.omega_identified and not result.jv_identified
    assert math.isnan(result.omega) and math.isnan(result.jv)
    assert "no significant peak" in result.reason


def test_results_before_compute_raise():
    with pytest.raises(RuntimeError, match="compute"):
        BellPulse().result  # noqa: B018


def test_bad_tracks_name_the_problem():
    short = from_positions(np.random.default_rng(0).random((3, 1, 2)), 10.0)
    with pytest.raises(ValueError, match="at least"):
        BellPulse().compute(short)
    with pytest.raises(ValueError, match="at least"):
        WallTurning(TankGeometry.walled(8.0, 10)).compute(short)
    blank = from_positions(np.full((50, 4, 2), np.nan), 10.0)
    for estimator in (BellPulse(), InteractionRadius(), WallTurning(TankGeometry.walled(8, 10))):
        with pytest.raises(ValueError, match="every position is NaN"):
            estimator.compute(blank)


# ---------------------------------------------------------------- the interaction radius


@pytest.fixture(scope="module", params=[(0.3, 10), (0.3, 40), (0.6, 10), (0.6, 40)],
                ids=lambda p: f"R{p[0]}_{p[1]}fps")
def crowd(request):
    """300 agents packed in a 10 m tank (contacts are frequent), from 20 s to 60 s."""
    radius, fps = request.param
    cfg = {"agents.n": 300, "agents.init_box": 8.0, "tank.size": 10.0, "tank.cells": 20,
           "repulsion.interaction_radius": radius}
    return radius, simulated(cfg, fps, 60.0, skip=20.0)


def test_interaction_radius_is_recovered(crowd):
    radius, tracks = crowd
    result = InteractionRadius(n_bootstrap=100).compute(tracks).result
    print(f"R_i {radius} at {tracks.fps} fps: {result.interaction_radius:.4f} "
          f"{result.interval}")
    assert result.identified
    assert inside(result.interval, radius)
    assert result.interaction_radius == pytest.approx(radius, rel=0.3)
    assert result.hole_level < 0.05


def test_sparse_animals_show_no_contacts():
    result = InteractionRadius(n_bootstrap=20).compute(fish(10, 2)).result
    assert not result.identified and math.isnan(result.interaction_radius)


# ---------------------------------------------------------------- wall turning

# (fps, tank.cells, walls.turning_rate [rad/s]) in an 8 m tank, where 100 agents meet the
# walls often: the onset dx/2 is 0.333 m (12 cells) or 0.286 m (14), both off the search
# grid; the rate the paper's pi or 1.5.
WALLS = {"12cells_pi_10fps": (10, 12, math.pi), "12cells_pi_40fps": (40, 12, math.pi),
         "14cells_1.5_10fps": (10, 14, 1.5), "14cells_1.5_40fps": (40, 14, 1.5)}


@pytest.fixture(scope="module", params=WALLS)
def walled(request):
    fps, cells, rate = WALLS[request.param]
    cfg = {"agents.n": 100, "agents.init_box": 6.0, "tank.size": 8.0, "tank.cells": cells,
           "walls.turning_rate": rate}
    return TankGeometry.walled(8.0, cells), rate, simulated(cfg, fps, 300.0)


def test_wall_distance_is_to_the_nearest_solid_face():
    tank = TankGeometry.walled(8.0, 10)  # solid ring: x < 0.8 m and x > 7.2 m
    d, delta_n = wall_distances(np.array([[1.0, 4.0], [7.0, 4.0], [4.0, 1.3]]), tank)
    assert d == pytest.approx([0.2, 0.2, 0.5])
    assert delta_n == pytest.approx([math.pi, 0.0, -math.pi / 2])


def test_wall_turning_onset_and_rate_are_recovered(walled):
    tank, rate, tracks = walled
    result = WallTurning(tank, n_bootstrap=100).compute(tracks).result
    print(result)
    assert result.identified
    # The simulator turns an agent when a solid cell is among its four nearest cell
    # centres: closer than dx / 2 to a straight wall.
    assert inside(result.onset_interval, tank.dx / 2)
    assert inside(result.turning_interval, rate)
    assert result.n_passages > 100
    assert result.position_noise == pytest.approx(0.01, rel=0.1)


def test_animals_away_from_walls_show_no_wall_turning():
    # The middle of a 40 m tank, far from its walls.
    result = WallTurning(TankGeometry.walled(40.0, 41), n_bootstrap=20).compute(
        fish(10, 3, offset=15.0)).result
    assert not result.identified and math.isnan(result.turning_rate)
    assert "too few wall encounters" in result.reason
