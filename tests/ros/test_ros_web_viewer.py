"""The live dashboard in a real browser: `jelly-dashboard --serve-web` beside a running
simulation node, its rerun web viewer opened in headless Chromium (Debian's package, driven by
Playwright's Python client; no browser download), and a screenshot that shows the tank: the
tracer heat map in Viridis colours inside grey walls, and the agents on it.

The viewer runs on WebGL in SwiftShader (Chromium's software renderer): headless Chromium has
no GPU and the viewer's WebGPU path needs one. Its 49 MB of wasm take some seconds to load
("Starting viewer"), so the screenshot is taken again until the tank is drawn with the agents
on it, or the time is up.

``JELLY_WEB_SCREENSHOT=PATH`` keeps the last screenshot there (the README's figure,
docs/figures/dashboard_web.png, is one).
"""

from __future__ import annotations

import io
import os
import re
import socket
import subprocess
import sys
import time

import matplotlib
import numpy as np
import pytest
from PIL import Image
from playwright.sync_api import sync_playwright
from ros_helpers import REPO, NodeProcess, ros_env, wait_for
from scipy import ndimage

from jelly_analysis_node.viz.palette import CLUSTER_COLOURS, SOLITARY_GREY
from jelly_analysis_node.viz.rerun_log import WALL_COLOUR, read_recording

STARTUP = 40.0  # [s] nodes up, the viewer's URL logged
#: [s] from opening the page until the tank must be drawn: on a quiet machine the viewer
#: draws within about 30 s; a screenshot waits while its wasm loads, up to 30 s each when
#: both cores are busy
DRAWN = 150.0
VIEWPORT = {"width": 1600, "height": 1000}
#: A quarter of phi's range fills the colour map within the test's tens of seconds of sim time.
TRACER_SCALE = 0.25
CHROMIUM_FLAGS = ["--enable-unsafe-swiftshader", "--use-angle=swiftshader"]
VIRIDIS = np.rint(matplotlib.colormaps["viridis"](np.linspace(0.0, 1.0, 256))[:, :3] * 255)
AGENT_COLOURS = np.vstack([CLUSTER_COLOURS, [SOLITARY_GREY]]).astype(np.float64)
TOLERANCE = 14.0  # RGB distance of a drawn pixel from its colour (rounding, sRGB, shading)


