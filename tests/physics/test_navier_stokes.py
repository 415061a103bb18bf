"""The Navier-Stokes tank flow: validation against published solutions, conservation, the
agent-facing providers, the flow file and the `jelly-sim flow` command."""

from __future__ import annotations

import argparse
import json
import re

import numpy as np
import pytest
from paths import REPO

from jelly_sim_node import params
from jelly_sim_node.apps import flow_command
from jelly_sim_node.flow import navier_stokes
from jelly_sim_node.flow.flow_file import read_flow_netcdf, write_flow_netcdf
from jelly_sim_node.flow.navier_stokes import NavierStokes, stable_time_step
from jelly_sim_node.flow.providers import FileFlow, snapshot_steps
from jelly_sim_node.flow.sources import flow_source
from jelly_sim_node.physics.grid import Grid

ROOT = REPO
CONFIG = ROOT / "config"

# Ghia, U., Ghia, K. N. & Shin, C. T. (1982). High-Re solutions for incompressible flow using
# the Navier-Stokes equations and a multigrid method. J. Comput. Phys. 48, 387-411.
# Table I: u along the vertical line through the cavity centre (x = 0.5), at y;
# Table II: v along the horizontal line through the centre (y = 0.5), at x. Lid speed 1.
GHIA_Y = np.array([1.0000, 0.9766, 0.9688, 0.9609, 0.9531, 0.8516, 0.7344, 0.6172, 0.5000,
                   0.4531, 0.2813, 0.1719, 0.1016, 0.0703, 0.0625, 0.0547, 0.0000])
GHIA_U = {
    100: np.array([1.0, 0.84123, 0.78871, 0.73722, 0.68717, 0.23151, 0.00332, -0.13641,
                   -0.20581, -0.21090, -0.15662, -0.10150, -0.06434, -0.04775, -0.04192,
                   -0.03717, 0.0]),
    1000: np.array([1.0, 0.65928, 0.57492, 0.51117, 0.46604, 0.33304, 0.18719, 0.05702,
                    -0.06080, -0.10648, -0.27805, -0.38289, -0.29730, -0.22220, -0.20196,
                    -0.18109, 0.0]),
}
GHIA_X = np.array([1.0000, 0.9688, 0.9609, 0.9531, 0.9453, 0.9063, 0.8594, 0.8047, 0.5000,
                   0.2344, 0.2266, 0.1563, 0.0938, 0.0781, 0.0703, 0.0625, 0.0000])
GHIA_V = {
    100: np.array([0.0, -0.05906, -0.07391, -0.08864, -0.10313, -0.16914, -0.22445, -0.24533,
                   0.05454, 0.17527, 0.17507, 0.16077, 0.12317, 0.10890, 0.10091, 0.09233, 0.0]),
    1000: np.array([0.0, -0.21388, -0.27669, -0.33714, -0.39188, -0.51550, -0.42665, -0.31966,
                    0.02526, 0.32235, 0.33075, 0.37095, 0.32627, 0.30353, 0.29012, 0.27485,
                    0.0]),
}

# Agreement with Ghia at 64 x 64 fluid cells, as a fraction of the lid speed (measured:
# Re 100: 0.004 u, 0.008 v; Re 1000: 0.018 u, 0.014 v).
GHIA_TOLERANCE = {100: 0.012, 1000: 0.025}


def tank_config(**flow) -> params.Config:
    return params.load_config(CONFIG / "grid2_flow.yaml").updated(
        {f"flow.{k}": v for k, v in flow.items()})


def centre_lines(u_face: np.ndarray, v_face: np.ndarray, grid: Grid):
    """u on the vertical and v on the horizontal centre line of the cavity, in cavity
    coordinates (0..1 across the fluid), with the wall values added."""
    m = grid.cells - 2
    assert m % 2 == 0, "the centre lines fall on faces for an even number of fluid cells"
    mid = m // 2 + 1
    s = np.concatenate([[0.0], (np.arange(1, m + 1) - 0.5) / m, [1.0]])
    u = np.concatenate([[0.0], u_face[1:m + 1, mid], [1.0]])
    v = np.concatenate([[0.0], v_face[mid, 1:m + 1], [0.0]])
    return s, u, v


# -- validation ------------------------------------------------------------------------------

