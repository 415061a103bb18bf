"""The configs shipped inside the package, found through the installed package (not the
checkout): ``TREX_SWARM_TWIN``, the twin of the tank of the TRex whole-swarm window
(``jelly_analysis_node.data.TREX_SWARM``), as ``jelly-sim fit`` made it; the checkout's
``config/fit_trex_sunbleak.yaml`` is a symlink to it."""

from __future__ import annotations

import os
from importlib.resources import files
from pathlib import Path

# A path parameter of the nodes: a file on disk (os.fspath raises for a zipped package).
TREX_SWARM_TWIN = Path(os.fspath(files(__name__) / "fit_trex_sunbleak.yaml"))
