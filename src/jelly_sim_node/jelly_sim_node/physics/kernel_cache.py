"""Where numba caches this package's compiled kernels.

numba keys a cached function by its own file only, so after an edit of model.py a cached
``stepper.advance`` would go on running the old drift compiled into it. The kernels of this
package are therefore cached in one directory per hash of the sources of ``physics/`` (where
every kernel and all it calls live; of the rest of the package it imports only the config
classes, whose values reach the kernels as arguments) and numba's version: an edit there recompiles everything, an edit elsewhere (a node, a command) nothing. A locator of our own serves only this package's
files, so importing it changes nothing for other numba users in the process.
"""

from __future__ import annotations

import functools
import hashlib
import os
import shutil
import time
from pathlib import Path

import numba
from numba.core import caching

PACKAGE_DIR = Path(__file__).resolve().parents[1]
KERNEL_DIR = "physics"  # the sources the compiled kernels are made of
STALE_AFTER = 7 * 86400.0  # s: cache directories of other source versions unused this long go


def kernel_cache_dir(package_dir: Path | None = None) -> Path:
    """The cache directory of the sources in ``package_dir`` (this package's by default):
    under NUMBA_CACHE_DIR if set, else ~/.cache/jelly-twin/numba (XDG_CACHE_HOME honoured)."""
    digest = _own_digest() if package_dir is None else _sources_digest(Path(package_dir))
    return _cache_root() / f"jelly_sim_node-{digest}"


@functools.cache
def _own_digest() -> str:  # every kernel asks when it is decorated: the sources are read once
    return _sources_digest(PACKAGE_DIR)


def _sources_digest(package_dir: Path) -> str:
    digest = hashlib.sha256(numba.__version__.encode())
    for path in sorted((package_dir / KERNEL_DIR).rglob("*.py")):
        if "__pycache__" not in path.parts:
            digest.update(path.relative_to(package_dir).as_posix().encode() + b"\0"
                          + path.read_bytes())
    return digest.hexdigest()[:16]


def _cache_root() -> Path:
    root = os.environ.get("NUMBA_CACHE_DIR")
    if not root:
        home = os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache"
        root = Path(home) / "jelly-twin" / "numba"
    return Path(root)


class KernelCacheLocator(caching._SourceFileBackedLocatorMixin, caching._CacheLocator):
    """numba's cache locator for the kernels of this package (others are left to numba)."""

    def __init__(self, py_func, py_file):
        self._py_file = py_file
        self._lineno = py_func.__code__.co_firstlineno
        self._cache_path = str(kernel_cache_dir() / self.get_suitable_cache_subpath(py_file))

    def get_cache_path(self):
        return self._cache_path

    @classmethod
    def from_function(cls, py_func, py_file):
        if not Path(py_file).resolve().is_relative_to(PACKAGE_DIR):
            return None
        return super().from_function(py_func, py_file)


def install() -> None:
    """Put `KernelCacheLocator` first in numba's list; without it (another numba) the kernels
    cache where numba's default puts them."""
    impl = getattr(caching, "CacheImpl", None) or getattr(caching, "_CacheImpl", None)
    locators = getattr(impl, "_locator_classes", None)
    if locators is not None and KernelCacheLocator not in locators:
        locators.insert(0, KernelCacheLocator)


def remove_stale() -> None:
    """Mark this version's cache directory in use and remove those of other source versions
    unused for `STALE_AFTER` (called when a run starts; deleting them is always safe)."""
    path = kernel_cache_dir()
    try:
        path.mkdir(parents=True, exist_ok=True)
        os.utime(path)
    except OSError:
        return
    for other in path.parent.glob("jelly_sim_node-*"):
        try:
            if other != path and time.time() - other.stat().st_mtime > STALE_AFTER:
                shutil.rmtree(other, ignore_errors=True)
        except OSError:
            pass
