"""jelly_sim_node: the ABP-jellyfish model (ROS-free numerics) and the simulation node."""

import hashlib
import os
import shutil
import time
from pathlib import Path

import numba

__version__ = "0.1.0"

_STALE_AFTER = 7 * 86400.0  # s: cache directories of other source versions unused this long go


def kernel_cache_dir(package_dir: Path = Path(__file__).parent) -> Path:
    """Where numba caches this package's compiled kernels: one directory per hash of the
    package's sources and numba's version, under NUMBA_CACHE_DIR if set, else
    ~/.cache/jelly-twin/numba (XDG_CACHE_HOME honoured).

    numba keys a cached function by its own file only, so after an edit of model.py a cached
    ``stepper.advance`` would go on running the old drift compiled into it; with the hash in
    the path any edit recompiles everything."""
    digest = hashlib.sha256(numba.__version__.encode())
    for path in sorted(package_dir.glob("*.py")):
        digest.update(path.name.encode() + b"\0" + path.read_bytes())
    root = os.environ.get("NUMBA_CACHE_DIR")
    if not root:
        home = os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache"
        root = Path(home) / "jelly-twin" / "numba"
    return Path(root) / f"jelly_sim_node-{digest.hexdigest()[:16]}"


def _use_kernel_cache() -> None:
    path = kernel_cache_dir()
    try:
        path.mkdir(parents=True, exist_ok=True)
        os.utime(path)  # marks it in use for the clean-up below
    except OSError:  # not writable: numba's own default (next to the sources)
        return
    numba.config.CACHE_DIR = str(path)
    for other in path.parent.glob("jelly_sim_node-*"):
        if other != path and time.time() - other.stat().st_mtime > _STALE_AFTER:
            shutil.rmtree(other, ignore_errors=True)


_use_kernel_cache()
