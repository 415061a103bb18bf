"""jelly_sim_node: the ABP-jellyfish model (ROS-free numerics), its simulation loop, run files,
the simulation node and the command-line tools.

The public API for scripts and notebooks::

    from jelly_sim_node import Simulation, load_config
    sim = Simulation(load_config("config/grid1_quiescent.yaml", {"agents.n": 64}))
    sim.run(duration=10.0)

Subpackages by layer (each imports only those before it): ``physics`` (compiled kernels),
``flow`` (the water), then ``params``/``simulation`` (the one loop), ``io`` (run files),
``ros`` (the node) and ``apps`` (the jelly-sim CLI, sweeps, the twin demo). Importing the
package loads nothing heavy: the names below are imported on first use.
"""

from __future__ import annotations

import importlib

__version__ = "0.1.0"

_EXPORTS = {
    "Simulation": ("jelly_sim_node.simulation", "Simulation"),
    "SimulationError": ("jelly_sim_node.simulation", "SimulationError"),
    "Config": ("jelly_sim_node.params", "Config"),
    "ConfigError": ("jelly_sim_node.params", "ConfigError"),
    "load_config": ("jelly_sim_node.params", "load"),
}
__all__ = ["Config", "ConfigError", "Simulation", "SimulationError", "__version__", "load_config"]


def __getattr__(name: str):
    if name not in _EXPORTS:
        raise AttributeError(f"module 'jelly_sim_node' has no attribute {name!r}")
    module, attr = _EXPORTS[name]
    value = getattr(importlib.import_module(module), attr)
    globals()[name] = value
    return value
