"""Fixtures every test directory shares: the repository's paths, a small configuration and one
short run file.

Session-scoped fixtures are made once per pytest process: under pytest-xdist each worker makes
its own, in its own temporary directory."""

from __future__ import annotations

from pathlib import Path

import pytest
from paths import REPO as REPO_ROOT

#: Agents of the small configuration: few enough that a run takes a moment, enough that every
#: statistic (clusters, Voronoi cells) is defined.
SMALL_AGENTS = 32
SHORT_DURATION = 3.0  # s: seven frames at the default output interval of 0.5 s


@pytest.fixture(scope="session")
def repo_root() -> Path:
    """The repository's top folder (config/, sweeps/, data/, src/, tests/)."""
    return REPO_ROOT


@pytest.fixture(scope="session")
def config_dir(repo_root: Path) -> Path:
    """The shipped configuration files."""
    return repo_root / "config"


@pytest.fixture(scope="session")
def small_config():
    """The defaults (grid 1, quiescent: the paper's Table 1) with `SMALL_AGENTS` agents."""
    from jelly_sim_node import params

    return params.Config().updated({"agents.n": SMALL_AGENTS})


@pytest.fixture(scope="session")
def short_run_file(small_config, tmp_path_factory) -> Path:
    """A run file of `small_config` over `SHORT_DURATION` s, written the way `jelly-sim run`
    writes one (`Simulation` and `NetCDFWriter`). Shared: open it read-only."""
    from jelly_sim_node.io.run_file import NetCDFWriter
    from jelly_sim_node.simulation import Simulation

    path = tmp_path_factory.mktemp("short_run") / "run.nc"
    sim = Simulation(small_config)
    with NetCDFWriter(path, sim) as writer:
        sim.run(duration=SHORT_DURATION, writers=[writer])
    return path
