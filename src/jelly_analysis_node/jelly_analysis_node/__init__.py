"""jelly_analysis_node: swarm statistics, tracking-file readers, the paper's figures and the
rerun views (all ROS-free), and the analysis, bridge and dashboard nodes (``ros``).

The public API for scripts and notebooks::

    from jelly_analysis_node import SwarmStatistics, load_tracks
    tracks = load_tracks("data/trex_demo")

Importing the package loads nothing heavy: the names below are imported on first use.
"""

import lazy_loader

__getattr__, __dir__, __all__ = lazy_loader.attach(__name__, submod_attrs={
    "statistics": ["SwarmStatistics", "TankGeometry"],
    "tracking": ["Calibration", "Tracks", "load_tracks"],
    "analyze": ["analyze_runs"],
})
