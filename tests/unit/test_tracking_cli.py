"""Your own tracking data through the command line: each bundled real sample (TRex,
idtracker.ai, FastTrack, SLEAP) -> `jelly-sim import` -> `jelly-sim analyze` (also straight
from the tracking source) -> `jelly-sim plot`, and `jelly-sim compare` against a short
`jelly-sim run` of the same tank; the defaults chosen for short clips, lab tanks and few
animals; bad input as one-line errors."""

from __future__ import annotations

import numpy as np
import pytest
import xarray as xr
from paths import SHARED_TRACKING

from jelly_analysis_node.run_files import run_dataset
from jelly_analysis_node.tracking import load_tracks
from jelly_sim_node.apps.cli import main

PACKAGE_DATA = (__import__("jelly_analysis_node.data", fromlist=["x"]).__path__[0])
TREX = f"{PACKAGE_DATA}/trex_demo"
TREX_CAL = f"{PACKAGE_DATA}/calibration_trex_demo.yaml"
DATA = SHARED_TRACKING
needs_data = pytest.mark.skipif(not DATA.is_dir(), reason=f"shared tracking data not at {DATA}")

#: sample -> (source, tracking options, tank edge [m]); the pixel files state no tank size or
#: (FastTrack, SLEAP) frame rate, so the test says them as a user would.
SAMPLES = {
    "trex": (TREX, ["--calibration", TREX_CAL], 3.0),
    "idtracker": (str(DATA / "idtrackerai_trajectorytools" / "test_trajectories_idtrackerai.npy"),
                  ["--tank-size", "1.5"], 1.5),
    "fasttrack": (str(DATA / "fasttrack_zfj001" / "tracking.txt"),
                  ["--tank-size", "0.5", "--fps", "25"], 0.5),
    "sleap": (str(DATA / "sleap_fly_courtship" / "predictions.analysis.h5"),
              ["--tank-size", "0.3", "--fps", "30", "--format", "sleap"], 0.3),
}
SIM_AGENTS = 12


def simulate(tmp_path, size: float):
    """A few seconds of the twin in a tank of edge ``size`` (coarse grid, few agents)."""
    out = tmp_path / f"sim_{size:g}.nc"
    assert main(["run", "--set", f"tank.size={size}", "--set", "tank.cells=12",
                 "--set", f"agents.n={SIM_AGENTS}", "--set", f"agents.init_box={0.6 * size}",
                 "--duration", "2", "--out", str(out), "--quiet"]) == 0
    return out


@pytest.mark.parametrize("sample", [
    pytest.param("trex"),
    *(pytest.param(s, marks=needs_data) for s in ("idtracker", "fasttrack", "sleap"))])
