"""A non-editable install runs with no checkout: the project built as a wheel and installed
into a fresh venv, which sees the shared venv's dependencies but not the checkout, then the
demo and the sim node started from its ``bin/`` in a folder outside the checkout."""

from __future__ import annotations

import json
import shutil
import signal
import subprocess
import sys
import sysconfig
from dataclasses import dataclass
from importlib import metadata
from pathlib import Path

import pytest
from ros_helpers import REPO, DomainIds, Probe, ros_env
from rosgraph_msgs.msg import Clock

from jelly_msgs_py import qos, topics
from jelly_msgs_py.processes import stop_process

DOMAINS = DomainIds("test_installed_package")
STARTUP = 60.0  # [s] bound on a node start-up, its kernels compiled (2 shared cores)


@dataclass
class Installed:
    venv: Path
    site: Path  # the fresh venv's site-packages, where the wheel went
    run_dir: Path  # the working directory of every command here, outside the checkout
    numba_cache: Path

    def env(self, domain: int) -> dict[str, str]:
        env = ros_env(domain)
        env.pop("PYTHONPATH", None)  # a developer's PYTHONPATH would point at the checkout
        env["NUMBA_CACHE_DIR"] = str(self.numba_cache)  # shared by this module's commands
        return env

    def run(self, cmd: list[str], domain: int, timeout: float) -> subprocess.CompletedProcess:
        return subprocess.run(cmd, env=self.env(domain), cwd=self.run_dir, capture_output=True,
                              text=True, timeout=timeout, check=False)


def _build_wheel(dest: Path, work: Path) -> Path:
    """The wheel of a copy of the project's sources (setuptools writes build/ and egg-info
    next to the sources it builds: the checkout stays clean)."""
    source = work / "source"
    source.mkdir(parents=True)
    for name in ("pyproject.toml", "README.md"):
        shutil.copy(REPO / name, source / name)
    shutil.copytree(REPO / "src", source / "src",
                    ignore=shutil.ignore_patterns("__pycache__", "*.egg-info", "build"))
    cmd = [sys.executable, "-m", "pip", "wheel", "--no-deps", "-q", "-w", str(dest), "."]
    setuptools = tuple(int(p) for p in metadata.version("setuptools").split(".")[:2])
    if setuptools >= (70, 1):  # builds wheels itself (the test extra asks for one that does)
        cmd.insert(4, "--no-build-isolation")  # offline, with the venv's setuptools
    # else pip builds in its isolated environment, with setuptools from the index or its cache
    done = subprocess.run(cmd, cwd=source, capture_output=True, text=True, timeout=300,
                          check=False)
    assert done.returncode == 0, done.stdout + done.stderr
    (wheel,) = dest.glob("jelly_twin-*.whl")
    return wheel


@pytest.fixture(scope="module")
def installed(tmp_path_factory) -> Installed:
    root = tmp_path_factory.mktemp("installed")
    assert not root.resolve().is_relative_to(REPO.resolve())
    wheel = _build_wheel(root / "dist", root / "build")
    venv = root / "venv"
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(venv)], check=True,
                   timeout=60)
    python = venv / "bin" / "python"
    # The shared pip installs into the fresh venv; before the .pth below, so that it does not
    # see the checkout's editable install of the same version as already there.
    subprocess.run([sys.executable, "-m", "pip", "--python", str(python), "install", "-q",
                    "--no-deps", "--no-index", str(wheel)], check=True, timeout=120)
    purelib = "import sysconfig; print(sysconfig.get_path('purelib'))"
    site = Path(subprocess.run([str(python), "-c", purelib], check=True, capture_output=True,
                               text=True, timeout=60).stdout.strip())
    # Plain path lines: the shared venv's dependencies, without running the .pth files there,
    # so the editable finder that maps the packages to the checkout stays off.
    shared = dict.fromkeys(sysconfig.get_path(k) for k in ("purelib", "platlib"))
    (site / "shared_venv.pth").write_text("".join(f"{p}\n" for p in shared))
    run_dir = root / "run"
    run_dir.mkdir()
    installed = Installed(venv, site, run_dir, root / "numba")
    # The installed copy compiles its kernels once, here (one output interval, 50 steps),
    # rather than inside the bounds of the nodes below.
    done = installed.run([str(venv / "bin" / "jelly-sim"), "run", "--duration", "0.5", "--out",
                          "warm_up.nc", "--quiet"], DOMAINS.next(), 600)
    assert done.returncode == 0 and (run_dir / "warm_up.nc").is_file(), done.stderr
    return installed


