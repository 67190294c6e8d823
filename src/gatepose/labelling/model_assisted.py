"""Model-assisted labels: run the detector (+ edge refinement) over a flight's images.

For real images without good labels (no MoCap, a bad time offset, a gate that moved),
the trained network finds the gates and :func:`gatepose.runtime.refine.refine_detection`
puts its corners on the image's edges at full resolution; the result is written as the
dataset's YOLO-pose TXT labels (``gatepose.dataset.labels.write_labels``), one per image,
same stem. Resumable (existing TXTs are kept unless ``overwrite``), atomic writes.

Visibility of a corner: 0 outside the image, 2 when the network's corner confidence is
at least ``kpt_conf``, else 1 (the pose head's visibility score says "occluded").
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Sequence

import numpy as np

from gatepose.containers import Detection, GateLabel
from gatepose.errors import ConfigError, InputError

__all__ = ["ModelLabelResult", "detections_to_labels", "label_images_with_model", "label_flight_with_model",
           "IMAGE_SUFFIXES"]

IMAGE_SUFFIXES = (".jpg", ".jpeg", ".png")


@dataclass
class ModelLabelResult:
    """What :func:`label_flight_with_model` wrote."""

    flight_dir: str
    labels_dir: str
    model: str
    refine: str
    n_images: int = 0
    n_written: int = 0
    n_skipped_existing: int = 0
    n_unreadable: int = 0
    n_gates: int = 0
    n_corners_refined: int = 0
    n_corners: int = 0
    seconds: float = 0.0
    files: list = field(default_factory=list, repr=False)

    def to_dict(self) -> dict:
        d = dict(self.__dict__)
        d.pop("files")
        return d

    def summary(self) -> str:
        ref = (f", {self.n_corners_refined}/{self.n_corners} corners refined" if self.refine != "none" else "")
        return (f"{self.labels_dir}: {self.n_written} label files written ({self.n_skipped_existing} kept, "
                f"{self.n_unreadable} unreadable images), {self.n_gates} gates{ref}, "
                f"model {self.model}, refine {self.refine}, {self.seconds:.1f} s")


def detections_to_labels(detections: Sequence[Detection], width: int = 640, height: int = 480,
                         kpt_conf: float = 0.5) -> list[GateLabel]:
    """Detections (pixels) -> :class:`GateLabel` s for the label TXT.

    Box: the detection's ``box_xyxy`` clipped to the image, as (cx, cy, w, h) px.
    Corners: as detected (refined); visibility 0 outside ``[0, width) x [0, height)`` (or
    non-finite), 2 with ``corner_conf >= kpt_conf``, else 1.
    """
    out = []
    for d in detections:
        x1, y1, x2, y2 = np.asarray(d.box_xyxy, float)
        x1, x2 = np.clip([x1, x2], 0, width)
        y1, y2 = np.clip([y1, y2], 0, height)
        if not (x2 > x1 and y2 > y1):
            continue
        c = np.asarray(d.corners_px, float)
        inside = np.all(np.isfinite(c), axis=1) & (c[:, 0] >= 0) & (c[:, 0] < width) \
            & (c[:, 1] >= 0) & (c[:, 1] < height)
        vis = np.where(inside, np.where(np.asarray(d.corner_conf) >= kpt_conf, 2, 1), 0)
        corners = np.where(inside[:, None], c, 0.0)
        out.append(GateLabel(np.array([(x1 + x2) / 2, (y1 + y2) / 2, x2 - x1, y2 - y1]), corners, vis,
                             class_id=int(d.class_id)))
    return out


def _list_images(folder: Path) -> list[Path]:
    return sorted(p for p in folder.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES)


def label_images_with_model(images: Sequence[Path], labels_dir: str | Path, detector, camera,
                            gate_model=None, refine: str = "edge", kpt_conf: float = 0.5,
                            overwrite: bool = False, refine_config=None, progress: bool = False,
                            result: ModelLabelResult | None = None) -> ModelLabelResult:
    """Label ``images`` into ``labels_dir`` (``<stem>.txt``) with ``detector.detect``.

    Args:
        images: image paths (any size; the camera model must match).
        detector: object with ``detect(image_bgr) -> list[Detection]`` (e.g. GateDetector).
        camera: :class:`gatepose.camera.Camera` of the images (used by refinement).
        refine: a mode of :data:`gatepose.runtime.refiners.REFINE_MODES` (``"edge"``,
            ``"crop"``, ``"crop+edge"`` or ``"none"``).
    """
    import cv2

    from gatepose.dataset.labels import write_labels

    from gatepose.runtime.refiners import REFINE_MODES, make_refiner

    if refine not in REFINE_MODES:
        raise ConfigError(f"refine must be one of {list(REFINE_MODES)}, got {refine!r}")
    res = result or ModelLabelResult("", str(labels_dir), "detector", refine)
    labels_dir = Path(labels_dir)
    labels_dir.mkdir(parents=True, exist_ok=True)
    refine_fn = make_refiner(refine, camera, gate_model, edge_config=refine_config) if refine != "none" else None
    it = images
    if progress:
        from tqdm import tqdm

        it = tqdm(images, desc="label model", unit="img")
    for path in it:
        res.n_images += 1
        out = labels_dir / (Path(path).stem + ".txt")
        if out.exists() and not overwrite:
            res.n_skipped_existing += 1
            continue
        img = cv2.imread(str(path), cv2.IMREAD_COLOR)
        if img is None:
            res.n_unreadable += 1
            continue
        dets = detector.detect(img)
        if refine_fn is not None:
            dets = refine_fn(img, dets)
            for d in dets:
                res.n_corners += 4
                res.n_corners_refined += int(np.sum(np.nan_to_num(d.corner_quality) > 0))
        labels = detections_to_labels(dets, img.shape[1], img.shape[0], kpt_conf)
        write_labels(out, labels, img.shape[1], img.shape[0])
        res.n_written += 1
        res.n_gates += len(labels)
        res.files.append(str(out))
    return res


def label_flight_with_model(flight_dir: str | Path, model: str | Path | None = None, *, detector=None,
                            refine: str = "edge", out_dir: str | Path | None = None, conf: float = 0.25,
                            kpt_conf: float = 0.5, imgsz: int | None = None, overwrite: bool = False,
                            camera=None, gate_model=None, progress: bool = False) -> ModelLabelResult:
    """Model-assisted labels for every image of a TII flight folder.

    Args:
        flight_dir: flight folder; images are read from ``camera_<flight>/``.
        model: exported detector (``.onnx`` / ``.xml``) for
            :class:`gatepose.runtime.detector.GateDetector` (or pass ``detector``).
        refine: ``"edge"`` (default) or ``"none"``.
        out_dir: label folder (default: the flight's ``labels_<flight>/``).
        conf, imgsz: detector score threshold and input size (None: the model's).
        kpt_conf: corner confidence for visibility 2 (else 1).
        overwrite: rewrite existing label files (default: keep them; resumable).
        camera: :class:`Camera` (default: the built-in calibration for the flight name).
    """
    from gatepose.dataset.tii import FlightLayout, camera_for_flight

    t0 = time.perf_counter()
    layout = FlightLayout.from_dir(flight_dir)
    if not layout.dir.is_dir():
        raise InputError(f"{flight_dir}: not a folder")
    img_dir = layout.camera_dir if layout.camera_dir.is_dir() else layout.dir
    images = _list_images(img_dir)
    if not images:
        raise InputError(f"{img_dir}: no images ({', '.join(IMAGE_SUFFIXES)})")
    if (model is None) == (detector is None):
        raise ConfigError("give exactly one of a model path or a detector")
    if detector is None:
        if not Path(model).exists():
            raise InputError(f"{model}: model file not found")
        from gatepose.runtime.detector import GateDetector

        kw = {"conf": conf}
        if imgsz:
            kw["imgsz"] = imgsz
        detector = GateDetector(model, **kw)
    if camera is None:
        camera = camera_for_flight(layout.name)
    labels_dir = Path(out_dir) if out_dir is not None else layout.labels_dir
    res = ModelLabelResult(str(layout.dir), str(labels_dir), str(model or "detector"), refine)
    label_images_with_model(images, labels_dir, detector, camera, gate_model, refine, kpt_conf, overwrite,
                            progress=progress, result=res)
    res.seconds = time.perf_counter() - t0
    return res