def test_sample_to_metrics_plot_and_comparison(sample, tmp_path, capsys):
    source, options, size = SAMPLES[sample]
    tracks = load_tracks(source, "sleap" if sample == "sleap" else None,
                         fps=float(options[options.index("--fps") + 1])
                         if "--fps" in options else None)
    run = tmp_path / "run.nc"
    assert main(["import", source, *options, "--out", str(run)]) == 0
    with xr.open_dataset(run) as ds:
        assert ds.attrs["tracked"] == 1 and ds.attrs["format"] == tracks.format
        assert ds.attrs["qa_observed_points"] == tracks.qa.observed_points
        assert ds.attrs["qa_id_switches"] == tracks.qa.id_switches
        assert ds.sizes["agent"] == tracks.n_ids and ds.sizes["time"] == tracks.n_frames
        assert float(ds["time"][0]) == 0.0 and "tracer" not in ds
        x = ds["x"].values
        inside = x[np.isfinite(x)]
        assert inside.min() >= -1e-9 and inside.max() <= size + 1e-9  # tank metres

    # analyze the tracking source itself (and, for the one sample always present, the
    # imported run: the same numbers)
    direct, imported = tmp_path / "direct.nc", tmp_path / "imported.nc"
    assert main(["analyze", source, *options, "--no-voronoi", "--out", str(direct),
                 "--quiet"]) == 0
    if sample == "trex":
        assert main(["analyze", str(run), "--no-voronoi", "--out", str(imported),
                     "--quiet"]) == 0
        with xr.open_dataset(direct) as a, xr.open_dataset(imported) as b:
            np.testing.assert_array_equal(a["R"].values, b["R"].values)
    with xr.open_dataset(direct) as a:
        duration = float(a["time"][-1])
        assert duration < 200  # every sample is shorter than the paper's CSD window ...
        window = a.attrs["csd_window"]
        assert window[1] == pytest.approx(duration) and 0 < window[0] < duration
        assert np.isfinite(a["csd"].values).all() and a["csd"].sum() == pytest.approx(1.0)
        assert np.isfinite(a["mean_cluster_size_window"])  # ... yet its window has frames
        animals = int(np.median(np.isfinite(x).sum(axis=1)))
        assert a.attrs["n_nearest"] == min(6, animals - 1)
        assert a.attrs["m_nearest"] == min(24, animals - 1)
        assert np.isfinite(a["R"].values).mean() > 0.5
        assert a.attrs["cluster_radius"] < 0.5  # every sample's tank is a lab tank
        assert a.attrs["smoothing_window"] == pytest.approx(min(20.0, duration / 10))
        r_observed = a["R"]
    assert main(["plot", str(direct), "--out", str(tmp_path / "plots")]) == 0
    assert {p.name for p in (tmp_path / "plots").iterdir()} == {
        f"direct_{panel}.png" for panel in ("timeseries", "csd", "density")}

    sim = simulate(tmp_path, size)
    comparison, png = tmp_path / "comparison.nc", tmp_path / "comparison.png"
    capsys.readouterr()
    assert main(["compare", str(sim), source, *options, "--out", str(comparison),
                 "--png", str(png)]) == 0
    printed = capsys.readouterr().out
    assert "R_difference" in printed and "density_distance" in printed
    assert png.read_bytes()[:4] == b"\x89PNG"
    with xr.open_dataset(comparison) as c:
        assert c.attrs["observed_time_shift"] == 0.0  # both clocks start at 0
        assert 1.9 < c.attrs["overlap"] <= 2.0 + 1e-9
        np.testing.assert_allclose(c["R_difference"], c["R_sim"] - c["R_observed"])
        # the observed R of the comparison is the analysis's R at the observed frames
        frames = c["time"].values[np.isin(np.round(c["time"].values, 6),
                                          np.round(r_observed["time"].values, 6))]
        assert frames.size > 5
        np.testing.assert_allclose(
            c["R_observed"].sel(time=frames),
            r_observed.sel(time=frames, method="nearest", tolerance=1e-5), rtol=1e-9)
        for name in ("csd_distance", "density_distance"):
            values = c[name].values
            assert np.isfinite(values).all() and (0 <= values).all() and (values <= 1).all()
        assert 0 <= c.attrs["csd_distance_overlap"] <= 1
        assert c.attrs["R_difference_mean"] == pytest.approx(
            float(np.abs(c["R_difference"]).mean()))


def write_csv(path, n: int, seconds: float, fps: float, size: float) -> None:
    rng = np.random.default_rng(3)
    frames = int(seconds * fps)
    xy = rng.uniform(0, size, (frames, n, 2))
    rows = [f"{f},{i},{xy[f, i, 0]:.4f},{xy[f, i, 1]:.4f}" for f in range(frames)
            for i in range(n)]
    path.write_text("\n".join(["frame,id,x,y", *rows]) + "\n")


