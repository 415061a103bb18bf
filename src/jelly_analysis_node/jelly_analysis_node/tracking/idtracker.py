"""idtracker.ai ``trajectories.npy``: a 0-d object array wrapping a dict with
``trajectories[frame, id, xy]``, ``frames_per_second``, ``body_length``, ``setup_points``, or
a plain (frames, ids, 2) array.

The pickle is read with a restricted unpickler that only builds numpy arrays, dicts, numbers
and strings, so a hostile file cannot run code. Ids are the 0-based columns (idtracker.ai's
GUI counts from 1).
"""

from __future__ import annotations

import math
import pickle
from pathlib import Path
from typing import Any

import numpy as np

from jelly_analysis_node.tracking.tracks import (
    DEFAULT_JUMP_FACTOR,
    QAReport,
    TrackingFileError,
    Tracks,
    _check_fps,
    _check_table,
    _finish_dense,
    _npy_header,
    _sanitize,
)

# Where idtracker.ai versions put the trajectories inside a session folder, preferred first.
IDTRACKER_FILES = ("trajectories/trajectories.npy", "trajectories.npy",
                   "trajectories/without_gaps.npy", "trajectories_wo_gaps.npy")

_SAFE_GLOBALS = {
    ("numpy", "ndarray"), ("numpy", "dtype"),
    ("numpy._core.multiarray", "_reconstruct"), ("numpy._core.multiarray", "scalar"),
    ("numpy._core.numeric", "_frombuffer"), ("_codecs", "encode"),
    ("collections", "OrderedDict"), ("builtins", "set"), ("builtins", "frozenset"),
    ("builtins", "complex"),
}


class _ForbiddenGlobal(pickle.UnpicklingError):
    pass


class _SafeUnpickler(pickle.Unpickler):
    """Builds only numpy arrays/scalars/dtypes and plain containers; anything else raises."""

    def find_class(self, module: str, name: str) -> Any:
        mod = module.replace("numpy.core", "numpy._core", 1) if module.startswith(
            "numpy.core") else module
        mod = {"__builtin__": "builtins", "copy_reg": "copyreg"}.get(mod, mod)
        if (mod, name) not in _SAFE_GLOBALS:
            raise _ForbiddenGlobal(f"global '{module}.{name}' is not allowed")
        return super().find_class(mod, name)


def _load_npy(path: Path) -> Any:
    try:
        with open(path, "rb") as fh:
            shape, dtype = _npy_header(fh)
            if not dtype.hasobject:
                claimed, held = math.prod(shape) * dtype.itemsize, path.stat().st_size - fh.tell()
                if claimed > held:
                    raise TrackingFileError(path, f"the header claims {claimed} bytes of data, "
                                            f"the file holds {held}: truncated or not a .npy")
                fh.seek(0)
                return np.load(fh, allow_pickle=False)
            obj = _SafeUnpickler(fh, encoding="latin1").load()
    except TrackingFileError:
        raise
    except FileNotFoundError:
        raise TrackingFileError(path, "no such file") from None
    except _ForbiddenGlobal as e:
        raise TrackingFileError(path, f"refusing to unpickle: {e} (only numpy arrays, dicts, "
                                "numbers and strings are loaded)") from None
    except (pickle.UnpicklingError, ValueError, OSError, EOFError, TypeError, AttributeError,
            IndexError, KeyError, MemoryError) as e:
        raise TrackingFileError(path, f"not a readable .npy file: {e}") from None
    if isinstance(obj, np.ndarray) and obj.dtype == object and obj.shape == ():
        obj = obj.item()
    return obj


def read_idtracker(path: Any, *, fps: float | None = None,
                   jump_factor: float = DEFAULT_JUMP_FACTOR,
                   jump_threshold: float | None = None) -> Tracks:
    """idtracker.ai trajectories .npy (dict or plain array) or the session folder holding
    it (see module doc)."""
    path = Path(path)
    if path.is_dir():
        for cand in IDTRACKER_FILES:
            if (path / cand).exists():
                path = path / cand
                break
    obj = _load_npy(path)
    meta: dict[str, Any] = {}
    file_fps = None
    if isinstance(obj, dict):
        if "trajectories" not in obj:
            raise TrackingFileError(path, f"dict has no 'trajectories' (keys: {sorted(obj)})",
                                    field="trajectories")
        traj = obj["trajectories"]
        if obj.get("frames_per_second") is not None:
            file_fps = _check_fps(obj["frames_per_second"], path)
        for k in ("body_length", "setup_points", "video_path", "version", "length_unit",
                  "width", "height"):
            if k in obj:
                meta[k] = obj[k]
    elif isinstance(obj, np.ndarray):
        traj = obj
    else:
        raise TrackingFileError(path, f"holds a {type(obj).__name__}, expected a dict with "
                                "'trajectories' or a (frames, ids, 2) array")
    traj = np.asarray(traj)
    if traj.ndim != 3 or traj.shape[2] != 2 or traj.dtype.kind not in "fiu":
        raise TrackingFileError(path, f"shape {traj.shape} dtype {traj.dtype}, expected a "
                                "numeric (frames, ids, 2) array", field="trajectories")
    _check_table(path, traj.shape[0], traj.shape[1])
    qa = QAReport(source=str(path), format="idtracker", rows=traj.shape[0] * traj.shape[1])
    pos = _sanitize(traj, qa)
    fps = _check_fps(fps, path) if fps is not None else file_fps
    if isinstance(obj, np.ndarray):
        qa.notes.append("plain array: no metadata (frame rate, body length)")
    return _finish_dense(path, "idtracker", pos, fps, "px", qa, meta, jump_factor,
                         jump_threshold)

