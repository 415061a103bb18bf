"""Wall-clock samples of a call, after one warm-up call (numba compiles or loads its cache)."""

from __future__ import annotations

import time

import numpy as np


def sample_seconds(fn, repeats: int) -> np.ndarray:
    """(repeats,) seconds of ``fn()``, after a first call that is not counted."""
    fn()
    samples = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        samples.append(time.perf_counter() - start)
    return np.array(samples)
