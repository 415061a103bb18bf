"""Today's code gives the bits of the files made before the package restructure."""

import json
from pathlib import Path

import numpy as np
import pytest
import xarray as xr

from jelly_sim_node import params
from jelly_sim_node.apps import cli

SMALL = ["--set", "agents.n=48", "--set", "tank.size=15", "--set", "tank.cells=21",
         "--set", "agents.init_box=13", "--set", "output.interval=3", "--set", "eps_phi0=0.64",
         "--seed", "3", "--duration", "30", "--quiet"]
RUNS = {
    "quiescent.nc": [],
    "uniform.nc": ["--set", "flow.kind=uniform", "--set", "flow.uniform_velocity=[0.02,-0.01]",
                   "--set", "counter_current.eps_u0=0.5"],
}
ANALYSIS = ["--window", "0", "30", "--smoothing", "3", "--quiet"]
# Attributes that name the code or the command, not the numbers.
PROVENANCE = {"code_version", "code_versions", "history", "source"}


def _same(made: Path, before: Path) -> None:
    new, old = xr.open_dataset(made), xr.open_dataset(before)
    with new, old:
        assert sorted(new.variables) == sorted(old.variables)
        for name in old.variables:
            np.testing.assert_array_equal(new[name].values, old[name].values, err_msg=name)
        keep = set(old.attrs) - PROVENANCE - {"config"}
        assert {k: str(new.attrs.get(k)) for k in keep} == {k: str(old.attrs[k]) for k in keep}
        if "config" in old.attrs:  # keys added since hold their defaults, which the old code had
            assert (params.from_dict(json.loads(new.attrs["config"]))
                    == params.from_dict(json.loads(old.attrs["config"])))


@pytest.fixture(scope="module")
def before(repo_root) -> Path:
    """The files made before the restructure."""
    return repo_root / "tests" / "fixtures" / "before_restructure"


@pytest.fixture(scope="module")
def runs(tmp_path_factory, config_dir):
    out = tmp_path_factory.mktemp("runs")
    for name, extra in RUNS.items():
        assert cli.main(["run", str(config_dir / "grid1_quiescent.yaml"), *SMALL, *extra,
                         "--out", str(out / name)]) == 0
    return out


@pytest.mark.parametrize("name", sorted(RUNS))
def test_run_files_keep_their_bits(runs, before, name):
    _same(runs / name, before / name)


def test_metrics_file_keeps_its_bits(runs, before, monkeypatch):
    monkeypatch.chdir(runs)  # the metrics name their run files as given
    assert cli.main(["analyze", "quiescent.nc", "uniform.nc", *ANALYSIS,
                     "--out", "metrics.nc"]) == 0
    _same(runs / "metrics.nc", before / "metrics.nc")
