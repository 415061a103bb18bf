"""SLEAP analysis HDF5 (``File > Export Analysis HDF5``): ``tracks[track, xy, node, frame]``.

``node="centroid"`` (default) is the mean of the nodes present in that frame (NaN only when
all are missing; it jitters by a fraction of a body length when extremities drop out);
``node="thorax"`` or an index takes one node. Frames with ``track_occupancy == 0`` are
missing. Needs h5py (the ``tracking`` extra), imported only when a SLEAP file is read.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from jelly_analysis_node.tracking.tracks import (
    _BYTES_PER_SLOT,
    DEFAULT_JUMP_FACTOR,
    QAReport,
    TrackingFileError,
    Tracks,
    _check_fps,
    _check_table,
    _finish_dense,
    _sanitize,
)


def _names(h: Any, key: str) -> list[str] | None:
    """The strings of dataset ``key`` (stored as bytes or str), None if absent."""
    if key not in h:
        return None
    return [n.decode() if isinstance(n, bytes) else str(n) for n in h[key][()]]


def read_sleap(path: Any, *, fps: float | None = None, node: str | int = "centroid",
               jump_factor: float = DEFAULT_JUMP_FACTOR,
               jump_threshold: float | None = None) -> Tracks:
    """SLEAP analysis HDF5 (see module doc for ``node``)."""
    try:
        import h5py
    except ImportError:  # pragma: no cover
        raise ImportError("reading SLEAP .h5 files needs h5py (pip install h5py)") from None
    path = Path(path)
    if not path.exists():
        raise TrackingFileError(path, "no such file")
    try:
        with h5py.File(path, "r") as h:
            if "tracks" not in h:
                raise TrackingFileError(path, f"no 'tracks' dataset (datasets: {list(h)}); not "
                                        "a SLEAP analysis file", field="tracks")
            ds = h["tracks"]
            if ds.ndim != 4 or ds.shape[1] != 2 or ds.dtype.kind not in "fiu":
                raise TrackingFileError(path, f"shape {ds.shape}, expected numeric (tracks, 2, "
                                        "nodes, frames)", field="tracks")
            n_t, _, n_n, n_f = ds.shape
            # judged from the claimed shape before reading: the stored copy, its float64
            # transpose and the node masks
            _check_table(path, n_f, n_t, _BYTES_PER_SLOT + n_n * (2 * ds.dtype.itemsize + 18),
                         what="the 'tracks' dataset claims ")
            tracks = np.asarray(ds[()])
            names = _names(h, "node_names")
            tnames = _names(h, "track_names")
            occ = None
            if "track_occupancy" in h:
                if h["track_occupancy"].shape != (n_f, n_t):
                    raise TrackingFileError(path, f"shape {h['track_occupancy'].shape}, "
                                            f"expected ({n_f}, {n_t})", field="track_occupancy")
                occ = np.asarray(h["track_occupancy"][()])
            attrs = dict(h.attrs)
    except TrackingFileError:
        raise
    except (OSError, KeyError, ValueError, TypeError) as e:
        raise TrackingFileError(path, f"not a readable HDF5 file: {e}") from None
    if names is not None and len(names) != n_n:
        raise TrackingFileError(path, f"{len(names)} node names for {n_n} nodes",
                                field="node_names")
    data = tracks.transpose(3, 0, 2, 1).astype(np.float64)  # (frame, track, node, xy)
    qa = QAReport(source=str(path), format="sleap", rows=n_f * n_t)
    if isinstance(node, str) and node == "centroid":
        ok = np.isfinite(data).all(axis=-1)  # (frame, track, node): node fully present
        cnt = ok.sum(axis=2)
        with np.errstate(invalid="ignore", divide="ignore"):
            pos = np.where(ok[..., None], data, 0.0).sum(axis=2) / cnt[..., None]
        none = cnt == 0
        pos[none] = np.nan
        with_inf = none & np.isinf(data).any(axis=(2, 3))
        qa.inf_to_nan += int(with_inf.sum())
        qa.nan_in_file += int((none & ~with_inf).sum())
        n_part = int((np.isfinite(data).any(axis=-1) & ~ok).sum())
        if n_part:
            qa.notes.append(f"{n_part} node points with one coordinate missing left out of "
                            "the centroid")
        used = "centroid of the nodes present"
    else:
        if isinstance(node, str):
            if names is None or node not in names:
                raise TrackingFileError(path, f"no node named {node!r} (nodes: {names})",
                                        field="node_names")
            j = names.index(node)
        else:
            j = int(node)
            if not 0 <= j < n_n:
                raise TrackingFileError(path, f"node index {j} out of range 0..{n_n - 1}")
        pos = _sanitize(data[:, :, j, :], qa)
        used = names[j] if names else f"node {j}"
    if occ is not None:
        unocc = (occ == 0) & np.isfinite(pos[..., 0])
        if unocc.any():
            qa.notes.append(f"{int(unocc.sum())} points in unoccupied track frames set to NaN")
            pos[unocc] = np.nan
    fps = _check_fps(fps, path)
    meta = {"node": used, "node_names": names, "track_names": tnames, "attrs": attrs}
    return _finish_dense(path, "sleap", pos, fps, "px", qa, meta, jump_factor, jump_threshold)
