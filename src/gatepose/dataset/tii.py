"""Read and write flights of the TII "Race Against the Machine" dataset.

Layout of one flight (``docs/dataset.md``; ``../shared/spec/tii-dataset.md``)::

    <root>/<name>/
        <name>_cam_ts_sync.csv       all signals at the camera timestamps
        <name>_500hz_freq_sync.csv   all signals at 500 Hz
        camera_<name>/               JPEG frames (same stem as the label TXT)
        labels_<name>/               YOLO-pose TXT per frame
        ros2bag_<name>/              ROS 2 bag

Columns are selected **by name**, never by position; gates are discovered from the
``gate{i}_int_x`` columns (any number of gates). Rotations ``*_rot[0..8]`` are stored
column-major. MoCap dropouts (a NaN in the drone pose, or a drone pose identical to the
previous row's: "frozen") mark a row invalid; :func:`dropout_counts` counts them.

Gate poses come two ways: the gate's rigid body (``gate{i}_int_*``) and its 4 markers
(``gate{i}_marker{j}_*``): centre = marker mean, x = gate normal = the smallest singular
vector of the centred markers, z = world up projected onto the gate plane, y = z x x.
The normal's sign follows the rigid body's x axis when that is known, else the markers'
winding: markers 1..4 are taken as tl, tr, br, bl seen from the front (which is how
:func:`markers_from_gate_pose` places them, at the outer frame corners), so
``(m2 - m1) x (m4 - m1)`` points along +x.
"""

from __future__ import annotations

import json
import logging
import re
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

from gatepose.atomic import atomic_path
from gatepose import geometry as geo
from gatepose.containers import Flight
from gatepose.errors import ConfigError, InputError

__all__ = [
    "FlightLayout", "read_flight", "write_flight", "build_table", "gate_poses", "gate_pose_from_markers",
    "markers_from_gate_pose", "dropout_counts", "DropoutCounts", "extrinsics_key_for", "load_T_b_c",
    "camera_for_flight", "camera_preset_for", "column_order", "detect_gate_ids", "EXTRINSICS_KEYS",
]

log = logging.getLogger(__name__)

EXTRINSICS_KEYS = ("ellipse", "lemniscate", "trackRATM", "piloted")

# Column groups in released order (the order inside a group is ours, documented in docs/dataset.md).
_HEAD = ["elapsed_time", "timestamp", "img_filename"]
_IMU = [f"accel_{a}" for a in "xyz"] + [f"gyro_{a}" for a in "xyz"]
_THRUST = [f"thrust[{i}]" for i in range(4)]
_RC = [f"channels_{c}" for c in ("roll", "pitch", "thrust", "yaw")] + [f"aux{i}" for i in range(1, 5)]
_DRONE = ([f"drone_{a}" for a in "xyz"] + [f"drone_{a}" for a in ("roll", "pitch", "yaw")]
          + [f"drone_velocity_linear_{a}" for a in "xyz"] + [f"drone_velocity_angular_{a}" for a in "xyz"]
          + ["drone_residual"] + [f"drone_rot[{k}]" for k in range(9)])

# Constants for signals a simulator cannot derive (plausible values of a hovering quad).
_DEFAULTS = {"thrust[0]": 0.45, "thrust[1]": 0.45, "thrust[2]": 0.45, "thrust[3]": 0.45,
             "channels_roll": 1500.0, "channels_pitch": 1500.0, "channels_thrust": 1500.0,
             "channels_yaw": 1500.0, "aux1": 2000.0, "aux2": 1000.0, "aux3": 1000.0, "aux4": 1000.0,
             "vbat": 16.2, "drone_residual": 0.0005}
_GATE_RESIDUAL = 0.0004
_GRAVITY = 9.80665
_CAM_SUFFIX = "_cam_ts_sync.csv"
_HZ_SUFFIX = "_500hz_freq_sync.csv"


def _gate_int_cols(i: int) -> list[str]:
    p = f"gate{i}_int_"
    return ([p + a for a in "xyz"] + [p + a for a in ("roll", "pitch", "yaw")] + [p + "residual"]
            + [f"{p}rot[{k}]" for k in range(9)])


def _gate_marker_cols(i: int) -> list[str]:
    return [f"gate{i}_marker{j}_{a}" for j in range(1, 5) for a in "xyz"]


