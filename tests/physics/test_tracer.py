"""The signalling tracer against theory: the rise rate J, the sink law, conservation,
saturation, no-flux walls and advection."""

from __future__ import annotations

import math

import numpy as np
import pytest

from jelly_sim_node import params
from jelly_sim_node.flow.snapshots import uniform_snapshot
from jelly_sim_node.physics import tracer
from jelly_sim_node.physics.grid import Grid, gradient_stencil
from jelly_sim_node.simulation import Simulation

QUIET_AGENTS = {"signaling.eps_phi0": 0.0}  # agents stay spread: the uniform-agent case


def tank_mean(sim: Simulation) -> float:
    return float(sim.tracer[sim.grid.fluid].mean())


def rise_rate(cfg: params.Config, grid: Grid) -> float:
    """J = C_phi N Omega / (2 pi A), A the fluid area."""
    return cfg.tracer.c_phi * cfg.agents.n * cfg.bell.omega / (2 * math.pi * grid.fluid_area)


def test_tank_mean_rises_at_j_without_sink():
    sim = Simulation(params.Config().updated(QUIET_AGENTS))
    j = rise_rate(sim.cfg, sim.grid)
    # The paper's 0.003 1/s uses A = 900 m^2; the fluid area inside the walls is 814 m^2.
    assert j * sim.grid.fluid_area / 900.0 == pytest.approx(0.003, rel=0.1)
    times, means = [], []
    for _ in range(20):
        sim.advance(500)
        times.append(sim.time)
        means.append(tank_mean(sim))
    slope = np.polyfit(times, means, 1)[0]
    assert slope == pytest.approx(j, rel=0.01)


def test_tank_mean_follows_the_sink_law():
    gamma = 0.02
    sim = Simulation(params.Config().updated({**QUIET_AGENTS, "tracer.gamma": gamma}))
    j = rise_rate(sim.cfg, sim.grid)
    for _ in range(12):
        sim.advance(1000)
        t = sim.time
        expected = j / gamma * (1 - math.exp(-gamma * t))
        assert tank_mean(sim) == pytest.approx(expected, rel=0.02), t


@pytest.mark.parametrize("cutoff", [1.0, 4.0])
def test_total_tracer_equals_total_deposited_to_round_off(cutoff):
    sim = Simulation(params.Config().updated({"tracer.d_phi": 0.05,
                                              "tracer.deposit_cutoff": cutoff}))
    sim.advance(3000)
    total = sim.tracer.sum() * sim.grid.dx**2
    deposited = sim.counters[0] * sim.cfg.tracer.c_phi
    assert sim.tracer.max() < 1.0  # not saturated
    assert total == pytest.approx(deposited, rel=1e-12)
    assert np.all(sim.tracer[sim.grid.solid] == 0.0)


def test_without_tracer_steering_the_deposit_cut_changes_the_tracer_and_no_agent():
    def run(cutoff):
        sim = Simulation(params.Config().updated({"signaling.eps_phi0": 0.0,
                                                  "tracer.deposit_cutoff": cutoff}))
        sim.advance(3000)
        return sim.state.copy(), sim.tracer.copy()

    (agents_1, tracer_1), (agents_4, tracer_4) = run(1.0), run(4.0)
    assert np.array_equal(agents_1, agents_4)  # eps_phi0 = 0: phi steers nobody
    assert np.abs(tracer_1 - tracer_4).max() > 1e-3 * tracer_1.max()


def test_saturation_keeps_tracer_at_most_one():
    sim = Simulation(params.Config().updated({"tracer.c_phi": 0.5, "agents.init_box": 2.0}))
    sim.advance(500)
    assert sim.tracer.max() <= 1.0
    assert sim.tracer.max() > 0.9


def _one_closure(grid: Grid, x: float, y: float, r_s: float, cutoff: float) -> np.ndarray:
    source = np.zeros(grid.solid.shape)
    scratch_x, scratch_y = np.zeros(grid.solid.shape[1]), np.zeros(grid.solid.shape[0])
    tracer.deposit(x, y, grid.dx, r_s, cutoff * r_s, 1.0, grid.solid, source, scratch_x,
                   scratch_y)
    return source


def _grid2() -> Grid:
    return Grid.from_config(params.Config().updated({"tank.size": 90.0, "tank.cells": 41}))


