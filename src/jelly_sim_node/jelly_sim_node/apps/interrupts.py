"""Ctrl-C while numba compiles a kernel.

numba runs parts of its compiler as ctypes callbacks, and an exception raised inside one is
printed and dropped ("Exception ignored on calling ctypes callback"): a KeyboardInterrupt
landing there leaves the compiler half done, which surfaces as an unrelated RuntimeError with
a traceback, or as a hang. The first run of a fresh install compiles its kernels lazily, inside
the simulation loop, with its output files already open. So a command holds a Ctrl-C that
arrives while the main thread holds numba's compiler lock and raises it once the lock is
released, where the command's own handling (partial files kept, one line) takes over.
"""

from __future__ import annotations

import signal
import threading
from collections.abc import Iterator
from contextlib import contextmanager

from numba.core import event


class _CompilerLockDepth(event.Listener):
    """How deep the main thread is in numba's (re-entrant) compiler lock, and whether a
    Ctrl-C waits for it to be released."""

    def __init__(self):
        self.depth = 0
        self.interrupt_waiting = False

    def on_start(self, _event) -> None:
        if threading.current_thread() is threading.main_thread():
            self.depth += 1

    def on_end(self, _event) -> None:
        if threading.current_thread() is not threading.main_thread():
            return
        self.depth -= 1
        if self.depth == 0 and self.interrupt_waiting:
            self.interrupt_waiting = False
            raise KeyboardInterrupt


@contextmanager
def interrupts_held_while_compiling() -> Iterator[None]:
    """Within the block, a SIGINT raises KeyboardInterrupt as usual, except while numba
    compiles in the main thread: then it is raised when the compilation ends."""
    lock_depth = _CompilerLockDepth()

    def on_sigint(_signum, _frame):
        if lock_depth.depth:
            lock_depth.interrupt_waiting = True
        else:
            raise KeyboardInterrupt

    previous = signal.signal(signal.SIGINT, on_sigint)
    event.register("numba:compiler_lock", lock_depth)
    try:
        yield
    finally:
        event.unregister("numba:compiler_lock", lock_depth)
        signal.signal(signal.SIGINT, previous)