def column_order(gate_ids: Sequence[int], with_image: bool = True) -> list[str]:
    """The released column order for gates ``gate_ids``.

    Groups: head, IMU, thrust, RC, vbat, drone, then every gate's rigid body
    (``gate{i}_int_x y z roll pitch yaw residual rot[0..8]``, gate by gate), then every
    gate's markers (``gate{i}_marker{j}_x y z``, gate by gate, marker 1..4).
    ``with_image=False`` drops ``img_filename`` (the 500 Hz CSV).
    """
    head = _HEAD if with_image else [c for c in _HEAD if c != "img_filename"]
    cols = head + _IMU + _THRUST + _RC + ["vbat"] + _DRONE
    for i in gate_ids:
        cols += _gate_int_cols(int(i))
    for i in gate_ids:
        cols += _gate_marker_cols(int(i))
    return cols


# ------------------------------------------------------------------------- layout
@dataclass(frozen=True)
class FlightLayout:
    """Paths of one flight folder in the released layout (nothing is created)."""

    root: Path
    name: str

    @classmethod
    def of(cls, root_dir: str | Path, name: str) -> "FlightLayout":
        """Layout of flight ``name`` under ``root_dir`` (the flight folder is ``root_dir/name``)."""
        return cls(Path(root_dir), str(name))

    @classmethod
    def from_dir(cls, flight_dir: str | Path) -> "FlightLayout":
        """Layout of an existing flight folder (its name is the folder's name)."""
        d = Path(flight_dir)
        return cls(d.parent, d.name)

    @property
    def dir(self) -> Path:
        return self.root / self.name

    @property
    def csv_cam(self) -> Path:
        return self.dir / f"{self.name}{_CAM_SUFFIX}"

    @property
    def csv_500hz(self) -> Path:
        return self.dir / f"{self.name}{_HZ_SUFFIX}"

    @property
    def camera_dir(self) -> Path:
        return self.dir / f"camera_{self.name}"

    @property
    def labels_dir(self) -> Path:
        return self.dir / f"labels_{self.name}"

    @property
    def bag_dir(self) -> Path:
        return self.dir / f"ros2bag_{self.name}"

    def label_path(self, img_filename: str) -> Path:
        """The label TXT of an image (same stem)."""
        return self.labels_dir / (Path(img_filename).stem + ".txt")


# ------------------------------------------------------------------- gate geometry
def markers_from_gate_pose(T_w_g: np.ndarray, gate_model: Any = None) -> np.ndarray:
    """Marker positions (..., 4, 3) in the world of gate poses (..., 4, 4).

    Markers 1..4 sit at the outer frame corners tl, tr, br, bl (front view) at mid-depth,
    so their mean is the gate origin. ``gate_model`` defaults to ``GateModel()``.
    """
    if gate_model is None:
        from gatepose.gate import GateModel
        gate_model = GateModel()
    P = gate_model.outer_corners()  # (4, 3)
    T = np.asarray(T_w_g, dtype=float)
    return np.einsum("...ij,kj->...ki", T[..., :3, :3], P) + T[..., None, :3, 3]


def gate_pose_from_markers(markers_w: np.ndarray, x_hint: np.ndarray | None = None) -> np.ndarray:
    """Gate poses (..., 4, 4) from 4 markers (..., 4, 3) in the world (NaN where any is NaN).

    Centre = marker mean; x = smallest singular vector of the centred markers, signed
    along ``x_hint`` (..., 3) where finite (e.g. the rigid body's x axis), else by the
    markers' winding (1..4 = tl, tr, br, bl seen from the front); z = world up projected
    onto the gate plane (falls back to markers 1+2 minus 3+4 for a gate lying flat);
    y = z x x.
    """
    M = np.asarray(markers_w, dtype=float)
    shape = M.shape[:-2]
    M = M.reshape(-1, 4, 3)
    ok = np.all(np.isfinite(M), axis=(1, 2))
    out = np.full((M.shape[0], 4, 4), np.nan)
    if not np.any(ok):
        return out.reshape(shape + (4, 4))
    m = M[ok]
    c = m.mean(axis=1)
    _, _, Vt = np.linalg.svd(m - c[:, None], full_matrices=False)
    x = Vt[:, 2, :]
    wind = np.cross(m[:, 1] - m[:, 0], m[:, 3] - m[:, 0])
    sign = np.sign(np.einsum("ij,ij->i", x, wind))
    if x_hint is not None:
        h = np.asarray(x_hint, dtype=float).reshape(-1, 3)
        h = np.broadcast_to(h, M.shape[:1] + (3,))[ok]
        hs = np.sign(np.einsum("ij,ij->i", x, h))
        sign = np.where(np.isfinite(hs) & (hs != 0), hs, sign)
    x = x * np.where(sign == 0, 1.0, sign)[:, None]
    up = np.array([0.0, 0.0, 1.0])
    z = up - (x @ up)[:, None] * x
    flat = np.linalg.norm(z, axis=1) < 1e-6
    if np.any(flat):
        alt = (m[flat, 0] + m[flat, 1] - m[flat, 2] - m[flat, 3])
        z[flat] = alt - np.einsum("ij,ij->i", alt, x[flat])[:, None] * x[flat]
    z /= np.linalg.norm(z, axis=1, keepdims=True)
    y = np.cross(z, x)
    R = np.stack([x, y, z], axis=2)
    out[ok] = geo.se3(R, c)
    return out.reshape(shape + (4, 4))


