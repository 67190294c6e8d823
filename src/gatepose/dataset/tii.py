"""Read and write flights of the TII "Race Against the Machine" dataset.

Layout of one flight: :mod:`gatepose.dataset.tii_layout` (``docs/dataset.md``;
``../shared/spec/tii-dataset.md``). Labels are read from ``label_<name>/`` (as released,
and as TII's scripts read them) or ``labels_<name>/`` (the README's spelling). The table
builder is :mod:`gatepose.dataset.tii_table`, the calibration lookup
:mod:`gatepose.dataset.tii_calib`, the per-sensor ``csv_raw/`` streams and their
synchronisation :mod:`gatepose.dataset.tii_raw`; all re-exported here.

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

import logging
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from gatepose.atomic import atomic_path
from gatepose import geometry as geo
from gatepose.containers import Flight
from gatepose.errors import ConfigError, InputError
from gatepose.dataset.tii_calib import (EXTRINSICS_KEYS, camera_for_flight, camera_preset_for,
                                        extrinsics_key_for, load_T_b_c)
from gatepose.dataset.tii_layout import CAM_SUFFIX, HZ_SUFFIX, LABEL_DIR_PREFIXES, FlightLayout, frame_filename
from gatepose.dataset.tii_table import (DRONE_COLUMNS, IMU_COLUMNS, RC_COLUMNS, THRUST_COLUMNS, TableColumns,
                                        build_table, column_order, gate_marker_columns,
                                        markers_from_gate_pose, nearest_names)

__all__ = [
    "FlightLayout", "read_flight", "write_flight", "build_table", "TableColumns", "gate_poses", "gate_pose_from_markers",
    "markers_from_gate_pose", "dropout_counts", "DropoutCounts", "extrinsics_key_for", "load_T_b_c",
    "camera_for_flight", "camera_preset_for", "column_order", "detect_gate_ids", "EXTRINSICS_KEYS",
    "frame_filename",
]

log = logging.getLogger(__name__)


# ------------------------------------------------------------------- gate geometry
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
        for suffix in (CAM_SUFFIX, HZ_SUFFIX):
            if name.endswith(suffix):
                return path, name[: -len(suffix)], suffix == CAM_SUFFIX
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
        read_labels: read ``label_<name>/<stem>.txt`` (or ``labels_<name>/``) per row
            (None where there is none); with neither folder, ``labels`` is None and a
            warning names the folders tried.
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
        mc = gate_marker_columns(i)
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
        mc = gate_marker_columns(i)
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
        if read_labels:
            labels = _read_flight_labels(flight_dir, name, image_paths, width, height)
    counts = int(np.sum(~valid))
    if counts:
        log.info("%s: %d MoCap dropout rows marked invalid", csv_path, counts)
    return Flight(name=name, timestamps_us=ts, T_w_b=T_w_b, valid=valid, gate_ids=np.asarray(gate_ids, int),
                  T_w_g_rigid=T_w_g, gate_markers=markers, image_paths=image_paths, labels=labels,
                  table=table, root=flight_dir)


def _read_flight_labels(flight_dir: Path, name: str, image_paths: list, width: int,
                        height: int) -> list | None:
    """Per image, its labels (None where it has no TXT); None when no label folder exists."""
    from gatepose.dataset.labels import read_labels as _read_labels

    tried = [flight_dir / f"{p}{name}" for p in LABEL_DIR_PREFIXES]
    lab_dir = next((d for d in tried if d.is_dir()), None)
    if lab_dir is None:
        log.warning("%s: no label folder (tried %s): the flight is read without labels", flight_dir,
                    ", ".join(f"{d.name}/" for d in tried))
        return None
    present = {q.name for q in lab_dir.iterdir()}
    out = []
    for p in image_paths:
        txt = None if p is None else Path(p.name).stem + ".txt"
        out.append(_read_labels(lab_dir / txt, width, height) if txt in present else None)
    return out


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


def _atomic_to_csv(df, path: Path) -> None:
    with atomic_path(path) as tmp:
        df.to_csv(tmp, index=False)  # full float precision: a round trip is exact


# Columns of a read flight's table that write_flight keeps (everything it cannot derive).
_PASSTHROUGH = IMU_COLUMNS + THRUST_COLUMNS + RC_COLUMNS + ["vbat"] + [c for c in DRONE_COLUMNS if "velocity" in c or "residual" in c]


def write_flight(flight: Flight, out_root: str | Path, *, write_500hz: bool = True,
                 write_labels: bool = True, width: int = 640, height: int = 480) -> FlightLayout:
    """Write ``flight`` as ``out_root/<flight.name>/`` in the released layout.

    Writes the camera CSV (one row per frame), the 500 Hz CSV (poses interpolated at
    500 Hz over the valid rows, unless ``write_500hz=False``) and, when ``flight.labels``
    is set, one label TXT per frame with labels (``None`` entries are skipped). Images
    are not written: render them into ``layout.camera_dir`` under the names of the
    ``img_filename`` column (``flight.image_paths``' names, else the released
    ``{row:05d}_{timestamp}.jpg``); the 500 Hz CSV names each row's nearest frame.
    Signals the Flight does not hold are taken from ``flight.table`` when present
    (a read flight), else derived or constant (:func:`build_table`). Writes are atomic.
    """
    layout = FlightLayout.of(out_root, flight.name)
    layout.dir.mkdir(parents=True, exist_ok=True)
    layout.camera_dir.mkdir(exist_ok=True)
    n = len(flight)
    names = ([Path(p).name if p is not None else "" for p in flight.image_paths]
             if flight.image_paths else [frame_filename(k, t) for k, t in enumerate(flight.timestamps_us)])
    extra = None
    if flight.table is not None:
        extra = {c: flight.table[c].to_numpy() for c in _PASSTHROUGH if c in flight.table.columns}
    markers = flight.gate_markers
    if not np.any(np.isfinite(markers)):
        markers = None
    df = build_table(flight.name, flight.timestamps_us, flight.T_w_b, flight.T_w_g_rigid, markers,
                     flight.gate_ids, TableColumns(img_filenames=names, extra=extra))
    _atomic_to_csv(df, layout.csv_cam)
    if write_500hz and n >= 2 and np.sum(flight.valid) >= 2:
        _write_500hz(flight, layout, markers, names)
    if write_labels and flight.labels is not None:
        from gatepose.dataset.labels import write_labels as _write_labels
        for name, labels in zip(names, flight.labels):
            if labels is not None and name:
                _write_labels(layout.label_path(name), labels, width, height)
    return layout


def _write_500hz(flight: Flight, layout: FlightLayout, markers: np.ndarray | None,
                 names: Sequence[str]) -> None:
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
    columns = TableColumns(img_filenames=nearest_names(tq, ts, names))
    df = build_table(flight.name, tq, T_b, Tg, M, flight.gate_ids, columns)
    _atomic_to_csv(df, layout.csv_500hz)


