"""The agent model against theory: speeds, heading persistence, repulsion, walls, tracer
response. Everything runs through `Simulation`, the same path as a batch run."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.special import i0

from jelly_sim_node import params
from jelly_sim_node.physics import model
from jelly_sim_node.physics.grid import corner_masks
from jelly_sim_node.simulation import Simulation

BIG_TANK = {"tank.size": 400.0, "agents.init_box": 100.0}  # walls out of reach for minutes


def make(overrides: dict, n: int | None = None) -> Simulation:
    cfg = params.Config().updated({**({"agents.n": n} if n else {}), **overrides})
    return Simulation(cfg)


def place(sim: Simulation, x, y, theta, bell_phase=None) -> None:
    state = sim.state.copy()
    n = state.shape[1]
    state[model.X] = np.broadcast_to(x, n)
    state[model.Y] = np.broadcast_to(y, n)
    state[model.THETA] = np.broadcast_to(theta, n)
    if bell_phase is not None:
        state[model.BELL] = np.broadcast_to(bell_phase, n)
    state[model.NOISE] = 0.0
    sim.reset(state)


def straight_swimmers(extra: dict) -> dict:
    # No heading noise and no turning: agents swim straight, so displacement / time is the
    # time-mean speed.
    return {**BIG_TANK, "noise.d_theta": 0.0, "signaling.eps_phi0": 0.0, "tracer.c_phi": 0.0,
            "counter_current.eps_u0": 0.0, "turbulence.eps_c0": 0.0, **extra}


def test_mean_speed_in_still_water_is_v0_exp_minus_jv_i0_jv():
    sim = make(straight_swimmers({}), n=400)
    rng = np.random.default_rng(0)
    x0 = 150 + 100 * rng.random(400)
    y0 = 150 + 100 * rng.random(400)
    place(sim, x0, y0, rng.uniform(-np.pi, np.pi, 400), rng.uniform(0, 2 * np.pi, 400))
    duration = 100.0
    sim.advance(round(duration / sim.dt))
    speed = np.hypot(sim.state[model.X] - x0, sim.state[model.Y] - y0).mean() / duration
    expected = 0.15 * math.exp(-1.0) * i0(1.0)
    assert expected == pytest.approx(0.0699, abs=5e-5)
    assert speed == pytest.approx(expected, rel=2e-3)


def test_mean_speed_against_a_current_follows_the_flow_speed_response():
    current = 0.045
    sim = make(straight_swimmers({"flow.kind": "uniform",
                                  "flow.uniform_velocity": [current, 0.0]}), n=200)
    rng = np.random.default_rng(1)
    x0 = 200 + 50 * rng.random(200)
    y0 = 150 + 100 * rng.random(200)
    place(sim, x0, y0, np.pi, rng.uniform(0, 2 * np.pi, 200))  # heading west, into the current
    duration = 100.0
    sim.advance(round(duration / sim.dt))
    through_water = (x0 - (sim.state[model.X] - current * duration)) / duration
    expected = (0.15 + 0.5 * current / (0.6 + current)) * math.exp(-1.0) * i0(1.0)
    assert expected == pytest.approx(0.0861, abs=5e-5)
    assert through_water.mean() == pytest.approx(expected, rel=2e-3)


def test_heading_correlation_decays_with_persistence_time_lambda2_over_d_theta():
    lam, d_theta = 5.0, 0.1
    sim = make({**BIG_TANK, "signaling.eps_phi0": 0.0, "tracer.c_phi": 0.0}, n=3000)
    theta0 = sim.state[model.THETA].copy()
    tau_p = lam**2 / d_theta
    assert tau_p == 250.0
    for t in (25.0, 50.0, 100.0):
        sim.advance(round((t - sim.time) / sim.dt))
        corr = np.cos(sim.state[model.THETA] - theta0).mean()
        # OU-driven heading from the stationary law: Var = 2 D / lam^2 (t - (1 - e^-lam t)/lam),
        # which is exp(-t / tau_p) up to the short correction.
        expected = math.exp(-(t - (1 - math.exp(-lam * t)) / lam) / tau_p)
        assert corr == pytest.approx(expected, abs=0.03), t
    assert corr == pytest.approx(math.exp(-100.0 / tau_p), abs=0.03)


def test_two_agents_inside_the_interaction_radius_separate():
    sim = make({**straight_swimmers({}), "swimming.v0": 0.0}, n=2)
    place(sim, [200.0, 200.05], [200.0, 200.0], 0.0)
    distances = []
    for _ in range(20):
        sim.advance(10)
        distances.append(np.ptp(sim.state[model.X]))
    assert np.all(np.diff(distances) > 0)
    assert distances[-1] > 0.14  # approaches R_i = 0.15 from inside, then no force
    assert np.all(np.abs(sim.state[model.Y] - 200.0) < 1e-12)  # repulsion is along the line


def test_coincident_agents_give_finite_state():
    sim = make({"agents.init_box": 2.0}, n=50)
    place(sim, 15.0, 15.0, np.linspace(-3, 3, 50))
    sim.advance(200)
    assert np.isfinite(sim.state).all()
    assert np.ptp(sim.state[model.X]) > 0.1  # they spread out


@pytest.mark.parametrize("n, spread, size", [(60, 0.3, 30.0), (1500, 1.5, 90.0)])
def test_verlet_list_holds_every_pair_within_its_radius_once(n, spread, size):
    """Against all pairs by brute force, in clumps (many neighbours) in a tank of far more
    cells than hash buckets (cells of the 2 x 2 block share buckets)."""
    from jelly_sim_node.physics.neighbors import NeighborList, build_neighbor_list

    rng = np.random.default_rng(n)
    centres = rng.uniform(5.0, size - 5.0, (5, 2))
    pos = centres[rng.integers(0, 5, n)] + rng.normal(0.0, spread / 3, (n, 2))
    pos = np.clip(pos, 1.0, size - 1.0)
    nl = NeighborList.allocate(n, size, 0.15)
    c = nl.cells
    assert (size / nl.cell_size) ** 2 > 4 * c.table_size  # hash collisions are common
    needed = build_neighbor_list(pos[:, 0], pos[:, 1], nl.radius, nl.cell_size, nl.cells_x,
                                 c.table_size, c.bucket_start, c.cursor, c.order, c.sorted_x,
                                 c.sorted_y, c.bucket_of, nl.pairs, nl.count, nl.members,
                                 nl.member_of, nl.ref_x, nl.ref_y)
    while needed > nl.capacity:
        nl = nl.grow(needed)
        needed = build_neighbor_list(pos[:, 0], pos[:, 1], nl.radius, nl.cell_size,
                                     nl.cells_x, c.table_size, c.bucket_start, c.cursor, c.order,
                                     c.sorted_x, c.sorted_y, c.bucket_of, nl.pairs, nl.count,
                                     nl.members, nl.member_of, nl.ref_x, nl.ref_y)
    listed, n_members = nl.count
    agents = nl.members[nl.pairs[:, :listed]]
    found = sorted(map(tuple, np.sort(agents, axis=0).T.tolist()))
    d2 = ((pos[:, None, :] - pos[None, :, :]) ** 2).sum(-1)
    i, j = np.nonzero(np.triu(d2 < nl.radius**2, 1))
    assert len(i) > n // 2  # the clumps make plenty of pairs
    assert found == sorted(zip(i.tolist(), j.tolist()))  # all of them, none twice
    assert n_members == len(set(i.tolist()) | set(j.tolist())) or n_members == n


@pytest.mark.parametrize("name, position, heading", [
    ("west", (1.1, 15.0), math.pi), ("east", (28.9, 15.0), 0.0),
    ("south", (15.0, 1.1), -math.pi / 2), ("north", (15.0, 28.9), math.pi / 2),
    ("south-west", (1.1, 1.1), -3 * math.pi / 4), ("south-east", (28.9, 1.1), -math.pi / 4),
    ("north-west", (1.1, 28.9), 3 * math.pi / 4), ("north-east", (28.9, 28.9), math.pi / 4),
])
def test_agent_heading_into_a_wall_or_corner_turns_away_within_about_a_second(
        name, position, heading):
    # Repulsion off: the 16 agents start at one point and must not push each other away.
    sim = make({"signaling.eps_phi0": 0.0, "tracer.c_phi": 0.0,
                "repulsion.interaction_radius": 1e-6}, n=16)
    # Headings spread +-0.3 rad around straight into the wall; straight-on agents need the
    # noise to leave the unstable fixed point, so allow a little more than 1 s for all.
    place(sim, position[0], position[1], heading + np.linspace(-0.3, 0.3, 16))
    into = np.array([math.cos(heading), math.sin(heading)])
    turned_at = np.full(16, np.nan)
    for step in range(400):
        sim.advance(1)
        assert not sim.grid.in_solid(sim.state[model.X], sim.state[model.Y]).any(), name
        e = np.stack([np.cos(sim.state[model.THETA]), np.sin(sim.state[model.THETA])])
        away = (into @ e) < 0
        turned_at[np.isnan(turned_at) & away] = sim.time
    assert not np.isnan(turned_at).any(), f"{name}: some agents never turned"
    assert np.median(turned_at) < 1.2, name
    assert turned_at.max() < 3.0, name


def test_no_agent_is_ever_in_a_solid_cell_over_a_long_dense_run():
    sim = make({"signaling.eps_phi0": 0.64}, n=1024)
    n, dx = sim.n_agents, sim.grid.dx
    # Half the swarm packed against the west wall and into the south-west corner: repulsion
    # throws agents at the walls, so the reset is exercised, not just the wall turning.
    rng = np.random.default_rng(3)
    x0, y0 = sim.state[model.X].copy(), sim.state[model.Y].copy()
    x0[:512] = dx + 0.4 * rng.random(512)
    y0[:512] = dx + 3.0 * rng.random(512)
    place(sim, x0, y0, sim.state[model.THETA])
    for _ in range(300):  # 60 s, checked every 0.2 s
        sim.advance(20)
        x, y = sim.state[model.X], sim.state[model.Y]
        assert not sim.grid.in_solid(x, y).any()
        assert sim.state.shape[1] == n and np.isfinite(sim.state).all()
    assert sim.counters[1] > 100  # moves into walls did happen and were reset
    assert sim.neighbors.capacity > 4 * n + 64  # the packed start outgrew the Verlet list


def _linear_tracer(sim: Simulation, low: float, high: float) -> None:
    x = sim.grid.x_centres
    ramp = low + (high - low) * (x - x[1]) / (x[-2] - x[1])
    sim.set_tracer(np.broadcast_to(ramp, sim.tracer.shape).copy())


def _tracer_follow_config() -> dict:
    return {"signaling.eps_phi0": 2.0, "tracer.c_phi": 0.0, "tracer.d_phi": 0.0,
            "noise.d_theta": 0.0, "agents.init_box": 4.0}


def test_agents_turn_up_a_tracer_gradient_inside_the_response_window():
    sim = make(_tracer_follow_config(), n=64)
    place(sim, 15.0 + np.linspace(-2, 2, 64), 15.0, np.linspace(1.0, 5.0, 64))  # not east
    _linear_tracer(sim, 0.3, 0.6)  # inside 0.17 < phi < 0.83, rising eastward
    sim.advance(600)  # eps_phi0 = 2 rad/s: even the agent near the unstable heading pi turns
    assert np.cos(sim.state[model.THETA]).min() > 0.99


@pytest.mark.parametrize("low, high", [(0.0, 0.12), (0.88, 1.0)])
def test_agents_ignore_a_tracer_gradient_outside_the_response_window(low, high):
    sim = make(_tracer_follow_config(), n=64)
    headings = np.linspace(1.0, 5.0, 64)
    place(sim, 15.0 + np.linspace(-2, 2, 64), 15.0, headings)
    _linear_tracer(sim, low, high)
    sim.advance(300)
    assert np.allclose(sim.state[model.THETA], np.angle(np.exp(1j * headings)), atol=1e-9)


def test_wall_normal_matches_appendix_a_directions():
    solid = np.zeros((3, 3), dtype=bool)
    cases = {  # (NE, SE, SW, NW) -> delta_n
        (1, 0, 0, 0): math.pi / 4, (1, 1, 0, 0): 0.0, (1, 0, 0, 1): math.pi / 2,
        (0, 1, 0, 0): -math.pi / 4, (0, 0, 1, 0): 5 * math.pi / 4, (0, 0, 0, 1): -5 * math.pi / 4,
        (0, 1, 1, 0): -math.pi / 2, (0, 0, 1, 1): -math.pi,
    }
    for (ne, se, sw, nw), expected in cases.items():
        solid[:] = False
        solid[1, 1], solid[0, 1], solid[0, 0], solid[1, 0] = ne, se, sw, nw
        mask = corner_masks(solid)[0, 0]
        # The torque's table: (cos delta_n, sin delta_n), so kappa sin(theta - delta_n).
        turn = complex(model.WALL_COS[mask], model.WALL_SIN[mask])
        assert turn == pytest.approx(np.exp(1j * expected), abs=1e-12)
    solid[:] = False
    mask = corner_masks(solid)[0, 0]
    assert (model.WALL_COS[mask], model.WALL_SIN[mask]) == (0.0, 0.0)


@pytest.mark.parametrize("kappa", [1.0, 5.0])
def test_an_agent_facing_a_wall_turns_away_at_the_configured_rate(kappa):
    # 0.9 m from the west edge: its four nearest cell centres include the west wall's
    # (dx = 30/41 m), delta_n = pi. There, d psi/dt = kappa sin(psi) for psi = theta - delta_n,
    # whose exact solution is tan(psi/2) = tan(psi0/2) e^(kappa t). Slow swimming keeps the
    # agent in the zone; no noise, no other torque.
    sim = make(straight_swimmers({"walls.turning_rate": kappa, "tank.size": 30.0,
                                  "agents.init_box": 20.0, "swimming.v0": 0.02}), n=1)
    psi0 = 0.01
    place(sim, 0.9, 15.0, math.pi - psi0)
    times, psi = [], []
    for _ in range(round(8.0 / kappa / 0.05)):
        sim.advance(5)
        times.append(sim.time)
        psi.append(abs(math.remainder(sim.state[model.THETA, 0] - math.pi, 2 * math.pi)))
    exact = 2 * np.arctan(math.tan(psi0 / 2) * np.exp(kappa * np.array(times)))
    assert psi[-1] > 2.5  # turned most of the way round
    # Heun's error at kappa dt = 0.05 stays below 5e-3 rad; a rate 1 % off misses by 0.05.
    np.testing.assert_allclose(psi, exact, rtol=0, atol=5e-3)
    assert sim.grid.dx < sim.state[model.X, 0] < 1.5 * sim.grid.dx  # stayed in the zone


def test_a_running_simulation_takes_a_new_wall_turning_rate():
    # As above, kappa = 1 rad/s for 2 s, then 4 rad/s (a live update, as the ROS node makes):
    # tan(psi/2) = tan(psi0/2) e^(1 * 2 + 4 (t - 2)).
    sim = make(straight_swimmers({"walls.turning_rate": 1.0, "tank.size": 30.0,
                                  "agents.init_box": 20.0, "swimming.v0": 0.02}), n=1)
    place(sim, 0.9, 15.0, math.pi - 0.01)
    sim.advance(200)
    sim.update_config(sim.cfg.updated({"walls.turning_rate": 4.0}))
    sim.advance(100)
    psi = abs(math.remainder(sim.state[model.THETA, 0] - math.pi, 2 * math.pi))
    assert psi == pytest.approx(2 * math.atan(math.tan(0.005) * math.exp(2.0 + 4.0)), abs=5e-3)


def test_corner_weights_clamp_to_the_grid_and_survive_nan():
    from jelly_sim_node.physics.grid import corner_weights

    # 5 x 4 centres 2 m apart (x = 1, 3, ..., 9 m): inside, on a centre, beyond the low and
    # the high edges; a coordinate that is not finite gives the first square (never an
    # index outside the grid).
    cases = {(4.0, 3.0): (1.0, 1.0, 0.5, 0.0), (3.0, 1.0): (1.0, 0.0, 0.0, 0.0),
             (-5.0, 0.5): (0.0, 0.0, 0.0, 0.0), (9.5, 7.9): (3.0, 2.0, 1.0, 1.0),
             (math.nan, 3.0): (0.0, 1.0, 0.0, 0.0), (3.0, math.inf): (1.0, 0.0, 0.0, 0.0)}
    for (x, y), expected in cases.items():
        assert corner_weights(x, y, 0.5, 5, 4) == expected, (x, y)


@pytest.mark.parametrize("cells, size", [(41, 90.0), (64, 1.0), (100, 3.0), (37, 0.7)])
def test_open_interior_is_exactly_the_fluid_cells_of_an_open_tank(cells, size):
    from jelly_sim_node.physics.grid import Grid, open_interior

    # The stepper settles a move with comparisons against [lo, hi) instead of the cell
    # lookup; they must agree to the last bit on both sides of each edge.
    solid = np.zeros((cells, cells), dtype=bool)
    solid[0, :] = solid[-1, :] = solid[:, 0] = solid[:, -1] = True
    grid = Grid(size, cells, solid)
    lo, hi = grid.interior
    edges = np.array([lo, hi])
    near = np.concatenate([np.nextafter(edges, -np.inf), edges, np.nextafter(edges, np.inf),
                           edges + np.array([1e-9, -1e-9])])
    x, y = np.meshgrid(near, np.full(near.size, 0.5 * size))
    for a, b in ((x, y), (y, x)):
        fast = (lo <= a) & (a < hi) & (lo <= b) & (b < hi)
        assert np.array_equal(fast, ~grid.in_solid(a, b))
    blocked = grid.solid.copy()
    blocked[cells // 2, cells // 2] = True  # an obstacle: no interval is open
    assert open_interior(blocked, grid.dx)[1] <= open_interior(blocked, grid.dx)[0]


def test_storage_is_sorted_by_field_cell_then_by_the_cell_lists_order():
    from jelly_sim_node.physics.neighbors import field_cell_order

    rng = np.random.default_rng(8)
    n, dx, cells = 3000, 2.0, 13
    x, y = rng.uniform(0.0, dx * cells, (2, n))
    x[:40] = dx * cells  # on the far edges: clamped into the last cells
    y[40:80] = dx * cells
    x[80:85] = np.nan  # a run gone bad: sorted on, into the last column, not out of bounds
    y[85:90] = -1.0
    cell_order = rng.permutation(n)  # stands for the cell list's order
    order = np.zeros(n, np.int64)
    field_cell_order(x, y, dx, cells, cells, np.zeros(cells * cells + 1, np.int64),
                     cell_order, order)
    assert np.array_equal(np.sort(order), np.arange(n))  # a permutation
    column = np.where(np.isnan(x), cells - 1, np.clip(x // dx, 0, cells - 1))
    cell = (np.clip(y // dx, 0, cells - 1) * cells + column)[order]
    assert np.all(np.diff(cell) >= 0)
    rank = np.argsort(cell_order)  # within a cell, in the given order
    same = np.diff(cell) == 0
    assert same.sum() > n // 2 and np.all(np.diff(rank[order])[same] > 0)


def test_vectorisable_sin_cos_exp_log_match_libm():
    from jelly_sim_node.physics import elementary

    rng = np.random.default_rng(11)
    # Headings and bell phases (small), and far arguments, and the quadrant edges.
    edges = (np.arange(-8, 9) * math.pi / 2)[:, None] + np.array([-1e-12, 0.0, 1e-12])
    xs = np.concatenate([rng.uniform(-7.0, 14.0, 3000), rng.uniform(-1e5, 1e5, 1000),
                         edges.ravel()])
    for x in xs:
        s, c = elementary.sincos(x)
        assert s == pytest.approx(math.sin(x), rel=4e-16, abs=4e-16 * max(1.0, abs(x) * 1e-11))
        assert c == pytest.approx(math.cos(x), rel=4e-16, abs=4e-16 * max(1.0, abs(x) * 1e-11))
    for x in np.concatenate([rng.uniform(-700.0, 700.0, 3000), rng.uniform(-1.0, 1.0, 1000)]):
        assert elementary.exp(x) == pytest.approx(math.exp(x), rel=4e-16)
    assert elementary.exp(-750.0) == 0.0
    assert elementary.exp(750.0) == math.inf
    assert elementary.exp(0.0) == 1.0
    # log over the whole positive normal range, the Box-Muller uniforms in (0, 1] and the
    # edges of its reduction to [sqrt(2)/2, sqrt(2))
    halving = np.array([math.sqrt(2.0), math.sqrt(0.5)])
    for x in np.concatenate([np.exp(rng.uniform(-708.0, 709.0, 3000)), rng.random(2000),
                             [2.0**-52, 2.0**-1022, 1.0, 2.0, 0.5, 1.7976931348623157e308],
                             halving, np.nextafter(halving, 0.0), np.nextafter(halving, 2.0)]):
        assert elementary.log(x) == pytest.approx(math.log(x), rel=4e-16, abs=1e-300)
