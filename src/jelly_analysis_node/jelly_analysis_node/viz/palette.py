"""The one palette of the twin's pictures: cluster colours, the colours of the simulated and
observed streams, and the grey of solitary agents. The rerun dashboard, the figure panels and
the twin demo's snapshot all colour from here.

Colours are RGB in 0-255 (``uint8``, as rerun takes them); :func:`as_floats` gives the 0-1
floats matplotlib takes.
"""

from __future__ import annotations

import numpy as np

#: Cluster colours by label (cluster 0 the largest; labels cycle through them): tab10 without
#: its grey and the two stream colours, then light tab20 variants.
CLUSTER_COLOURS = np.array([(214, 39, 40), (44, 160, 44), (148, 103, 189), (140, 86, 75),
                            (227, 119, 194), (188, 189, 34), (23, 190, 207), (255, 187, 120),
                            (152, 223, 138), (197, 176, 213)], dtype=np.uint8)
#: Agents alone (K = 1) and lost tracks.
SOLITARY_GREY = (170, 170, 170)
#: The twin's two streams: the simulation and the observed (tracked) swarm.
STREAM_COLOURS = {"sim": (31, 119, 180), "observed": (255, 127, 14), "forecast": (0, 140, 130)}
#: The fit report's data sets: the observed tracks, twin runs of the fitted config (the
#: simulation's colour) and of the config the fit started from.
FIT_COLOURS = {"observed": STREAM_COLOURS["observed"], "fitted": STREAM_COLOURS["sim"],
               "simulation": STREAM_COLOURS["sim"],
               "base": (90, 90, 90)}


def in_clusters(labels: np.ndarray) -> np.ndarray:
    """(N,) bool: the agent belongs to a cluster of two or more (label -1, a lost track,
    belongs to none)."""
    labels = np.asarray(labels, dtype=np.int64)
    valid = labels >= 0
    if not valid.any():
        return valid
    sizes = np.bincount(labels[valid])
    return valid & (sizes[np.where(valid, labels, 0)] >= 2)


def cluster_colours(labels: np.ndarray) -> np.ndarray:
    """(N, 3) uint8 colour per agent from its cluster label (as
    :func:`jelly_analysis_node.statistics.cluster_labels` gives them): the cluster's colour
    for clusters of two or more, grey for solitary agents and lost tracks."""
    labels = np.asarray(labels, dtype=np.int64)
    colours = np.tile(np.array(SOLITARY_GREY, dtype=np.uint8), (labels.size, 1))
    member = in_clusters(labels)
    colours[member] = CLUSTER_COLOURS[labels[member] % len(CLUSTER_COLOURS)]
    return colours


def as_floats(rgb) -> np.ndarray:
    """RGB 0-255 (one colour or (N, 3)) as matplotlib's 0-1 floats."""
    return np.asarray(rgb, dtype=np.float64) / 255.0
