"""Today's code gives the bits of its reference files (`tests/fixtures/reference_bits`), and,
with the deposit cut at 4 R_s, the numbers of the files made before the package restructure
(`tests/fixtures/before_restructure`): that code deposited over the square of half-width 4 R_s,
today's cut is the disk of 4 R_s, which leaves out the square's corners, where the kernel is
below e^-16 of its peak."""

import contextlib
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
WIDE_CUT = ["--set", "tracer.deposit_cutoff=4"]
RUNS = {
    "quiescent.nc": [],
    "uniform.nc": ["--set", "flow.kind=uniform", "--set", "flow.uniform_velocity=[0.02,-0.01]",
                   "--set", "counter_current.eps_u0=0.5"],
}
ANALYSIS = ["--window", "0", "30", "--smoothing", "3", "--quiet"]
# Attributes that name the code or the command, not the numbers.
PROVENANCE = {"code_version", "code_versions", "history", "source"}


def _same(made: Path, before: Path, atol: float = 0.0, old_keys: dict | None = None) -> None:
    new, old = xr.open_dataset(made), xr.open_dataset(before)
    with new, old:
        assert sorted(new.variables) == sorted(old.variables)
        for name in old.variables:
            if atol and np.issubdtype(old[name].dtype, np.floating):
                np.testing.assert_allclose(new[name].values, old[name].values, rtol=0,
                                           atol=atol, err_msg=name)
            else:
                np.testing.assert_array_equal(new[name].values, old[name].values, err_msg=name)
        keep = set(old.attrs) - PROVENANCE - {"config"}
        assert {k: str(new.attrs.get(k)) for k in keep} == {k: str(old.attrs[k]) for k in keep}
        if "config" in old.attrs:  # keys added since hold their defaults, or ``old_keys``
            assert (params.from_dict(json.loads(new.attrs["config"]))
                    == params.from_dict(json.loads(old.attrs["config"])).updated(old_keys or {}))


@pytest.fixture(scope="module")
def fixtures(repo_root) -> Path:
    return repo_root / "tests" / "fixtures"


def _make(out: Path, extra: list[str], config_dir: Path) -> Path:
    with contextlib.chdir(out):  # the metrics name their run files as given
        for name, flags in RUNS.items():
            assert cli.main(["run", str(config_dir / "grid1_quiescent.yaml"), *SMALL, *flags,
                             *extra, "--out", name]) == 0
        assert cli.main(["analyze", *RUNS, *ANALYSIS, "--out", "metrics.nc"]) == 0
    return out


@pytest.fixture(scope="module")
def runs(tmp_path_factory, config_dir):
    return {"default": _make(tmp_path_factory.mktemp("default"), [], config_dir),
            "wide": _make(tmp_path_factory.mktemp("wide"), WIDE_CUT, config_dir)}


@pytest.mark.parametrize("name", [*sorted(RUNS), "metrics.nc"])
def test_files_keep_their_bits(runs, fixtures, name):
    _same(runs["default"] / name, fixtures / "reference_bits" / name)


@pytest.mark.parametrize("name", [*sorted(RUNS), "metrics.nc"])
def test_the_wide_cut_gives_the_numbers_of_the_code_before(runs, fixtures, name):
    _same(runs["wide"] / name, fixtures / "before_restructure" / name, atol=1e-5,
          old_keys={"tracer.deposit_cutoff": 4.0})