@pytest.mark.parametrize("cutoff", [1.0, 4.0])
def test_a_closure_deposits_c_phi_on_the_fluid_cells_within_the_cut(cutoff):
    """Appendix B: the cells within the cut get the Gaussian's share of C_phi, none beyond."""
    grid, r_s = _grid2(), 2.0
    rng = np.random.default_rng(1)
    xx, yy = np.meshgrid(grid.x_centres, grid.y_centres)
    counts = []
    for x, y in rng.uniform(3.0, 87.0, (200, 2)):
        source = _one_closure(grid, x, y, r_s, cutoff)
        d2 = (xx - x) ** 2 + (yy - y) ** 2
        assert source.sum() * grid.dx**2 == pytest.approx(1.0, rel=1e-12)
        assert np.all(source[grid.solid] == 0.0)
        marked = source > 0
        if marked.sum() > 1:  # else the nearest fluid cell took it all
            assert np.all(d2[marked] <= (cutoff * r_s) ** 2)
            expected = np.exp(-d2 / r_s**2) * marked
            np.testing.assert_allclose(source, expected / (expected.sum() * grid.dx**2),
                                       rtol=1e-12, atol=1e-300)
            assert marked.sum() == ((d2 <= (cutoff * r_s) ** 2) & grid.fluid).sum()
        counts.append(int(marked.sum()))
    if cutoff == 1.0:  # R_s = 2 m on dx = 2.2 m: the paper's footprint of 1-4 cells
        assert 1 <= min(counts) and max(counts) <= 4 and len(set(counts)) >= 3
    else:
        assert np.median(counts) > 30  # ~40 cells away from the walls


def test_a_closure_with_no_fluid_cell_within_the_cut_goes_to_the_nearest_fluid_cell():
    grid = _grid2()
    # Beside the west wall, between two cell centres: no fluid centre within 0.3 m.
    x, y = grid.dx * 1.05, grid.dx * 20.2
    source = _one_closure(grid, x, y, 0.3, 1.0)
    (j, i), = np.argwhere(source > 0)
    assert grid.fluid[j, i] and source[j, i] * grid.dx**2 == pytest.approx(1.0, rel=1e-12)
    xx, yy = np.meshgrid(grid.x_centres, grid.y_centres)
    d2 = np.where(grid.fluid, (xx - x) ** 2 + (yy - y) ** 2, np.inf)
    assert d2[j, i] == d2.min()
    # Inside a wall cell too, the nearest fluid cell takes it.
    source = _one_closure(grid, grid.dx * 0.5, grid.dx * 7.3, 0.3, 1.0)
    (j, i), = np.argwhere(source > 0)
    assert (j, i) == (7, 1)


def _blob(grid: Grid, x0: float, y0: float, width: float) -> np.ndarray:
    xx, yy = np.meshgrid(grid.x_centres, grid.y_centres)
    return np.where(grid.solid, 0.0, np.exp(-((xx - x0) ** 2 + (yy - y0) ** 2) / width**2))


def _step_tracer(phi, grid, u, v, d_phi, steps, dt):
    flux_x = np.zeros((grid.ny, grid.nx + 1))
    flux_y = np.zeros((grid.ny + 1, grid.nx))
    for _ in range(steps):
        tracer.transport(phi, grid.solid, u, v, True, d_phi, 1.0, grid.dx, dt, flux_x, flux_y)


def test_walls_are_impermeable_to_diffusing_tracer():
    grid = Grid.from_config(params.Config())
    phi = _blob(grid, 2.0, 2.0, 1.5)  # against the south-west corner
    total = phi.sum()
    zero = uniform_snapshot(grid, (0.0, 0.0))
    _step_tracer(phi, grid, zero.u, zero.v, 0.05, 2000, 0.05)
    assert phi.sum() == pytest.approx(total, rel=1e-12)
    assert phi.min() >= 0.0


