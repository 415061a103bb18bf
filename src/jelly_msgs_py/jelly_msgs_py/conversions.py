"""Vectorised, lossless conversions between numpy arrays and standard ROS 2 messages.

Messages (all in frame ``topics.TANK_FRAME``, conventions in ``jelly_msgs_py.topics``):

- **Agents** -> ``sensor_msgs/PointCloud2``, height 1, width N, little endian, point_step
  24: fields ``x, y, z, theta, bell_phase`` (FLOAT32, offsets 0, 4, 8, 12, 16; z = 0, the
  tank is flat, but point-cloud viewers need x, y and z) and ``id`` (UINT32, offset 20). Built and read through a numpy structured dtype (``AGENT_DTYPE``), no
  per-point Python loop. Float32 values and uint32 ids round-trip bit-exactly (float64
  input is rounded once to float32; the readers widen to float64 exactly). ``theta`` and
  ``bell_phase`` are NaN when unknown (observed agents); ``is_dense`` is True iff every x
  and y is finite. The reader accepts any PointCloud2 with FLOAT32/FLOAT64 ``x``, ``y``
  (e.g. a tracker's x, y, z cloud), any endianness, padding and row_step; missing
  ``theta``/``bell_phase`` become NaN, a missing ``z`` 0 and a missing ``id`` 0..N-1.
- **Poses for viewers** -> ``geometry_msgs/PoseArray``: z = 0, yaw = theta (identity
  orientation when theta is not finite), published as serialised bytes written from the
  arrays (a PoseArray message is a list of Pose objects, one per agent); reading one still
  takes an object per pose, the numbers are computed vectorised.
- **Scalar grid** -> ``sensor_msgs/Image`` 32FC1; **flow** (u, v) -> 32FC2 (interleaved u, v
  per cell). Image row 0 = grid row 0 = south; height = ny, width = nx. ``mac_to_centres``
  turns the solver's staggered faces into the cell-centred (u, v) that the Image carries.
- **Tank** -> ``nav_msgs/OccupancyGrid``: 100 = solid (wall or obstacle), 0 = fluid;
  ``info.resolution`` = dx, ``info.origin`` = south-west corner of cell (0, 0), identity
  orientation. ``info.resolution`` is float32 on the wire, so dx comes back as
  float32(dx) (relative error < 6e-8); the mask and the float64 origin are exact.
- **Named values** (metrics, diagnostics, twin events): :mod:`jelly_msgs_py.reports`.

Non-finite data: the readers pass NaN/inf through unchanged; a consumer that needs finite
numbers (the simulation) calls ``check_finite(array, what)`` or passes
``require_finite=True``, which raises a ValueError naming the field. The writers send a
finite value too large for float32 as NaN, never as inf (`float32_overflow` finds them, for
a sender that counts them).
"""

from __future__ import annotations

import array
import math
import struct
from typing import Any, NamedTuple

import numpy as np
from builtin_interfaces.msg import Time
from geometry_msgs.msg import Point, Pose, PoseArray, Quaternion
from nav_msgs.msg import MapMetaData, OccupancyGrid
from sensor_msgs.msg import Image, PointCloud2, PointField
from std_msgs.msg import Header

from jelly_msgs_py.topics import TANK_FRAME

CDR_LITTLE_ENDIAN = b"\x00\x01\x00\x00"  # the encapsulation header of a serialised message

__all__ = [
    "AGENT_DTYPE",
    "AGENT_FIELDS",
    "FREE",
    "OCCUPIED",
    "AgentArrays",
    "TankMap",
    "agents_to_cloud",
    "check_finite",
    "cloud_to_agents",
    "cloud_to_array",
    "float32_overflow",
    "flow_to_image",
    "grid_to_image",
    "image_to_flow",
    "image_to_grid",
    "mac_to_centres",
    "make_header",
    "occupancy_to_tank",
    "posearray_bytes",
    "posearray_to_agents",
    "stamp_to_sec",
    "tank_to_occupancy",
    "to_stamp",
]

# ---------------------------------------------------------------- common helpers

_NS = 1_000_000_000


def float32_overflow(values: Any) -> np.ndarray:
    """True where a finite value is too large for float32: cast, it would be inf."""
    a = np.asarray(values, dtype=np.float64)
    with np.errstate(over="ignore"):
        return np.isfinite(a) & ~np.isfinite(a.astype(np.float32))