# -------------------------------------------------------------------------- reading
def detect_gate_ids(columns: Sequence[str]) -> list[int]:
    """Gate numbers ``i`` of the ``gate{i}_*`` columns (sorted)."""
    ids = set()
    for c in columns:
        m = re.match(r"gate(\d+)_", c)
        if m:
            ids.add(int(m.group(1)))
    return sorted(ids)


@dataclass(frozen=True)
class DropoutCounts:
    """MoCap dropouts of a flight: rows with a NaN drone pose, rows frozen on the previous pose."""

    rows: int
    nan: int
    frozen: int

    @property
    def invalid(self) -> int:
        return self.nan + self.frozen

    def to_dict(self) -> dict:
        return {"rows": self.rows, "nan": self.nan, "frozen": self.frozen, "invalid": self.invalid}


def _frozen_mask(values: np.ndarray) -> np.ndarray:
    """(N,) True where a row (N, K) equals the previous row exactly (and is finite)."""
    same = np.zeros(len(values), dtype=bool)
    if len(values) > 1:
        same[1:] = np.all(values[1:] == values[:-1], axis=1)
    return same


def dropout_counts(flight: Flight) -> DropoutCounts:
    """Count a flight's invalid rows: NaN drone pose vs frozen (finite but repeated) pose."""
    finite = np.all(np.isfinite(flight.T_w_b.reshape(len(flight), -1)), axis=1)
    invalid = ~flight.valid
    return DropoutCounts(rows=len(flight), nan=int(np.sum(invalid & ~finite)),
                         frozen=int(np.sum(invalid & finite)))


def _resolve_csv(path: Path, csv: str) -> tuple[Path, str, bool]:
    """(csv path, flight name, is the camera CSV) from a folder or a CSV path."""
    if path.is_file() or path.suffix.lower() == ".csv":
        name = path.name
        for suffix in (_CAM_SUFFIX, _HZ_SUFFIX):
            if name.endswith(suffix):
                return path, name[: -len(suffix)], suffix == _CAM_SUFFIX
        return path, path.parent.name, "img_filename" in _header(path)
    layout = FlightLayout.from_dir(path)
    if csv in ("cam_ts_sync", "cam"):
        return layout.csv_cam, layout.name, True
    if csv in ("500hz", "500hz_freq_sync"):
        return layout.csv_500hz, layout.name, False
    raise ConfigError(f"csv must be 'cam_ts_sync' or '500hz', got {csv!r}")


def _header(path: Path) -> list[str]:
    try:
        with open(path, encoding="utf-8") as f:
            return [c.strip() for c in f.readline().strip().split(",")]
    except OSError:
        return []


#: No arena is larger: a MoCap position beyond this many metres is a unit or export error.
MAX_ARENA_M = 1000.0
_DET_TOL = 0.1  # |det R - 1| beyond this is no rotation (MoCap matrices are orthonormal to 1e-12)


def _check_pose_rows(csv_path: Path, values: np.ndarray, prefix: str) -> None:
    """InputError naming line and field for the first finite row (N, 12: x y z, rot[0..8])
    that is no plausible pose: a position beyond :data:`MAX_ARENA_M` or a rotation matrix
    whose determinant is not 1 (NaN rows are dropouts and pass)."""
    finite = np.all(np.isfinite(values), axis=1)
    far = finite[:, None] & (np.abs(values[:, :3]) > MAX_ARENA_M)
    if far.any():
        row, axis = (int(v[0]) for v in np.nonzero(far))
        raise InputError(f"{csv_path}:{row + 2}: field {prefix}_{'xyz'[axis]}: {values[row, axis]:g} m is "
                         f"outside any arena (|value| > {MAX_ARENA_M:g} m; positions are in metres)")
    R = geo.rotation_from_column_major(np.where(finite[:, None], values[:, 3:], 0.0))
    det = np.linalg.det(R)
    bad = finite & ~(np.abs(det - 1.0) <= _DET_TOL)
    if bad.any():
        row = int(np.argmax(bad))
        raise InputError(f"{csv_path}:{row + 2}: field {prefix}_rot[0..8]: not a rotation matrix "
                         f"(determinant {det[row]:.3g}, expected 1)")


