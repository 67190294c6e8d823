"""``gatepose bench int8``: quantise the detector and the crop model, time both precisions, pick.

Calibration images are our own: every k-th image of a dataset YAML's train split (the
domain-randomised training scenes by default), letterboxed for the detector and cut
around their labelled corners for the crop model (:mod:`gatepose.runtime.quantize`). Each
int8 model is timed against its fp32 original on ONNX Runtime and OpenVINO, and the faster
is named per backend (int8 only where it gains at least 10 %). Its accuracy cost is
``gatepose bench precision --int8-model ... --refine crop``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from gatepose.errors import InputError
from gatepose.jsonio import write_json

__all__ = ["Int8Result", "quantize_and_pick"]


@dataclass
class Int8Result:
    """The int8 models written and, per (model, backend), both latencies and the choice."""

    detector_int8: Path
    crop_int8: Path | None
    rows: list[dict] = field(default_factory=list)
    machine: dict = field(default_factory=dict)
    calibration_images: int = 0
    json_path: Path | None = None

    def to_dict(self) -> dict:
        return {"detector_int8": str(self.detector_int8),
                "crop_int8": None if self.crop_int8 is None else str(self.crop_int8),
                "rows": self.rows, "machine": self.machine, "calibration_images": self.calibration_images,
                "json_path": None if self.json_path is None else str(self.json_path)}

    def summary(self) -> str:
        lines = ["| model | backend | fp32 ms | int8 ms | speedup | chosen |", "|---|---|---|---|---|---|"]
        for r in self.rows:
            lines.append(f"| {r['model']} | {r['backend']} | {r['fp32_ms']:.2f} | {r['int8_ms']:.2f} | "
                         f"{r['speedup']:.2f} x | {r['chosen']} |")
        lines.append(f"calibrated on {self.calibration_images} images; machine: {self.machine.get('cpu')}, "
                     f"{self.machine.get('cores')} cores, load {self.machine.get('loadavg_1m')}")
        lines += [f"int8 detector -> {self.detector_int8}"] + (
            [f"int8 crop model -> {self.crop_int8}"] if self.crop_int8 else [])
        return "\n".join(lines)


def _calibration_set(data: str | Path, n: int, split: str):
    from gatepose.dataset.labels import read_labels
    from gatepose.evaluation.keypoint_val import dataset_images
    from gatepose.runtime.stream import read_image

    paths, _ = dataset_images(data, split)
    if not paths:
        raise InputError(f"{data}: no {split} images to calibrate on")
    paths = paths[::max(1, len(paths) // n)][:n]
    images, corners = [], []
    for p in paths:
        im = read_image(p)
        lab = Path(str(p).replace("/images/", "/labels/")).with_suffix(".txt")
        labs = read_labels(lab, im.shape[1], im.shape[0]) if lab.is_file() else []
        images.append(im)
        corners.append(np.array([g.corners_px for g in labs], float).reshape(-1, 4, 2))
    return images, corners


def quantize_and_pick(data: str | Path, out_dir: str | Path, detector: str | Path | None = None,
                      crop_model: str | Path | None = None, n_images: int = 64, threads: int = 2,
                      split: str = "train", backends=("ort", "openvino")) -> Int8Result:
    """Quantise ``detector`` (default: the shipped one) and ``crop_model`` (default: the
    shipped one; ``"none"`` skips it) calibrated on ``n_images`` of ``data``'s ``split``,
    write them to ``out_dir`` and time fp32 vs int8 on each backend."""
    from gatepose.evaluation.speed import machine_info
    from gatepose.runtime.metadata import CROP_MODEL, DETECTOR_MODEL, shipped_model
    from gatepose.runtime.quantize import (crop_calibration, detector_calibration, faster_model, int8_path,
                                           quantize_model)
    from gatepose.runtime.refine.crop import CropRefiner

    det = Path(detector) if detector is not None else shipped_model(DETECTOR_MODEL)
    crop = None if str(crop_model) == "none" else (Path(crop_model) if crop_model else shipped_model(CROP_MODEL))
    out = Path(out_dir)
    images, corners = _calibration_set(data, n_images, split)
    from gatepose.runtime.detector import GateDetector

    hw = GateDetector(det, threads=threads).input_hw
    det_batches = detector_calibration(images, hw)
    det8 = quantize_model(det, det_batches, out / int8_path(det).name)
    jobs = [("detector", det, det8, det_batches[0])]
    crop8 = None
    if crop is not None:
        crop_px = CropRefiner(crop, threads=threads).crop_px
        batches = crop_calibration(images, corners, crop_px)
        crop8 = quantize_model(crop, batches, out / int8_path(crop).name)
        jobs.append(("crop model", crop, crop8, np.concatenate(batches)[:8]))
    rows = []
    for name, fp32, q, x in jobs:
        for b in backends:
            _, t = faster_model(fp32, q, b, x, threads=threads)
            rows.append({"model": name, "backend": b, **t})
    res = Int8Result(det8, crop8, rows, machine_info(), len(images))
    res.json_path = out / "int8.json"
    write_json(res.json_path, res.to_dict())
    return res