def check_finite(values: Any, what: str) -> np.ndarray:
    """``values`` as an array if all are finite, else ValueError naming ``what``.

    The message says how many NaN and inf values there are and the index of the first.
    """
    a = np.asarray(values)
    if a.dtype.kind in "biu":
        return a
    bad = ~np.isfinite(a)
    if bad.any():
        first = np.unravel_index(int(np.argmax(bad)), a.shape) if a.ndim else ()
        n_nan = int(np.isnan(a).sum())
        raise ValueError(f"{what}: {int(bad.sum())} non-finite value(s) of {a.size} "
                         f"(NaN: {n_nan}, inf: {int(bad.sum()) - n_nan}); first at index "
                         f"{tuple(int(i) for i in first)}")
    return a


def to_stamp(t: Time | float | None) -> Time:
    """A ``builtin_interfaces/Time`` from a Time, float seconds, int nanoseconds or None (0)."""
    if t is None:
        return Time()
    if isinstance(t, Time):
        return t
    if hasattr(t, "to_msg"):  # rclpy.time.Time
        return t.to_msg()
    if isinstance(t, (int, np.integer)) and not isinstance(t, bool):
        ns = int(t)
    elif isinstance(t, (float, np.floating)):
        if not math.isfinite(t):
            raise ValueError(f"stamp must be finite, got {t}")
        t = float(t)
        sec = math.floor(t)
        ns = sec * _NS + round((t - sec) * _NS)
    else:
        raise TypeError(f"stamp must be builtin_interfaces/Time, seconds (float) or "
                        f"nanoseconds (int), got {type(t).__name__}")
    if ns < 0:
        raise ValueError(f"stamp must not be negative, got {t}")
    sec, nsec = divmod(ns, _NS)
    if sec >= 2**31:
        raise ValueError(f"stamp {t} does not fit builtin_interfaces/Time (int32 seconds)")
    return Time(sec=sec, nanosec=nsec)


def stamp_to_sec(stamp: Time) -> float:
    return stamp.sec + stamp.nanosec * 1e-9


def make_header(stamp: Time | float | None = None, frame_id: str = TANK_FRAME) -> Header:
    return Header(stamp=to_stamp(stamp), frame_id=frame_id)


def _bytes_field(data: bytes | np.ndarray, typecode: str = "B") -> array.array:
    """array.array from raw bytes: one memcpy (the message setters copy without checks)."""
    a = array.array(typecode)
    a.frombytes(data if isinstance(data, bytes) else np.ascontiguousarray(data).tobytes())
    return a


def _as_1d(values: Any, n: int, name: str, dtype: Any) -> np.ndarray:
    a = np.asarray(values, dtype=dtype)
    if a.shape != (n,):
        raise ValueError(f"{name} must have shape ({n},), got {a.shape}")
    return a


def _positions(positions: Any) -> np.ndarray:
    p = np.asarray(positions)
    if p.ndim != 2 or p.shape[1] != 2:
        raise ValueError(f"positions must have shape (N, 2), got {p.shape}")
    if p.dtype.kind not in "fiu":
        raise ValueError(f"positions must be numeric, got dtype {p.dtype}")
    return p


def _ids(ids: Any, n: int) -> np.ndarray:
    if ids is None:
        return np.arange(n, dtype=np.uint32)
    a = np.asarray(ids)
    if a.shape != (n,):
        raise ValueError(f"ids must have shape ({n},), got {a.shape}")
    if a.dtype.kind == "f":
        if not np.all(np.isfinite(a)) or np.any(a != np.round(a)):
            raise ValueError("ids must be integers")
    elif a.dtype.kind not in "iub":
        raise ValueError(f"ids must be integers, got dtype {a.dtype}")
    if a.size and (a.min() < 0 or a.max() > np.iinfo(np.uint32).max):
        raise ValueError(f"ids must be in [0, 2**32), got range [{a.min()}, {a.max()}]")
    return a.astype(np.uint32)


# ---------------------------------------------------------------- agents: PointCloud2

AGENT_DTYPE = np.dtype({
    "names": ["x", "y", "z", "theta", "bell_phase", "id"],
    "formats": ["<f4", "<f4", "<f4", "<f4", "<f4", "<u4"],
    "offsets": [0, 4, 8, 12, 16, 20],
    "itemsize": 24,
})