def _check_last_row(csv_path: Path, n_columns: int, n_rows: int) -> None:
    """InputError when the CSV's last line is cut off (fewer fields than the header and no
    line end: a copy or a recording that stopped mid-write), instead of a silent NaN row."""
    with open(csv_path, "rb") as fh:
        fh.seek(0, 2)
        fh.seek(max(0, fh.tell() - 65536))
        tail = fh.read()
    if not tail or tail.endswith(b"\n"):
        return
    n_fields = tail.rsplit(b"\n", 1)[-1].count(b",") + 1
    if n_fields < n_columns:
        raise InputError(f"{csv_path}:{n_rows + 1}: last row cut off ({n_fields} of {n_columns} fields, "
                         "no line end): the file is truncated")


def read_flight(path: str | Path, csv: str = "cam_ts_sync", read_labels: bool = True,
                width: int = 640, height: int = 480) -> Flight:
    """Read a TII flight into a :class:`Flight`.

    Args:
        path: the flight folder (``.../flight-01a-ellipse``) or one of its CSV files.
        csv: which CSV of a folder: ``"cam_ts_sync"`` (one row per image) or ``"500hz"``.
        read_labels: read ``labels_<name>/<stem>.txt`` per row (None where there is none).
        width, height: image size (px) to undo the labels' normalisation.

    Returns:
        Flight with ``T_w_b`` (N, 4, 4), ``T_w_g_rigid`` (N, G, 4, 4), ``gate_markers``
        (N, G, 4, 3) (NaN where absent), ``valid`` (N,) False for MoCap dropouts,
        ``image_paths`` (N,) (camera CSV only), ``table`` the raw DataFrame.

    Raises:
        InputError: missing file, missing columns (listed by name), non-numeric values,
            no data rows.
    """
    import pandas as pd

    path = Path(path)
    csv_path, name, is_cam = _resolve_csv(path, csv)
    if not csv_path.exists():
        raise InputError(f"{csv_path}: flight CSV not found")
    try:
        table = pd.read_csv(csv_path, skipinitialspace=True)
    except (pd.errors.ParserError, pd.errors.EmptyDataError, UnicodeDecodeError) as e:
        raise InputError(f"{csv_path}: cannot parse CSV ({str(e).splitlines()[0]})") from None
    table.columns = [str(c).strip() for c in table.columns]
    cols = set(table.columns)
    gate_ids = detect_gate_ids(table.columns)  # every gate{i}_* needs its rigid-body columns
    required = ["timestamp"] + [f"drone_{a}" for a in "xyz"] + [f"drone_rot[{k}]" for k in range(9)]
    if is_cam:
        required.append("img_filename")
    for i in gate_ids:
        required += [f"gate{i}_int_{a}" for a in "xyz"] + [f"gate{i}_int_rot[{k}]" for k in range(9)]
        mc = _gate_marker_cols(i)
        if any(c in cols for c in mc):  # markers are all-or-nothing
            required += mc
    missing = [c for c in required if c not in cols]
    if missing:
        raise InputError(f"{csv_path}: missing columns: {', '.join(missing)}")

    def num(names: list[str]) -> np.ndarray:
        try:
            return table[names].apply(pd.to_numeric, errors="raise").to_numpy(dtype=float)
        except (ValueError, TypeError):
            for c in names:
                bad = pd.to_numeric(table[c], errors="coerce").isna() & table[c].notna()
                if bad.any():
                    row = int(np.argmax(bad.to_numpy()))
                    raise InputError(f"{csv_path}:{row + 2}: field {c}: not a number: "
                                     f"{table[c].iloc[row]!r}") from None
            raise

    n = len(table)
    if n == 0:
        raise InputError(f"{csv_path}: no data rows (only the header line)")
    _check_last_row(csv_path, len(table.columns), n)
    ts_raw = num(["timestamp"])[:, 0]
    if not np.all(np.isfinite(ts_raw)):
        row = int(np.argmax(~np.isfinite(ts_raw)))
        raise InputError(f"{csv_path}:{row + 2}: field timestamp: missing or not finite")
    ts = np.round(ts_raw).astype(np.int64)
    drone = num([f"drone_{a}" for a in "xyz"] + [f"drone_rot[{k}]" for k in range(9)])
    _check_pose_rows(csv_path, drone, "drone")
    T_w_b = geo.se3(geo.rotation_from_column_major(drone[:, 3:]), drone[:, :3])
    finite = np.all(np.isfinite(drone), axis=1)
    T_w_b[~finite] = np.nan
    valid = finite & ~_frozen_mask(drone)
    g = len(gate_ids)
    T_w_g = np.full((n, g, 4, 4), np.nan)
    markers = np.full((n, g, 4, 3), np.nan)
    for k, i in enumerate(gate_ids):
        a = num([f"gate{i}_int_{c}" for c in "xyz"] + [f"gate{i}_int_rot[{j}]" for j in range(9)])
        _check_pose_rows(csv_path, a, f"gate{i}_int")
        T = geo.se3(geo.rotation_from_column_major(a[:, 3:]), a[:, :3])
        T[~np.all(np.isfinite(a), axis=1)] = np.nan
        T_w_g[:, k] = T
        mc = _gate_marker_cols(i)
        if mc[0] in cols:
            markers[:, k] = num(mc).reshape(n, 4, 3)
    # images and labels sit next to the CSV, named after the flight (the released layout)
    flight_dir = csv_path.parent
    image_paths: list = []
    labels = None
    if is_cam:
        names = table["img_filename"].tolist()
        cam_dir = flight_dir / f"camera_{name}"
        image_paths = [None if (not isinstance(f, str) or not f.strip()) else cam_dir / f.strip()
                       for f in names]
        lab_dir = flight_dir / f"labels_{name}"
        if read_labels and lab_dir.is_dir():
            from gatepose.dataset.labels import read_labels as _read_labels
            labels = []
            present = {q.name for q in lab_dir.iterdir()}
            for p in image_paths:
                txt = None if p is None else Path(p.name).stem + ".txt"
                labels.append(_read_labels(lab_dir / txt, width, height) if txt in present else None)
    counts = int(np.sum(~valid))
    if counts:
        log.info("%s: %d MoCap dropout rows marked invalid", csv_path, counts)
    return Flight(name=name, timestamps_us=ts, T_w_b=T_w_b, valid=valid, gate_ids=np.asarray(gate_ids, int),
                  T_w_g_rigid=T_w_g, gate_markers=markers, image_paths=image_paths, labels=labels,
                  table=table, root=flight_dir)


