"""Label a TII flight folder from its MoCap: one YOLO-pose TXT per valid frame plus a COCO
keypoints JSON (:func:`label_flight`), with :func:`gatepose.labelling.projection.project_flight`.
"""

from __future__ import annotations

import os
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from gatepose.camera import Camera
from gatepose.errors import ConfigError, InputError
from gatepose.labelling.projection import ProjectionConfig, project_flight

__all__ = ["label_flight", "LabelConfig", "LabelResult"]


@dataclass
class LabelResult:
    """What :func:`label_flight` wrote and counted."""

    flight: str
    out_dir: Path
    coco_path: Path | None
    frames: int
    labelled: int
    skipped_invalid: int
    skipped_no_image: int
    dropouts_nan: int
    dropouts_frozen: int
    gates: int
    gates_seen_from_behind: int
    corners_v0: int
    corners_v1: int
    corners_v2: int
    camera: str
    extrinsics_key: str | None
    gate_source: str
    time_offset_s: float
    seconds: float
    projection_seconds: float = field(default=0.0)
    mocap_smoothing_ms: float = field(default=0.0)

    def to_dict(self) -> dict:
        from dataclasses import asdict

        d = asdict(self)
        d["out_dir"] = str(self.out_dir)
        d["coco_path"] = None if self.coco_path is None else str(self.coco_path)
        return d

    def summary(self) -> str:
        return (f"{self.flight}: labelled {self.labelled}/{self.frames} frames "
                f"({self.skipped_invalid} MoCap dropouts skipped: {self.dropouts_nan} NaN, "
                f"{self.dropouts_frozen} frozen; {self.skipped_no_image} without image), "
                f"{self.gates} gates ({self.gates_seen_from_behind} from behind), corners "
                f"v2={self.corners_v2} v1={self.corners_v1} v0={self.corners_v0}; "
                f"camera {self.camera}, labels in {self.out_dir}"
                + (f", COCO {self.coco_path}" if self.coco_path else "")
                + f" [{self.seconds:.2f} s]")


def _camera_from(camera: Any, flight_name: str) -> Camera:
    from gatepose.camera import CameraError
    from gatepose.dataset.tii import camera_for_flight

    if isinstance(camera, Camera):
        return camera
    try:
        if camera is None:
            return camera_for_flight(flight_name)
        return Camera.from_file(camera)
    except CameraError as e:
        raise InputError(str(e)) from None


@dataclass(frozen=True)
class LabelConfig:
    """How :func:`label_flight` labels a flight folder (YAML-loadable with ``load_config``).

    Attributes:
        projection: the projection settings (:class:`ProjectionConfig`).
        extrinsics_path: ``drone_to_camera.json`` for a ``T_b_c`` of None (None: the
            packaged copy).
        extrinsics_key: its rotation key (None: from the flight's name).
        csv: the flight CSV's stem.
        write_coco: write the COCO keypoints JSON too.
    """

    projection: ProjectionConfig = field(default_factory=ProjectionConfig)
    extrinsics_path: str | None = None
    extrinsics_key: str | None = None
    csv: str = "cam_ts_sync"
    write_coco: bool = True


