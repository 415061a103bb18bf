"""The calibration from tracker coordinates (px, TRex units, ...) to tank metres: a scale and
offset with optional y flip, or a plane-to-plane homography; read from and written to YAML.
Knows nothing of the readers: ``Tracks.calibrated`` applies it to a table."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import yaml


class CalibrationError(ValueError):
    """An invalid calibration; names the file (if any) and the key."""


_CAL_KEYS = {"type", "scale", "offset", "flip_y", "homography", "tank_size", "units_in",
             "description"}


@dataclass(frozen=True, eq=False)
class Calibration:
    """Map from tracker coordinates (px, TRex units, ...) to tank metres.

    ``matrix`` is the 3x3 homogeneous map: (x_m, y_m, w) = matrix @ (u, v, 1), divided by w.
    ``kind`` is "scale_offset" (x_m = sx u + ox, y_m = +-sy v + oy, the sign negative with
    ``flip_y`` because image y points down) or "homography" (any plane-to-plane projection,
    e.g. fitted to four marked tank corners with ``from_correspondences``).

    YAML (``from_yaml``; unknown keys are errors)::

        type: scale_offset      # or: homography
        scale: 0.024            # m per input unit: a number or [sx, sy]
        offset: [0.0, 3.0]      # m, added after scaling (and flipping)
        flip_y: true            # y_tank = offset_y - sy * y
        # homography: [[h11, h12, h13], [h21, h22, h23], [h31, h32, h33]]
        tank_size: 3.0          # optional: tank edge [m] (or [sx, sy]) for the outside count
        units_in: px            # optional, informative
        description: ...        # optional
    """

    matrix: np.ndarray
    kind: str = "scale_offset"
    tank_size: float | tuple[float, float] | None = None
    units_in: str = ""
    description: str = ""

    def __post_init__(self) -> None:
        m = np.array(self.matrix, dtype=np.float64)
        if m.shape != (3, 3) or not np.isfinite(m).all():
            raise CalibrationError(f"calibration matrix must be a finite 3x3, got {m.shape}")
        if _singular(m):
            raise CalibrationError("calibration matrix is singular")
        m.setflags(write=False)
        object.__setattr__(self, "matrix", m)

    # -- constructors
    @classmethod
    def identity(cls) -> Calibration:
        return cls(np.eye(3))

    @classmethod
    def scale_offset(cls, scale: float | Sequence[float], offset: Sequence[float] = (0.0, 0.0),
                     flip_y: bool = False, **kw: Any) -> Calibration:
        sx, sy = _pair(scale, "scale", positive=True)
        ox, oy = _pair(offset, "offset")
        return cls(np.array([[sx, 0.0, ox], [0.0, -sy if flip_y else sy, oy], [0, 0, 1.0]]),
                   "scale_offset", **kw)

    @classmethod
    def homography(cls, matrix: Any, **kw: Any) -> Calibration:
        m = _matrix(matrix)
        return cls(m / m[2, 2] if m[2, 2] != 0 else m, "homography", **kw)

    @classmethod
    def from_correspondences(cls, image_points: Any, tank_points: Any, **kw: Any) -> Calibration:
        """Least-squares homography (normalised DLT) from >= 4 point pairs."""
        src = np.asarray(image_points, dtype=np.float64)
        dst = np.asarray(tank_points, dtype=np.float64)
        if src.shape != dst.shape or src.ndim != 2 or src.shape[1] != 2 or src.shape[0] < 4:
            raise CalibrationError(f"need >= 4 matching (x, y) pairs, got {src.shape} and "
                                   f"{dst.shape}")

        def norm(p: np.ndarray) -> np.ndarray:
            c = p.mean(axis=0)
            s = math.sqrt(2) / max(np.sqrt(((p - c) ** 2).sum(axis=1)).mean(), 1e-300)
            return np.array([[s, 0, -s * c[0]], [0, s, -s * c[1]], [0, 0, 1]])

        ts, td = norm(src), norm(dst)
        hs = (ts @ np.c_[src, np.ones(len(src))].T).T
        hd = (td @ np.c_[dst, np.ones(len(dst))].T).T
        rows = []
        for (x, y, _), (u, v, _) in zip(hs, hd):
            rows.append([-x, -y, -1, 0, 0, 0, u * x, u * y, u])
            rows.append([0, 0, 0, -x, -y, -1, v * x, v * y, v])
        _, sv, vt = np.linalg.svd(np.array(rows))
        if sv[-2] < 1e-12 * sv[0]:
            raise CalibrationError("degenerate point pairs (collinear?)")
        h = np.linalg.inv(td) @ vt[-1].reshape(3, 3) @ ts
        return cls.homography(h, **kw)

    @classmethod
    def fit_extent(cls, tracks: Any, tank_size: float | Sequence[float],
                   margin: float = 0.0, flip_y: bool = True, **kw: Any) -> Calibration:
        """Uniform scale + offset that centres the finite positions' bounding box in the tank
        and fits it inside with ``margin`` metres to spare on every side. ``tracks`` is a
        ``Tracks`` (anything with ``extent()``) or a (..., 2) array of positions. ``flip_y``
        (default, image coordinates) turns image-down into tank-north."""
        if callable(getattr(tracks, "extent", None)):
            x0, x1, y0, y1 = tracks.extent()
        else:
            p = np.asarray(tracks, dtype=np.float64).reshape(-1, 2)
            p = p[np.isfinite(p).all(axis=1)]
            if p.size == 0:
                raise CalibrationError("no finite positions to fit")
            x0, x1, y0, y1 = p[:, 0].min(), p[:, 0].max(), p[:, 1].min(), p[:, 1].max()
        lx, ly = _pair(tank_size, "tank_size", positive=True)
        if not (0 <= margin and 2 * margin < min(lx, ly)):
            raise CalibrationError(f"margin {margin} must be >= 0 and < half the tank")
        wx, wy = x1 - x0, y1 - y0
        if max(wx, wy) <= 0:
            raise CalibrationError("the positions have zero extent")
        s = min((lx - 2 * margin) / wx if wx > 0 else math.inf,
                (ly - 2 * margin) / wy if wy > 0 else math.inf)
        cx, cy = 0.5 * (x0 + x1), 0.5 * (y0 + y1)
        sy = -s if flip_y else s
        kw.setdefault("tank_size", float(lx) if lx == ly else (float(lx), float(ly)))
        return cls(np.array([[s, 0, 0.5 * lx - s * cx], [0, sy, 0.5 * ly - sy * cy], [0, 0, 1]]),
                   "scale_offset", **kw)

    @classmethod
    def from_dict(cls, d: Any, source: str = "calibration") -> Calibration:
        if isinstance(d, dict) and set(d) == {"calibration"}:
            d = d["calibration"]
        if not isinstance(d, dict):
            raise CalibrationError(f"{source}: expected a mapping, got {type(d).__name__}")
        unknown = set(d) - _CAL_KEYS
        if unknown:
            raise CalibrationError(f"{source}: unknown key(s) {sorted(unknown)}; allowed: "
                                   f"{sorted(_CAL_KEYS)}")
        kind = d.get("type", "homography" if "homography" in d else "scale_offset")
        extra: dict[str, Any] = {}
        try:
            if d.get("tank_size") is not None:
                ts = _pair(d["tank_size"], "tank_size", positive=True)
                extra["tank_size"] = ts[0] if np.ndim(d["tank_size"]) == 0 else ts
            extra["units_in"] = str(d.get("units_in", ""))
            extra["description"] = str(d.get("description", ""))
            if kind == "scale_offset":
                if "homography" in d:
                    raise CalibrationError("'homography' given with type scale_offset")
                if "scale" not in d:
                    raise CalibrationError("'scale' is required for type scale_offset")
                flip = d.get("flip_y", False)
                if not isinstance(flip, bool):
                    raise CalibrationError(f"'flip_y' must be true or false, got {flip!r}")
                return cls.scale_offset(d["scale"], d.get("offset", (0.0, 0.0)), flip, **extra)
            if kind == "homography":
                for k in ("scale", "offset", "flip_y"):
                    if k in d:
                        raise CalibrationError(f"{k!r} is not allowed with type homography "
                                               "(put it into the matrix)")
                if "homography" not in d:
                    raise CalibrationError("'homography' (3x3 list) is required")
                return cls.homography(d["homography"], **extra)
            raise CalibrationError(f"'type' must be scale_offset or homography, got {kind!r}")
        except CalibrationError as e:
            raise CalibrationError(f"{source}: {e}") from None

    @classmethod
    def from_yaml(cls, path: str | Path) -> Calibration:
        p = Path(path)
        try:
            d = yaml.safe_load(p.read_text())
        except OSError as e:
            raise CalibrationError(f"{p}: cannot read: {e.strerror or e}") from None
        except yaml.YAMLError as e:
            raise CalibrationError(f"{p}: invalid YAML: {e}") from None
        return cls.from_dict(d, str(p))

    def to_dict(self) -> dict[str, Any]:
        d: dict[str, Any] = {"type": self.kind}
        m = self.matrix
        if self.kind == "scale_offset":
            sx, sy = float(m[0, 0]), float(m[1, 1])
            d["scale"] = sx if sx == abs(sy) else [sx, abs(sy)]
            d["offset"] = [float(m[0, 2]), float(m[1, 2])]
            d["flip_y"] = bool(sy < 0)
        else:
            d["homography"] = m.tolist()
        if self.tank_size is not None:
            d["tank_size"] = (list(self.tank_size) if isinstance(self.tank_size, tuple)
                              else self.tank_size)
        if self.units_in:
            d["units_in"] = self.units_in
        if self.description:
            d["description"] = self.description
        return d

    def to_yaml(self, path: str | Path) -> None:
        Path(path).write_text(yaml.safe_dump(self.to_dict(), sort_keys=False))

    # -- use
    def apply(self, positions: Any) -> np.ndarray:
        """(..., 2) positions in tank metres (NaN stays NaN)."""
        p = np.asarray(positions, dtype=np.float64)
        if p.shape[-1:] != (2,):
            raise ValueError(f"positions must have shape (..., 2), got {p.shape}")
        m = self.matrix
        x, y = p[..., 0], p[..., 1]
        out = np.empty_like(p)
        if self.kind == "scale_offset" or (m[2, 0] == 0 and m[2, 1] == 0):
            out[..., 0] = m[0, 0] * x + m[0, 1] * y + m[0, 2]
            out[..., 1] = m[1, 0] * x + m[1, 1] * y + m[1, 2]
            if m[2, 2] != 1:
                out /= m[2, 2]
            return out
        w = m[2, 0] * x + m[2, 1] * y + m[2, 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            out[..., 0] = (m[0, 0] * x + m[0, 1] * y + m[0, 2]) / w
            out[..., 1] = (m[1, 0] * x + m[1, 1] * y + m[1, 2]) / w
        out[w <= 0] = np.inf  # behind the horizon: no tank point
        out[np.isnan(x) | np.isnan(y)] = np.nan
        return out


def _pair(v: Any, name: str, positive: bool = False) -> tuple[float, float]:
    if isinstance(v, bool) or v is None:
        raise CalibrationError(f"{name!r} must be a number or a pair of numbers, got {v!r}")
    vals = [v, v] if np.ndim(v) == 0 else list(v) if np.ndim(v) == 1 else None
    if vals is None or len(vals) != 2:
        raise CalibrationError(f"{name!r} must be a number or a pair of numbers, got {v!r}")
    out = []
    for a in vals:
        if isinstance(a, bool) or not isinstance(a, (int, float, np.integer, np.floating)):
            raise CalibrationError(f"{name!r} must be numeric, got {a!r}")
        a = float(a)
        if not math.isfinite(a) or (positive and a <= 0):
            raise CalibrationError(f"{name!r} must be {'positive and ' if positive else ''}"
                                   f"finite, got {v!r}")
        out.append(a)
    return out[0], out[1]


def _matrix(v: Any) -> np.ndarray:
    try:
        m = np.array(v, dtype=np.float64)
    except (TypeError, ValueError):
        raise CalibrationError(f"'homography' must be a 3x3 list of numbers, got {v!r}") from None
    if m.shape != (3, 3):
        raise CalibrationError(f"'homography' must be 3x3, got shape {m.shape}")
    if not np.isfinite(m).all():
        raise CalibrationError("'homography' has non-finite entries")
    if _singular(m):
        raise CalibrationError("'homography' is singular")
    return m


def _singular(m: np.ndarray) -> bool:
    """True for a 3x3 map too close to singular to invert reliably."""
    return bool(abs(np.linalg.det(m)) < 1e-300 or np.linalg.cond(m) > 1e15)
