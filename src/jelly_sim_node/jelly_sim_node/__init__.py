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

import lazy_loader

__version__ = "0.1.0"

__getattr__, __dir__, __all__ = lazy_loader.attach(__name__, submod_attrs={
    "params": ["Config", "ConfigError", "load_config"],
    "simulation": ["Simulation", "SimulationError", "TimeInterval", "IterationInterval"],
})
__all__ += ["__version__"]
