"""Typed containers, one per concept of the pipeline, with shapes checked when built.

| container    | holds                                                                  |
| ------------ | ---------------------------------------------------------------------- |
| `GateLabel`  | `box_xywh` (4,) px, `corners_px` (4, 2), `visibility` (4,) in {0, 1, 2} |
| `Detection`  | `box_xyxy` (4,) px, `score`, `corners_px` (4, 2), `corner_conf` (4,)    |
| `GatePose`   | `T_c_g` (4, 4), reprojection error (px), `ok`, `reason`, `border_px`    |
| `MapGate`    | `T_w_g` (4, 4), `hits`                                                  |
| `Flight`     | one flight of the TII dataset (or a simulated one)                      |

Pixels follow OpenCV (pixel centres at integer coordinates). Corner order is tl, tr, br,
bl as seen in the image. Containers are frozen; their arrays are read-only copies.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["GateLabel", "Detection", "GatePose", "MapGate", "Flight"]


def _arr(value: Any, shape: tuple, name: str, owner: str, dtype=float) -> np.ndarray:
    a = np.array(value, dtype=dtype)  # a copy, never a view of the caller's array
    if a.shape != shape:
        raise ValueError(f"{owner}.{name} must have shape {shape}, got {a.shape}")
    a.setflags(write=False)
    return a


def _set(obj: Any, name: str, value: Any) -> None:
    object.__setattr__(obj, name, value)


@dataclass(frozen=True)
class GateLabel:
    """One gate's label in one image (the YOLO-pose line's content, in pixels).

    ``box_xywh`` is (cx, cy, w, h) in pixels; ``corners_px`` (4, 2) the inner corners tl,
    tr, br, bl as seen in the image; ``visibility`` (4,) COCO flags: 0 outside the image
    (coordinates then 0), 1 occluded, 2 visible. ``gate_id`` names the MoCap gate it
    came from (-1 when unknown, e.g. labels read from TXT).
    """

    box_xywh: np.ndarray
    corners_px: np.ndarray
    visibility: np.ndarray
    gate_id: int = -1
    class_id: int = 0

    def __post_init__(self) -> None:
        _set(self, "box_xywh", _arr(self.box_xywh, (4,), "box_xywh", "GateLabel"))
        _set(self, "corners_px", _arr(self.corners_px, (4, 2), "corners_px", "GateLabel"))
        vis = _arr(self.visibility, (4,), "visibility", "GateLabel", dtype=int)
        if not np.all((vis >= 0) & (vis <= 2)):  # int array: same as isin (0, 1, 2), 20x faster
            raise ValueError(f"GateLabel.visibility must be in {{0, 1, 2}}, got {vis.tolist()}")
        _set(self, "visibility", vis)
        if not np.all(np.isfinite(self.box_xywh)) or not np.all(np.isfinite(self.corners_px)):
            raise ValueError("GateLabel values must be finite")

    @property
    def box_xyxy(self) -> np.ndarray:
        """Box as (x1, y1, x2, y2) pixels (4,)."""
        cx, cy, w, h = self.box_xywh
        return np.array([cx - w / 2, cy - h / 2, cx + w / 2, cy + h / 2])

    @property
    def n_visible(self) -> int:
        """Corners with visibility > 0 (labelled in the image)."""
        return int(np.sum(self.visibility > 0))


@dataclass(frozen=True)
class Detection:
    """A detector output in original-image pixels.

    ``box_xyxy`` (4,), ``score`` in [0, 1], ``corners_px`` (4, 2) tl, tr, br, bl,
    ``corner_conf`` (4,) in [0, 1] (the pose head's visibility score per corner), and
    ``corner_quality`` (4,) filled by refinement (NaN when not refined).
    """

    box_xyxy: np.ndarray
    score: float
    corners_px: np.ndarray
    corner_conf: np.ndarray
    corner_quality: np.ndarray = field(default_factory=lambda: np.full(4, np.nan))
    class_id: int = 0

    def __post_init__(self) -> None:
        _set(self, "box_xyxy", _arr(self.box_xyxy, (4,), "box_xyxy", "Detection"))
        _set(self, "corners_px", _arr(self.corners_px, (4, 2), "corners_px", "Detection"))
        _set(self, "corner_conf", _arr(self.corner_conf, (4,), "corner_conf", "Detection"))
        _set(self, "corner_quality", _arr(self.corner_quality, (4,), "corner_quality", "Detection"))
        _set(self, "score", float(self.score))

    def with_corners(self, corners_px: np.ndarray, corner_quality: np.ndarray) -> "Detection":
        """A copy with refined corners (4, 2) and their quality (4,)."""
        return Detection(self.box_xyxy, self.score, corners_px, self.corner_conf, corner_quality,
                         self.class_id)

    def to_dict(self) -> dict:
        return {"box_xyxy": self.box_xyxy.tolist(), "score": self.score,
                "corners_px": self.corners_px.tolist(), "corner_conf": self.corner_conf.tolist(),
                "corner_quality": [None if np.isnan(q) else float(q) for q in self.corner_quality]}


@dataclass(frozen=True)
class GatePose:
    """A gate pose in the camera frame from PnP.

    ``T_c_g`` (4, 4) maps gate-frame points to the camera frame;
    ``reprojection_error_px`` is the RMS corner reprojection error; ``ok`` is False for a
    rejected pose, with ``reason`` saying why (then ``T_c_g`` is NaN). ``border_px`` is how
    near its corners come to the image border (px, the smallest of x, y, W - 1 - x and
    H - 1 - y over the 4 corners; inf when unknown): a gate cut off by the image edge
    still gets 4 corners from the detector, the unseen ones put at or near the edge.
    """

    T_c_g: np.ndarray
    reprojection_error_px: float = float("nan")
    ok: bool = True
    reason: str = ""
    border_px: float = float("inf")

    def __post_init__(self) -> None:
        _set(self, "T_c_g", _arr(self.T_c_g, (4, 4), "T_c_g", "GatePose"))
        _set(self, "reprojection_error_px", float(self.reprojection_error_px))
        _set(self, "border_px", float(self.border_px))
        if self.ok and not np.all(np.isfinite(self.T_c_g)):
            raise ValueError("GatePose.T_c_g must be finite when ok")

    @classmethod
    def rejected(cls, reason: str) -> "GatePose":
        """A rejected pose (NaN transform) with its reason."""
        return cls(np.full((4, 4), np.nan), float("nan"), ok=False, reason=reason)

    @property
    def distance_m(self) -> float:
        """Distance from the camera to the gate centre (m)."""
        return float(np.linalg.norm(self.T_c_g[:3, 3]))


@dataclass(frozen=True)
class MapGate:
    """A gate of the track map: pose ``T_w_g`` (4, 4) in the world frame and its hit count."""

    T_w_g: np.ndarray
    hits: int

    def __post_init__(self) -> None:
        _set(self, "T_w_g", _arr(self.T_w_g, (4, 4), "T_w_g", "MapGate"))
        _set(self, "hits", int(self.hits))


@dataclass(frozen=True, eq=False)
class Flight:
    """One flight: drone poses per row, gate poses per row, images and labels.

    Rows are the CSV's rows (camera timestamps for ``*_cam_ts_sync.csv``). ``G`` gates,
    named by ``gate_ids`` (the ``i`` of ``gate{i}_*`` columns; any number of gates).

    Attributes:
        name: flight name, e.g. ``flight-06a-ellipse``.
        timestamps_us: (N,) int64 µs.
        T_w_b: (N, 4, 4) MoCap body pose per row (NaN where the MoCap dropped out).
        valid: (N,) bool, False for MoCap dropouts (NaN or frozen rows).
        gate_ids: (G,) int.
        T_w_g_rigid: (N, G, 4, 4) each gate's rigid-body pose per row.
        gate_markers: (N, G, 4, 3) each gate's 4 MoCap markers per row (NaN if absent).
        image_paths: N paths (or None per row when a row has no image).
        labels: per row, the list of labels read from the label TXT (None if not read).
        table: the raw CSV as a pandas DataFrame (columns in file order), or None.
        root: the flight folder, or None for an in-memory flight.
    """

    name: str
    timestamps_us: np.ndarray
    T_w_b: np.ndarray
    valid: np.ndarray
    gate_ids: np.ndarray
    T_w_g_rigid: np.ndarray
    gate_markers: np.ndarray
    image_paths: list = field(default_factory=list)
    labels: list | None = None
    table: Any = None
    root: Path | None = None

    def __post_init__(self) -> None:
        ts = np.asarray(self.timestamps_us).astype(np.int64)
        n = ts.shape[0]
        if ts.ndim != 1:
            raise ValueError(f"Flight.timestamps_us must be (N,), got {ts.shape}")
        gids = np.asarray(self.gate_ids, dtype=int).reshape(-1)
        g = gids.shape[0]
        ts.setflags(write=False)
        _set(self, "timestamps_us", ts)
        _set(self, "gate_ids", _arr(gids, (g,), "gate_ids", "Flight", dtype=int))
        _set(self, "T_w_b", _arr(self.T_w_b, (n, 4, 4), "T_w_b", "Flight"))
        _set(self, "valid", _arr(self.valid, (n,), "valid", "Flight", dtype=bool))
        _set(self, "T_w_g_rigid", _arr(self.T_w_g_rigid, (n, g, 4, 4), "T_w_g_rigid", "Flight"))
        _set(self, "gate_markers", _arr(self.gate_markers, (n, g, 4, 3), "gate_markers", "Flight"))
        paths = list(self.image_paths) if self.image_paths is not None else []
        if paths and len(paths) != n:
            raise ValueError(f"Flight.image_paths must have {n} entries, got {len(paths)}")
        _set(self, "image_paths", paths)
        if self.labels is not None and len(self.labels) != n:
            raise ValueError(f"Flight.labels must have {n} entries, got {len(self.labels)}")

    def __len__(self) -> int:
        return int(self.timestamps_us.shape[0])

    @property
    def n_gates(self) -> int:
        return int(self.gate_ids.shape[0])

    @property
    def times_s(self) -> np.ndarray:
        """(N,) seconds since the first row."""
        return (self.timestamps_us - self.timestamps_us[0]) / 1e6 if len(self) else np.zeros(0)
