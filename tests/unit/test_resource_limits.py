"""Resource bombs from small inputs: a few-KB file that claims a huge table is refused, or
read by what it really holds, before anything large is allocated (issue 20, class 1); a config the machine cannot hold is refused before the simulation
allocates it."""

from __future__ import annotations

import tracemalloc
import zipfile

import numpy as np
import pytest

from jelly_analysis_node.tracking import TrackingFileError, load_tracks
from jelly_analysis_node.tracking.tracks import MAX_TABLE_BYTES
from jelly_sim_node import params, simulation
from jelly_sim_node.physics import stepper
from jelly_sim_node.simulation import Simulation


def test_sparse_frame_numbers_are_rows_with_gaps_not_a_dense_table(tmp_path):
    # every frame from 0 to 3e8 would be a 14 GiB table; the frames with data are three rows
    f = tmp_path / "sparse.csv"
    f.write_text("frame,id,x,y\n0,1,1.0,2.0\n1,1,1.5,2.0\n300000000,1,3.0,4.0\n")
    tracks = load_tracks(f, fps=10.0)
    assert tracks.frames.tolist() == [0, 1, 300_000_000]
    assert tracks.positions[:, 0].tolist() == [[1.0, 2.0], [1.5, 2.0], [3.0, 4.0]]
    assert tracks.time[-1] == pytest.approx(3e7)
    assert tracks.qa.gaps == 1 and tracks.qa.max_gap_frames == 300_000_000 - 2
    assert any("sparse frames" in n for n in tracks.qa.notes)


def test_dense_frame_axis_is_kept_within_the_limit(tmp_path):
    f = tmp_path / "gap.csv"
    f.write_text("frame,id,x,y\n0,1,1.0,2.0\n5,1,3.0,4.0\n")
    tracks = load_tracks(f)
    assert tracks.frames.tolist() == list(range(6))
    assert np.isnan(tracks.positions[1:5]).all()


def test_sparse_table_still_too_large_is_refused_with_a_hint(tmp_path):
    # ids that each appear at a distinct far-apart frame: the sparse table is frames x ids
    n = int((MAX_TABLE_BYTES / 48) ** 0.5) + 2
    rows = "".join(f"{k * 10**9},{k},1.0,1.0\n" for k in range(n))
    f = tmp_path / "wide.csv"
    f.write_text("frame,id,x,y\n" + rows)
    with pytest.raises(TrackingFileError, match=r"GiB limit \(MAX_TABLE_BYTES\); read a part"):
        load_tracks(f)


def test_sleap_file_claiming_billions_of_frames_is_refused_before_reading(tmp_path):
    h5py = pytest.importorskip("h5py")
    f = tmp_path / "bomb.h5"
    with h5py.File(f, "w") as h:  # chunked, nothing written: a few KB on disk
        h.create_dataset("tracks", shape=(4, 2, 3, 2_000_000_000), dtype="f4",
                         chunks=(1, 2, 1, 1024))
    assert f.stat().st_size < 100_000
    with pytest.raises(TrackingFileError, match="'tracks' dataset claims 2000000000 frames"):
        load_tracks(f)


def test_trex_npz_that_inflates_to_gigabytes_is_refused_from_its_header(tmp_path):
    f = tmp_path / "fish0.npz"
    shape = (MAX_TABLE_BYTES // 8 + 1,)
    header = np.lib.format.header_data_from_array_1_0(np.zeros(1))
    header["shape"] = shape
    with zipfile.ZipFile(f, "w", zipfile.ZIP_DEFLATED) as z:
        for key in ("X", "Y"):
            with z.open(f"{key}.npy", "w") as m:  # the data itself is never written
                np.lib.format.write_array_header_1_0(m, header)
    with pytest.raises(TrackingFileError, match="'X' claims"):
        load_tracks(f, format="trex")


def test_idtracker_npy_claiming_more_than_it_holds_is_refused(tmp_path):
    f = tmp_path / "trajectories.npy"
    header = np.lib.format.header_data_from_array_1_0(np.zeros((1, 1, 2)))
    header["shape"] = (10**9, 4, 2)
    with open(f, "wb") as fh:
        np.lib.format.write_array_header_1_0(fh, header)
        fh.write(np.zeros(16).tobytes())
    with pytest.raises(TrackingFileError, match="the header claims 64000000000 bytes"):
        load_tracks(f)


# ---------------------------------------------------------------- the simulation's memory


def _traced_build(n: int) -> tuple[int, int]:
    """(bytes a Simulation of n agents holds once built, its estimate)."""
    cfg = params.Config().updated({"agents.n": n})
    Simulation(params.Config().updated({"agents.n": 10}))  # imports and caches, untraced
    tracemalloc.start()
    try:
        sim = Simulation(cfg)
        held = tracemalloc.get_traced_memory()[0]
    finally:
        tracemalloc.stop()
    return held, stepper.memory_estimate(n, sim.grid, sim.coefficients)


def test_estimate_matches_what_a_simulation_allocates_per_agent():
    # the difference of two sizes: what each agent costs, without fixed overheads; few
    # enough agents that the neighbour list keeps its initial room
    (held_a, est_a), (held_b, est_b) = _traced_build(20_000), _traced_build(40_000)
    # the estimate also counts a frame's copy of the state, made only when a frame is taken
    frame = 5 * 8 * 20_000
    assert est_b - est_a == pytest.approx(held_b - held_a + frame, rel=0.1)


def test_ten_million_agents_are_refused_before_allocating(monkeypatch):
    monkeypatch.setattr(simulation, "available_memory", lambda: 16 << 30)
    cfg = params.Config().updated({"agents.n": 10**7})
    tracemalloc.start()
    try:
        with pytest.raises(params.ConfigError, match=r"agents.n = 10000000 .* needs about "
                           r"[\d.]+ GiB, more than this machine can hold \(80% of 16 GiB "
                           r"available\)"):
            Simulation(cfg)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert peak < 50 << 20


def test_a_refused_reset_keeps_the_current_state(monkeypatch):
    sim = Simulation(params.Config().updated({"agents.n": 50}))
    sim.advance(3)
    before, t = sim.state.copy(), sim.time
    monkeypatch.setattr(simulation, "available_memory", lambda: 1 << 10)
    with pytest.raises(params.ConfigError, match="agents.n = 50 "):
        sim.reset()
    assert sim.time == t and np.array_equal(sim.state, before)
    monkeypatch.setattr(simulation, "available_memory", lambda: None)  # unknown: no check
    sim.reset()
    assert sim.time == 0.0