# ------------------------------------------------------------------- static gates
def _robust_pose(T: np.ndarray) -> np.ndarray:
    """One pose (4, 4) from samples (N, 4, 4): median translation, mean rotation of inliers."""
    ok = np.all(np.isfinite(T.reshape(len(T), -1)), axis=1)
    if not np.any(ok):
        return np.full((4, 4), np.nan)
    T = T[ok]
    t_med = np.median(T[:, :3, 3], axis=0)
    d = np.linalg.norm(T[:, :3, 3] - t_med, axis=1)
    inl = d <= max(0.05, 3 * np.median(d))
    R = geo.average_rotations(geo.project_to_so3(T[inl, :3, :3]))
    return geo.se3(R, t_med)


def gate_poses(flight: Flight, source: str = "rigid-body") -> np.ndarray:
    """Static gate poses (G, 4, 4) ``T_w_g`` over the flight's valid rows.

    ``source="rigid-body"``: median translation and mean rotation of the rigid-body rows
    (outliers beyond 5 cm dropped); ``"markers"``: the pose of each marker's median
    position (:func:`gate_pose_from_markers`, normal signed along the rigid body's x).
    Rows where the drone's MoCap dropped out are ignored unless no other row has the gate.
    A gate never seen is NaN.
    """
    if source not in ("rigid-body", "markers"):
        raise ConfigError(f"gate source must be 'rigid-body' or 'markers', got {source!r}")
    out = np.full((flight.n_gates, 4, 4), np.nan)
    rows = flight.valid if np.any(flight.valid) else np.ones(len(flight), bool)
    for k in range(flight.n_gates):
        rigid = _robust_pose(flight.T_w_g_rigid[rows, k])
        if np.all(np.isnan(rigid)):
            rigid = _robust_pose(flight.T_w_g_rigid[:, k])
        if source == "rigid-body":
            out[k] = rigid
            continue
        m = flight.gate_markers[rows, k]
        m = m[np.all(np.isfinite(m.reshape(len(m), -1)), axis=1)]
        if len(m) == 0:
            m = flight.gate_markers[:, k]
            m = m[np.all(np.isfinite(m.reshape(len(m), -1)), axis=1)]
        if len(m) == 0:
            raise InputError(f"flight {flight.name}: gate {int(flight.gate_ids[k])} has no marker data "
                             f"(use gate source 'rigid-body')")
        out[k] = gate_pose_from_markers(np.median(m, axis=0), x_hint=rigid[:3, 0])
    return out


# -------------------------------------------------------------------------- writing
def _finite_diff(t_s: np.ndarray, x: np.ndarray) -> np.ndarray:
    """d x / d t (N, ...) by central differences (one-sided at the ends); NaN rows stay NaN."""
    if len(t_s) < 2:
        return np.zeros_like(x)
    return np.gradient(x, t_s, axis=0)