# (name, offset, datatype) of the agent cloud's PointFields
AGENT_FIELDS = (
    ("x", 0, PointField.FLOAT32),
    ("y", 4, PointField.FLOAT32),
    ("z", 8, PointField.FLOAT32),  # 0: the tank is flat; viewers (RViz2, rerun) need x, y, z
    ("theta", 12, PointField.FLOAT32),
    ("bell_phase", 16, PointField.FLOAT32),
    ("id", 20, PointField.UINT32),
)

_PF_TYPES = {
    PointField.INT8: "i1", PointField.UINT8: "u1", PointField.INT16: "i2",
    PointField.UINT16: "u2", PointField.INT32: "i4", PointField.UINT32: "u4",
    PointField.FLOAT32: "f4", PointField.FLOAT64: "f8",
}


class AgentArrays(NamedTuple):
    """Agent state read from a message: positions (N, 2), theta, bell_phase (N,) float64
    (exact widenings of the float32 wire values, NaN = unknown) and ids (N,) uint32."""

    positions: np.ndarray
    theta: np.ndarray
    bell_phase: np.ndarray
    ids: np.ndarray


def agents_to_cloud(positions: Any, theta: Any = None, bell_phase: Any = None, ids: Any = None,
                    *, stamp: Time | float | None = None,
                    frame_id: str = TANK_FRAME) -> PointCloud2:
    """PointCloud2 of N agents: positions (N, 2) [m], theta [rad], bell_phase [rad],
    ids (default 0..N-1). theta/bell_phase None -> NaN (unknown). A value too large for
    float32 (`float32_overflow`) goes as NaN, for positions both x and y."""
    p = _positions(positions).astype(np.float64)
    n = p.shape[0]
    p[float32_overflow(p).any(axis=1)] = np.nan  # the point is lost, not sent as inf
    rec = np.empty(n, dtype=AGENT_DTYPE)
    rec["x"] = p[:, 0]
    rec["y"] = p[:, 1]
    rec["z"] = 0.0
    for name, values in (("theta", theta), ("bell_phase", bell_phase)):
        a = np.full(n, np.nan) if values is None else _as_1d(values, n, name, np.float64)
        rec[name] = np.where(float32_overflow(a), np.nan, a)
    rec["id"] = _ids(ids, n)
    msg = PointCloud2()
    msg.header = make_header(stamp, frame_id)
    msg.height = 1
    msg.width = n
    msg.fields = [PointField(name=nm, offset=off, datatype=dt, count=1)
                  for nm, off, dt in AGENT_FIELDS]
    msg.is_bigendian = False
    msg.point_step = AGENT_DTYPE.itemsize
    msg.row_step = AGENT_DTYPE.itemsize * n
    msg.data = _bytes_field(rec.tobytes())
    msg.is_dense = bool(np.isfinite(rec["x"]).all() and np.isfinite(rec["y"]).all())
    return msg


def _cloud_records(msg: PointCloud2) -> tuple[np.ndarray, dict[str, str]]:
    """Structured view of the cloud restricted to the fields we know; returns (rec, kinds)."""
    n_pts = msg.height * msg.width
    step = msg.point_step
    endian = ">" if msg.is_bigendian else "<"
    names, formats, offsets = [], [], []
    for f in msg.fields:
        if f.name not in AGENT_DTYPE.names or f.name in names:
            continue
        if f.datatype not in _PF_TYPES:
            raise ValueError(f"PointCloud2 field {f.name!r}: unknown datatype {f.datatype}")
        if f.count != 1:
            raise ValueError(f"PointCloud2 field {f.name!r}: count {f.count} != 1")
        size = int(_PF_TYPES[f.datatype][1])
        if f.offset + size > step:
            raise ValueError(f"PointCloud2 field {f.name!r} (offset {f.offset}) does not fit "
                             f"point_step {step}")
        names.append(f.name)
        formats.append(endian + _PF_TYPES[f.datatype])
        offsets.append(f.offset)
    for req in ("x", "y"):
        if req not in names:
            raise ValueError(f"PointCloud2 has no field {req!r} (fields: "
                             f"{[f.name for f in msg.fields]})")
    dt = np.dtype({"names": names, "formats": formats, "offsets": offsets, "itemsize": step})
    if n_pts == 0:
        return np.empty(0, dtype=dt), {nm: dt.fields[nm][0].kind for nm in names}
    rows = _packed_rows(msg.data, msg.row_step, msg.height, msg.width * step, "PointCloud2",
                        "row_step", "width * point_step")
    rec = np.ascontiguousarray(rows).reshape(-1).view(dt)
    kinds = {nm: dt.fields[nm][0].kind for nm in names}
    return rec, kinds


