"""Synthetic recordings with known parameters, the ground truth of the fit's tests and
benchmarks: a twin run (`twin_runs.simulate_tracks`) as a tracker delivers it (position
noise, missing frames, identities swapped); `kinematics_fit.free_swimming` cuts the frames
near walls and other animals for an estimator whose model leaves them out."""

from __future__ import annotations

import dataclasses

import numpy as np

from jelly_analysis_node.tracking.tracks import Tracks


def tracked(tracks: Tracks, *, noise: float, missing: float, swaps: int,
            seed: int) -> Tracks:
    """What a tracker would deliver from ``tracks``: Gaussian position noise (``noise`` per
    axis, the tracks' units), a fraction ``missing`` of the (frame, id) points dropped at
    random, and ``swaps`` identity swaps, each of two ids seen at a frame between a quarter
    and three quarters of the recording and at the frame before, which exchange their
    tracks from there on."""
    rng = np.random.default_rng(seed)
    pos = np.array(tracks.positions, dtype=np.float64)
    pos += rng.normal(0.0, noise, pos.shape)
    pos[rng.random(pos.shape[:2]) < missing] = np.nan
    n_frames = pos.shape[0]
    for _ in range(swaps):
        frame = int(rng.integers(max(1, n_frames // 4), max(2, 3 * n_frames // 4)))
        seen = np.nonzero(np.isfinite(pos[frame - 1:frame + 1, :, 0]).all(axis=0))[0]
        if seen.size < 2:
            continue
        a, b = rng.choice(seen, 2, replace=False)
        pos[frame:, [a, b]] = pos[frame:, [b, a]]
    return dataclasses.replace(tracks, positions=pos, source=f"{tracks.source} (tracked)")
