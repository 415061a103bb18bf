"""`jelly-sim fit` refuses what it cannot fit with one line naming the problem (no
traceback), and never overwrites an output without --overwrite (or its alias --force)."""

from __future__ import annotations

import numpy as np
import pytest

from jelly_sim_node.apps.cli import main


def write_csv(path, positions: np.ndarray) -> str:
    """(n_frames, n_ids, 2) positions as frame,id,x,y rows (NaN rows left out)."""
    rows = ["frame,id,x,y"]
    for k, frame in enumerate(positions):
        for i, (x, y) in enumerate(frame):
            if np.isfinite(x):
                rows.append(f"{k},{i},{x:.5f},{y:.5f}")
    path.write_text("\n".join(rows) + "\n")
    return str(path)


def walkers(n_frames: int, n_ids: int, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    steps = rng.normal(0.0, 0.01, (n_frames, n_ids, 2))
    return 1.0 + rng.uniform(0, 1, (1, n_ids, 2)) + np.cumsum(steps, axis=0)


def run_fit(capsys, *args) -> tuple[int, str]:
    code = main(["fit", *map(str, args)])
    err = capsys.readouterr().err.strip().splitlines()
    return code, err[-1] if err else ""


@pytest.fixture
def metres(tmp_path):
    """A calibration that leaves metres as they are, in a 3 m tank."""
    cal = tmp_path / "cal.yaml"
    cal.write_text("type: scale_offset\nscale: 1.0\noffset: [0.0, 0.0]\nflip_y: false\n"
                   "tank_size: 3.0\n")
    return str(cal)


def test_too_few_frames_are_named(tmp_path, capsys, metres):
    csv = write_csv(tmp_path / "t.csv", walkers(20, 5))
    code, err = run_fit(capsys, csv, "--calibration", metres, "--fps", 10,
                        "--out", tmp_path / "fit.yaml")
    assert code == 2
    assert err.startswith("jelly-sim fit:") and "too few frames (20" in err
    assert not (tmp_path / "fit.yaml").exists()


def test_one_animal_is_named(tmp_path, capsys, metres):
    csv = write_csv(tmp_path / "t.csv", walkers(300, 1))
    code, err = run_fit(capsys, csv, "--calibration", metres, "--fps", 10,
                        "--out", tmp_path / "fit.yaml")
    assert code == 2 and "only 1 animal is tracked" in err


def test_all_missing_positions_are_named(tmp_path, capsys, metres):
    csv = tmp_path / "t.csv"
    csv.write_text("frame,id,x,y\n" + "".join(f"{k},{i},nan,nan\n" for k in range(100)
                                               for i in range(3)))
    code, err = run_fit(capsys, csv, "--calibration", metres, "--fps", 10,
                        "--out", tmp_path / "fit.yaml")
    assert code == 2 and "missing" in err and "Traceback" not in err


def test_a_missing_frame_rate_asks_for_fps(tmp_path, capsys, metres):
    csv = write_csv(tmp_path / "t.csv", walkers(300, 4))
    code, err = run_fit(capsys, csv, "--calibration", metres, "--out", tmp_path / "fit.yaml")
    assert code == 2 and "no frame rate" in err and "--fps" in err


def test_an_unknown_tank_size_is_named(tmp_path, capsys):
    csv = write_csv(tmp_path / "t.csv", walkers(300, 4))
    code, err = run_fit(capsys, csv, "--fps", 10, "--out", tmp_path / "fit.yaml")
    assert code == 2 and "--tank-size" in err


def test_a_missing_file_is_named(tmp_path, capsys, metres):
    code, err = run_fit(capsys, tmp_path / "nothing.csv", "--calibration", metres,
                        "--out", tmp_path / "fit.yaml")
    assert code == 2 and "nothing.csv: no such file" in err


def test_an_existing_output_is_kept_without_overwrite(tmp_path, capsys, metres):
    csv = write_csv(tmp_path / "t.csv", walkers(300, 4))
    out = tmp_path / "fit.yaml"
    out.write_text("mine\n")
    code, err = run_fit(capsys, csv, "--calibration", metres, "--fps", 10, "--out", out)
    assert code == 2 and "exists; pass --overwrite" in err
    assert out.read_text() == "mine\n"


@pytest.mark.parametrize("item, message", [
    ("no_such_key=0:1", "no_such_key"),
    ("eps_phi0=0.5", "expected KEY=LO:HI"),
    ("eps_phi0=a:b", "expected KEY=LO:HI"),
])
def test_a_bad_prior_is_named(tmp_path, capsys, metres, item, message):
    csv = write_csv(tmp_path / "t.csv", walkers(300, 4))
    code, err = run_fit(capsys, csv, "--calibration", metres, "--fps", 10, "--infer", item,
                        "--out", tmp_path / "fit.yaml")
    assert code == 2 and message in err