def _angular_velocity_body(t_s: np.ndarray, R: np.ndarray) -> np.ndarray:
    """Body-frame angular velocity (N, 3) rad/s of rotations R_w_b (N, 3, 3)."""
    n = len(R)
    w = np.zeros((n, 3))
    if n < 2:
        return w
    dR = np.swapaxes(R[:-1], 1, 2) @ R[1:]
    dt = np.diff(t_s)
    step = np.full((n - 1, 3), np.nan)
    good = np.all(np.isfinite(dR.reshape(n - 1, -1)), axis=1) & (dt > 0)
    step[good] = geo.matrix_to_axis_angle(dR[good]) / dt[good, None]
    w[:-1] = step
    w[1:-1] = 0.5 * (step[:-1] + step[1:])
    w[-1] = step[-1]
    return w


def build_table(name: str, timestamps_us: np.ndarray, T_w_b: np.ndarray, T_w_g_rigid: np.ndarray,
                gate_markers: np.ndarray | None, gate_ids: Sequence[int],
                img_filenames: Sequence[str] | None = None, extra: Mapping[str, Any] | None = None,
                with_image: bool = True):
    """A flight table (pandas DataFrame) with the released columns in the released order.

    Args:
        name: flight name (for messages).
        timestamps_us: (N,) int µs.
        T_w_b: (N, 4, 4) body poses (NaN rows = MoCap dropout, written as empty fields).
        T_w_g_rigid: (N, G, 4, 4) or static (G, 4, 4) gate rigid-body poses.
        gate_markers: (N, G, 4, 3) or (G, 4, 3) markers; None = derived from the rigid
            bodies with :func:`markers_from_gate_pose`.
        gate_ids: (G,) the ``i`` of ``gate{i}_*``.
        img_filenames: N JPEG names (default ``frame_{row:06d}.jpg``).
        extra: column -> value (N,) or scalar, overriding the derived or constant ones
            (IMU, thrust, RC channels, velocities, residuals, ...).
        with_image: include ``img_filename`` (False for the 500 Hz CSV).

    Velocities come from finite differences of the poses, the IMU from them (specific
    force in the body frame, gyro = body angular velocity); signals that cannot be
    derived (thrust, RC channels, aux, vbat) are plausible constants.
    """
    import pandas as pd

    ts = np.asarray(timestamps_us).astype(np.int64).reshape(-1)
    n = len(ts)
    T_w_b = np.asarray(T_w_b, dtype=float)
    gate_ids = [int(i) for i in gate_ids]
    g = len(gate_ids)
    if T_w_b.shape != (n, 4, 4):
        raise ValueError(f"{name}: T_w_b must be ({n}, 4, 4), got {T_w_b.shape}")
    T_g = np.asarray(T_w_g_rigid, dtype=float)
    if T_g.shape == (g, 4, 4):
        T_g = np.broadcast_to(T_g, (n, g, 4, 4))
    if T_g.shape != (n, g, 4, 4):
        raise ValueError(f"{name}: T_w_g_rigid must be ({n}, {g}, 4, 4) or ({g}, 4, 4), got {T_g.shape}")
    if gate_markers is None:
        M = markers_from_gate_pose(T_g)
    else:
        M = np.asarray(gate_markers, dtype=float)
        if M.shape == (g, 4, 3):
            M = np.broadcast_to(M, (n, g, 4, 3))
        if M.shape != (n, g, 4, 3):
            raise ValueError(f"{name}: gate_markers must be ({n}, {g}, 4, 3) or ({g}, 4, 3), got {M.shape}")
    t_s = (ts - ts[0]) / 1e6 if n else np.zeros(0)
    R = T_w_b[:, :3, :3]
    p = T_w_b[:, :3, 3]
    data: dict[str, Any] = {"elapsed_time": t_s, "timestamp": ts}
    if with_image:
        data["img_filename"] = (list(img_filenames) if img_filenames is not None
                                else [f"frame_{k:06d}.jpg" for k in range(n)])
        if len(data["img_filename"]) != n:
            raise ValueError(f"{name}: img_filenames must have {n} entries")
    v = _finite_diff(t_s, p)
    a_w = _finite_diff(t_s, v)
    w_b = _angular_velocity_body(t_s, R)
    f_b = np.einsum("nji,nj->ni", R, a_w + np.array([0.0, 0.0, _GRAVITY]))  # R^T (a + g)
    for k, ax in enumerate("xyz"):
        data[f"accel_{ax}"] = f_b[:, k]
    for k, ax in enumerate("xyz"):
        data[f"gyro_{ax}"] = w_b[:, k]
    for c in _THRUST + _RC + ["vbat"]:
        data[c] = _DEFAULTS[c]
    rpy = geo.matrix_to_rpy(R)
    for k, ax in enumerate("xyz"):
        data[f"drone_{ax}"] = p[:, k]
    for k, ax in enumerate(("roll", "pitch", "yaw")):
        data[f"drone_{ax}"] = rpy[:, k]
    for k, ax in enumerate("xyz"):
        data[f"drone_velocity_linear_{ax}"] = v[:, k]
    for k, ax in enumerate("xyz"):
        data[f"drone_velocity_angular_{ax}"] = w_b[:, k]
    data["drone_residual"] = np.where(np.isfinite(p[:, 0]), _DEFAULTS["drone_residual"], np.nan)
    rot = geo.rotation_to_column_major(R)
    for k in range(9):
        data[f"drone_rot[{k}]"] = rot[:, k]
    for gk, i in enumerate(gate_ids):
        Tg = T_g[:, gk]
        pre = f"gate{i}_int_"
        for k, ax in enumerate("xyz"):
            data[pre + ax] = Tg[:, k, 3]
        grpy = geo.matrix_to_rpy(Tg[:, :3, :3])
        for k, ax in enumerate(("roll", "pitch", "yaw")):
            data[pre + ax] = grpy[:, k]
        data[pre + "residual"] = np.where(np.isfinite(Tg[:, 0, 3]), _GATE_RESIDUAL, np.nan)
        grot = geo.rotation_to_column_major(Tg[:, :3, :3])
        for k in range(9):
            data[f"{pre}rot[{k}]"] = grot[:, k]
    for gk, i in enumerate(gate_ids):
        for j in range(4):
            for k, ax in enumerate("xyz"):
                data[f"gate{i}_marker{j + 1}_{ax}"] = M[:, gk, j, k]
    cols = column_order(gate_ids, with_image=with_image)
    if extra:
        for c, val in extra.items():
            if c not in cols:
                raise ValueError(f"{name}: extra column {c!r} is not a released column")
            data[c] = val
    return pd.DataFrame({c: (np.broadcast_to(data[c], (n,)) if np.ndim(data[c]) == 0 else data[c])
                         for c in cols})


