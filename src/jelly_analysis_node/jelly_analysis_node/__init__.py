"""jelly_analysis_node: swarm statistics, tracking-file readers, the paper's figures and the
rerun views (all ROS-free), and the analysis, bridge and dashboard nodes (``ros``).

The public API for scripts and notebooks::

    from jelly_analysis_node import SwarmStatistics, load_tracks
    tracks = load_tracks("data/trex_demo")

Importing the package loads nothing heavy: the names below are imported on first use.
"""

from __future__ import annotations

import importlib

_EXPORTS = {
    "SwarmStatistics": ("jelly_analysis_node.statistics", "SwarmStatistics"),
    "TankGeometry": ("jelly_analysis_node.statistics", "TankGeometry"),
    "load_tracks": ("jelly_analysis_node.tracking", "load_tracks"),
    "Tracks": ("jelly_analysis_node.tracking", "Tracks"),
    "Calibration": ("jelly_analysis_node.tracking", "Calibration"),
    "analyze_runs": ("jelly_analysis_node.analyze", "analyze_runs"),
}
__all__ = ["Calibration", "SwarmStatistics", "TankGeometry", "Tracks", "analyze_runs", "load_tracks"]


def __getattr__(name: str):
    if name not in _EXPORTS:
        raise AttributeError(f"module 'jelly_analysis_node' has no attribute {name!r}")
    module, attr = _EXPORTS[name]
    value = getattr(importlib.import_module(module), attr)
    globals()[name] = value
    return value