def test_the_fresh_venv_imports_the_installed_copy_with_its_data(installed):
    code = ("import json, sys, jelly_sim_node, jelly_analysis_node, jelly_msgs_py\n"
            "from jelly_analysis_node import data\n"
            "print(json.dumps({'modules': [m.__file__ for m in (jelly_sim_node, "
            "jelly_analysis_node, jelly_msgs_py)], 'sample': str(data.TREX_DEMO), "
            "'calibration': str(data.TREX_DEMO_CALIBRATION), 'path': sys.path, "
            "'editable': [m for m in sys.modules if 'editable' in m]}))")
    done = installed.run([str(installed.venv / "bin" / "python"), "-c", code], DOMAINS.next(),
                         60)
    assert done.returncode == 0, done.stderr
    found = json.loads(done.stdout)
    for path in found["modules"]:
        assert Path(path).is_relative_to(installed.site), path
    sample, calibration = Path(found["sample"]), Path(found["calibration"])
    assert sample == installed.site / "jelly_analysis_node" / "data" / "trex_demo"
    assert len(list(sample.glob("*.npz"))) == 40 and (sample / "ATTRIBUTION.md").is_file()
    assert calibration == sample.parent / "calibration_trex_demo.yaml" and calibration.is_file()
    sources = (REPO / "src").resolve()  # the shared dependencies may sit in the checkout's .venv
    assert not [p for p in found["path"] if p and Path(p).resolve().is_relative_to(sources)]
    assert not found["editable"]  # the checkout's editable finder was not installed


def test_the_installed_twin_demo_runs_on_the_packaged_tracking_sample(installed):
    domain = DOMAINS.next()
    out = installed.run_dir / "demo"
    done = installed.run([str(installed.venv / "bin" / "jelly-twin-demo"), "--out", "demo",
                          "--duration", "6", "--horizon", "2", "--forecast-period", "3",
                          "--members", "1", "--uncalibrated-members", "1",
                          "--fit-period", "60", "--domain", str(domain)], domain, 300)
    logs = "".join(f"\n--- {p.name}\n{p.read_text(errors='replace')}"
                   for p in sorted((out / "logs").glob("*.log")))
    assert done.returncode == 0, done.stdout + done.stderr + logs
    assert "6.0 s of the tank twinned" in done.stdout
    assert "tank (TRex sunbleak, 3 m)" in done.stdout
    assert (out / "twin.png").stat().st_size > 10_000 and (out / "twin.rrd").stat().st_size > 0
    data = installed.site / "jelly_analysis_node" / "data"
    bridge = (out / "logs" / "bridge.log").read_text()
    assert f"trex {data / 'trex_swarm'}: " in bridge, bridge
    assert f"see {data / 'trex_swarm' / 'ATTRIBUTION.md'}" in done.stdout
    twin = installed.site / "jelly_sim_node" / "data" / "fit_trex_sunbleak.yaml"
    assert str(twin) in (out / "logs" / "forecast.log").read_text() + \
        (out / "logs" / "fit.log").read_text()


def test_the_installed_sim_node_publishes_and_stops_on_sigint(installed):
    domain = DOMAINS.next()
    log = installed.run_dir / "sim_node.log"
    with open(log, "w") as out:
        proc = subprocess.Popen([str(installed.venv / "bin" / "jelly-sim-node"), "--ros-args",
                                 "-p", "real_time_factor:=1.0"], env=installed.env(domain),
                                cwd=installed.run_dir, stdout=out, stderr=subprocess.STDOUT)
        try:
            with Probe(domain) as probe:
                clock = probe.collect(Clock, topics.CLOCK, qos.CLOCK_QOS)
                assert probe.spin_until(lambda: len(clock) >= 10, STARTUP), log.read_text()
            proc.send_signal(signal.SIGINT)
            assert proc.wait(15) == 0, log.read_text()
        finally:
            stop_process(proc)
