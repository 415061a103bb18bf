"""Agents and tracer in a flow: counter-current swimming, turbulence avoidance, advection,
the outlet as the only tracer sink, and passive agents piling up in front of the outlet."""

from __future__ import annotations

import math

import numpy as np
import pytest

from jelly_sim_node import params
from jelly_sim_node.flow.providers import SteadyFlow
from jelly_sim_node.flow.snapshots import FlowSnapshot
from jelly_sim_node.physics import model
from jelly_sim_node.physics.grid import Grid
from jelly_sim_node.simulation import Simulation

OPEN_WATER = {"tank.size": 400.0, "agents.init_box": 100.0, "noise.d_theta": 0.0,
              "signaling.eps_phi0": 0.0, "tracer.c_phi": 0.0}


def with_state(sim: Simulation, x, y, theta) -> Simulation:
    state = sim.state.copy()
    state[model.X], state[model.Y], state[model.THETA] = x, y, theta
    state[model.NOISE] = 0.0
    sim.reset(state)
    return sim


def uniform_current(speed: float, extra: dict, n: int = 64) -> Simulation:
    cfg = params.Config().updated({**OPEN_WATER, "agents.n": n, "flow.kind": "uniform",
                                   "flow.uniform_velocity": [speed, 0.0],
                                   "turbulence.eps_c0": 0.0, **extra})
    headings = np.linspace(-2.8, 2.8, n)  # all but straight downstream (the unstable point)
    return with_state(Simulation(cfg), np.full(n, 150.0), np.linspace(150, 250, n), headings)


def test_agents_turn_to_face_a_current_above_the_threshold():
    sim = uniform_current(0.045, {})
    sim.advance(6000)  # 60 s against eps_U0 = 0.16 rad/s
    against = np.cos(sim.state[model.THETA] - math.pi)
    assert against.min() > 0.99


def test_agents_ignore_a_current_below_the_threshold():
    sim = uniform_current(0.02, {})
    before = sim.state[model.THETA].copy()
    sim.advance(6000)
    assert np.abs(np.angle(np.exp(1j * (sim.state[model.THETA] - before)))).max() < 0.01


def shear_flow(grid: Grid, k: float, y0: float) -> SteadyFlow:
    """u = k (y - y0)^2, v = 0: |C| = 2 k |y - y0| rises away from y0."""
    y_u = (np.arange(grid.ny) + 0.5) * grid.dx
    u = np.repeat((k * (y_u - y0) ** 2)[:, None], grid.nx + 1, axis=1)
    v = np.zeros((grid.ny + 1, grid.nx))
    return SteadyFlow(FlowSnapshot(0.0, u, v).derive(grid, no_slip=False))


def test_turbulence_avoidance_turns_agents_down_the_vorticity_gradient():
    cfg = params.Config().updated({**OPEN_WATER, "tank.cells": 81, "agents.n": 64,
                                   "counter_current.eps_u0": 0.0, "swimming.v0": 0.01})
    grid = Grid.from_config(cfg)
    flow = shear_flow(grid, 2.5e-4, 100.0)  # |C| = 0.01 1/s at y = 120 m, twice S_C2
    sim = Simulation(cfg, flow=flow)
    # Any heading but within 0.3 rad of straight up the gradient (the unstable point).
    headings = np.concatenate([np.linspace(-1.4, 1.27, 32), np.linspace(1.87, 4.5, 32)])
    with_state(sim, np.linspace(150, 250, 64), np.full(64, 120.0), headings)
    absc = np.interp(120.0, grid.y_centres, flow.snapshot.abs_vorticity[:, 40])
    assert absc == pytest.approx(0.01, rel=0.05)
    sim.advance(6000)  # 60 s against eps_C0 = 0.08 rad/s
    assert np.sin(sim.state[model.THETA]).max() < -0.95  # heading south, to lower |C|


def channel_config(extra: dict) -> params.Config:
    """A 30 m channel: inlet over the whole west wall, outlet over the whole east wall."""
    wall = {"start": 0.0, "end": 30.0}
    return params.Config().updated({
        "agents.n": 1, "tracer.c_phi": 0.0, "tracer.d_phi": 0.001, "flow.kind": "navier_stokes",
        "flow.rho": 1000.0, "flow.mu": 20.0, "flow.inflow_speed": 0.05, "flow.spinup": 600.0,
        "flow.inlets": [{"wall": "west", **wall}], "flow.outlets": [{"wall": "east", **wall}],
        **extra})


def test_tracer_blob_moves_with_the_flow_and_leaves_through_the_outlet():
    sim = Simulation(channel_config({}))
    g = sim.grid
    xx, yy = np.meshgrid(g.x_centres, g.y_centres)
    sim.set_tracer(np.exp(-((xx - 8.0) ** 2 + (yy - 15.0) ** 2) / 2.0**2))
    total0 = sim.tracer.sum()
    speed = sim.flow.bracket(0.0)[0].centre_velocity()[0][20, 10]  # centre-line u
    assert speed > 0.05  # faster than the mean: the profile is parabolic

    def centroid_x():
        return (sim.tracer * xx).sum() / sim.tracer.sum()

    start = centroid_x()
    sim.advance(10000)  # 100 s: the blob has not reached the outlet yet
    assert sim.tracer.sum() == pytest.approx(total0, rel=1e-6)  # advection conserves
    assert (centroid_x() - start) / 100.0 == pytest.approx(speed, rel=0.1)
    sim.advance(60000)  # 600 s more: it has left through the outlet, the only sink
    assert sim.tracer.sum() < 0.02 * total0
    assert sim.tracer.min() >= 0.0


def test_passive_agents_stay_in_fluid_and_pile_up_in_front_of_the_outlet(config_dir):
    # The paper's inflow tank in a developed flow, agents with no preference and no speed
    # response; v0 = 0 makes them purely advected, the clearest case of the outlet trap.
    flow_cfg = params.load_config(
        config_dir / "grid2_flow.yaml",
        {"agents.n": 300, "signaling.eps_phi0": 0.0, "counter_current.eps_u0": 0.0,
         "turbulence.eps_c0": 0.0, "swimming.v1": 0.0, "swimming.v0": 0.0,
         "flow.spinup": 3000.0, "tracer.c_phi": 0.0})
    sim = Simulation(flow_cfg)
    g = sim.grid
    outlet = flow_cfg.flow.outlets[0]
    near = lambda: ((sim.state[model.X] > g.size - g.dx - 6.0)
                    & (np.abs(sim.state[model.Y] - 0.5 * (outlet.start + outlet.end)) < 6.0))
    before = near().mean()
    for _ in range(40):  # 4000 s, checked every 100 s
        sim.advance(10000)
        assert not g.in_solid(sim.state[model.X], sim.state[model.Y]).any()
        assert sim.n_agents == 300
    assert before < 0.02
    assert near().mean() > 5 * before + 0.05


def test_reset_restarts_a_solved_flow_from_its_start():
    sim = Simulation(channel_config({"flow.spinup": 0.0}))
    sim.advance(2000)
    later = sim.flow.bracket(sim.time)[0].u.copy()
    sim.reset()
    assert sim.time == 0.0
    start = sim.flow.bracket(0.0)[0].u
    assert not np.array_equal(start, later)  # the flow too is back at its start
    sim.advance(2000)
    assert np.array_equal(sim.flow.bracket(sim.time)[0].u, later)
