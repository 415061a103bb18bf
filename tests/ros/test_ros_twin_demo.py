"""The launch-free twin demo end to end (short): six node processes on one localhost domain
twin the bundled TRex tank; a recording, a PNG and a summary with the forecast skill."""

from __future__ import annotations

import re
import subprocess
import sys

from ros_helpers import ros_env

from jelly_analysis_node.viz.rerun_log import read_recording


def test_the_twin_demo_twins_the_real_tank_and_scores_a_forecast(tmp_path, ros_domain,
                                                                repo_root):
    out = tmp_path / "demo"
    done = subprocess.run(
        [sys.executable, "-m", "jelly_sim_node.apps.twin_demo", "--out", str(out),
         "--duration", "12", "--horizon", "4", "--forecast-period", "5", "--members", "2",
         "--uncalibrated-members", "2", "--fit-period", "30", "--domain", str(ros_domain)],
        env=ros_env(ros_domain), cwd=repo_root, capture_output=True, text=True, timeout=240,
        check=False)
    assert done.returncode == 0, done.stdout + done.stderr
    text = done.stdout
    assert "12.0 s of the tank twinned" in text
    synced = re.search(r"from the observed frame stamped (\d+\.\d+) s: (\d+) agents", text)
    assert synced and float(synced.group(1)) < 1.5, text  # the frame at --sync-at 1 s
    assert 600 < int(synced.group(2)) < 1000, text  # the swarm seen then
    assert "twin (config/fit_trex_sunbleak.yaml)" in text and "tank (TRex sunbleak, 3 m)" in text
    assert "1 sync(s)" in text and "twin vs tank" in text
    scored = re.search(r"forecasts: (\d+) published \((\d+) valid before the recording "
                       r"ends\), (\d+) scored", text)
    assert scored and int(scored.group(3)) >= 1 and scored.group(2) == scored.group(3), text
    skill = re.search(r"skill against uncalibrated \(of the mean CRPS\): R (\S+),", text)
    assert skill and skill.group(1) != "nan", text
    assert (out / "twin.png").stat().st_size > 10_000
    rec = read_recording(out / "twin.rrd")
    missing = {"/tank/walls", "/tank/sim/agents", "/tank/observed/agents", "/metrics/R/sim",
               "/metrics/R/observed", "/metrics/R/forecast", "/skill/R_skill_uncalibrated",
               "/comparison/csd_distance"} - set(rec)
    assert not missing, f"{missing} not in the recording; the demo said:\n{text}"
    events = " ".join(str(c) for _, c in rec["/events"])
    assert "sync at" in events and "forecast scored" in events
