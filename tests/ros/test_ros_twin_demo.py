"""The launch-free twin demo end to end (short): four node processes on one localhost domain,
a recording, a PNG and a summary."""

from __future__ import annotations

import subprocess
import sys

from ros_helpers import ros_env

from jelly_analysis_node.viz.rerun_log import read_recording


def test_the_twin_demo_runs_and_writes_recording_snapshot_and_summary(tmp_path, ros_domain,
                                                                     repo_root):
    out = tmp_path / "demo"
    done = subprocess.run(
        [sys.executable, "-m", "jelly_sim_node.apps.twin_demo", "--out", str(out), "--duration", "6",
         "--real-time-factor", "3", "--domain", str(ros_domain)],
        env=ros_env(ros_domain), cwd=repo_root, capture_output=True, text=True, timeout=150,
        check=False)
    assert done.returncode == 0, done.stdout + done.stderr
    text = done.stdout
    assert "6.0 s simulated" in text and "simulation (grid 1, quiescent)" in text
    assert "observed (TRex sunbleak demo" in text and "sim vs observed" in text
    assert "bridge QA [WARN]" in text and "inf_to_nan 17926" in text
    assert (out / "twin.png").stat().st_size > 10_000
    rec = read_recording(out / "twin.rrd")
    missing = {"/tank/walls", "/tank/tracer", "/tank/sim/agents", "/tank/observed/agents",
               "/metrics/R/sim", "/metrics/R/observed", "/comparison/csd_distance"} - set(rec)
    # The summary (comparisons, their last values) tells why a series is missing: the
    # recording keeps finite values only.
    assert not missing, f"{missing} not in the recording; the demo said:\n{text}"
