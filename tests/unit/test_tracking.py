"""Tracking-file readers, QA counts and calibration, on the real files in ../shared and on
deliberately broken copies."""

from __future__ import annotations

import shutil
from pathlib import Path

import h5py
import numpy as np
import pytest
import yaml
from paths import REPO, SHARED_TRACKING

from jelly_analysis_node.tracking import (
    Calibration,
    CalibrationError,
    TrackingFileError,
    count_outside,
    detect_format,
    load_tracks,
    read_fasttrack,
    read_idtracker,
    read_sleap,
    read_trex,
)

DATA = SHARED_TRACKING
TREX_WIN = DATA / "trex_sunbleak1024" / "window_fish0-39_frames0-1999"
TREX_ORIG = DATA / "trex_sunbleak1024" / "original" / \
    "reversals3m_1024_dotbot_20181025_105202.stitched_fish0.npz"
IDT = DATA / "idtrackerai_trajectorytools"
FAST = DATA / "fasttrack_zfj001" / "tracking.txt"
SLEAP = DATA / "sleap_fly_courtship" / "predictions.analysis.h5"
DEMO_CAL = REPO / "config" / "calibration_trex_demo.yaml"
DEMO_DATA = REPO / "data" / "trex_demo"

needs_data = pytest.mark.skipif(not DATA.is_dir(), reason=f"shared tracking data not at {DATA}")


# ---------------------------------------------------------------- TRex

@needs_data
def test_trex_window_folder():
    t = load_tracks(TREX_WIN)
    assert t.format == "trex" and t.units == "trex_cm"
    assert t.n_ids == 40 and np.array_equal(t.ids, np.arange(40))
    assert t.frames[0] == 6 and t.frames[-1] == 1999 and t.n_frames == 1994
    assert abs(t.fps - 40.0) < 0.1
    q = t.qa
    assert q.nan_in_file == 0 and q.inf_to_nan == 17926 and q.partial_points == 0
    assert q.gaps == 2478 and q.max_gap_frames == 14  # README: 2478 gaps, runs up to 14
    assert q.malformed_rows == q.duplicate_rows == 0
    assert q.missing_points == t.positions[..., 0].size - q.observed_points
    assert q.id_switches == 333 and q.id_switch_examples
    # values are the file's float32 values, placed by frame
    z = np.load(TREX_WIN / "reversals3m_1024_dotbot_20181025_105202.stitched_fish7.npz")
    fr = z["frame"].astype(int)
    x = z["X#wcentroid"]
    ok = np.isfinite(x)
    assert np.array_equal(t.positions[fr[ok] - 6, 7, 0], x[ok].astype(np.float64))
    assert np.isnan(t.positions[fr[~ok] - 6, 7]).all()
    assert np.allclose(t.time[fr - 6], z["time"])
    ids, p = t.frame_points(100)
    assert p.shape == (ids.size, 2) and np.isfinite(p).all()


@needs_data
def test_trex_glob_list_and_single_original():
    g = read_trex(str(TREX_WIN / "*fish1?.npz"))
    assert list(g.ids) == list(range(10, 20))
    files = sorted(TREX_WIN.glob("*fish3.npz")) + sorted(TREX_WIN.glob("*fish30.npz"))
    lst = load_tracks(files)
    assert list(lst.ids) == [3, 30]
    o = load_tracks(TREX_ORIG)
    z = np.load(TREX_ORIG)
    assert o.n_frames == 20006 and o.frames[0] == 8 and o.frames[-1] == 20013
    assert o.qa.inf_to_nan == int((z["missing"] == 1).sum()) == 6323
    assert o.qa.missing_points == 6323


@needs_data
def test_trex_demo_subset_matches_source_and_calibrates_into_tank():
    demo = load_tracks(DEMO_DATA)
    src = load_tracks(TREX_WIN)
    assert np.array_equal(demo.positions, src.positions, equal_nan=True)
    assert sum(f.stat().st_size for f in DEMO_DATA.glob("*.npz")) < 2_000_000
    m = load_tracks(DEMO_DATA, calibration=DEMO_CAL)
    assert m.units == "m" and m.qa.outside_tank == 0
    x0, x1, y0, y1 = m.extent()
    assert 0 < x0 < x1 < 3 and 0 < y0 < y1 < 3
    # y is flipped: the fish at the image top (small y) is at the tank's north (large y)
    k, i = np.argwhere(np.isfinite(src.positions[..., 1]))[0]
    assert m.positions[k, i, 1] == pytest.approx(3.0 - 0.024 * src.positions[k, i, 1])


