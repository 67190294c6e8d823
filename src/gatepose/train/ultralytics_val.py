"""Ultralytics' own PoseValidator and predictor on a .pt model, offline, with our sigmas.

``ultralytics_validate`` gives the headline numbers of ``gatepose val`` for .pt models
(Ultralytics' box and pose mAP); ``predict_pt`` gives per-image ``Detection`` lists for
our own OKS evaluation (per-flight breakdown, corner errors).
"""

from __future__ import annotations

import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

import numpy as np

from gatepose.errors import InputError

__all__ = ["UltralyticsRun", "ultralytics_validate", "predict_pt", "model_imgsz"]


@dataclass(frozen=True)
class UltralyticsRun:
    """How Ultralytics runs a .pt model: ``imgsz`` (None: Ultralytics' choice), ``device``
    (None: its choice; ``"cpu"``, ``"0"``), torch CPU ``threads`` (None: torch's), ``batch``."""

    imgsz: int | None = None
    device: str | int | None = None
    threads: int | None = 2
    batch: int = 16


def model_imgsz(model_pt: str | Path) -> int | None:
    """The input size a .pt model was trained at (its checkpoint's train args), or None."""
    import torch

    ck = torch.load(model_pt, map_location="cpu", weights_only=False)
    args = ck.get("train_args") or {}
    im = args.get("imgsz")
    if isinstance(im, (list, tuple)):
        im = max(im)
    return int(im) if im else None


def _yolo(model_pt, threads: int | None, out_dir=None):
    from gatepose.train.offline import prepare_offline, thread_callbacks

    prepare_offline((Path(out_dir) / ".yolo") if out_dir else None)
    from ultralytics import YOLO

    if not Path(model_pt).is_file():
        raise InputError(f"{model_pt}: model file not found")
    yolo = YOLO(str(model_pt), task="pose")
    for event, fns in thread_callbacks(threads).items():
        for fn in fns:
            yolo.add_callback(event, fn)
    return yolo


def ultralytics_validate(model_pt: str | Path, data_yaml: str | Path, run: UltralyticsRun | None = None, *,
                         sigmas=None, split: str = "val", out_dir: str | Path | None = None,
                         plots: bool = False) -> dict:
    """Run Ultralytics' PoseValidator; return its metrics as fractions.

    ``run``: imgsz, device, threads and batch (default ``UltralyticsRun()``). ``sigmas`` (one
    or 4) replace the dataset YAML's ``kpt_oks_sigmas`` through a copy of the YAML (the
    supported path; ``PoseValidator.sigma`` reads it). Keys: box_map50_95, box_map50,
    pose_map50_95, pose_map50, box/pose precision and recall, speed_ms, sigmas, imgsz.
    """
    run = run if run is not None else UltralyticsRun()
    imgsz, batch, device, threads = run.imgsz, run.batch, run.device, run.threads
    from gatepose.train.curriculum import METRIC_KEYS
    from gatepose.train.dataset_yaml import read_dataset_yaml, with_sigmas, write_dataset_yaml

    out = Path(out_dir) if out_dir else Path(tempfile.mkdtemp(prefix="gatepose-val-"))
    out.mkdir(parents=True, exist_ok=True)
    if sigmas is not None:
        data_yaml = with_sigmas(data_yaml, sigmas, out / "dataset.yaml")
    else:  # absolute 'path' so Ultralytics never resolves it against its datasets_dir
        data_yaml = write_dataset_yaml(out / "dataset.yaml", read_dataset_yaml(data_yaml))
    yolo = _yolo(model_pt, threads, out)
    kw = dict(data=str(data_yaml), split=split, batch=batch, plots=plots, project=str(out),
              name="ultralytics", exist_ok=True, verbose=False)
    if imgsz:
        kw["imgsz"] = int(imgsz)
    if device is not None:
        kw["device"] = device
    metrics = yolo.val(**kw)
    rd = metrics.results_dict
    res = {ours: float(rd[k]) for k, ours in METRIC_KEYS.items() if k in rd}
    res["speed_ms"] = {k: float(v) for k, v in getattr(metrics, "speed", {}).items()}
    used = read_dataset_yaml(data_yaml).get("kpt_oks_sigmas")
    res["sigmas"] = [float(s) for s in used] if used else [0.25] * 4
    res["imgsz"] = int(kw.get("imgsz") or model_imgsz(model_pt) or 640)
    return res


def predict_pt(model_pt: str | Path, image_paths: Sequence[str | Path], run: UltralyticsRun | None = None, *,
               conf: float = 0.001, iou: float = 0.7, max_det: int = 300) -> list[list]:
    """Per image, the model's ``Detection`` list (original-image pixels), as the validator
    would see them (low ``conf`` for mAP); ``run``: imgsz, device, threads, batch (default
    ``UltralyticsRun()``)."""
    from gatepose.containers import Detection

    run = run if run is not None else UltralyticsRun()
    imgsz, batch, device, threads = run.imgsz, run.batch, run.device, run.threads

    yolo = _yolo(model_pt, threads)
    kw = dict(conf=conf, iou=iou, max_det=max_det, verbose=False, stream=True)
    if imgsz:
        kw["imgsz"] = int(imgsz)
    if device is not None:
        kw["device"] = device
    out: list[list] = []
    paths = [str(p) for p in image_paths]
    for i in range(0, len(paths), batch):
        for r in yolo.predict(paths[i:i + batch], **kw):
            dets = []
            if r.boxes is not None and len(r.boxes):
                boxes = r.boxes.xyxy.cpu().numpy()
                scores = r.boxes.conf.cpu().numpy()
                kp = r.keypoints.data.cpu().numpy()  # (n, 4, 3): x, y, visibility score
                for b, s, k in zip(boxes, scores, kp):
                    dets.append(Detection(b, float(s), k[:, :2].astype(float),
                                          np.asarray(k[:, 2], float) if k.shape[1] > 2
                                          else np.ones(4)))
            out.append(dets)
    return out
