"""Twin runs: a config simulated in-process and recorded as a tracker would see it, a table
of positions at the recording's frame rate (`Tracks`, in tank metres), so that the fit
compares like with like and the collective inference's simulations need no files."""

from __future__ import annotations

import math

import numpy as np

from jelly_analysis_node.tracking.tracks import QAReport, Tracks
from jelly_sim_node.params import Config
from jelly_sim_node.physics import model
from jelly_sim_node.simulation import Simulation, TimeInterval


def frame_step(fps: float, largest: float = 0.01) -> float:
    """The largest simulator step of at most ``largest`` (the paper's 0.01 s) that divides
    the frame interval 1/fps, so that every frame falls on a step."""
    return 1.0 / fps / math.ceil(1.0 / fps / largest - 1e-9)


def simulate_tracks(cfg: Config, fps: float, duration: float, *, seed: int | None = None,
                    source: str = "twin run") -> Tracks:
    """``cfg`` run for ``duration`` s from its initial state, positions recorded every 1/fps
    (frame 0 at t = 0) as a `Tracks` table: one id per agent, in metres, no noise.

    ``cfg.run.dt`` must divide 1/fps (see `frame_step`); ValueError names both otherwise."""
    sim = Simulation(cfg, seed=seed)
    frames: list[np.ndarray] = []
    sim.add_callback(lambda s: frames.append(s.state[[model.X, model.Y]].T.copy()),
                     TimeInterval(1.0 / fps), name="record")
    sim.run_until(duration)
    positions = np.array(frames)
    index = np.arange(positions.shape[0])
    return Tracks(frames=index, time=index / fps, ids=np.arange(positions.shape[1]),
                  positions=positions, fps=float(fps), units="m", format="simulation",
                  source=source, qa=QAReport(source, "simulation"))
