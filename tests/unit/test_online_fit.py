"""The online fit's window and calibration rule (`jelly_sim_node.twin.online_fit`): frames fed
one by one with their stamps, as the fit node receives them (in the twin's coordinates, some
lost on the way), come back as the recording they were cut from, in tank metres; the fit of a
window recovers the known truth of a simulated recording; `moved_beyond` moves only the keys
whose current value the estimate's interval excludes.

Truth: the simulator's grid-1 tank (30 m, 41 cells) with 40 agents at V0 = 0.25 m/s (the base
config's 0.15) and D_theta = 1 rad^2/s^3 (tau_p = 25 s, the base's 250 s), no tracer coupling,
recorded for 40 s at 10 fps with 1 cm tracker noise."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from scipy import special

from jelly_sim_node import load_config
from jelly_sim_node.twin.fit.synthetic import tracked
from jelly_sim_node.twin.fit.twin_runs import frame_step, simulate_tracks
from jelly_sim_node.twin.online_fit import (
    Estimate,
    ObservedWindow,
    fit_window,
    fluid_box,
    moved_beyond,
)

FPS = 10.0
TRUTH = {"agents.n": 40, "swimming.v0": 0.25, "noise.d_theta": 1.0,
         "signaling.eps_phi0": 0.0, "run.dt": frame_step(FPS)}
T0 = 1000.0  # [s] stamp of the recording's first frame


@pytest.fixture(scope="module")
def recording():
    """(the recording in twin coordinates, the config it was simulated with)."""
    cfg = load_config(overrides=TRUTH)
    tracks = simulate_tracks(cfg, FPS, 40.0, seed=1)
    return tracked(tracks, noise=0.01, missing=0.02, swaps=0, seed=2), cfg


def feed(window: ObservedWindow, tracks, frames) -> None:
    for k in frames:
        window.add(T0 + tracks.time[k], tracks.ids, tracks.positions[k])


def test_fluid_box_is_the_tank_between_the_wall_cells(recording):
    cfg = recording[1]
    dx = cfg.tank.size / cfg.tank.cells
    solid = np.ones((cfg.tank.cells,) * 2, bool)
    solid[1:-1, 1:-1] = False
    corner, size = fluid_box(solid, dx)
    assert corner == pytest.approx((dx, dx)) and size == pytest.approx(cfg.tank.size - 2 * dx)
    assert fluid_box(solid, dx, (5.0, -1.0))[0] == pytest.approx((5.0 + dx, dx - 1.0))
    with pytest.raises(ValueError, match="no fluid cell"):
        fluid_box(np.ones((4, 4), bool), 1.0)
    solid[1, 1:-1] = True  # one more row of wall: 38 x 39 cells of fluid
    with pytest.raises(ValueError, match="square"):
        fluid_box(solid, dx)


def test_the_window_is_the_last_seconds_of_the_recording_in_tank_metres(recording):
    tracks, cfg = recording
    dx = cfg.tank.size / cfg.tank.cells
    lost = np.random.default_rng(0).random(tracks.n_frames) < 0.1
    lost[[-1, -151]] = False  # the window's first and last frames arrive
    window = ObservedWindow(15.0)
    feed(window, tracks, np.nonzero(~lost)[0])
    last = slice(tracks.n_frames - 151, tracks.n_frames)  # 15 s at 10 fps: 151 frames
    assert window.n_frames == int((~lost[last]).sum())
    assert window.span == pytest.approx(15.0) and window.fps == pytest.approx(FPS)
    assert window.newest == pytest.approx(T0 + tracks.time[-1])
    got = window.tracks(origin=(dx, dx))
    assert got.units == "m" and got.fps == pytest.approx(FPS) and got.n_frames == 151
    np.testing.assert_allclose(got.time, T0 + tracks.time[last], atol=1e-9)
    seen = np.isfinite(tracks.positions[last, :, 0]).any(axis=0)
    np.testing.assert_array_equal(got.ids, tracks.ids[seen])
    want = tracks.positions[last][:, seen] - dx
    want[lost[last]] = np.nan  # a frame lost on the way is a gap
    np.testing.assert_allclose(got.positions, want, atol=1e-12)
    assert got.qa.observed_points == int(np.isfinite(want[..., 0]).sum())


def test_ids_seen_in_some_frames_are_columns_missing_elsewhere():
    window = ObservedWindow(10.0)
    window.add(0.0, np.array([7, 3]), np.array([[1.0, 1.0], [2.0, 2.0]]))
    window.add(0.5, np.array([3, 9, 3]), np.array([[2.5, 2.0], [4.0, 4.0], [8.0, 8.0]]))
    window.add(1.0, np.array([7, 9]), np.array([[np.nan, 1.0], [4.0, 4.5]]))
    t = window.tracks()
    np.testing.assert_array_equal(t.ids, [3, 7, 9])
    nan = [np.nan, np.nan]
    np.testing.assert_array_equal(t.positions, [[[2.0, 2.0], [1.0, 1.0], nan],
                                                [[2.5, 2.0], nan, [4.0, 4.0]],
                                                [nan, nan, [4.0, 4.5]]])
    assert window.duplicate_ids == 1  # id 3 twice in one frame: the first kept


def test_old_frames_leave_the_window_and_a_stamp_going_back_starts_it_again():
    window = ObservedWindow(2.0)
    for k in range(50):
        window.add(0.1 * k, np.array([1]), np.array([[0.1 * k, 0.0]]))
    assert window.n_frames == 21 and window.span == pytest.approx(2.0)
    window.add(4.9, np.array([1]), np.array([[9.0, 0.0]]))  # the same stamp again: replaces
    assert window.n_frames == 21 and window.repeated == 1
    assert window.tracks().positions[-1, 0, 0] == 9.0
    window.add(1.0, np.array([1]), np.array([[0.0, 0.0]]))  # a reset clock
    assert window.n_frames == 1 and window.restarts == 1
    with pytest.raises(ValueError, match="1 frame in the window"):
        window.tracks()
    window.add(1.1, np.array([1]), np.array([[0.0, 0.0]]))
    window.add(2.9, np.array([1]), np.array([[0.0, 0.0]]))  # 18 rows for 3 frames
    window.add(3.0, np.array([1]), np.array([[0.0, 0.0]]))
    window.add(3.1, np.array([1]), np.array([[0.0, 0.0]]))
    window.tracks()
    window.window = 100.0
    window.add(50.0, np.array([1]), np.array([[0.0, 0.0]]))  # 490 rows for 6 frames
    with pytest.raises(ValueError, match="no frame rate"):
        window.tracks()
    with pytest.raises(ValueError, match="positive"):
        ObservedWindow(0.0)


def test_moved_beyond_moves_only_what_the_interval_excludes():
    estimates = {"swimming.v0": Estimate(0.25, 0.24, 0.26),
                 "noise.d_theta": Estimate(1.0, 0.7, 1.5),
                 "bell.omega": Estimate(7.5, math.nan, math.nan),
                 "walls.turning_rate": Estimate(2.0, 1.5, 2.5)}
    current = {"swimming.v0": 0.15, "noise.d_theta": 0.7, "bell.omega": 1.0}
    assert moved_beyond(estimates, current) == {"swimming.v0": 0.25}  # bound included
    assert moved_beyond(estimates, {"swimming.v0": 0.2599}) == {}
    assert moved_beyond(estimates, {"noise.d_theta": 1.6, "walls.turning_rate": 0.5}) == {
        "noise.d_theta": 1.0, "walls.turning_rate": 2.0}
    assert moved_beyond({}, current) == {}


def test_a_window_fit_recovers_the_truth_and_keeps_the_rest(recording):
    """The first and the last 20 s, the first with 30 of the 40 tracks: V0's interval (which
    carries J_v's: V0 = <V> / (e^-Jv I0(Jv)) with a fitted J_v) and tau_p's hold the truth
    in both (the frames near walls are cut though the wall turning is not identified: turns
    left in shorten tau_p), the second holds the first's V0 (a calibration from the first is
    not undone by the second), the base's V0 and D_theta are moved; what is not identified
    is named with its reason."""
    tracks, cfg = recording
    dx = cfg.tank.size / cfg.tank.cells
    base = load_config()
    fits = []
    for first, animals in ((0, 30), (200, None)):
        window = ObservedWindow(20.0)
        feed(window, tracks, range(first, first + 201))
        fits.append(fit_window(window.tracks((dx, dx)), cfg.tank.size - 2 * dx, base,
                               n_bootstrap=4, max_animals=animals))
    assert fits[0].fitted_animals == 30 and fits[1].fitted_animals == 40
    assert "30 of the 40 tracks fitted" in "; ".join(fits[0].notes)
    for fit in fits:
        assert fit.animals == 39  # 40 agents, 2 % of the points lost
        assert fit.fps == pytest.approx(FPS) and fit.span == pytest.approx(20.0)
        tau = next(r for r in fit.rows if r.symbol == "tau_p")
        assert tau.low <= 25.0 <= tau.high
        assert set(fit.estimates) <= {r.config_key for r in fit.rows if r.identified}
        v0, jv = fit.estimates["swimming.v0"], fit.estimates["swimming.jv"]
        assert v0.low <= 0.25 <= v0.high and jv.low <= 1.0 <= jv.high
        log_profile = lambda j: math.log(special.i0e(j))
        assert math.log(v0.high / v0.low) > log_profile(jv.low) - log_profile(jv.high)
        assert 0.5 < fit.estimates["noise.d_theta"].value < 2.0
        assert fit.position_noise == pytest.approx(0.01, rel=0.1)
        assert "walls.turning_rate" in fit.not_identified  # too few wall passages in 20 s
        moved = moved_beyond(fit.estimates, {"swimming.v0": base.swimming.v0,
                                             "noise.d_theta": base.noise.d_theta})
        assert set(moved) == {"swimming.v0", "noise.d_theta"}
        q = fit.quality()
        assert q["identified"] == len(fit.estimates) and 0 < q["free_swimming_fraction"] <= 1
    first, second = fits
    assert moved_beyond(second.estimates, {"swimming.v0": first.estimates["swimming.v0"].value}
                        ) == {}


def test_a_window_the_fit_cannot_use_is_named(recording):
    tracks, _ = recording
    short = dataclasses.replace(tracks, frames=tracks.frames[:20], time=tracks.time[:20],
                                positions=tracks.positions[:20])
    with pytest.raises(ValueError, match="too few frames"):
        fit_window(short, 28.5, load_config())
    with pytest.raises(ValueError, match="max_animals"):
        fit_window(tracks, 28.5, load_config(), max_animals=1)



def test_a_held_pulse_gives_the_v0_of_that_pulse(recording):
    """Without the pulse fit, V0 = <V> / (e^-Jv I0(Jv)) takes the base's J_v: a twin that
    keeps its pulse gets the V0 that gives the animals' mean speed with that pulse."""
    tracks, cfg = recording
    dx = cfg.tank.size / cfg.tank.cells
    window = ObservedWindow(20.0)
    feed(window, tracks, range(tracks.n_frames))
    base = load_config(overrides={"swimming.jv": 0.5})
    held = fit_window(window.tracks((dx, dx)), cfg.tank.size - 2 * dx, base, n_bootstrap=2,
                      fit_pulse=False)
    rows = {r.symbol: r for r in held.rows}
    assert not rows["J_v"].identified and "held" in rows["J_v"].reason
    assert rows["J_v"].value == 0.5 and not rows["Omega"].identified
    assert rows["V0"].value == pytest.approx(rows["<V>"].value / special.i0e(0.5), rel=1e-9)