@pytest.mark.parametrize("number", [0.24, 0.26])
def test_diffusion_is_stable_exactly_up_to_the_limit_the_config_enforces(number):
    """The explicit scheme multiplies a checkerboard by 1 - 8 r per step, r = D_phi dt / dx^2:
    it decays below r = 1/4 and grows above, where the config is rejected, naming the keys."""
    cfg = params.Config()
    grid = Grid.from_config(cfg)
    dt = cfg.run.dt
    d_phi = number * grid.dx**2 / dt
    jj, ii = np.indices(grid.solid.shape)
    phi = np.where(grid.solid, 0.0, 0.5 + 0.1 * (-1.0) ** (ii + jj))
    centre = grid.ny // 2, grid.nx // 2
    steps = 10  # the walls' influence moves a cell per step: the centre is 20 cells away
    zero = uniform_snapshot(grid, (0.0, 0.0))
    _step_tracer(phi, grid, zero.u, zero.v, d_phi, steps, dt)
    amplitude = abs(phi[centre] - 0.5) / 0.1
    assert amplitude == pytest.approx(abs(1.0 - 8.0 * number) ** steps, rel=1e-9)
    if number > params.MAX_DIFFUSION_NUMBER:
        with pytest.raises(params.ConfigError, match=r"tracer\.d_phi \* run\.dt / dx\^2 = 0\.26"):
            cfg.updated({"tracer.d_phi": d_phi})
    else:
        assert cfg.updated({"tracer.d_phi": d_phi}).tracer.d_phi == d_phi


def test_a_blob_moves_with_a_uniform_flow_at_the_flow_speed():
    cfg = params.Config().updated({"tank.cells": 81})
    grid = Grid.from_config(cfg)
    phi = _blob(grid, 8.0, 15.0, 1.5)
    flow = uniform_snapshot(grid, (0.1, 0.05))
    xx, yy = np.meshgrid(grid.x_centres, grid.y_centres)

    def centroid():
        return np.array([(phi * xx).sum(), (phi * yy).sum()]) / phi.sum()

    start = centroid()
    duration, dt = 100.0, 0.05
    _step_tracer(phi, grid, flow.u, flow.v, 0.0, round(duration / dt), dt)
    moved = centroid() - start
    assert moved == pytest.approx([10.0, 5.0], abs=0.1)
    assert phi.min() >= -1e-12 and phi.max() <= 1.0 + 1e-12  # limiter: no new extrema


def test_transport_and_gradient_by_rows_give_the_whole_grids_bits():
    """What threads share out of a large grid (stepper.py): rows in chunks, fluxes of all
    first, then the update, then the gradient, must equal the whole-grid call, bit for bit,
    with advection, walls and an obstacle inside."""
    from jelly_sim_node.physics.grid import gradient

    cfg = params.Config().updated({"tank.cells": 161})
    grid = Grid.from_config(cfg)
    flow = uniform_snapshot(grid, (0.1, -0.05))
    flow.u *= 1.0 + 0.5 * np.sin(np.arange(grid.ny) / 7.0)[:, None]  # sheared: both signs
    flow.v *= np.cos(np.arange(grid.nx) / 5.0)[None, :]
    solid = grid.solid.copy()
    solid[70:90, 60:75] = True
    phi = np.where(solid, 0.0, _blob(grid, 12.0, 14.0, 4.0) + 0.3 * _blob(grid, 20.0, 8.0, 2.0))
    stencil = gradient_stencil(solid, grid.dx)
    whole, rows = phi.copy(), phi.copy()
    fx, fy = np.zeros((grid.ny, grid.nx + 1)), np.zeros((grid.ny + 1, grid.nx))
    bounds = [(0, 1), (1, 40), (40, 41), (41, 120), (120, grid.ny)]
    gx_w, gy_w, gx_r, gy_r = (np.zeros_like(phi) for _ in range(4))
    for _ in range(30):
        tracer.transport(whole, solid, flow.u, flow.v, True, 0.01, 0.999, grid.dx, 0.05, fx, fy)
        for lo, hi in bounds:
            tracer.transport_fluxes(rows, solid, flow.u, flow.v, True, 0.01, grid.dx, fx, fy,
                                    lo, hi)
        for lo, hi in bounds:
            tracer.transport_update(rows, solid, fx, fy, 0.999, grid.dx, 0.05, lo, hi)
    gradient(whole, stencil, gx_w, gy_w, 0, grid.ny)
    for lo, hi in bounds:
        gradient(rows, stencil, gx_r, gy_r, lo, hi)
    assert not np.array_equal(whole, phi)  # it moved
    assert np.array_equal(whole, rows)
    assert np.array_equal(gx_w, gx_r) and np.array_equal(gy_w, gy_r)
    assert np.abs(gx_w).max() > 0.0
