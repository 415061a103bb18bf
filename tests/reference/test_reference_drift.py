"""The compiled drift and step agree with an independent plain-NumPy implementation
(numpy_step.py beside this file, written from MODEL.md array by array)."""

from __future__ import annotations

import numpy as np
import numpy_step
import pytest

from jelly_sim_node import params
from jelly_sim_node.flow.snapshots import uniform_snapshot
from jelly_sim_node.physics import model
from jelly_sim_node.physics.neighbors import build_neighbor_list
from jelly_sim_node.simulation import Simulation


def crowded_sim(extra: dict) -> Simulation:
    cfg = params.Config().updated({"agents.n": 600, "agents.init_box": 6.0,
                                   "signaling.s_phi2": 0.05, "signaling.eps_phi0": 0.5, **extra})
    sim = Simulation(cfg)
    rng = np.random.default_rng(5)
    state = sim.state.copy()
    state[model.X, :100] = sim.grid.dx + 2.0 * rng.random(100)  # some against the walls
    sim.reset(state)
    xx, yy = np.meshgrid(sim.grid.x_centres, sim.grid.y_centres)
    sim.set_tracer(0.3 + 0.2 * np.sin(xx / 3.0) * np.cos(yy / 4.0))
    return sim


def compiled_drift(sim, snapshot, has_flow):
    """The whole d(state)/dt: `model.drift`'s rows, then the affine ones."""
    out = np.zeros_like(sim.state)
    nl, g, a = sim.neighbors, sim.grid, snapshot
    c = nl.cells
    needed = build_neighbor_list(sim.state[model.X], sim.state[model.Y], nl.radius, nl.cell_size,
                                 nl.cells_x, c.table_size, c.bucket_start, c.cursor, c.order,
                                 c.sorted_x, c.sorted_y, c.bucket_of, nl.pairs, nl.count,
                                 nl.members, nl.member_of, nl.ref_x, nl.ref_y)
    assert needed <= nl.capacity
    pulse = np.zeros(sim.n_agents)
    model.bell_pulses(sim.state[model.BELL], sim.params[model.P_JV], pulse)
    work = np.zeros((model.REPULSION_ROWS, sim.n_agents))
    model.repulsion(sim.state[model.X], sim.state[model.Y], sim.params[model.P_RI], nl.pairs,
                    nl.count, nl.members, work)
    model.drift(sim.state, pulse, work, np.zeros(model.BLOCK_SIZE), out, sim.params, g.dx,
                g.corner_masks, sim.coefficients.wall_torque, sim.tracer, sim.tracer_gx,
                sim.tracer_gy, has_flow, a.u, a.v, a.abs_vorticity, a.grad_abs_vorticity_x,
                a.grad_abs_vorticity_y, 0, sim.n_agents)
    rows = slice(model.N_DRIFT_ROWS, None)
    out[rows] = sim.affine[0, rows, None] * sim.state[rows] + sim.affine[1, rows, None]
    return out


# The narrow tracer window has both edges' responses off their plateaus at once (the
# compiled drift evaluates the farther edge only then: `model.tracer_edges_apart`). In the
# 6 m box every agent is a member of the Verlet list; in the 25 m box few are, and the
# repulsion works on copies of their positions (`model.repulsion`).
@pytest.mark.parametrize("velocity, window", [
    (None, {}), ((0.04, -0.02), {}),
    (None, {"signaling.s_phi1": 12.0, "signaling.s_phi2": 0.3}),
    (None, {"agents.init_box": 25.0})])
def test_compiled_drift_equals_numpy_drift(velocity, window):
    sim = crowded_sim(window)
    assert model.tracer_edges_apart(sim.params) == ("signaling.s_phi1" not in window)
    snap = uniform_snapshot(sim.grid, velocity or (0.0, 0.0))
    flow = None
    if velocity:
        # A sheared current, so that vorticity and its gradient are non-zero too.
        snap.u *= 1.0 + 0.5 * np.sin(np.arange(snap.u.shape[0]) / 5.0)[:, None]
        snap.derive(sim.grid)
        flow = (snap.u, snap.v, snap.abs_vorticity, snap.grad_abs_vorticity_x,
                snap.grad_abs_vorticity_y)
    got = compiled_drift(sim, snap, velocity is not None)
    crowded = "agents.init_box" not in window
    assert (sim.neighbors.count[1] == sim.n_agents) == crowded
    assert sim.neighbors.count[0] > 10
    want = numpy_step.drift(sim.state, sim.params, sim.grid.solid, sim.grid.dx, sim.tracer,
                            sim.tracer_gx, sim.tracer_gy, flow)
    assert np.abs(got[model.X:model.Y + 1]).max() > 0.1  # repulsion and swimming are on
    np.testing.assert_allclose(got, want, rtol=1e-9, atol=1e-12)


@pytest.mark.parametrize("cutoff", [1.0, 4.0])
def test_compiled_step_equals_numpy_step(cutoff):
    a = crowded_sim({"tracer.c_phi": 0.05, "tracer.deposit_cutoff": cutoff})
    b = crowded_sim({"tracer.c_phi": 0.05, "tracer.deposit_cutoff": cutoff})
    ref = numpy_step.NumpyStepper(b)
    for _ in range(30):
        a.advance(1)
        ref.step()
    # Summation orders differ (pair sums, kernel stencils), and 600 crowded agents amplify
    # round-off a little each step: agreement to 1e-8 after 30 steps.
    np.testing.assert_allclose(a.state, b.state, rtol=0, atol=1e-8)
    np.testing.assert_allclose(a.tracer, b.tracer, rtol=1e-8, atol=1e-13)
    assert a.counters[0] > 0  # bell closures deposited tracer


def test_the_list_skin_weighs_listed_pairs_against_list_builds():
    from jelly_sim_node.physics import neighbors

    r_i, size, n = 0.15, 90.0, 1000

    def chosen(listed, served):
        search = np.zeros(5)
        neighbors.set_skin(search, r_i, 0.3 * r_i, size)
        search[neighbors.SERVED] = served
        neighbors.retune(search, listed, n, r_i, size)
        assert search[neighbors.CELL_SIZE] == 2 * search[neighbors.RADIUS]
        assert search[neighbors.SERVED] == 0
        return round((search[neighbors.RADIUS] - r_i) / r_i, 2)

    assert chosen(10, 15) == 0.8  # sparse: pairs cost nothing, builds do
    assert chosen(5000, 15) == 0.3  # clustered: five pairs per agent
    assert chosen(1200, 10) == 0.5  # crowded and short-lived, as 131072 agents on grid 2
    assert chosen(10, 0) == 0.3  # no list yet: the default