def _atomic_to_csv(df, path: Path) -> None:
    with atomic_path(path) as tmp:
        df.to_csv(tmp, index=False)  # full float precision: a round trip is exact


# Columns of a read flight's table that write_flight keeps (everything it cannot derive).
_PASSTHROUGH = _IMU + _THRUST + _RC + ["vbat"] + [c for c in _DRONE if "velocity" in c or "residual" in c]


def write_flight(flight: Flight, out_root: str | Path, *, write_500hz: bool = True,
                 write_labels: bool = True, width: int = 640, height: int = 480) -> FlightLayout:
    """Write ``flight`` as ``out_root/<flight.name>/`` in the released layout.

    Writes the camera CSV (one row per frame), the 500 Hz CSV (poses interpolated at
    500 Hz over the valid rows, unless ``write_500hz=False``) and, when ``flight.labels``
    is set, one label TXT per frame with labels (``None`` entries are skipped). Images
    are not written: render them into ``layout.camera_dir`` under the names of the
    ``img_filename`` column (``flight.image_paths``' names, else ``frame_{row:06d}.jpg``).
    Signals the Flight does not hold are taken from ``flight.table`` when present
    (a read flight), else derived or constant (:func:`build_table`). Writes are atomic.
    """
    layout = FlightLayout.of(out_root, flight.name)
    layout.dir.mkdir(parents=True, exist_ok=True)
    layout.camera_dir.mkdir(exist_ok=True)
    n = len(flight)
    names = ([Path(p).name if p is not None else "" for p in flight.image_paths]
             if flight.image_paths else [f"frame_{k:06d}.jpg" for k in range(n)])
    extra = None
    if flight.table is not None:
        extra = {c: flight.table[c].to_numpy() for c in _PASSTHROUGH if c in flight.table.columns}
    markers = flight.gate_markers
    if not np.any(np.isfinite(markers)):
        markers = None
    df = build_table(flight.name, flight.timestamps_us, flight.T_w_b, flight.T_w_g_rigid, markers,
                     flight.gate_ids, img_filenames=names, extra=extra)
    _atomic_to_csv(df, layout.csv_cam)
    if write_500hz and n >= 2 and np.sum(flight.valid) >= 2:
        _write_500hz(flight, layout, markers)
    if write_labels and flight.labels is not None:
        from gatepose.dataset.labels import write_labels as _write_labels
        for name, labels in zip(names, flight.labels):
            if labels is not None and name:
                _write_labels(layout.label_path(name), labels, width, height)
    return layout


