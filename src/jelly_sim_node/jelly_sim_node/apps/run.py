"""One simulation run to a run file: the NetCDF file, and on request a picture of the final
swarm and a rerun recording; what `jelly-sim run`, `jelly-sim demo` and every sweep task do."""

from __future__ import annotations

from contextlib import ExitStack
from pathlib import Path

from jelly_sim_node import params
from jelly_sim_node.io.run_file import NetCDFWriter
from jelly_sim_node.simulation import Simulation


def _progress(total: float, desc: str, enabled: bool):
    """A tqdm bar over simulated seconds and the callback that moves it."""
    from tqdm import tqdm

    bar = tqdm(total=round(total, 3), unit="s sim", desc=desc, disable=not enabled,
               bar_format="{l_bar}{bar}| {n:.1f}/{total:.1f} s [{elapsed}<{remaining}]")

    def update(sim):
        bar.update(round(sim.time - bar.n, 3))  # update() honours mininterval, refresh() not

    return bar, update


def run_to_file(cfg: params.Config, out: Path, png: Path | None = None, progress: bool = True,
                command: str = "", rrd: Path | None = None) -> Path:
    """Run ``cfg`` for ``run.duration`` writing NetCDF to ``out`` (and a final PNG, and a
    rerun recording ``rrd`` in the dashboard's layout). ``command`` is kept in the file's
    ``history``. Returns ``out``."""
    sim = Simulation(cfg).compile()  # before the files open: a Ctrl-C there leaves none
    bar, update = _progress(cfg.run.duration, out.name, progress)
    try:
        with ExitStack() as stack:
            writers = [stack.enter_context(NetCDFWriter(out, sim, command=command))]
            if rrd is not None:  # rerun-sdk is optional (the viz extra)
                from jelly_analysis_node.viz.rerun_log import RrdWriter

                writers.append(stack.enter_context(RrdWriter(rrd, sim)))
            sim.run(writers=writers, callbacks=[update])
    finally:
        bar.close()
    if png is not None:  # matplotlib only when a picture is asked for
        from jelly_analysis_node.figures.snapshot import swarm_snapshot

        swarm_snapshot(png, sim.grid, sim.frame())
    return out