def cloud_to_array(msg: PointCloud2) -> np.ndarray:
    """The cloud as a packed ``AGENT_DTYPE`` structured array (missing fields: NaN / 0..N-1)."""
    rec, kinds = _cloud_records(msg)
    n = rec.shape[0]
    out = np.empty(n, dtype=AGENT_DTYPE)
    for name in ("x", "y", "z", "theta", "bell_phase"):
        if name in kinds:
            if kinds[name] != "f":
                raise ValueError(f"PointCloud2 field {name!r} must be FLOAT32 or FLOAT64")
            out[name] = rec[name]
        else:
            out[name] = 0.0 if name == "z" else np.nan
    out["id"] = _ids(rec["id"], n) if "id" in kinds else np.arange(n, dtype=np.uint32)
    return out


def cloud_to_agents(msg: PointCloud2, *, require_finite: bool = False) -> AgentArrays:
    """Agent state from a PointCloud2 (see module doc). With ``require_finite`` a NaN or inf
    in x or y raises ValueError naming the field."""
    rec, kinds = _cloud_records(msg)
    n = rec.shape[0]
    cols = {}
    for name in ("x", "y", "theta", "bell_phase"):
        if name in kinds:
            if kinds[name] != "f":
                raise ValueError(f"PointCloud2 field {name!r} must be FLOAT32 or FLOAT64")
            cols[name] = rec[name].astype(np.float64)
        else:
            cols[name] = np.full(n, np.nan)
    if require_finite:
        check_finite(cols["x"], "PointCloud2 field 'x'")
        check_finite(cols["y"], "PointCloud2 field 'y'")
    ids = _ids(rec["id"], n) if "id" in kinds else np.arange(n, dtype=np.uint32)
    return AgentArrays(np.stack([cols["x"], cols["y"]], axis=1), cols["theta"],
                       cols["bell_phase"], ids)


# ---------------------------------------------------------------- agents: PoseArray

def posearray_bytes(positions: Any, theta: Any = None, *, stamp: Time | float | None = None,
                    frame_id: str = TANK_FRAME) -> bytes:
    """The serialised PoseArray (CDR, little endian, as rclpy's ``publish`` takes bytes) for
    viewers: position (x, y, 0), yaw theta. Written from the arrays in one buffer: a PoseArray
    message needs a Python object per pose, which costs far more than the step at 10^4 agents.
    Positions must be finite (a viewer cannot draw NaN; filter missing agents first)."""
    p = check_finite(_positions(positions), "PoseArray positions").astype(np.float64)
    n = p.shape[0]
    half = np.zeros(n) if theta is None else 0.5 * _as_1d(theta, n, "theta", np.float64)
    ok = np.isfinite(half)
    t = to_stamp(stamp)
    name = frame_id.encode() + b"\0"
    # CDR aligns each primitive to its size, counted from after the 4-byte encapsulation.
    head = struct.pack("<iII", t.sec, t.nanosec, len(name)) + name
    head += b"\0" * (-len(head) % 4) + struct.pack("<I", n)
    if n:  # the first double's alignment (none without one)
        head += b"\0" * (-len(head) % 8)
    poses = np.zeros((n, 7), dtype="<f8")  # position x, y, z; orientation x, y, z, w
    poses[:, 0:2] = p
    poses[:, 5] = np.where(ok, np.sin(np.where(ok, half, 0.0)), 0.0)
    poses[:, 6] = np.where(ok, np.cos(np.where(ok, half, 0.0)), 1.0)
    return CDR_LITTLE_ENDIAN + head + poses.tobytes()


def posearray_to_agents(msg: PoseArray) -> AgentArrays:
    """Positions (x, y) and yaw from a PoseArray; ids 0..N-1 (PoseArray has none),
    bell_phase NaN. A zero quaternion gives theta NaN."""
    q = np.array([(ps.position.x, ps.position.y, ps.orientation.x, ps.orientation.y,
                   ps.orientation.z, ps.orientation.w) for ps in msg.poses],
                 dtype=np.float64).reshape(-1, 6)
    x, y, qx, qy, qz, qw = q.T
    norm = qx**2 + qy**2 + qz**2 + qw**2
    with np.errstate(invalid="ignore", divide="ignore"):
        yaw = np.arctan2(2.0 * (qw * qz + qx * qy), norm - 2.0 * (qy**2 + qz**2))
    yaw[norm == 0] = np.nan
    n = q.shape[0]
    return AgentArrays(np.stack([x, y], axis=1), yaw, np.full(n, np.nan),
                       np.arange(n, dtype=np.uint32))