def label_flight(flight_dir: str | Path, out_dir: str | Path | None = None, camera: Camera | str | Path | None = None,
                 T_b_c: np.ndarray | None = None, config: LabelConfig | None = None, *,
                 coco_path: str | Path | None = None, overwrite: bool = False) -> LabelResult:
    """Label a flight folder: one YOLO-pose TXT per valid frame plus a COCO keypoints JSON.

    Args:
        flight_dir: a TII flight folder.
        out_dir: where the TXTs go (default ``<flight>/label_<flight>/``, the layout's place).
        camera: a Camera, a calibration file (JSON/NPZ), or None for the preset matching
            the flight's name (:func:`gatepose.dataset.tii.camera_for_flight`).
        T_b_c: (4, 4), or None to load ``config.extrinsics_path`` (default: the packaged
            ``drone_to_camera.json``) with ``config.extrinsics_key`` (default from the name).
        config: the labelling settings (default ``LabelConfig()``).
        coco_path: the COCO JSON (default ``<out_dir>/../<flight>_coco_keypoints.json``).
        overwrite: without ``out_dir``, the flight's own ``label_<flight>/`` (or an existing
            ``labels_<flight>/``) is replaced only
            with this (ConfigError otherwise: they may be the only truth labels); the TXTs of
            frames this run does not label (dropouts) are removed, so one folder holds one
            label source.

    Frames with a MoCap dropout (or outside the pose range with a time offset) and rows
    without an image get no TXT (counted); a valid frame with no gate gets an empty TXT.
    """
    from tqdm import tqdm

    from gatepose.dataset.coco import write_coco_keypoints
    from gatepose.dataset.labels import atomic_write_text, format_label_line
    from gatepose.dataset.tii import FlightLayout, dropout_counts, extrinsics_key_for, load_T_b_c, read_flight

    t0 = time.perf_counter()
    cfg = config if config is not None else LabelConfig()
    flight_dir = Path(flight_dir)
    if not flight_dir.is_dir():
        raise InputError(f"{flight_dir}: not a flight folder")
    flight = read_flight(flight_dir, csv=cfg.csv, read_labels=False)
    layout = FlightLayout.from_dir(flight_dir)
    if out_dir is None and not overwrite and layout.labels_dir.is_dir():
        n_old = sum(1 for _ in layout.labels_dir.glob("*.txt"))
        if n_old:
            raise ConfigError(f"{layout.labels_dir}: holds {n_old} labels already (the flight's own; "
                              "they may be its truth); pass --out DIR to write elsewhere, or "
                              "--overwrite to replace them all")
    cam = _camera_from(camera, flight.name)
    key = None
    if T_b_c is None:
        key = cfg.extrinsics_key if cfg.extrinsics_key is not None else extrinsics_key_for(flight.name)
        T_b_c = load_T_b_c(cfg.extrinsics_path, flight.name, key)
    tp = time.perf_counter()
    proj = project_flight(flight, cam, T_b_c, cfg.projection)
    tp = time.perf_counter() - tp
    out = Path(out_dir) if out_dir is not None else layout.labels_dir
    out.mkdir(parents=True, exist_ok=True)
    has_img = np.array([p is not None for p in flight.image_paths] if flight.image_paths else [False] * len(flight))
    write = proj.frame_ok & has_img
    images, per_image = [], []
    written: set[str] = set()
    cam_dir_name = layout.camera_dir.name
    out_s = os.fspath(out)  # plain strings in the per-frame loop (pathlib costs ~0.1 ms a call)
    for i in tqdm(np.flatnonzero(write), desc=f"label {flight.name}", unit="frame", disable=None, leave=False):
        name = flight.image_paths[i].name
        text = "".join(format_label_line(lb, cam.width, cam.height) + "\n" for lb in proj.labels[i])
        atomic_write_text(os.path.join(out_s, name.rsplit(".", 1)[0] + ".txt"), text)
        written.add(name.rsplit(".", 1)[0] + ".txt")
        images.append({"id": int(i) + 1, "file_name": f"{cam_dir_name}/{name}"})
        per_image.append(proj.labels[i])
    if overwrite and out_dir is None:  # no label of an earlier source survives beside the new ones
        for old in out.glob("*.txt"):
            if old.name not in written:
                old.unlink()
    cpath = None
    if cfg.write_coco:
        cpath = Path(coco_path) if coco_path is not None else out.parent / f"{flight.name}_coco_keypoints.json"
        write_coco_keypoints(cpath, images, per_image, cam.width, cam.height)
    k = proj.kept & write[:, None]
    v = proj.visibility[k]
    dc = dropout_counts(flight)
    return LabelResult(
        flight=flight.name, out_dir=out, coco_path=cpath, frames=len(flight), labelled=int(write.sum()),
        skipped_invalid=int(np.sum(~proj.frame_ok)), skipped_no_image=int(np.sum(proj.frame_ok & ~has_img)),
        dropouts_nan=dc.nan, dropouts_frozen=dc.frozen, gates=int(k.sum()),
        gates_seen_from_behind=int(np.sum(proj.behind & k)), corners_v0=int(np.sum(v == 0)),
        corners_v1=int(np.sum(v == 1)), corners_v2=int(np.sum(v == 2)), camera=cam.name or "custom",
        extrinsics_key=key, gate_source=cfg.projection.gate_source,
        time_offset_s=float(cfg.projection.time_offset_s),
        seconds=time.perf_counter() - t0, projection_seconds=tp,
        mocap_smoothing_ms=float(cfg.projection.mocap_smoothing_ms))
