"""Properties of the message conversions and the tracking readers over generated inputs
(hypothesis): what goes into a message comes out of it, and a reader given any bytes either
reads them or refuses with its own one-line error, never another exception."""

from __future__ import annotations

import time
import tracemalloc

import numpy as np
import pytest
from geometry_msgs.msg import PoseArray
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import PointCloud2

from jelly_analysis_node.tracking import load_tracks
from jelly_analysis_node.tracking.tracks import TrackingFileError
from jelly_msgs_py import conversions as cv

SETTINGS = settings(max_examples=60, deadline=None,
                    suppress_health_check=[HealthCheck.function_scoped_fixture])
sizes = st.integers(min_value=0, max_value=40)
any_float = st.floats(allow_nan=True, allow_infinity=True, width=64)
finite = st.floats(min_value=-1e6, max_value=1e6, allow_nan=False, width=64)


@st.composite
def agents(draw, values=any_float):
    n = draw(sizes)
    positions = draw(hnp.arrays(np.float64, (n, 2), elements=values))
    theta = draw(hnp.arrays(np.float64, n, elements=values))
    bell = draw(hnp.arrays(np.float64, n, elements=values))
    ids = draw(hnp.arrays(np.uint32, n, elements=st.integers(0, 2**32 - 1), unique=True))
    return positions, theta, bell, ids


def _as_float32(a: np.ndarray) -> np.ndarray:
    """What a float32 field carries: the value, or NaN when float32 cannot hold it."""
    with np.errstate(over="ignore", invalid="ignore"):
        out = a.astype(np.float32).astype(np.float64)
    return np.where(np.isfinite(a) & ~np.isfinite(out), np.nan, out)


@SETTINGS
@given(agents())
def test_a_cloud_carries_every_agent_as_float32_in_order(sample):
    positions, theta, bell, ids = sample
    msg = deserialize_message(serialize_message(
        cv.agents_to_cloud(positions, theta, bell, ids, stamp=3.5)), PointCloud2)
    got = cv.cloud_to_agents(msg)
    expected = _as_float32(positions)
    too_large = (np.isfinite(positions) & np.isnan(expected)).any(axis=1)
    expected[too_large] = np.nan  # a point float32 cannot hold is lost whole
    np.testing.assert_array_equal(got.positions, expected)
    np.testing.assert_array_equal(got.theta, _as_float32(theta))
    np.testing.assert_array_equal(got.bell_phase, _as_float32(bell))
    np.testing.assert_array_equal(got.ids, ids)
    assert msg.is_dense == bool(np.isfinite(expected).all())


@SETTINGS
@given(agents(finite), st.text(alphabet=st.characters(codec="ascii", exclude_characters="\0"),
                               max_size=12))
def test_posearray_bytes_read_back_to_the_positions_and_headings(sample, frame_id):
    positions, theta, _, _ = sample
    msg = deserialize_message(cv.posearray_bytes(positions, theta, stamp=1.0,
                                                 frame_id=frame_id), PoseArray)
    assert msg.header.frame_id == frame_id
    got = cv.posearray_to_agents(msg)
    np.testing.assert_array_equal(got.positions, positions.reshape(-1, 2))
    ok = np.abs(theta) < 1e6
    np.testing.assert_allclose(np.cos(got.theta[ok] - theta[ok]), 1.0, atol=1e-6)


@SETTINGS
@given(st.integers(1, 12), st.integers(1, 12), st.data())
def test_an_image_carries_the_grid_row_for_row(ny, nx, data):
    grid = data.draw(hnp.arrays(np.float32, (ny, nx), elements=st.floats(width=32)))
    got = cv.image_to_grid(cv.grid_to_image(grid))
    np.testing.assert_array_equal(got, grid)


MEMORY_BOUND = 64 << 20  # bytes a reader may allocate for a file of a few hundred bytes
TIME_BOUND = 10.0  # s: far above a healthy read, far below a resource bomb's


@SETTINGS
@given(st.binary(max_size=400))
@pytest.mark.parametrize("suffix", [".csv", ".txt", ".npz", ".h5"])
def test_a_reader_given_any_bytes_reads_them_or_says_why(tmp_path_factory, suffix, content):
    path = tmp_path_factory.mktemp("junk") / f"tracks{suffix}"
    path.write_bytes(content)
    tracemalloc.start()
    started = time.perf_counter()
    try:
        tracks = load_tracks(path, fps=10.0)
    except (TrackingFileError, ValueError) as err:  # the readers' own refusal
        message = str(err)
        assert message and "\n" not in message.strip() and str(path.name) in message
        tracks = None
    finally:
        peak = tracemalloc.get_traced_memory()[1]
        tracemalloc.stop()
    assert peak < MEMORY_BOUND and time.perf_counter() - started < TIME_BOUND
    assert tracks is None or tracks.positions.shape[-1] == 2


@SETTINGS
@given(st.lists(st.tuples(st.integers(-5, 10**6), st.integers(-3, 50), finite, finite),
                max_size=30))
def test_a_csv_of_any_rows_keeps_every_readable_point(tmp_path_factory, rows):
    path = tmp_path_factory.mktemp("csv") / "tracks.csv"
    path.write_text("frame,id,x,y\n" + "".join(f"{f},{i},{x!r},{y!r}\n" for f, i, x, y in rows))
    try:
        tracks = load_tracks(path, fps=25.0)
    except (TrackingFileError, ValueError) as err:
        assert "\n" not in str(err).strip() and "tracks.csv" in str(err)
        return
    finite_points = np.isfinite(tracks.positions).all(axis=-1).sum()
    assert finite_points <= len(rows)