@pytest.mark.parametrize("re_number", [100, 1000])
def test_lid_driven_cavity_matches_ghia_ghia_shin_1982(re_number, tmp_path):
    """`jelly-sim flow config/cavity_re*.yaml` reproduces Ghia et al.'s centre-line profiles."""
    path = CONFIG / f"cavity_re{re_number}.yaml"
    cfg = params.load_config(path)
    grid = Grid.from_config(cfg)
    fluid_edge = (grid.cells - 2) * grid.dx
    assert cfg.flow.rho * cfg.flow.lid_speed * fluid_edge / cfg.flow.mu == pytest.approx(
        re_number)
    out = tmp_path / "cavity.nc"
    assert flow_command.main([str(path), "--out", str(out), "--no-progress"]) == 0

    record = read_flow_netcdf(out)
    s, u, v = centre_lines(record.u_face[-1], record.v_face[-1], grid)
    u_err = np.abs(np.interp(GHIA_Y, s, u) - GHIA_U[re_number]).max()
    v_err = np.abs(np.interp(GHIA_X, s, v) - GHIA_V[re_number]).max()
    assert u_err < GHIA_TOLERANCE[re_number]
    assert v_err < GHIA_TOLERANCE[re_number]

    # the file has centre fields on the grid with cell-centre coordinates
    import xarray as xr

    with xr.open_dataset(out) as ds:
        assert ds["u"].dims == ds["v"].dims == ds["vorticity"].dims == ("time", "y", "x")
        np.testing.assert_allclose(ds["x_centre"], grid.x_centres)
        np.testing.assert_allclose(ds["y_centre"], grid.y_centres)
        primary = ds["vorticity"].isel(time=-1).values[grid.cells // 2, grid.cells // 2]
        assert primary < 0  # the lid drives a clockwise primary vortex
        assert params.from_dict(json.loads(ds.attrs["config"])) == cfg


def channel_config(cells_across: int = 11) -> params.Config:
    dx = 0.1
    height = cells_across * dx
    return params.from_dict({
        "tank": {"size": 4.0, "cells": 40, "obstacles": [[0.0, height + dx, 4.0, 4.0]]},
        "agents": {"init_box": 3.6},  # the start box must reach into the channel
        "flow": {"kind": "navier_stokes", "rho": 1.0, "mu": 0.01, "inflow_speed": 0.1,
                 "cfl": 0.9,
                 "inlets": [{"wall": "west", "start": dx, "end": height + dx}],
                 "outlets": [{"wall": "east", "start": dx, "end": height + dx}]}})


def test_plane_poiseuille_flow_is_parabolic_with_u_max_one_and_a_half_u_mean():
    """A plug inflow develops into u(y) = 6 U y (H - y) / H^2 (Re = U H / nu = 11)."""
    cfg = channel_config(11)
    grid = Grid.from_config(cfg)
    solver = NavierStokes(grid, cfg.flow)
    assert solver.run_to_steady(tol=1e-6, max_time=200.0)
    rows = np.arange(1, 12)
    height = 11 * grid.dx
    y = (rows - 0.5) * grid.dx
    for column in (20, 30):  # developed: the entrance length is about 0.05 Re H = 0.6 m
        profile = solver.u[rows, column]
        mean = profile.mean()
        assert mean == pytest.approx(cfg.flow.inflow_speed, rel=1e-12)
        assert profile.max() / mean == pytest.approx(1.5, rel=0.01)
        exact = 6 * mean * y * (height - y) / height**2
        assert np.abs(profile - exact).max() < 0.01 * profile.max()
    # vorticity -du/dy = -6 U (H - 2y) / H^2 away from the walls
    snap = solver.snapshot()
    exact_vorticity = -6 * mean * (height - 2 * y[1:-1]) / height**2
    np.testing.assert_allclose(snap.vorticity[rows[1:-1], 25], exact_vorticity,
                               atol=0.025 * np.abs(exact_vorticity).max())
    assert np.abs(solver.v[:, 15:35]).max() < 0.01 * cfg.flow.inflow_speed  # parallel flow


# -- conservation and boundaries -------------------------------------------------------------

def test_tank_inflow_equals_outflow_and_divergence_is_at_solver_tolerance():
    cfg = tank_config()
    grid = Grid.from_config(cfg)
    solver = NavierStokes(grid, cfg.flow)
    solver.advance(1000.0)
    scale = cfg.flow.inflow_speed / grid.dx
    for _ in range(20):
        solver.step()
        assert solver.outflow_rate() == pytest.approx(solver.inflow_rate, rel=1e-12)
        assert np.abs(solver.divergence()).max() < 1e-12 * scale
    assert solver.inflow_rate == pytest.approx(0.1 * grid.dx)  # one 2.2 m inlet cell
    # the boundary flux is all there is: total divergence = inflow - outflow = 0
    assert solver.divergence().sum() * grid.dx**2 == pytest.approx(0.0, abs=1e-13)


def test_boundary_faces_inlet_outlet_walls_and_no_slip():
    cfg = tank_config()
    grid = Grid.from_config(cfg)
    solver = NavierStokes(grid, cfg.flow)
    solver.advance(600.0)
    n = grid.cells
    inlet = grid.segment_cells(cfg.flow.inlets[0])
    outlet = grid.segment_cells(cfg.flow.outlets[0])
    # inlet on the north wall: v = -inflow_speed (into the tank) on the faces below the wall
    np.testing.assert_array_equal(solver.v[n - 1, inlet], -cfg.flow.inflow_speed)
    # outlet on the east wall: outward (positive u) flow on the wall faces
    assert np.all(solver.u[outlet, n - 1] > 0)
    # all other faces between fluid and solid carry no normal velocity
    walls_u = solver.u_cls == navier_stokes.FIXED
    walls_v = solver.v_cls == navier_stokes.FIXED
    walls_v[n - 1, inlet] = False
    assert np.all(solver.u[walls_u] == 0) and np.all(solver.v[walls_v] == 0)
    # nothing inside the walls
    assert np.all(solver.u[solver.u_cls == navier_stokes.GHOST] == 0)
    # no slip: the tangential velocity next to a wall is much smaller than one cell further in
    # (half a cell from the wall vs one and a half cells)
    assert np.abs(solver.u[1, 5:-5]).mean() < np.abs(solver.u[3, 5:-5]).mean()


def test_flow_around_an_obstacle_stays_divergence_free_and_out_of_the_solid():
    cfg = tank_config().updated({"tank.obstacles": [[40.0, 40.0, 50.0, 60.0]]})
    grid = Grid.from_config(cfg)
    solver = NavierStokes(grid, cfg.flow)
    solver.advance(1500.0)
    assert np.abs(solver.divergence()).max() < 1e-12
    obstacle = grid.solid.copy()
    obstacle[[0, -1], :] = obstacle[:, [0, -1]] = False
    assert obstacle.sum() > 0
    assert np.all(solver.u[:, 1:-1][obstacle[:, 1:] | obstacle[:, :-1]] == 0)
    assert np.all(solver.v[1:-1, :][obstacle[1:, :] | obstacle[:-1, :]] == 0)


def test_pressure_laplacian_is_factorised_once(monkeypatch):
    calls = []
    real = navier_stokes.spla.splu
    monkeypatch.setattr(navier_stokes.spla, "splu", lambda a, **k: calls.append(1) or real(a, **k))
    cfg = tank_config()
    solver = NavierStokes(Grid.from_config(cfg), cfg.flow)
    for _ in range(10):
        solver.step()
    assert len(calls) == 1


def test_time_step_is_the_documented_explicit_stability_limit():
    cfg = tank_config()
    grid = Grid.from_config(cfg)
    solver = NavierStokes(grid, cfg.flow)
    nu = cfg.flow.mu / cfg.flow.rho
    expected = cfg.flow.cfl / (2 * 0.1 / grid.dx + 4 * nu / grid.dx**2)
    assert solver.dt == pytest.approx(expected) == stable_time_step(grid.dx, nu, 0.1, 0.5)
    assert solver.dt == pytest.approx(5.39, abs=0.01)
    # the guard shrinks dt if the flow outruns the reference speed, and never grows it
    solver.advance(3000.0)
    assert solver.dt <= expected
    assert solver._courant(solver.dt) <= cfg.flow.cfl * 1.0001


# -- the tank of the paper -------------------------------------------------------------------

def test_default_inlet_gives_the_papers_flow_features():
    """At 4800 s (paper Fig. 10): a jet from the inlet splitting the tank, a small clockwise
    vortex left of it, a large counter-clockwise vortex right of it, a quiescent upper right."""
    cfg = params.load_config(CONFIG / "grid2_flow.yaml")
    grid = Grid.from_config(cfg)
    solver = NavierStokes(grid, cfg.flow)
    solver.advance(4800.0)
    snap = solver.snapshot()
    uc, vc = snap.centre_velocity()
    speed = np.hypot(uc, vc)
    x, y = np.meshgrid(grid.x_centres, grid.y_centres)
    fluid = grid.fluid
    jet_x = grid.x_centres[grid.segment_cells(cfg.flow.inlets[0])[0]]
    jet = fluid & (np.abs(x - jet_x) < 3) & (y > 50)
    assert vc[jet].mean() < -0.03  # southward jet from the inlet
    left = fluid & (x < jet_x - 3) & (y > 20) & (y < 80)
    right = fluid & (x > jet_x + 5) & (y < 60)
    cell_area = grid.dx**2
    assert snap.vorticity[left].sum() * cell_area < -1.0  # circulation [m^2/s]: clockwise
    assert snap.vorticity[right].sum() * cell_area > 1.0  # counter-clockwise
    assert right.sum() > 3 * left.sum()  # on a larger area
    core = fluid & (x > 30) & (x < 75) & (y > 10) & (y < 50)
    assert snap.vorticity[core].max() > cfg.turbulence.s_c2  # a vortex core inside it
    assert snap.vorticity[left].min() < -2 * cfg.turbulence.s_c2  # strong on the left
    upper_right = fluid & (x > 60) & (y > 60)
    assert speed[upper_right].mean() < 0.3 * speed[jet].mean()  # quiescent corner
    assert speed[upper_right].mean() < cfg.counter_current.s_u2  # below the current threshold


def test_behaviour_presets_in_grid2_flow_yaml_are_valid_set_lines():
    text = (CONFIG / "grid2_flow.yaml").read_text()
    base = params.load_config(CONFIG / "grid2_flow.yaml")
    lines = [ln for ln in text.splitlines() if re.match(r"#\s+--set ", ln)]
    presets = [params.parse_set(re.findall(r"--set (\S+=\S+)", ln)) for ln in lines]
    assert len(presets) == 3  # the fourth behaviour is the file as it is
    none, tracer_only, counter_current = presets[:3]
    cfg = base.updated(none)
    assert (cfg.signaling.eps_phi0, cfg.counter_current.eps_u0, cfg.turbulence.eps_c0,
            cfg.swimming.v1) == (0, 0, 0, 0)
    cfg = base.updated(tracer_only)
    assert cfg.signaling.eps_phi0 == 0.04 and cfg.counter_current.eps_u0 == 0
    cfg = base.updated(counter_current)
    assert cfg.signaling.eps_phi0 == 0 and cfg.counter_current.eps_u0 > 0
    assert cfg.turbulence.eps_c0 > 0
    assert base.signaling.eps_phi0 == 0.04 and base.counter_current.eps_u0 == 0.16  # all three
    assert (base.tracer.gamma, base.tracer.d_phi, base.signaling.s_phi2, base.tracer.c_phi,
            base.tracer.r_s) == (0.0, 0.05, 0.03, 0.00031, 2.0)


# -- providers, files, command line ----------------------------------------------------------

def test_solver_flow_brackets_agent_time_after_the_spinup():
    cfg = tank_config(spinup=100.0)
    grid = Grid.from_config(cfg)
    provider = flow_source(cfg, grid)
    assert provider.moving
    a, b = provider.bracket(0.0)
    assert a.time == 0.0 <= b.time
    assert provider.solver.time == pytest.approx(100.0 + b.time)
    assert a.vorticity.shape == a.grad_abs_vorticity_x.shape == (grid.ny, grid.nx)
    assert np.any(a.v)  # the spun-up jet is there at agent time 0
    last = 0.0
    for t in np.linspace(0.0, 60.0, 37):
        a, b = provider.bracket(float(t))
        assert a.time <= t <= b.time
        assert a.time >= last
        last = a.time
    assert 0 < b.time - a.time <= provider.every * stable_time_step(
        grid.dx, cfg.flow.mu / cfg.flow.rho, cfg.flow.inflow_speed, cfg.flow.cfl) * (1 + 1e-9)
    a, b = provider.bracket(b.time)  # at a snapshot time it moves on: a.time <= t < b.time
    assert a.time < b.time
    with pytest.raises(ValueError, match="only advances"):
        provider.bracket(0.0)


def test_snapshots_come_every_solver_step_when_dt_exceeds_a_second():
    assert snapshot_steps(5.4) == 1
    assert snapshot_steps(0.01) == 100


def test_flow_file_replays_exactly_what_the_solver_gives_the_agents(tmp_path):
    out = tmp_path / "flow.nc"
    code = flow_command.main([str(CONFIG / "grid2_flow.yaml"), "--set", "flow.spinup=50",
                              "--duration", "40", "--out", str(out), "--no-progress"])
    assert code == 0
    cfg_file = tank_config(spinup=50.0).updated({"flow.kind": "file", "flow.file": str(out)})
    grid = Grid.from_config(cfg_file)
    replay = flow_source(cfg_file, grid)
    live = flow_source(tank_config(spinup=50.0), grid)
    assert isinstance(replay, FileFlow) and replay.moving
    assert replay.times[0] == 0.0 and replay.times[-1] >= 40.0
    for t in (0.0, 3.3, float(replay.times[2]), 17.0, 39.9):
        (ra, rb), (la, lb) = replay.bracket(t), live.bracket(t)
        assert (ra.time, rb.time) == (la.time, lb.time)
        np.testing.assert_array_equal(ra.u, la.u)
        np.testing.assert_array_equal(rb.v, lb.v)
        np.testing.assert_array_equal(ra.grad_abs_vorticity_y, la.grad_abs_vorticity_y)
    # past the end the last frame is held
    a, b = replay.bracket(1e6)
    assert a is b is replay.snapshots[-1]


def test_flow_file_with_one_frame_is_a_steady_flow_and_interval_frames(tmp_path):
    out = tmp_path / "flow.nc"
    assert flow_command.main([str(CONFIG / "grid2_flow.yaml"), "--set", "flow.spinup=30",
                              "--out", str(out), "--no-progress"]) == 0
    record = read_flow_netcdf(out)
    assert record.times.tolist() == [0.0]
    assert record.attrs["spinup"] == pytest.approx(30.0)
    steady = FileFlow(record.snapshots(Grid.from_config(tank_config())))
    a, b = steady.bracket(123.0)
    assert a is b
    out2 = tmp_path / "frames.nc"
    assert flow_command.main([str(CONFIG / "grid2_flow.yaml"), "--duration", "25",
                              "--interval", "10", "--out", str(out2), "--no-progress"]) == 0
    assert read_flow_netcdf(out2).times.tolist() == pytest.approx([0.0, 10.0, 20.0, 25.0])


def test_flow_file_on_another_grid_is_refused_with_the_mismatch_named(tmp_path):
    cfg = tank_config()
    grid = Grid.from_config(cfg)
    solver = NavierStokes(grid, cfg.flow)
    out = write_flow_netcdf(tmp_path / "f.nc", cfg, grid, [solver.snapshot()])
    other = cfg.updated({"tank.cells": 45, "flow.kind": "file", "flow.file": str(out)})
    with pytest.raises(ValueError, match=r"tank.cells = 41 in the file, 45 in the config"):
        flow_source(other, Grid.from_config(other))
    moved = cfg.updated({"tank.obstacles": [[40.0, 40.0, 50.0, 50.0]], "flow.kind": "file",
                         "flow.file": str(out)})
    with pytest.raises(ValueError, match="solid mask differs"):
        flow_source(moved, Grid.from_config(moved))
    missing = cfg.updated({"flow.kind": "file", "flow.file": str(tmp_path / "nope.nc")})
    with pytest.raises(FileNotFoundError, match="jelly-sim flow"):
        flow_source(missing, grid)


def test_flow_subcommand_registers_and_rejects_a_config_without_a_solver(tmp_path, capsys):
    parser = argparse.ArgumentParser(prog="jelly-sim")
    sub = parser.add_subparsers(dest="command", required=True)
    flow_command.register_cli(sub)
    args = parser.parse_args(["flow", "cfg.yaml", "--set", "mu=3", "--duration", "10",
                              "--out", "x.nc"])
    assert args.func is flow_command.run and args.overrides == ["mu=3"]
    assert args.duration == 10.0 and args.interval is None
    code = flow_command.main([str(CONFIG / "grid2_flow.yaml"), "--set", "flow.kind=none",
                              "--out", str(tmp_path / "x.nc")])
    assert code == 2
    assert "navier_stokes" in capsys.readouterr().err