def _trex_copy(tmp_path, n=3):
    d = tmp_path / "trex"
    d.mkdir()
    for f in sorted(TREX_WIN.glob("*.npz"))[:n]:
        shutil.copy(f, d / f.name)
    return d


def _rewrite(path, **changes):
    z = dict(np.load(path))
    for k, v in changes.items():
        if v is None:
            z.pop(k)
        else:
            z[k] = v
    np.savez(path, **z)


@needs_data
def test_trex_broken_copies(tmp_path):
    d = _trex_copy(tmp_path)
    files = sorted(d.glob("*.npz"))
    (d / "reversals3m_1024_dotbot_20181025_105202.stitched_statistics.npz").write_bytes(b"x")
    assert read_trex(d).n_ids == 3  # sidecar skipped
    # a NaN frame and a non-integer frame are malformed rows, counted with the row index
    z = np.load(files[0])
    fr = z["frame"].copy()
    fr[5], fr[9] = np.nan, 10.5
    _rewrite(files[0], frame=fr)
    t = read_trex(d)
    assert t.qa.malformed_rows == 2
    assert [e.line for e in t.qa.malformed_examples] == [5, 9]
    assert "frame nan" in t.qa.malformed_examples[0].reason
    # a duplicated frame is counted, the first kept
    fr = z["frame"].copy()
    fr[3] = fr[2]
    _rewrite(files[0], frame=fr)
    assert read_trex(d).qa.duplicate_rows == 1
    # wrong shapes, missing keys, truncated files: clear errors naming file and field
    _rewrite(files[1], **{"X#wcentroid": np.zeros(7, np.float32)})
    with pytest.raises(TrackingFileError, match=r"fish1[0-9]*\.npz: field 'X#wcentroid': shape"):
        read_trex(d, position="wcentroid")
    shutil.copy(TREX_WIN / files[1].name, files[1])
    _rewrite(files[1], **{"Y#wcentroid": None})
    with pytest.raises(TrackingFileError, match="field 'Y#wcentroid': missing key"):
        read_trex(d, position="wcentroid")
    raw = (TREX_WIN / files[1].name).read_bytes()
    files[1].write_bytes(raw[: len(raw) // 2])
    with pytest.raises(TrackingFileError, match=files[1].name):
        read_trex(d)
    files[1].write_bytes(b"")
    with pytest.raises(TrackingFileError, match="not a readable .npz"):
        read_trex(d)


@needs_data
def test_trex_identity_conflicts(tmp_path):
    a = TREX_WIN / "reversals3m_1024_dotbot_20181025_105202.stitched_fish2.npz"
    other = tmp_path / "otherrecording_fish5.npz"
    shutil.copy(a, other)
    with pytest.raises(TrackingFileError, match="different recordings"):
        read_trex([a, other])
    dup = tmp_path / "x" / a.name
    dup.parent.mkdir()
    shutil.copy(a, dup)
    with pytest.raises(TrackingFileError, match="identity 2 also in"):
        read_trex([a, dup])
    with pytest.raises(TrackingFileError, match="no TRex"):
        read_trex(tmp_path / "empty*.npz")


# ---------------------------------------------------------------- idtracker.ai

@needs_data
@pytest.mark.parametrize("name, shape, fps, nan_pts, gaps, max_gap, switches", [
    ("test_trajectories_idtrackerai.npy", (508, 8), 28.0, 43, 3, 23, 10),
    ("test_trajectories_idtrackerai_with_border.npy", (508, 8), 28.0, 43, 3, 23, 10),
    ("trajectories_with_points.npy", (1000, 15), 32.0, 7, 1, 7, 1),
    ("test_trajectories.npy", (300, 100), None, 1744, 432, 15, 0),
])
def test_idtracker_files(name, shape, fps, nan_pts, gaps, max_gap, switches):
    t = load_tracks(IDT / name)
    assert t.format == "idtracker" and (t.n_frames, t.n_ids) == shape
    assert t.fps == fps and t.units == "px"
    q = t.qa
    assert q.nan_in_file == q.missing_points == nan_pts and q.inf_to_nan == 0
    assert (q.gaps, q.max_gap_frames, q.id_switches) == (gaps, max_gap, switches)
    if fps:
        assert t.time[10] == pytest.approx(10 / fps)
    else:
        assert np.isnan(t.time).all()
        assert load_tracks(IDT / name, fps=25).time[25] == 1.0


@needs_data
def test_idtracker_metadata_and_raw_values():
    t = read_idtracker(IDT / "test_trajectories_idtrackerai_with_border.npy")
    assert float(t.meta["body_length"]) == 58.0
    assert t.meta["setup_points"]["border"].shape == (11, 2)
    raw = np.load(IDT / "test_trajectories_idtrackerai.npy", allow_pickle=True).item()
    assert np.array_equal(t.positions, raw["trajectories"], equal_nan=True)
    # id 1 gap (239, 23), ids 3 and 7 NaN at frame 0 (README)
    assert np.isnan(t.positions[239:262, 1]).all() and np.isfinite(t.positions[238, 1]).all()
    assert np.isnan(t.positions[0, [3, 7]]).all()
    # the 102 px/frame step is among the suspected switches
    assert max(e[2] for e in t.qa.id_switch_examples) == pytest.approx(101.92, abs=0.01)


class _Evil:
    def __reduce__(self):
        return (Path.touch, (Path("/tmp/jelly_twin_pwned_by_pickle"),))


def test_idtracker_refuses_code_and_reports_broken_files(tmp_path):
    evil = tmp_path / "evil.npy"
    np.save(evil, np.array({"trajectories": np.zeros((2, 1, 2)), "x": _Evil()}, dtype=object),
            allow_pickle=True)
    with pytest.raises(TrackingFileError, match="refusing to unpickle"):
        read_idtracker(evil)
    assert not Path("/tmp/jelly_twin_pwned_by_pickle").exists()
    no_traj = tmp_path / "no_traj.npy"
    np.save(no_traj, np.array({"frames_per_second": 30}, dtype=object), allow_pickle=True)
    with pytest.raises(TrackingFileError, match="field 'trajectories'.*no 'trajectories'"):
        read_idtracker(no_traj)
    wrong = tmp_path / "wrong.npy"
    np.save(wrong, np.array({"trajectories": np.zeros((5, 3, 3))}, dtype=object),
            allow_pickle=True)
    with pytest.raises(TrackingFileError, match=r"shape \(5, 3, 3\)"):
        read_idtracker(wrong)
    flat = tmp_path / "flat.npy"
    np.save(flat, np.zeros((5, 2)))
    with pytest.raises(TrackingFileError, match="expected a numeric"):
        read_idtracker(flat)
    badfps = tmp_path / "badfps.npy"
    np.save(badfps, np.array({"trajectories": np.zeros((5, 1, 2)), "frames_per_second": -3},
                             dtype=object), allow_pickle=True)
    with pytest.raises(TrackingFileError, match="field 'fps'"):
        read_idtracker(badfps)
    inf = tmp_path / "inf.npy"
    a = np.ones((4, 2, 2))
    a[1, 0, 0] = np.inf
    a[2, 1, 1] = np.nan  # partial
    np.save(inf, a)
    q = read_idtracker(inf).qa
    assert (q.inf_to_nan, q.nan_in_file, q.partial_points, q.missing_points) == (1, 1, 2, 2)


@needs_data
def test_idtracker_truncated_copy(tmp_path):
    raw = (IDT / "trajectories_with_points.npy").read_bytes()
    cut = tmp_path / "trajectories.npy"
    cut.write_bytes(raw[:20000])
    with pytest.raises(TrackingFileError, match="trajectories.npy: not a readable"):
        load_tracks(cut)
    assert detect_format(tmp_path) == "idtracker"
    cut.write_bytes(b"")
    with pytest.raises(TrackingFileError, match="not a readable"):
        read_idtracker(tmp_path)


@pytest.mark.parametrize("inside", ["trajectories/trajectories.npy", "trajectories.npy",
                                    "trajectories/without_gaps.npy", "trajectories_wo_gaps.npy"])
def test_idtracker_session_folder_is_detected_where_the_reader_looks(tmp_path, inside):
    traj = np.arange(24, dtype=np.float64).reshape(4, 3, 2)
    (tmp_path / inside).parent.mkdir(parents=True, exist_ok=True)
    np.save(tmp_path / inside, traj)
    t = load_tracks(tmp_path)
    assert t.format == "idtracker" and t.source == str(tmp_path / inside)
    assert np.array_equal(t.positions, traj)


# ---------------------------------------------------------------- FastTrack

@needs_data
def test_fasttrack_file():
    t = load_tracks(FAST)
    assert t.format == "fasttrack" and (t.n_frames, t.n_ids) == (200, 14)
    q = t.qa
    assert q.rows == 2475 and q.observed_points == 2475 and q.missing_points == 325
    assert q.max_gap_frames == 15 and q.gaps == 71 and q.id_switches == 0
    assert q.malformed_rows == q.duplicate_rows == q.nan_in_file == 0
    a = np.genfromtxt(FAST, names=True, delimiter="\t")
    row = a[(a["imageNumber"] == 23) & (a["id"] == 4)][0]
    assert tuple(t.positions[23, 4]) == (row["xBody"], row["yBody"])
    head = read_fasttrack(FAST.parent, part="head")
    assert tuple(head.positions[23, 4]) == (row["xHead"], row["yHead"])
    assert np.isnan(t.time).all() and load_tracks(FAST, fps=50).time[50] == 1.0


@needs_data
def test_fasttrack_broken_copies(tmp_path):
    lines = FAST.read_text().splitlines()
    bad = lines.copy()
    bad[10] = bad[10].replace("\t", "\tabc", 1)  # line 11: yHead non-numeric, but unused
    f = bad[20].split("\t")
    f[7] = "oops"  # line 21: the used yBody is non-numeric
    bad[20] = "\t".join(f)
    bad[30] = "\t".join(bad[30].split("\t")[:5])  # line 31: truncated row
    bad[40] = bad[40].rsplit("\t", 1)[0] + "\t-2"  # line 41: negative id
    bad.append(lines[-1])  # duplicate of the last detection
    bad.append(lines[-1][: len(lines[-1]) // 2])  # truncated final row (cut mid-write)
    p = tmp_path / "tracking.txt"
    p.write_text("\n".join(bad) + "\n")
    t = load_tracks(p)
    q = t.qa
    assert q.malformed_rows == 4 and q.duplicate_rows == 1
    got = {e.line: e.reason for e in q.malformed_examples}
    assert set(got) == {21, 31, 41, len(bad)}  # only the fields that are used must parse
    assert "field 'y' is not a number: 'oops'" in got[21]
    assert "expected 23 fields, got 5" in got[31]
    assert "negative id -2" in got[41]
    assert q.observed_points == 2475 - 3
    p.write_text(lines[0].replace("xBody", "xCorps") + "\n" + "\n".join(lines[1:]))
    with pytest.raises(TrackingFileError, match="tracking.txt:1: field 'x'"):
        read_fasttrack(p)
    p.write_text("")
    with pytest.raises(TrackingFileError, match="empty file"):
        read_fasttrack(p)
    p.write_text(lines[0] + "\n")
    with pytest.raises(TrackingFileError, match="no data rows"):
        load_tracks(p)
    p.write_text(lines[0] + "\n" + "\n".join("x\ty" for _ in range(3)))
    with pytest.raises(TrackingFileError, match="no valid data rows.*expected 23 fields"):
        read_fasttrack(p)


# ---------------------------------------------------------------- SLEAP

@needs_data
def test_sleap_file():
    t = load_tracks(SLEAP)
    assert t.format == "sleap" and (t.n_frames, t.n_ids) == (3000, 2)
    assert t.meta["node"].startswith("centroid") and len(t.meta["node_names"]) == 13
    assert t.qa.missing_points == 0 and t.qa.id_switches == 44
    with h5py.File(SLEAP) as h:
        tr = h["tracks"][()]
    assert np.allclose(t.positions[100, 1], np.nanmean(tr[1, :, :, 100], axis=1))
    th = read_sleap(SLEAP, node="thorax")
    assert th.qa.missing_points == 0  # thorax never NaN (README)
    assert np.array_equal(th.positions[:, 0], tr[0, :, 1, :].T)
    assert th.qa.median_step == pytest.approx(2.38, abs=0.01)
    leg = read_sleap(SLEAP, node="hindlegR4")
    assert leg.qa.nan_in_file == leg.qa.missing_points > 0
    assert leg.qa.missing_points / 6000 == pytest.approx(0.062, abs=0.005)
    with pytest.raises(TrackingFileError, match="no node named 'tail'"):
        read_sleap(SLEAP, node="tail")


def test_sleap_broken_files(tmp_path):
    p = tmp_path / "a.h5"
    with h5py.File(p, "w") as h:
        h["something"] = np.zeros(3)
    with pytest.raises(TrackingFileError, match="field 'tracks'"):
        load_tracks(p)
    with h5py.File(p, "w") as h:
        h["tracks"] = np.zeros((2, 3, 4, 5))
    with pytest.raises(TrackingFileError, match=r"shape \(2, 3, 4, 5\)"):
        read_sleap(p)
    with h5py.File(p, "w") as h:
        h["tracks"] = np.zeros((2, 2, 4, 5))
        h["track_occupancy"] = np.ones((5, 3), np.uint8)
    with pytest.raises(TrackingFileError, match="field 'track_occupancy'"):
        read_sleap(p)
    with h5py.File(p, "w") as h:
        tr = np.ones((1, 2, 2, 4))
        tr[0, :, :, 1] = np.nan  # all nodes missing at frame 1
        tr[0, 0, 1, 2] = np.inf  # one node broken at frame 2: left out of the centroid
        h["tracks"] = tr
        h["track_occupancy"] = np.array([[1], [1], [1], [0]], np.uint8)
    t = read_sleap(p)
    assert np.isnan(t.positions[1, 0]).all() and np.isnan(t.positions[3, 0]).all()
    assert tuple(t.positions[2, 0]) == (1.0, 1.0) and t.qa.nan_in_file == 1
    p.write_bytes(b"not hdf5 at all")
    with pytest.raises(TrackingFileError, match="not a readable HDF5"):
        read_sleap(p)


# ---------------------------------------------------------------- CSV and MOT

def test_plain_csv_with_problems(tmp_path):
    p = tmp_path / "t.csv"
    p.write_text("# exported by hand\n"
                 "frame,id,x,y\n"  # line 2
                 "0,1,1.0,2.0\n"
                 "0,2,3,4\n"
                 "1,1,1.5,abc\n"  # 5: non-numeric
                 "1,2,3.1\n"  # 6: truncated
                 "2,1,nan,2\n"  # 7: partial NaN
                 "2,2,inf,inf\n"  # 8: inf
                 "\n"
                 "3,1.5,1,1\n"  # 10: non-integer id
                 "3,1,1,1\n"
                 "3,1,9,9\n"  # 12: duplicate
                 "-1,1,0,0\n")  # 13: negative frame
    t = load_tracks(p)
    assert t.format == "csv" and list(t.ids) == [1, 2] and list(t.frames) == [0, 1, 2, 3]
    q = t.qa
    assert q.malformed_rows == 4 and [e.line for e in q.malformed_examples] == [5, 6, 10, 13]
    assert q.duplicate_rows == 1 and q.duplicate_examples[0].line == 12
    assert (q.nan_in_file, q.inf_to_nan, q.partial_points) == (1, 1, 1)
    assert tuple(t.positions[3, 0]) == (1.0, 1.0)
    assert q.gaps == 1 and q.max_gap_frames == 2


@pytest.mark.parametrize("text", [
    "frame\tid\tx\ty\n0\t0\t1\t2\n1\t0\t2\t3\n",
    "frame;track_id;pos_x;pos_y\n0;0;1;2\n1;0;2;3\n",
    "0 0 1 2\n1 0 2 3\n",
    "0,0,1,2\n1,0,2,3\n",
    '"frame","id","x","y","extra"\n0,0,1,2,9\n1,0,2,3,9\n',
])
def test_csv_dialects(tmp_path, text):
    p = tmp_path / "t.txt"
    p.write_text(text)
    t = load_tracks(p, fps=10)
    assert t.format == "csv"
    assert np.array_equal(t.positions[:, 0], [[1, 2], [2, 3]]) and t.time[1] == 0.1


def test_mot(tmp_path):
    p = tmp_path / "gt.txt"
    p.write_text("1,1,10,20,4,6,1,-1,-1,-1\n"
                 "1,-1,10,20,4,6,0.5,-1,-1,-1\n"  # untracked detection: ignored
                 "2,1,11,20,4,6,1,-1,-1,-1\n"
                 "2,2,50,60,10,10,0.2,-1,-1,-1\n"
                 "3,1,11,20,-4,6,1,-1,-1,-1\n")  # negative width: malformed
    t = load_tracks(p)
    assert t.format == "mot" and list(t.ids) == [1, 2]
    assert tuple(t.positions[0, 0]) == (12.0, 23.0) and tuple(t.positions[1, 1]) == (55, 65)
    assert t.qa.ignored_rows == 1 and t.qa.malformed_rows == 1
    assert t.qa.malformed_examples[0].line == 5
    c = load_tracks(p, min_conf=0.5)
    assert c.qa.ignored_rows == 2 and list(c.ids) == [1]
    h = tmp_path / "h.csv"
    h.write_text("frame,id,bb_left,bb_top,bb_width,bb_height,conf\n1,7,0,0,2,2,1\n")
    assert tuple(load_tracks(h).positions[0, 0]) == (1.0, 1.0)


def test_detection_and_override(tmp_path):
    six = tmp_path / "six.csv"
    six.write_text("0,1,2,3,4,5\n")
    with pytest.raises(TrackingFileError, match="pass format="):
        load_tracks(six)
    assert load_tracks(six, format="csv").positions[0, 0].tolist() == [2.0, 3.0]
    assert load_tracks(six, format="mot").positions[0, 0].tolist() == [4.0, 5.5]
    unk = tmp_path / "u.csv"
    unk.write_text("a,b,c\n1,2,3\n")
    with pytest.raises(TrackingFileError, match="unknown header"):
        load_tracks(unk)
    with pytest.raises(TrackingFileError, match="unknown extension"):
        (tmp_path / "x.xyz").write_text("1")
        load_tracks(tmp_path / "x.xyz")
    with pytest.raises(TrackingFileError, match="no such file"):
        load_tracks(tmp_path / "missing.csv")
    with pytest.raises(ValueError, match="format must be"):
        load_tracks(six, format="excel")
    binary = tmp_path / "b.csv"
    binary.write_bytes(b"\x00\x01\x02frame")
    with pytest.raises(TrackingFileError, match="binary"):
        load_tracks(binary)
    huge = tmp_path / "huge.csv"
    huge.write_text("0,0,1,1\n99999999999,0,1,1\n")
    assert load_tracks(huge).frames.tolist() == [0, 99999999999]  # sparse: a gap, not rows


@needs_data
def test_detect_real_files():
    assert detect_format(TREX_WIN) == "trex" and detect_format(TREX_ORIG) == "trex"
    assert detect_format(IDT / "test_trajectories.npy") == "idtracker"
    assert detect_format(FAST) == "fasttrack" and detect_format(FAST.parent) == "fasttrack"
    assert detect_format(SLEAP) == "sleap"


def test_id_switch_heuristic(tmp_path):
    f = np.arange(100)
    a = np.stack([f * 0.1, np.zeros(100)], 1)
    b = np.stack([f * 0.1, np.full(100, 10.0)], 1)
    a[50:60], b[50:60] = b[50:60].copy(), a[50:60].copy()  # swap for 10 frames, then back
    rows = [f"{k},{i},{p[k, 0]},{p[k, 1]}" for k in f for i, p in ((0, a), (1, b))]
    p = tmp_path / "swap.csv"
    p.write_text("frame,id,x,y\n" + "\n".join(rows))
    q = load_tracks(p).qa
    assert q.median_step == pytest.approx(0.1)
    assert q.id_switches == 4
    assert sorted((e[0], e[1]) for e in q.id_switch_examples) == [(50, 0), (50, 1), (60, 0),
                                                                 (60, 1)]
    assert load_tracks(p, jump_factor=200).qa.id_switches == 0
    assert load_tracks(p, jump_threshold=0.05).qa.id_switches == 198


# ---------------------------------------------------------------- calibration

def test_calibration_scale_offset_flip_and_yaml(tmp_path):
    c = Calibration.scale_offset(0.5, (1.0, 10.0), flip_y=True, tank_size=10.0)
    out = c.apply(np.array([[2.0, 4.0], [np.nan, np.nan]]))
    assert out[0].tolist() == [2.0, 8.0] and np.isnan(out[1]).all()
    p = tmp_path / "cal.yaml"
    c.to_yaml(p)
    d = Calibration.from_yaml(p)
    assert np.array_equal(d.matrix, c.matrix) and d.tank_size == 10.0
    s2 = Calibration.from_dict({"scale": [2, 3], "offset": [0, 0]})
    assert s2.apply([[1.0, 1.0]]).tolist() == [[2.0, 3.0]]
    nested = Calibration.from_dict({"calibration": {"scale": 1.0}})
    assert np.array_equal(nested.matrix, np.eye(3))


def test_calibration_homography():
    h = np.array([[0.01, 0.001, -0.5], [0.0005, -0.012, 9.0], [1e-5, 2e-5, 1.0]])
    img = np.array([[100.0, 50], [900, 80], [880, 700], [120, 720], [500, 400], [300, 200]])
    ref = Calibration.homography(h)
    tank = ref.apply(img)
    fit = Calibration.from_correspondences(img, tank)
    assert np.allclose(fit.apply(img), tank, atol=1e-9)
    assert np.allclose(fit.matrix, h / h[2, 2], rtol=1e-6, atol=1e-12)
    grid = np.stack(np.meshgrid(np.arange(0, 1000, 50.0), np.arange(0, 800, 50.0)), -1)
    assert np.allclose(fit.apply(grid), ref.apply(grid))  # any leading shape
    with pytest.raises(CalibrationError, match="collinear"):
        Calibration.from_correspondences([[0, 0], [1, 1], [2, 2], [3, 3]],
                                         [[0, 0], [1, 1], [2, 2], [3, 3]])


@pytest.mark.parametrize("doc, match", [
    ("scale: -1\n", "'scale' must be positive"),
    ("scale: [1, 2, 3]\n", "'scale' must be a number or a pair"),
    ("scale: abc\n", "'scale' must be numeric"),
    ("offset: [0, 0]\n", "'scale' is required"),
    ("scale: 1\nflip_y: 'yes'\n", "'flip_y' must be true or false"),
    ("scale: 1\nsclae: 2\n", r"unknown key\(s\) \['sclae'\]"),
    ("type: homography\nhomography: [[1, 0], [0, 1]]\n", "must be 3x3"),
    ("type: homography\nhomography: [[1, 0, 0], [2, 0, 0], [0, 0, 1]]\n", "singular"),
    ("type: homography\nhomography: [[1,0,0],[0,1,0],[0,0,1]]\nflip_y: true\n",
     "'flip_y' is not allowed with type homography"),
    ("type: affine\nscale: 1\n", "'type' must be scale_offset or homography"),
    ("scale: 1\ntank_size: 0\n", "'tank_size' must be positive"),
    ("- 1\n- 2\n", "expected a mapping"),
    ("scale: [1\n", "invalid YAML"),
])
def test_calibration_yaml_errors(tmp_path, doc, match):
    p = tmp_path / "bad.yaml"
    p.write_text(doc)
    with pytest.raises(CalibrationError, match=match) as e:
        Calibration.from_yaml(p)
    assert str(p) in str(e.value)


def test_calibration_missing_file(tmp_path):
    with pytest.raises(CalibrationError, match="cannot read"):
        Calibration.from_yaml(tmp_path / "none.yaml")


def test_demo_calibration_file():
    d = yaml.safe_load(DEMO_CAL.read_text())
    c = Calibration.from_yaml(DEMO_CAL)
    assert d["type"] == "scale_offset" and c.tank_size == 3.0
    assert c.apply([[0.0, 0.0], [125.0, 125.0]]).tolist() == [[0.0, 3.0], [3.0, 0.0]]


@needs_data
def test_fit_extent_and_outside_count():
    t = load_tracks(TREX_WIN)
    c = Calibration.fit_extent(t, 30.0, margin=1.0)
    m = t.calibrated(c)
    x0, x1, y0, y1 = m.extent()
    assert m.qa.outside_tank == 0 and min(x0, y0) >= 1 - 1e-9 and max(x1, y1) <= 29 + 1e-9
    assert max(x1 - x0, y1 - y0) == pytest.approx(28.0)
    small = t.calibrated(Calibration.from_yaml(DEMO_CAL), tank_size=2.0)
    n_out = small.qa.outside_tank
    assert n_out == count_outside(small.positions, 2.0) > 0 and small.qa.outside_examples
    assert np.isfinite(small.positions[..., 0]).sum() == t.qa.observed_points  # kept
    assert t.qa.outside_tank is None  # the original is untouched
    s = small.qa.summary()
    assert s["outside_tank"] == n_out and s["inf_to_nan"] == 17926
    with pytest.raises(CalibrationError, match="margin"):
        Calibration.fit_extent(t, 3.0, margin=2.0)