# ---------------------------------------------------------------- grids: Image

def grid_to_image(field: Any, *, stamp: Time | float | None = None,
                  frame_id: str = TANK_FRAME) -> Image:
    """Image 32FC1 of a (ny, nx) cell-centred scalar field; row 0 = south."""
    a = np.asarray(field)
    if a.ndim != 2:
        raise ValueError(f"scalar grid must have shape (ny, nx), got {a.shape}")
    return _image(a.astype("<f4", copy=False), "32FC1", stamp, frame_id)


def flow_to_image(u: Any, v: Any, *, stamp: Time | float | None = None,
                  frame_id: str = TANK_FRAME) -> Image:
    """Image 32FC2 of cell-centred velocities u, v, each (ny, nx); channel 0 = u (east),
    channel 1 = v (north). Use ``mac_to_centres`` first for staggered (MAC) faces."""
    u, v = np.asarray(u), np.asarray(v)
    if u.ndim != 2 or u.shape != v.shape:
        raise ValueError(f"u and v must both have shape (ny, nx), got {u.shape} and {v.shape}"
                         " (staggered faces? use mac_to_centres)")
    return _image(np.stack([u, v], axis=-1).astype("<f4"), "32FC2", stamp, frame_id)


def mac_to_centres(u_faces: Any, v_faces: Any) -> tuple[np.ndarray, np.ndarray]:
    """Cell-centred (u, v), each (ny, nx), from MAC faces u (ny, nx+1), v (ny+1, nx)."""
    u, v = np.asarray(u_faces, dtype=np.float64), np.asarray(v_faces, dtype=np.float64)
    if u.ndim != 2 or v.ndim != 2 or (u.shape[0], u.shape[1] - 1) != (v.shape[0] - 1, v.shape[1]):
        raise ValueError(f"MAC faces must be u (ny, nx+1) and v (ny+1, nx), got {u.shape}, "
                         f"{v.shape}")
    return 0.5 * (u[:, :-1] + u[:, 1:]), 0.5 * (v[:-1, :] + v[1:, :])


def _image(a: np.ndarray, encoding: str, stamp: Any, frame_id: str) -> Image:
    msg = Image(header=make_header(stamp, frame_id))
    msg.height, msg.width = int(a.shape[0]), int(a.shape[1])
    msg.encoding = encoding
    msg.is_bigendian = 0
    msg.step = a.itemsize * (a.shape[2] if a.ndim == 3 else 1) * msg.width
    msg.data = _bytes_field(np.ascontiguousarray(a).tobytes())
    return msg


_FLOAT_ENCODINGS = {"32FC1": ("f4", 1), "32FC2": ("f4", 2), "64FC1": ("f8", 1),
                    "64FC2": ("f8", 2)}


def _packed_rows(data: Any, row_step: int, height: int, row_bytes: int, what: str,
                 step_name: str, row_name: str) -> np.ndarray:
    """The (height, row_bytes) uint8 payload of a message whose rows are ``row_step`` bytes
    apart (padding after each row dropped); a short buffer or step is a ValueError."""
    raw = np.frombuffer(data, dtype=np.uint8)
    if row_step < row_bytes:
        raise ValueError(f"{what} {step_name} {row_step} < {row_name} {row_bytes}")
    if raw.size < row_step * height:
        raise ValueError(f"{what} data has {raw.size} bytes, expected {step_name} * height = "
                         f"{row_step * height}")
    return raw[:row_step * height].reshape(height, row_step)[:, :row_bytes]


def _image_array(msg: Image, channels: int) -> np.ndarray:
    if msg.encoding not in _FLOAT_ENCODINGS or _FLOAT_ENCODINGS[msg.encoding][1] != channels:
        want = "32FC1" if channels == 1 else "32FC2"
        raise ValueError(f"Image encoding {msg.encoding!r}: expected {want} (or 64F)")
    kind, _ = _FLOAT_ENCODINGS[msg.encoding]
    dt = np.dtype((">" if msg.is_bigendian else "<") + kind)
    row = msg.width * channels * dt.itemsize
    rows = _packed_rows(msg.data, msg.step, msg.height, row, "Image", "step",
                        "width * pixel size")
    a = np.ascontiguousarray(rows).view(dt).reshape(msg.height, msg.width, channels)
    return a.astype(dt.newbyteorder("="))


