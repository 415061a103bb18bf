"""One vocabulary across `jelly-sim`'s subcommands: every one described, the same option names
and metavars by unit, a version, and `config` printing ranges and a YAML file `run` reads back."""

from __future__ import annotations

import argparse
import re

import pytest

from jelly_sim_node import params
from jelly_sim_node.apps import cli


def _subparsers() -> dict[str, argparse.ArgumentParser]:
    parser = cli.build_parser()
    action = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return dict(action.choices)


def test_every_subcommand_has_a_description_and_the_shared_names():
    subs = _subparsers()
    assert {"run", "config", "demo", "flow", "sweep", "analyze", "plot", "figures", "fit",
            "transition"} <= set(subs)
    for name, p in subs.items():
        assert p.description and len(p.description) > 40, name
        text = p.format_help()
        assert "--no-progress" not in text and "--out-dir" not in text, name
        options = {s for a in p._actions for s in a.option_strings if a.help != argparse.SUPPRESS}
        assert "--out" in options or name in ("config", "transition", "csd-fit", "inflow"), name
        for action in p._actions:
            if action.type is int and action.metavar:
                assert action.metavar == "N", f"{name} {action.option_strings}"
    # flow's description is its whole text, not a paragraph cut mid-sentence
    assert "with `--interval S`: every S seconds" in subs["flow"].description


def test_quiet_is_understood_by_its_earlier_name_too():
    parser = cli.build_parser()
    for argv in (["sweep", "s.yaml", "--out", "d"], ["flow", "c.yaml", "--out", "f.nc"]):
        assert parser.parse_args([*argv, "--quiet"]).quiet
        assert parser.parse_args([*argv, "--no-progress"]).quiet
    assert parser.parse_args(["plot", "m.nc", "--out-dir", "d"]).out == "d"


def test_version(capsys):
    with pytest.raises(SystemExit) as stop:
        cli.main(["--version"])
    assert stop.value.code == 0
    assert re.fullmatch(r"jelly-sim \d+\.\d+\.\d+\S*\n", capsys.readouterr().out)


def test_config_prints_units_and_ranges(capsys):
    assert cli.main(["config", "--set", "n=64"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert "agents.n = 64    (1 <= n <= 10000000)    # number of agents" in lines
    assert any(line.startswith("signaling.s_phi2 = ") and "(0 <= s_phi2 <= 0.5)" in line
               for line in lines)
    assert len(lines) == len(params.parameter_table())


@pytest.mark.parametrize("config", ["grid2_flow.yaml", "grid1_quiescent.yaml"])
def test_config_yaml_is_a_file_run_reads_back(config, config_dir, tmp_path, capsys):
    argv = ["config", str(config_dir / config), "--set", "agents.n=77", "--set", "gamma=0.001"]
    assert cli.main([*argv, "--yaml"]) == 0
    saved = tmp_path / "saved.yaml"
    saved.write_text(capsys.readouterr().out)
    expected = params.load_config(config_dir / config, {"agents.n": 77, "gamma": 0.001})
    assert params.load_config(saved) == expected
    text = saved.read_text()
    assert "  n: 77  # 1 <= n <= 10000000; number of agents" in text
    assert cli.main(["run", str(saved), "--duration", "0.5", "--set", "flow.kind=none",
                     "--out", str(tmp_path / "r.nc"), "--quiet"]) == 0