def test_five_animals_in_a_short_clip_of_a_small_tank_get_chosen_defaults(tmp_path, capsys):
    csv = tmp_path / "five.csv"
    write_csv(csv, n=5, seconds=20, fps=10, size=3.0)
    out = tmp_path / "m.nc"
    assert main(["analyze", str(csv), "--tank-size", "3", "--fps", "10", "--out",
                 str(out)]) == 0
    warned = capsys.readouterr().err
    assert "R6 needs 6 neighbours, R4 is used" in warned and "Hex_24" in warned
    assert "shorter than the CSD window" in warned and "R_c = 0.5 m would span" in warned
    with xr.open_dataset(out) as m:
        assert (m.attrs["n_nearest"], m.attrs["m_nearest"]) == (4, 4)
        assert np.isfinite(m["R"].values).all() and np.isfinite(m["hex"].values).all()
        assert np.isfinite(m["csd"].values).all()
        assert m.attrs["csd_window"][1] == pytest.approx(19.9)
        assert m.attrs["cluster_radius"] == pytest.approx(0.5 / np.sqrt(900 / 256)
                                                          * 3 / np.sqrt(5))
    # what the user sets is kept, without a warning about it
    assert main(["analyze", str(csv), "--tank-size", "3", "--fps", "10", "--n", "2",
                 "--rc", "0.3", "--window", "0", "20", "--out", str(out), "--overwrite"]) == 0
    warned = capsys.readouterr().err
    assert "R6" not in warned and "R_c" not in warned and "CSD window" not in warned
    with xr.open_dataset(out) as m:
        assert m.attrs["n_nearest"] == 2 and m.attrs["cluster_radius"] == 0.3


def one_line_error(capsys, command: str) -> str:
    err = capsys.readouterr().err.strip()
    assert "Traceback" not in err and len(err.splitlines()) == 1, err
    assert err.startswith(f"jelly-sim {command}:")
    return err


def test_bad_input_is_one_line_and_exit_2(tmp_path, capsys):
    out = tmp_path / "run.nc"
    assert main(["import", TREX, "--out", str(out)]) == 2  # pixels, no tank size
    assert "tank's size is unknown" in one_line_error(capsys, "import")
    assert main(["import", TREX, "--calibration", str(tmp_path / "none.yaml"),
                 "--out", str(out)]) == 2
    assert "none.yaml" in one_line_error(capsys, "import")
    with pytest.raises(SystemExit) as exit_info:
        main(["import", TREX, "--format", "vhs", "--out", str(out)])
    assert exit_info.value.code == 2
    assert "invalid choice: 'vhs'" in capsys.readouterr().err

    not_a_run = tmp_path / "other.nc"
    xr.Dataset({"temperature": ("t", np.zeros(3))}).to_netcdf(not_a_run)
    assert main(["analyze", str(not_a_run), "--out", str(tmp_path / "m.nc")]) == 2
    assert "lacks the variable 'x'" in one_line_error(capsys, "analyze")
    assert main(["compare", str(not_a_run), TREX, "--tank-size", "3",
                 "--out", str(tmp_path / "c.nc")]) == 2
    assert "other.nc" in one_line_error(capsys, "compare")
    assert main(["import", str(not_a_run), "--tank-size", "3", "--out", str(out)]) == 2
    assert "not a tracking source" in one_line_error(capsys, "import")

    assert main(["import", TREX, "--calibration", TREX_CAL, "--out", str(out),
                 "--quiet"]) == 0
    assert main(["import", TREX, "--calibration", TREX_CAL, "--out", str(out)]) == 2
    assert "--overwrite" in one_line_error(capsys, "import")
    ds = run_dataset(np.full((3, 2), 1.0), np.full((3, 2), 1.0), np.arange(3.0), size=30.0)
    ds.to_netcdf(tmp_path / "big_tank.nc")
    assert main(["compare", str(tmp_path / "big_tank.nc"), str(out),
                 "--out", str(tmp_path / "c.nc")]) == 2
    assert "the tank's 3 m differ from" in one_line_error(capsys, "compare")


def test_the_papers_runs_keep_the_papers_settings():
    from jelly_analysis_node.analysis_defaults import AnalysisSettings, DataShape

    for size, animals in ((30.0, 256), (90.0, 1024)):
        chosen = AnalysisSettings().resolved(DataShape(size, animals, 0.0, 300.0))
        assert chosen.warnings == []
        assert (chosen.n_nearest, chosen.m_nearest) == (6, 24)
        assert chosen.cluster_radius == (0.5 if size < 60 else 1.0)
        assert chosen.csd_window == (30.0, 200.0)
        assert (chosen.smoothing_window, chosen.normalisation_span) == (20.0, 5.0)
