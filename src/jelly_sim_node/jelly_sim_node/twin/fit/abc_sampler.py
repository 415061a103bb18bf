"""A pyabc sampler on a dask client whose result does not depend on the cluster's timing.

pyabc's own ``DaskDistributedSampler`` reseeds every job from the operating system's entropy,
so no two fits agree. Here evaluation k of generation t draws its parameters and its
simulation seed from ``SeedSequence([seed, t + 1, k])`` (t = -1 is pyabc's calibration
sample), and a generation keeps the evaluations in index order up to the n-th accepted one,
as pyabc's sampler does: whichever worker finishes first, the same seed gives the same
populations, epsilons and posterior. ``nr_evaluations_`` counts the evaluations a generation
kept; ``submitted_`` every evaluation submitted so far, kept or not (those past the n-th
accepted one are cancelled, or dropped if finished: the cost of keeping every worker busy).

The generation's sampling function (pyabc's ``simulate_one``: draw parameters, simulate,
compare, accept) is pickled once per generation and sent to every worker, which unpickles it
once (:func:`evaluate`); each task then runs ``batch_size`` evaluations in that worker's
process, so no process starts and the compiled kernels stay loaded.
"""

from __future__ import annotations

import math
import random

import cloudpickle
import numpy as np
from pyabc.sampler import Sampler

#: The sampling function a worker last unpickled: (token, function).
_unpickled: tuple[str, object] = ("", None)


def evaluate(token: str, pickled: bytes, seed: int, generation: int, first: int,
             count: int) -> list[tuple[int, object]]:
    """Evaluations ``first .. first + count - 1`` of ``generation`` on this worker:
    ``[(index, particle), ...]``, each from its own seeded random state (pyabc draws from
    numpy's global generator)."""
    global _unpickled
    if _unpickled[0] != token:
        _unpickled = (token, cloudpickle.loads(pickled))
    simulate_one = _unpickled[1]
    out = []
    for index in range(first, first + count):
        state = np.random.SeedSequence([seed, generation + 1, index]).generate_state(4)
        np.random.seed(state)
        random.seed(int(state[0]))
        out.append((index, simulate_one()))
    return out


class SeededDaskSampler(Sampler):
    """Reproducible ABC-SMC sampling on a dask ``client`` (see the module doc).

    Args:
        client: a ``distributed.Client``; its workers' threads set how many tasks run at once.
        seed: the fit's seed (>= 0).
        batch_size: evaluations per task (more hides the scheduler's per-task cost for fast
            models, but wastes up to a batch per task at the end of a generation).
        tasks_per_thread: tasks kept queued per worker thread, so that a worker never waits
            for the next task while this process handles a result.
    """

    def __init__(self, client, seed: int, *, batch_size: int = 1, tasks_per_thread: int = 2):
        super().__init__()
        if seed < 0 or batch_size < 1 or tasks_per_thread < 1:
            raise ValueError(f"seed must be >= 0, batch_size and tasks_per_thread >= 1; got "
                             f"{seed}, {batch_size}, {tasks_per_thread}")
        self.client = client
        self.seed = int(seed)
        self.batch_size = int(batch_size)
        self.tasks_per_thread = int(tasks_per_thread)
        self.submitted_ = 0

    def __getstate__(self):  # pyabc pickles its components; a client does not travel
        state = dict(self.__dict__)
        state.pop("client", None)
        return state

    def sample_until_n_accepted(self, n, simulate_one, t, *, max_eval=np.inf,
                                all_accepted=False, ana_vars=None):
        from distributed import wait

        token = f"{self.analysis_id}-{t}"
        pickled = self.client.scatter(cloudpickle.dumps(simulate_one), broadcast=True,
                                      hash=False)
        slots = self.tasks_per_thread * max(1, sum(self.client.nthreads().values()))
        finished: dict[int, object] = {}  # index -> particle
        running: dict[object, int] = {}  # future -> its first index
        submitted = 0
        try:
            while True:
                # the n-th accepted among the finished: the sample ends there or earlier
                bound = self._nth_accepted(finished, n, contiguous=False)
                while bound is None and len(running) < slots and submitted < max_eval:
                    room = max_eval - submitted  # > 0, maybe inf or fractional
                    count = self.batch_size if room >= self.batch_size else math.ceil(room)
                    future = self.client.submit(evaluate, token, pickled, self.seed, t,
                                                submitted, count, pure=False)
                    running[future] = submitted
                    submitted += count
                if bound is not None:
                    for future in [f for f, first in running.items() if first > bound]:
                        future.cancel()
                        del running[future]
                if not running:
                    break
                done, _ = wait(list(running), return_when="FIRST_COMPLETED")
                for future in done:
                    del running[future]
                    finished.update(future.result())
        finally:
            for future in running:
                future.cancel()
        cutoff = self._nth_accepted(finished, n, contiguous=True)
        kept = range(cutoff + 1 if cutoff is not None else submitted)
        self.submitted_ += submitted
        sample = self._create_empty_sample()
        for index in kept:
            sample.append(finished[index])
        self.nr_evaluations_ = len(kept)
        if cutoff is None:
            sample.ok = False  # max_eval reached before n acceptances
        return sample

    @staticmethod
    def _nth_accepted(finished: dict[int, object], n: int, *, contiguous: bool) -> int | None:
        """The index of the n-th accepted evaluation in index order, or None if fewer are
        accepted; ``contiguous``: counting from 0 and stopping at the first unfinished one."""
        accepted = 0
        for index in (range(len(finished)) if contiguous else sorted(finished)):
            if index not in finished:
                return None
            accepted += bool(finished[index].accepted)
            if accepted == n:
                return index
        return None
