"""The data shipped inside the package, found through the installed package (not the checkout):
the TRex sunbleak demo subset (CC BY 4.0, see ``trex_demo/ATTRIBUTION.md``) and its
calibration to the 3 m tank; the whole swarm's first 50 s at 10 fps (``trex_swarm``, the
twin demo's tank; ``trex_swarm/ATTRIBUTION.md``) and its calibration to the coordinates of
its twin, ``config/fit_trex_sunbleak.yaml``. The checkout's ``data/trex_demo`` and
``config/calibration_trex_demo.yaml`` are symlinks to these files.

    from jelly_analysis_node.data import TREX_DEMO, TREX_DEMO_CALIBRATION
    tracks = load_tracks(TREX_DEMO, calibration=TREX_DEMO_CALIBRATION)
"""

from __future__ import annotations

import os
from importlib.resources import files
from pathlib import Path


def _installed_file(name: str) -> Path:
    # The nodes take these as path parameters, so they must be files on disk: os.fspath
    # raises for a package imported from a zip rather than handing out a path that is not.
    return Path(os.fspath(files(__name__) / name))


TREX_DEMO = _installed_file("trex_demo")  # directory of 40 TRex .npz files
TREX_DEMO_CALIBRATION = _installed_file("calibration_trex_demo.yaml")
TREX_SWARM = _installed_file("trex_swarm")  # directory of 1126 TRex .npz files, 10 fps
TREX_SWARM_TWIN_CALIBRATION = _installed_file("calibration_trex_swarm_twin.yaml")
