"""Cost of the per-frame swarm statistics: milliseconds per frame, per measure and in all.

Targets (issue "Swarm statistics"): one frame of N = 1024 agents, all measures, under 5 ms;
N = 100000 under 1 s. NUMBA_NUM_THREADS=1 and no query workers; "all measures" overlaps the
Delaunay triangulation with the nearest-neighbour query on a second thread (the default of
`SwarmStatistics`), and is also timed with everything on one thread.

Frames: N = 1024 uniform in the 72 m start box of the paper's grid 2 (90 m tank, 41 cells,
R_c = 1 m); N = 100000 at the same agent density (a 711 m box in an 800 m tank) and, as the
worst case for the clusters, packed into the 90 m tank (12 agents/m^2, one percolating cluster).

    .venv/bin/python benchmarks/bench_statistics.py   # prints, writes benchmarks/statistics.json
"""

from __future__ import annotations

import json
import os
import platform
from pathlib import Path

os.environ.setdefault("NUMBA_NUM_THREADS", "1")

import numpy as np
from timing import sample_seconds

from jelly_analysis_node.statistics import (
    SwarmStatistics,
    TankGeometry,
    density_map,
    find_clusters,
    hexatic_order,
    mean_square_distance,
    tracer_ratio,
)

CELLS = 41
CLUSTER_RADIUS = 1.0  # grid 2


def _frames() -> dict[str, tuple[np.ndarray, TankGeometry]]:
    rng = np.random.default_rng(0)
    cases = {}
    for label, n, box, tank in (("N=1024", 1024, 72.0, 90.0),
                                ("N=100000", 100_000, 72.0 * np.sqrt(100_000 / 1024), 800.0),
                                ("N=100000 dense", 100_000, 88.0, 90.0)):
        low = (tank - box) / 2
        cases[label] = (rng.uniform(low, low + box, (n, 2)), TankGeometry.walled(tank, CELLS))
    return cases


def _time_ms(fn, repeats: int) -> dict[str, float]:
    samples = sample_seconds(fn, repeats) * 1e3
    return {"median_ms": round(float(np.median(samples)), 4),
            "min_ms": round(float(samples.min()), 4)}


def _case(positions: np.ndarray, tank: TankGeometry, tracer: np.ndarray,
          repeats: int) -> dict:
    stats = SwarmStatistics(tank, cluster_radius=CLUSTER_RADIUS)
    one_thread = SwarmStatistics(tank, cluster_radius=CLUSTER_RADIUS, overlap=False)
    no_voronoi = SwarmStatistics(tank, cluster_radius=CLUSTER_RADIUS, voronoi=False)
    nb = one_thread.neighbours(positions)
    nb.delaunay_edges()

    def delaunay_fresh():
        nb._triangulation = None
        return nb.delaunay_edges()

    def voronoi_bonds():
        nb._cache.pop("voronoi", None)
        mean_square_distance(nb, "voronoi")
        hexatic_order(nb, "voronoi")

    case = {
        "neighbours (tree + 24-nearest query)": _time_ms(
            lambda: one_thread.neighbours(positions), repeats),
        "R (6 nearest)": _time_ms(lambda: mean_square_distance(nb, 6), repeats),
        "hex (24 nearest)": _time_ms(lambda: hexatic_order(nb, 24), repeats),
        "delaunay triangulation": _time_ms(delaunay_fresh, repeats),
        "R_voronoi + hex_voronoi (bonds)": _time_ms(voronoi_bonds, repeats),
        "clusters on the Delaunay edges": _time_ms(
            lambda: find_clusters(nb, CLUSTER_RADIUS, "delaunay"), repeats),
        "clusters from the nearest lists": _time_ms(
            lambda: find_clusters(nb, CLUSTER_RADIUS, "nearest"), max(1, repeats // 2)),
        "tracer ratio": _time_ms(lambda: tracer_ratio(nb.points, tracer, tank), repeats),
        "density map": _time_ms(lambda: density_map(nb.points, tank), repeats),
        "all measures (SwarmStatistics.compute)": _time_ms(
            lambda: stats.compute(positions, tracer), repeats),
        "all measures on one thread (overlap=False)": _time_ms(
            lambda: one_thread.compute(positions, tracer), repeats),
        "all but the Voronoi variants": _time_ms(
            lambda: no_voronoi.compute(positions, tracer), repeats),
    }
    case["largest cluster"] = int(find_clusters(nb, CLUSTER_RADIUS).sizes[0])
    return case


def run(repeats_small: int = 200, repeats_large: int = 5) -> dict:
    """Milliseconds per frame: ``{case: {measure: {median_ms, min_ms}}}`` plus the machine."""
    tracer = np.random.default_rng(1).uniform(0.0, 1.0, (CELLS, CELLS))
    results: dict = {"machine": {"python": platform.python_version(),
                                 "processor": platform.processor() or platform.machine(),
                                 "cpus": os.cpu_count(), "threads": "1 (+1 for the overlap)",
                                 "load_average": os.getloadavg()[0]}}
    for label, (positions, tank) in _frames().items():
        repeats = repeats_small if positions.shape[0] < 10_000 else repeats_large
        results[label] = _case(positions, tank, tracer, repeats)
    return results


if __name__ == "__main__":
    figures = run()
    for case, measures in figures.items():
        if case == "machine":
            continue
        print(case)
        for name, value in measures.items():
            if isinstance(value, dict):
                print(f"  {name:42s} {value['median_ms']:10.3f} ms (min {value['min_ms']:.3f})")
            else:
                print(f"  {name:42s} {value}")
    out = Path(__file__).with_name("statistics.json")
    out.write_text(json.dumps(figures, indent=2) + "\n")
    print(f"wrote {out}")