def chromium() -> str:
    """Debian's chromium, installed with apt when it is missing (`.ci/install-chromium`, as
    `make test` does); the test skips only when there is none and none can be installed."""
    done = subprocess.run([str(REPO / ".ci" / "install-chromium")], capture_output=True,
                          text=True, timeout=900, check=False)
    if done.returncode != 0:
        pytest.skip(f"no Chromium for the browser test: {done.stderr.strip()}")
    return done.stdout.strip().splitlines()[-1]


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def nearest(pixels: np.ndarray, colours: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """For (N, 3) pixels: the index of the nearest of (K, 3) colours and its distance
    (computed once per distinct pixel colour: a screenshot has a few thousand)."""
    packed = pixels.astype(np.int64) @ np.array([1 << 16, 1 << 8, 1])
    distinct, back = np.unique(packed, return_inverse=True)
    rgb = np.column_stack([distinct >> 16, (distinct >> 8) & 255, distinct & 255])
    d = np.linalg.norm(rgb[:, None, :] - colours[None, :, :], axis=2)
    return d.argmin(axis=1)[back], d.min(axis=1)[back]


def tank_picture(png: bytes) -> dict:
    """What a screenshot shows of the simulated tank: the bounding box of the heat map (the
    biggest patch of Viridis pixels), how much of that box they fill, the spread of their
    colour-map positions, the share of wall grey in the band around the box and the number
    of agent-coloured pixels in it."""
    rgb = np.asarray(Image.open(io.BytesIO(png)).convert("RGB"))
    level, dist = (a.reshape(rgb.shape[:2]) for a in nearest(rgb.reshape(-1, 3), VIRIDIS))
    patches, n = ndimage.label(dist < TOLERANCE)
    if n == 0:
        return {"heat_map_pixels": 0}
    sizes = np.bincount(patches.ravel())[1:]
    heat_map = patches == 1 + int(sizes.argmax())
    rows, cols = ndimage.find_objects(heat_map.astype(np.int8))[0]
    box = heat_map[rows, cols]
    _, agent_dist = nearest(rgb[rows, cols].reshape(-1, 3), AGENT_COLOURS)
    pad = 2  # [px]: within the ring of wall cells around the heat map (~5 px wide here)
    band = np.zeros(rgb.shape[:2], bool)
    band[max(rows.start - pad, 0):rows.stop + pad, max(cols.start - pad, 0):cols.stop + pad] = True
    band[rows, cols] = False
    wall = np.linalg.norm(rgb[band].astype(float) - WALL_COLOUR[:3], axis=1) < TOLERANCE
    return {"heat_map_pixels": int(sizes.max()),
            "box": (rows.start, rows.stop, cols.start, cols.stop), "fill": float(box.mean()),
            "colour_spread": float(np.ptp(np.percentile(level[heat_map] / 255.0, [5, 95]))),
            "wall_fraction": float(wall.mean()),
            "agent_pixels": int((agent_dist < TOLERANCE).sum())}


def rows_of(recorded: dict, entity: str) -> list:
    return [t for t, _ in recorded.get(entity, []) if t is not None]


def drawn(picture: dict) -> bool:
    if "box" not in picture:
        return False
    r0, r1, c0, c1 = picture["box"]
    height, width = r1 - r0, c1 - c0
    return (height > 100 and 0.8 < width / height < 1.25  # a square tank, not a stray strip
            and picture["fill"] > 0.8 and picture["colour_spread"] > 0.1
            and picture["wall_fraction"] > 0.5 and picture["agent_pixels"] >= 30)


def test_the_web_viewer_draws_the_live_tank_in_chromium(ros_domain, tmp_path):
    browser_path = chromium()
    port = free_port()
    saved = tmp_path / "live.rrd"  # the file sink works beside the served relay
    url = None
    with NodeProcess("jelly_sim_node.ros.sim_node", ros_domain) as sim, \
            NodeProcess("jelly_analysis_node.ros.dashboard_node", ros_domain,
                        ["-p", f"tracer_scale:={TRACER_SCALE}"],
                        args=["--serve-web", "--port", str(port), "--save", str(saved)]) as dash, \
            sync_playwright() as pw:

        def logged_url() -> bool:
            nonlocal url
            found = re.search(r"web viewer: (\S+)", dash.output())
            url = found and found.group(1)
            return bool(url) or not dash.alive()

        # the browser starts while the nodes do
        browser = pw.chromium.launch(executable_path=browser_path, headless=True,
                                     args=CHROMIUM_FLAGS)
        try:
            page = browser.new_page(viewport=VIEWPORT)
            assert wait_for(logged_url, STARTUP) and url, dash.output()
            assert url.startswith(f"http://127.0.0.1:{port}/?url=rerun%2Bhttp%3A%2F%2F127.0.0.1%3A")
            page.goto(url + "&renderer=webgl", wait_until="commit")
            end = time.monotonic() + DRAWN
            picture: dict = {}
            while time.monotonic() < end and not drawn(picture):
                png = page.screenshot()
                picture = tank_picture(png)
        finally:
            browser.close()
        keep = os.environ.get("JELLY_WEB_SCREENSHOT")
        if keep:
            with open(keep, "wb") as f:
                f.write(png)
        assert sim.alive() and dash.alive(), dash.output()
        assert dash.stop() == 0, dash.output()
        log = dash.output()
    assert drawn(picture), (picture, log[-2000:])
    recorded = read_recording(saved)
    assert rows_of(recorded, "/tank/tracer") and rows_of(recorded, "/tank/sim/agents"), log


def test_the_web_options_are_in_the_help_and_bad_ports_are_one_line(ros_domain, capsys):
    from jelly_analysis_node.ros import dashboard_node

    with pytest.raises(SystemExit) as shown:
        dashboard_node.main(["jelly-dashboard", "--help"])
    out = capsys.readouterr().out
    assert shown.value.code == 0 and "--serve-web" in out and "--port" in out
    assert "127.0.0.1" in out and "9090" in out
    for args, culprit in ((["--serve-web", "--port", "http"], "'http'"),
                          (["--serve-web", "--port", "65536"], "'65536'"),
                          (["--save", "run.rrd", "--port", "9000"], "--port goes with"),
                          (["--serve", "--serve-web"], "not allowed with")):
        with pytest.raises(SystemExit) as refused:
            dashboard_node.main(["jelly-dashboard", *args])
        err = capsys.readouterr().err
        assert refused.value.code == 2 and culprit in err, (args, err)
        assert len(err.strip().splitlines()) == 1, (args, err)
    with socket.socket() as taken:  # a port in use: the node does not start
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        done = subprocess.run(
            [sys.executable, "-m", "jelly_analysis_node.ros.dashboard_node", "--serve-web",
             "--port", str(taken.getsockname()[1])], env=ros_env(ros_domain), cwd=REPO,
            capture_output=True, text=True, timeout=120, check=False)
    assert done.returncode == 2 and "pick a free --port" in done.stderr, done.stderr
    assert len(done.stderr.strip().splitlines()) == 1, done.stderr
