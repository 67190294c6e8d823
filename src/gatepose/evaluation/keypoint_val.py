"""``gatepose val``: OKS mAP, box mAP, corner errors and a per-flight breakdown.

- ``.pt`` models: the headline box/pose mAP comes from Ultralytics' own PoseValidator,
  through a ``pt_backend`` the caller hands in (``gatepose.train.ultralytics_val``, which
  :mod:`gatepose.app.val` passes: evaluation never imports training);
  the per-flight breakdown and corner errors from our ``oks.py`` on the model's
  predictions (Ultralytics' predictor, conf 0.001 as its validator).
- ``.onnx`` / ``.xml`` models: ``gatepose.runtime.detector.GateDetector`` predictions,
  refined by the pipeline config's ``refine`` (``crop`` by default; ``none``, ``edge``,
  ``crop+edge``: ``gatepose.runtime.refine.modes`` with the flight's camera), all scored by
  ``oks.py`` (a ``.pt``'s headline stays Ultralytics' only without refinement).

``oks.py`` reproduces Ultralytics' computation exactly on the same predictions (tested),
so both headline sources use the same definition of mAP.
Flights come from the image names of ``gatepose dataset build`` (``<flight>__<stem>``).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Sequence

import numpy as np

from gatepose.dataset.yolo_yaml import dataset_images
from gatepose.dataset.yolo_yaml import label_path as _label_path
from gatepose.errors import ConfigError, InputError, MissingDependencyError
from gatepose.evaluation.oks import corner_errors, evaluate_boxes, evaluate_keypoints

__all__ = ["ValResult", "validate", "dataset_images", "source_of"]

_SEP = "__"
DEFAULT_SIGMA = 0.025  # thesis: every gate corner at 0.025


def source_of(image_path: str | Path) -> str:
    """Flight / scene-set name from a dataset image name ``<source>__<stem>`` ('' if none)."""
    stem = Path(image_path).stem
    return stem.split(_SEP, 1)[0] if _SEP in stem else ""


def _image_size(path: Path) -> tuple[int, int]:
    import cv2

    img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if img is None:
        raise InputError(f"{path}: cannot read image")
    return img.shape[1], img.shape[0]


@dataclass
class ValResult:
    """Validation metrics (mAP as fractions in [0, 1]; errors in original-image pixels)."""

    model: str
    data: str
    split: str
    sigmas: list
    imgsz: int | None
    refine: str
    n_images: int
    n_gt: int
    pose_map50_95: float
    pose_map50: float
    box_map50_95: float
    box_map50: float
    headline_source: str  # 'ultralytics' (PoseValidator) or 'gatepose.oks'
    gatepose_oks: dict = field(default_factory=dict)  # our oks.py on all images (any model)
    corner_median_px: float = float("nan")
    corner_p90_px: float = float("nan")
    corner_mean_px: float = float("nan")
    n_matched: int = 0  # GT gates matched by a detection (conf >= 0.25, IoU >= 0.5)
    # the same over every gate a refined detection matches (conf >= REFINE_MIN_SCORE): a
    # refiner that rescores gates by its own corners moves these far less than the 0.25 ones
    corner_median_all_px: float = float("nan")
    corner_p90_all_px: float = float("nan")
    n_matched_all: int = 0
    per_flight: dict = field(default_factory=dict)
    ultralytics: dict | None = None
    time_s: float = 0.0

    def to_dict(self) -> dict:
        return dict(self.__dict__)

    def summary(self) -> str:
        lines = [f"{self.model} on {self.data} [{self.split}], sigma {self.sigmas[0]:g}, "
                 f"imgsz {self.imgsz}, refine {self.refine}  ({self.headline_source})",
                 f"  pose mAP50-95 {100 * self.pose_map50_95:.2f}  mAP50 {100 * self.pose_map50:.2f}"
                 f"  | box mAP50-95 {100 * self.box_map50_95:.2f}  mAP50 {100 * self.box_map50:.2f}",
                 f"  corner error median {self.corner_median_px:.2f} px, p90 {self.corner_p90_px:.2f} px"
                 f"  ({self.n_matched}/{self.n_gt} gates matched, {self.n_images} images)",
                 f"  every matched gate (score >= {REFINE_MIN_SCORE:g}): median {self.corner_median_all_px:.2f} px, "
                 f"p90 {self.corner_p90_all_px:.2f} px ({self.n_matched_all}/{self.n_gt} gates)"]
        if self.per_flight:
            lines.append(f"  {'flight':<28} {'images':>6} {'pose mAP':>9} {'mAP50':>7} "
                         f"{'box mAP':>8} {'median px':>9}")
            for name, m in self.per_flight.items():
                lines.append(f"  {name or '(none)':<28} {m['n_images']:>6d} "
                             f"{100 * m['pose_map50_95']:>9.2f} {100 * m['pose_map50']:>7.2f} "
                             f"{100 * m['box_map50_95']:>8.2f} {m['corner_median_px']:>9.2f}")
        return "\n".join(lines)


def _camera_for(source: str, width: int, height: int):
    """The calibration of a TII flight named ``source``; for any other image an ideal
    pixel-space camera of its size (no calibration known: refinement in pixels)."""
    from gatepose.camera import Camera

    if source.startswith("flight-"):
        try:
            from gatepose.dataset.tii import camera_for_flight

            cam = camera_for_flight(source)
            if (cam.width, cam.height) == (width, height):
                return cam
        except (ImportError, ConfigError):
            pass
    return Camera.pixel(width, height)


#: Predictions below this score are scored unrefined: mAP needs conf 0.001, i.e. ~20
#: candidates per image, and those low-score ones only shape the precision-recall tail.
#: 0.01, not 0.1: small real gates behind near ones score 0.01-0.1 and count only refined
#: (docs/results.md "Gates ranked by their corners, and a second look").
REFINE_MIN_SCORE = 0.01


#: The score threshold of every mAP: the precision-recall curve runs down to it
#: (Ultralytics' val uses the same), so ``val`` ignores the pipeline's ``detector.conf``.
VAL_CONF = 0.001


def _refine_all(images: Sequence[Path], preds: list[list], refine, min_score: float = REFINE_MIN_SCORE,
                threads: int = 2) -> list[list]:
    """``preds`` with the corners of every detection scoring >= ``min_score`` refined by
    ``refine`` (a :class:`~gatepose.runtime.config.RefinementConfig`; an int8 crop model
    chosen on ``threads`` threads)."""
    import cv2

    from gatepose.gate import GateModel
    from gatepose.runtime.refine.modes import make_refiner

    gate = GateModel()
    refine = refine.with_crop_model_chosen(threads)  # once for the whole evaluation
    refiners: dict = {}
    out = []
    for path, dets in zip(images, preds):
        if not any(d.score >= min_score for d in dets):
            out.append(dets)
            continue
        img = cv2.imread(str(path))
        if img is None:
            raise InputError(f"{path}: cannot read image")
        key = (source_of(path), img.shape[1], img.shape[0])
        if key not in refiners:
            refiners[key] = make_refiner(refine.mode, _camera_for(*key), gate, crop_model=refine.crop_model,
                                         edge_config=refine.edge, crop_config=refine.crop,
                                         crop_backend=refine.crop_backend)
        idx = [i for i, d in enumerate(dets) if d.score >= min_score]
        new = list(dets)
        for i, d in zip(idx, refiners[key](img, [dets[i] for i in idx])):
            new[i] = d
        out.append(new)
    return out


def _detector_predictions(model: Path, images: Sequence[Path], detector) -> list[list]:
    """GateDetector output on every image with the ``detector`` settings (a
    :class:`~gatepose.runtime.config.DetectorConfig`) at the score threshold :data:`VAL_CONF`."""
    import cv2

    try:
        from gatepose.runtime.detector import GateDetector
    except ImportError as e:
        raise MissingDependencyError(
            f"{model.suffix} models need gatepose.runtime.detector.GateDetector ({e})") from e
    model = detector.model_file(model)
    det = GateDetector(str(model), backend=detector.backend, imgsz=detector.imgsz, conf=VAL_CONF,
                       iou=detector.iou, threads=detector.threads)
    out = []
    for p in images:
        img = cv2.imread(str(p))
        if img is None:
            raise InputError(f"{p}: cannot read image")
        out.append(list(det.detect(img)))
    return out


def _metrics(preds, gts, sigmas) -> dict:
    k = evaluate_keypoints(preds, gts, sigmas)
    b = evaluate_boxes(preds, gts)
    ce = corner_errors(preds, gts)
    ca = corner_errors(preds, gts, conf=REFINE_MIN_SCORE)
    return {"pose_map50_95": k.map50_95, "pose_map50": k.map50, "box_map50_95": b.map50_95,
            "box_map50": b.map50, "n_images": len(gts), "n_gt": k.n_gt, "n_pred": k.n_pred,
            "n_matched": ce["n_matched"], "corner_median_px": ce["median_px"],
            "corner_p90_px": ce["p90_px"], "corner_mean_px": ce["mean_px"],
            "n_matched_all": ca["n_matched"], "corner_median_all_px": ca["median_px"],
            "corner_p90_all_px": ca["p90_px"]}


def validate(model: str | Path, data: str | Path, config=None, *, sigmas=None, split: str = "val",
             device=None, out_dir: str | Path | None = None, pt_backend=None) -> ValResult:
    """Evaluate a model on a dataset YAML's split (see module docstring).

    Args:
        model: ``.pt`` (Ultralytics), ``.onnx`` or ``.xml`` (OpenVINO) file.
        data: Ultralytics dataset YAML (from ``gatepose dataset build``).
        config: the :class:`~gatepose.runtime.config.PipelineConfig` (None: the defaults):
            its ``detector`` (imgsz, None = the model's own; iou; backend; threads; the score
            threshold is :data:`VAL_CONF`, as every mAP needs) and its ``refine`` (corner
            refinement before scoring: mode, crop model and backend; default ``crop``).
        sigmas: OKS sigma(s); None -> the YAML's ``kpt_oks_sigmas``, else 0.025.
        split: dataset split (``val``, ``test``, ``train``).
        device, out_dir: Ultralytics' device and output folder (``.pt`` models only).
        pt_backend: for ``.pt`` models, a namespace with ``model_imgsz``, ``UltralyticsRun``,
            ``predict_pt`` and ``ultralytics_validate`` (:mod:`gatepose.train.ultralytics_val`).
    """
    from gatepose.dataset.labels import read_labels
    from gatepose.runtime.config import PipelineConfig

    t0 = time.time()
    config = config or PipelineConfig()
    det_cfg, refine = config.detector, config.refine.mode
    imgsz, threads = det_cfg.imgsz, det_cfg.threads
    model, data = Path(model), Path(data)
    if not model.is_file():
        raise InputError(f"{model}: model file not found")
    images, d = dataset_images(data, split)
    if sigmas is None:
        sigmas = d.get("kpt_oks_sigmas") or DEFAULT_SIGMA
    s = np.asarray(sigmas, float).ravel()
    s = np.repeat(s, 4) if s.size == 1 else s
    if s.size != 4 or not np.all(s > 0):
        raise ConfigError(f"sigmas must be one or 4 positive values, got {sigmas}")
    gts = []
    for p in images:
        lab = _label_path(p)
        if lab.is_file():
            w, h = _image_size(p)
            gts.append(read_labels(lab, w, h))
        else:
            gts.append([])

    suffix = model.suffix.lower()
    ultra = None
    if suffix == ".pt":
        if pt_backend is None:
            raise ConfigError(f"{model}: .pt models are scored through gatepose.app.val.validate_model "
                              "(Ultralytics' validator; export to .onnx to score without torch)")
        imgsz = imgsz or pt_backend.model_imgsz(model)
        run = pt_backend.UltralyticsRun(imgsz=imgsz, device=device, threads=threads)
        ultra = pt_backend.ultralytics_validate(model, data, run, sigmas=s.tolist(), split=split, out_dir=out_dir)
        preds = pt_backend.predict_pt(model, images, run, conf=VAL_CONF, iou=det_cfg.iou)
    elif suffix in (".onnx", ".xml"):
        preds = _detector_predictions(model, images, det_cfg)
    else:
        raise ConfigError(f"{model}: unsupported model type {suffix!r} (use .pt, .onnx or .xml)")
    if refine != "none":
        preds = _refine_all(images, preds, config.refine, threads=threads)

    overall = _metrics(preds, gts, s)
    per_flight: dict = {}
    srcs = [source_of(p) for p in images]
    for name in sorted(set(srcs)):
        idx = [i for i, x in enumerate(srcs) if x == name]
        per_flight[name] = _metrics([preds[i] for i in idx], [gts[i] for i in idx], s)
    if ultra is not None and refine == "none":
        head = {k: ultra[k] for k in ("pose_map50_95", "pose_map50", "box_map50_95", "box_map50")}
        source = "ultralytics"
    else:
        head = {k: overall[k] for k in ("pose_map50_95", "pose_map50", "box_map50_95", "box_map50")}
        source = "gatepose.oks"
    return ValResult(model=str(model), data=str(data), split=split, sigmas=s.tolist(),
                     imgsz=imgsz, refine=refine, n_images=len(images), n_gt=overall["n_gt"],
                     headline_source=source, gatepose_oks=overall,
                     corner_median_px=overall["corner_median_px"],
                     corner_p90_px=overall["corner_p90_px"],
                     corner_mean_px=overall["corner_mean_px"], n_matched=overall["n_matched"],
                     corner_median_all_px=overall["corner_median_all_px"],
                     corner_p90_all_px=overall["corner_p90_all_px"], n_matched_all=overall["n_matched_all"],
                     per_flight=per_flight, ultralytics=ultra, time_s=time.time() - t0, **head)