def image_to_grid(msg: Image, *, require_finite: bool = False) -> np.ndarray:
    """(ny, nx) float32 array (float64 for 64FC1) from an Image 32FC1; row 0 = south."""
    a = _image_array(msg, 1)[:, :, 0]
    if require_finite:
        check_finite(a, f"Image ({msg.encoding}) {msg.header.frame_id!r}")
    return a


def image_to_flow(msg: Image, *, require_finite: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """(u, v), each (ny, nx) float32, from an Image 32FC2."""
    a = _image_array(msg, 2)
    if require_finite:
        check_finite(a[:, :, 0], "flow Image channel u")
        check_finite(a[:, :, 1], "flow Image channel v")
    return a[:, :, 0].copy(), a[:, :, 1].copy()


# ---------------------------------------------------------------- tank: OccupancyGrid

OCCUPIED = 100
FREE = 0


class TankMap(NamedTuple):
    """The tank as an OccupancyGrid carries it: solid mask (ny, nx), cell edge dx [m] (float32
    on the wire), origin (x, y) [m] of the south-west corner of cell (0, 0). A map may be
    rectangular and offset; the analysis' square tank at the origin is
    ``jelly_analysis_node.statistics.TankGeometry``."""

    solid: np.ndarray
    dx: float
    origin: tuple[float, float]

    @property
    def size(self) -> tuple[float, float]:
        """(width, height) [m] = (nx dx, ny dx)."""
        return self.solid.shape[1] * self.dx, self.solid.shape[0] * self.dx

    @property
    def edge(self) -> float:
        """The longer side [m], rounded to 0.1 mm: dx travels as float32 (relative error
        6e-8), and a real tank's edge is a whole number of tenths of a millimetre (exact for
        tanks up to ~800 m)."""
        return float(round(max(self.size), 4))


def tank_to_occupancy(solid: Any, dx: float, *, origin: tuple[float, float] = (0.0, 0.0),
                      stamp: Time | float | None = None,
                      frame_id: str = TANK_FRAME) -> OccupancyGrid:
    """OccupancyGrid of a (ny, nx) solid mask: 100 solid, 0 fluid; resolution dx."""
    s = np.asarray(solid)
    if s.ndim != 2:
        raise ValueError(f"solid mask must have shape (ny, nx), got {s.shape}")
    if s.dtype != bool:
        if not np.isin(s, (0, 1)).all():
            raise ValueError("solid mask must be boolean (or 0/1)")
        s = s.astype(bool)
    if not (math.isfinite(dx) and dx > 0):
        raise ValueError(f"dx must be a positive number, got {dx}")
    st = to_stamp(stamp)
    msg = OccupancyGrid(header=Header(stamp=st, frame_id=frame_id))
    msg.info = MapMetaData(map_load_time=st, resolution=float(dx), width=s.shape[1],
                           height=s.shape[0])
    msg.info.origin = Pose(position=Point(x=float(origin[0]), y=float(origin[1]), z=0.0),
                           orientation=Quaternion(w=1.0))
    msg.data = _bytes_field(np.where(s, OCCUPIED, FREE).astype(np.int8).tobytes(), "b")
    return msg


def occupancy_to_tank(msg: OccupancyGrid, *, threshold: int = 50,
                      unknown_is_solid: bool = True) -> TankMap:
    """TankMap from an OccupancyGrid: solid where value >= threshold, and where the
    value is -1 (unknown) if ``unknown_is_solid``. Rotated maps are rejected."""
    info = msg.info
    n = info.width * info.height
    data = np.frombuffer(msg.data, dtype=np.int8) if len(msg.data) else np.empty(0, np.int8)
    if data.size != n:
        raise ValueError(f"OccupancyGrid has {data.size} cells, expected width * height = "
                         f"{info.width} * {info.height}")
    if not (info.resolution > 0):
        raise ValueError(f"OccupancyGrid resolution must be > 0, got {info.resolution}")
    o = info.origin.orientation
    if not (abs(o.x) < 1e-9 and abs(o.y) < 1e-9 and abs(o.z) < 1e-9 and abs(abs(o.w) - 1) < 1e-9):
        raise ValueError("OccupancyGrid origin must have identity orientation (rotated maps "
                         "are not supported)")
    grid = data.reshape(info.height, info.width)
    solid = grid >= threshold
    if unknown_is_solid:
        solid |= grid < 0
    return TankMap(solid, float(info.resolution),
                   (float(info.origin.position.x), float(info.origin.position.y)))
