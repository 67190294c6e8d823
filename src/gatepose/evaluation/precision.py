"""Accuracy cost of the faster backends and precisions: pose mAP of each against ONNX Runtime fp32.

``gatepose bench precision`` (:func:`precision_check`): on a dataset YAML's val split, the
pose OKS mAP of ONNX Runtime fp32 (the reference), OpenVINO f32, OpenVINO's device default
(bf16 on AMX CPUs), an int8 model (:mod:`gatepose.runtime.quantize`) and optionally a
reduced JPEG decode, each with the same corner refinement, and how far corners move.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

import numpy as np

from gatepose.jsonio import write_json

__all__ = ["PrecisionConfig", "PrecisionRow", "PrecisionResult", "precision_check"]


@dataclass
class PrecisionRow:
    """Accuracy of one backend/precision on a validation split, against ORT fp32."""

    backend: str
    precision: str
    decode_reduce: int
    pose_map50_95: float
    pose_map50: float
    delta_map_points: float  # (this - fp32) * 100
    corner_shift_median_px: float  # vs fp32, on detections matched by best score
    corner_shift_max_px: float
    n_images: int

    def to_dict(self) -> dict:
        return {k: (round(v, 5) if isinstance(v, float) else v) for k, v in self.__dict__.items()}


@dataclass
class PrecisionResult:
    model: str
    data: str
    sigmas: list
    rows: list[PrecisionRow]
    json_path: Path | None = None
    refine: str = "none"

    def to_dict(self) -> dict:
        return {"model": self.model, "data": self.data, "sigmas": self.sigmas, "refine": self.refine,
                "rows": [r.to_dict() for r in self.rows],
                "json_path": str(self.json_path) if self.json_path else None}

    def summary(self) -> str:
        lines = [f"{self.model} on {self.data} (sigmas {self.sigmas}, refine {self.refine})",
                 "| backend | precision | decode | pose mAP50-95 | mAP50 | delta vs fp32 (points) | corner shift median / max (px) |",
                 "|---|---|---|---|---|---|---|"]
        for r in self.rows:
            lines.append(f"| {r.backend} | {r.precision} | 1/{r.decode_reduce} | {100 * r.pose_map50_95:.2f} | "
                         f"{100 * r.pose_map50:.2f} | {r.delta_map_points:+.2f} | "
                         f"{r.corner_shift_median_px:.3f} / {r.corner_shift_max_px:.3f} |")
        if self.json_path:
            lines.append(f"json -> {self.json_path}")
        return "\n".join(lines)


def _predict(model, backend: str, hint, red: int, images, imgs, threads: int, conf: float) -> tuple[str, list]:
    from gatepose.runtime.detector import GateDetector
    from gatepose.runtime.stream import read_image

    det = GateDetector(model, backend=backend, threads=threads, conf=conf,
                       precision=hint if backend == "openvino" else None)
    ims = imgs if red == 1 else [read_image(p, red) for p in images]
    prec = det.describe()["precision"]
    return prec, [det.detect(im, scale=red) for im in ims]


@dataclass(frozen=True)
class PrecisionConfig:
    """What :func:`precision_check` scores.

    Attributes:
        variants: (backend, OpenVINO precision hint[, decode reduce]) per variant; the first
            is the reference (ORT fp32, full decode); hint None is OpenVINO's device default.
        sigmas: OKS sigmas (None: the dataset YAML's ``kpt_oks_sigmas``, else 0.025).
        max_images: first images of the val split (None: all).
        threads: inference threads; conf: score threshold (mAP's low 0.001).
        decode_reduce: > 1 adds OpenVINO default precision on images decoded at that fraction.
        refine: corner refinement of every variant (``none``, ``crop``, ...).
        crop_model: the crop model refining the variants (None: the shipped one).
        int8_model: adds that model on ONNX Runtime and on OpenVINO, refined with
            ``int8_crop_model`` where given (else ``crop_model``).
    """

    variants: Sequence[tuple] = (("ort", None), ("openvino", "f32"), ("openvino", None))
    sigmas: object = None
    max_images: int | None = 300
    threads: int = 2
    conf: float = 0.001
    decode_reduce: int = 1
    refine: str = "none"
    crop_model: str | Path | None = None
    int8_model: str | Path | None = None
    int8_crop_model: str | Path | None = None


def precision_check(model: str | Path, data: str | Path, config: PrecisionConfig = PrecisionConfig(),
                    out_dir: str | Path | None = None) -> PrecisionResult:
    """Pose mAP of each (backend, OpenVINO precision hint[, decode reduce]) vs ORT fp32.

    The first of ``config.variants`` is the reference (ORT fp32, full decode). ``None`` as
    hint is OpenVINO's device default (bf16 on AMX CPUs). ``decode_reduce`` > 1 adds a
    variant: OpenVINO default precision on images decoded at 1/decode_reduce size.
    ``int8_model`` (:mod:`gatepose.runtime.quantize`) adds it on ONNX Runtime and on
    OpenVINO, refined with ``int8_crop_model`` where given. ``refine`` (e.g. ``"crop"``):
    every variant's corners are refined as ``gatepose val --refine`` does (the crop model
    on ONNX Runtime) before scoring. Corner shifts compare each variant's best detection
    per image with the reference's (original px). ``precision.json`` goes to ``out_dir``.
    """
    from gatepose.dataset.labels import read_labels
    from gatepose.evaluation.keypoint_val import _refine_all, dataset_images
    from gatepose.evaluation.oks import evaluate_keypoints
    from gatepose.runtime.config import RefinementConfig
    from gatepose.runtime.stream import read_image

    c = config
    sigmas, max_images, crop_model, refine = c.sigmas, c.max_images, c.crop_model, c.refine
    images, d = dataset_images(data, "val")
    if max_images is not None:
        images = images[:max_images]
    s = sigmas if sigmas is not None else (d.get("kpt_oks_sigmas") or 0.025)
    jobs = [(*v, *(1,) * (3 - len(v)), model, crop_model) for v in c.variants]
    if c.decode_reduce > 1:
        jobs.append(("openvino", None, int(c.decode_reduce), model, crop_model))
    if c.int8_model is not None:
        jobs += [(b, None, 1, c.int8_model, c.int8_crop_model or crop_model) for b in ("ort", "openvino")]
    imgs = [read_image(p) for p in images]
    gts = []
    for p, im in zip(images, imgs):
        lab = Path(str(p).replace("/images/", "/labels/")).with_suffix(".txt")
        gts.append(read_labels(lab, im.shape[1], im.shape[0]) if lab.is_file() else [])
    rows, ref = [], None
    for backend, hint, red, m, crop in jobs:
        prec, preds = _predict(m, backend, hint, red, images, imgs, c.threads, c.conf)
        if refine != "none":
            preds = _refine_all(images, preds, RefinementConfig(mode=refine, crop_model=crop))
        k = evaluate_keypoints(preds, gts, s)
        ref = ref or (float(k.map50_95), preds)
        shifts = [np.abs(a[0].corners_px - b[0].corners_px).max() for a, b in zip(preds, ref[1]) if a and b]
        rows.append(PrecisionRow(backend, prec, red, float(k.map50_95), float(k.map50),
                                 100 * (float(k.map50_95) - ref[0]),
                                 float(np.median(shifts)) if shifts else float("nan"),
                                 float(np.max(shifts)) if shifts else float("nan"), len(imgs)))
    res = PrecisionResult(str(model), str(data), np.atleast_1d(np.asarray(s, float)).tolist(), rows,
                          refine=refine)
    if out_dir is not None:
        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        res.json_path = out / "precision.json"
        write_json(res.json_path, res.to_dict())
    return res
