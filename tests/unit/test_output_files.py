"""Outputs never destroy what exists: every `jelly-sim` subcommand refuses an existing output
without --overwrite, an output equal to an input, a folder given as a file and a folder it
cannot write, in one line before any work; a run writes under a partial name renamed when
complete; a full disk is named, keeps the frames written so far valid, and frames a full disk
cut short are ignored (and reported) by the reader."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from jelly_analysis_node.analyze import analyze_runs
from jelly_analysis_node.run_files import incomplete_note, open_run, run_times
from jelly_sim_node.apps import analysis_commands
from jelly_sim_node.apps.cli import build_parser, main
from jelly_sim_node.io import output_files, run_file
from jelly_sim_node.io.output_files import partial_path

RUN = ["run", "--quiet", "--duration", "2", "--set", "agents.n=16"]  # frames at 0, 0.5 .. 2 s
FRAMES = 5
READ_ONLY = Path("/sys")  # not writable even by root


def _cli(capsys, *argv) -> tuple[int, str]:
    code = main([str(a) for a in argv])
    return code, capsys.readouterr().err


def _one_line(err: str) -> str:
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in err, err
    return lines[0]


def test_an_existing_output_is_kept_without_overwrite_and_replaced_with_it(tmp_path, capsys):
    out = tmp_path / "run.nc"
    out.write_bytes(b"mine")
    code, err = _cli(capsys, *RUN, "--out", out)
    assert code == 2 and "exists; pass --overwrite" in _one_line(err)
    assert out.read_bytes() == b"mine"
    assert _cli(capsys, *RUN, "--out", out, "--overwrite")[0] == 0
    with open_run(out) as ds:
        assert run_times(ds).size == FRAMES
    assert not partial_path(out).exists()


def test_missing_output_folders_are_made(tmp_path, capsys):
    out = tmp_path / "new" / "folder" / "run.nc"
    assert _cli(capsys, *RUN, "--out", out)[0] == 0
    assert out.is_file() and list(out.parent.iterdir()) == [out]  # no partial, no probe left


def test_an_output_equal_to_an_input_is_refused(tmp_path, capsys, short_run_file):
    config = tmp_path / "c.yaml"
    config.write_text("agents:\n  n: 16\n")
    code, err = _cli(capsys, *RUN, config, "--out", config, "--overwrite")
    assert code == 2 and "is the input config" in _one_line(err)
    assert config.read_text() == "agents:\n  n: 16\n"
    before = short_run_file.read_bytes()
    code, err = _cli(capsys, "analyze", short_run_file, "--out", short_run_file, "--overwrite")
    assert code == 2 and "is the input run file 1" in _one_line(err)
    assert short_run_file.read_bytes() == before
    code, err = _cli(capsys, "flow", config, "--out", config, "--overwrite")
    assert code == 2 and "is the input config" in _one_line(err)
    code, err = _cli(capsys, *RUN, "--out", tmp_path / "a.nc", "--png", tmp_path / "a.nc")
    assert code == 2 and "--png" in _one_line(err) and "is also --out" in err


@pytest.mark.skipif(not READ_ONLY.is_dir(), reason="needs Linux's /sys")
@pytest.mark.parametrize("option", ["--out", "--png", "--rrd"])
def test_unwritable_outputs_are_refused_before_the_run(tmp_path, capsys, option):
    out = tmp_path / "run.nc"
    paths = {"--out": out, option: READ_ONLY / f"x.{option[2:]}"}
    code, err = _cli(capsys, *RUN, *[a for kv in paths.items() for a in kv])
    line = _one_line(err)
    assert code == 2 and option in line and f"cannot write in the folder {READ_ONLY}" in line
    assert not out.exists() and not partial_path(out).exists()  # nothing was run


def test_a_folder_given_as_an_output_file_is_refused(tmp_path, capsys):
    code, err = _cli(capsys, *RUN, "--out", tmp_path)
    assert code == 2 and f"--out {tmp_path} is a folder" in _one_line(err)
    code, err = _cli(capsys, *RUN, "--out", tmp_path / "r.nc", "--png", tmp_path)
    assert code == 2 and "--png" in _one_line(err)
    file = tmp_path / "f"
    file.write_text("")
    code, err = _cli(capsys, "figures", tmp_path, "--out", file)
    assert code == 2 and "is a file, not a folder" in _one_line(err)


def test_fit_takes_overwrite_and_keeps_force_as_its_alias():
    parser = build_parser()
    for flag in ("--overwrite", "--force"):
        assert parser.parse_args(["fit", "t.csv", "--out", "f.yaml", flag]).overwrite


def _disk_full_after(monkeypatch, blocks: int) -> None:
    """One frame a block; the free space check sees a full disk from block ``blocks`` on."""
    calls = []

    def free_bytes(folder):
        calls.append(folder)
        return 0 if len(calls) > blocks else 1 << 40

    monkeypatch.setattr(run_file, "BLOCK_FRAMES", 1)
    monkeypatch.setattr(run_file, "free_bytes", free_bytes)


def test_a_full_disk_is_named_and_keeps_the_frames_written_so_far(tmp_path, capsys,
                                                                  monkeypatch):
    out = tmp_path / "run.nc"
    out.write_bytes(b"the good run")
    _disk_full_after(monkeypatch, 3)
    code, err = _cli(capsys, *RUN, "--out", out, "--overwrite")
    partial = partial_path(out)
    assert code == 1 and _one_line(err) == (
        f"jelly-sim run: no space left on {partial}; {partial} keeps the frames written so "
        f"far ({out} untouched)")
    assert out.read_bytes() == b"the good run"
    with open_run(partial) as ds:
        assert incomplete_note(ds) is None
        np.testing.assert_allclose(run_times(ds), [0.0, 0.5, 1.0])
        assert np.isfinite(ds["x"].values).all() and np.isfinite(ds["tracer"].values).all()


def test_frames_cut_short_are_ignored_and_reported(tmp_path, capsys, monkeypatch):
    """A block whose write fails half-way (the time axis grown, the fields not written: what
    "NetCDF: HDF error" leaves on a full disk) is not read as data."""
    out = tmp_path / "run.nc"
    _disk_full_after(monkeypatch, 4)  # the check before block 3 passes, the one after fails
    write_block = run_file.NetCDFWriter._write_block

    def cut_short(self, frames, k0, k1):
        if k0 < 3:
            return write_block(self, frames, k0, k1)
        self.time[k0:k1] = [f.time for f in frames]
        raise RuntimeError("NetCDF: HDF error")

    monkeypatch.setattr(run_file.NetCDFWriter, "_write_block", cut_short)
    code, err = _cli(capsys, *RUN, "--out", out)
    partial = partial_path(out)
    assert code == 1 and f"no space left on {partial}" in _one_line(err)
    with open_run(partial) as ds:
        np.testing.assert_allclose(run_times(ds), [0.0, 0.5, 1.0])
        assert ds.attrs["frames_incomplete"] == 1
        assert np.isfinite(ds["tracer"].values).all()
    lines = []
    metrics = analyze_runs([partial], voronoi=False, log=lines.append)
    assert metrics.sizes["time"] == 3
    assert any(f"{partial}: 1 frame(s) never completed" in line for line in lines)


def test_a_full_disk_under_analyze_is_named_and_the_old_metrics_kept(tmp_path, capsys,
                                                                     monkeypatch,
                                                                     short_run_file):
    out = tmp_path / "metrics.nc"
    out.write_bytes(b"the good metrics")

    def half_written(metrics, path):  # what netCDF4 does on a full disk
        Path(path).write_bytes(b"half")
        raise RuntimeError("NetCDF: HDF error")

    monkeypatch.setattr(analysis_commands, "write_metrics", half_written)
    monkeypatch.setattr(output_files, "free_bytes", lambda folder: 0)
    code, err = _cli(capsys, "analyze", short_run_file, "--out", out, "--overwrite",
                     "--no-voronoi", "--quiet")
    assert code == 1
    assert _one_line(err) == f"jelly-sim analyze: no space left on {partial_path(out)}"
    assert out.read_bytes() == b"the good metrics" and not partial_path(out).exists()