def _write_500hz(flight: Flight, layout: FlightLayout, markers: np.ndarray | None) -> None:
    ts = flight.timestamps_us
    t0, t1 = int(ts[flight.valid][0]), int(ts[flight.valid][-1])
    tq = np.arange(t0, t1 + 1, 2000, dtype=np.int64)  # 500 Hz
    T_b, _ = geo.interpolate_poses(tq.astype(float), ts.astype(float), flight.T_w_b, flight.valid)
    g = flight.n_gates
    if g:
        Tg = np.stack([_robust_pose(flight.T_w_g_rigid[:, k]) for k in range(g)])
        M = None if markers is None else np.nanmedian(markers, axis=0)
    else:
        Tg, M = np.zeros((0, 4, 4)), None
    df = build_table(flight.name, tq, T_b, Tg, M, flight.gate_ids, with_image=False)
    _atomic_to_csv(df, layout.csv_500hz)


# ------------------------------------------------------------------ calibration
_FLIGHT_RE = re.compile(r"flight-(\d+)([ap])-", re.IGNORECASE)


def extrinsics_key_for(flight_name: str) -> str:
    """Rotation key of ``drone_to_camera.json`` for a flight name.

    A piloted flight (``flight-03p-ellipse``, or ``piloted`` in the name) -> ``piloted``;
    else ``trackRATM``, ``lemniscate`` or ``ellipse`` by the name. ConfigError otherwise.
    """
    s = str(flight_name)
    m = _FLIGHT_RE.search(s)
    if (m and m.group(2).lower() == "p") or "piloted" in s.lower():
        return "piloted"
    low = s.lower()
    if "trackratm" in low:
        return "trackRATM"
    if "lemniscate" in low:
        return "lemniscate"
    if "ellipse" in low:
        return "ellipse"
    raise ConfigError(f"cannot tell the extrinsics key from flight name {s!r}: "
                      f"name one of {', '.join(EXTRINSICS_KEYS)} (--extrinsics-key)")


def load_T_b_c(path: str | Path | None = None, flight_name: str | None = None,
               key: str | None = None) -> np.ndarray:
    """Camera-to-body transform ``T_b_c`` (4, 4) from ``drone_to_camera.json``.

    ``path`` defaults to the packaged copy of the dataset's file. The rotation key is
    ``key`` if given, else chosen from ``flight_name`` (:func:`extrinsics_key_for`), else
    ``ellipse``. The quaternion (w, x, y, z) maps camera (RDF) vectors to the body (FLU):
    ``R_b_c``; the translation is the camera's position in the body frame (m).
    """
    if path is None:
        ref = resources.files("gatepose") / "data" / "calibration" / "drone_to_camera.json"
        with resources.as_file(ref) as p:
            return load_T_b_c(p, flight_name, key)
    path = Path(path)
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise InputError(f"{path}: extrinsics file not found") from None
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        raise InputError(f"{path}: not valid JSON ({e})") from None
    if key is None:
        key = extrinsics_key_for(flight_name) if flight_name else "ellipse"
    try:
        tr = data["translation"]
        rot = data["rotation"]
    except (KeyError, TypeError):
        raise InputError(f"{path}: needs 'translation' and 'rotation' fields") from None
    if not isinstance(rot, dict) or key not in rot:
        have = sorted(rot) if isinstance(rot, dict) else []
        raise ConfigError(f"{path}: no rotation key {key!r} (has {', '.join(have)})")
    try:
        t = np.array([float(tr[a]) for a in "xyz"])
        q = np.array([float(rot[key][a]) for a in "wxyz"])
    except (KeyError, TypeError, ValueError) as e:
        raise InputError(f"{path}: field {e} missing or not a number under translation/rotation.{key}") from None
    if not (np.all(np.isfinite(t)) and np.all(np.isfinite(q))) or np.linalg.norm(q) < 1e-9:
        raise InputError(f"{path}: rotation.{key} / translation must be finite and non-zero")
    return geo.se3(geo.quat_wxyz_to_matrix(q), t)


def camera_preset_for(flight_name: str) -> str:
    """Camera preset name for a flight: ellipse/lemniscate -> ``tii-ellipse-lemniscate``,
    trackRATM -> ``tii-trackRATM-autonomous`` or ``-piloted``. ConfigError otherwise."""
    low = str(flight_name).lower()
    if "trackratm" in low:
        return "tii-trackRATM-piloted" if extrinsics_key_for(flight_name) == "piloted" else "tii-trackRATM-autonomous"
    if "ellipse" in low or "lemniscate" in low:
        return "tii-ellipse-lemniscate"
    raise ConfigError(f"cannot tell the camera from flight name {flight_name!r}: pass a calibration (--camera)")


def camera_for_flight(flight_name: str):
    """The built-in :class:`gatepose.camera.Camera` matching a flight's name."""
    from gatepose.camera import Camera

    return Camera.preset(camera_preset_for(flight_name))
