"""Ultralytics' own ``YOLO(...).predict`` timed on images: what a user would run instead of gatepose.

The other half of ``gatepose bench speed --versus-ultralytics`` (:mod:`gatepose.app.speed`),
here because only ``gatepose.train`` may import Ultralytics. The network is the same
``.pt`` exported to ONNX and to OpenVINO (Ultralytics' two fastest CPU backends) at the
timed input size; each export is timed over the same JPEG files, one ``predict`` call per
image (Ultralytics reads, letterboxes, infers and runs its NMS), detection only.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

import numpy as np

from gatepose.errors import InputError

__all__ = ["time_predict", "PredictTiming", "PREDICT_FORMATS"]

#: Ultralytics export formats timed (its CPU backends: ONNX Runtime, OpenVINO).
PREDICT_FORMATS = ("onnx", "openvino")


@dataclass(frozen=True)
class PredictTiming:
    """How Ultralytics' predict is timed.

    Attributes:
        frames: timed calls; warmup: untimed calls before them.
        threads: torch's intra-op threads (Ultralytics' NMS and tensors).
        conf: score threshold (Ultralytics' default 0.25, as gatepose's).
        formats: the export formats timed (:data:`PREDICT_FORMATS`).
    """

    frames: int = 300
    warmup: int = 30
    threads: int = 2
    conf: float = 0.25
    formats: Sequence[str] = PREDICT_FORMATS


def time_predict(model_pt: str | Path, images: Sequence[str | Path], imgsz: int,
                 timing: PredictTiming = PredictTiming(),
                 export_dir: str | Path = "runs/bench/ultralytics") -> list[dict]:
    """Frames/s of Ultralytics' predict on ``model_pt`` exported to each of ``timing.formats``.

    Args:
        model_pt: the Ultralytics ``.pt``.
        images: JPEG files, cycled for ``timing.warmup`` untimed and ``timing.frames`` timed calls.
        imgsz: input size of the export (as gatepose's timed model).
        timing: frames, warm-up, threads, conf and formats (:class:`PredictTiming`).
        export_dir: where the exports are cached (``gatepose export``'s names).

    Returns:
        One dict per format: ``imgsz``, ``format``, ``model``, ``fps`` (timed frames / wall
        seconds), ``median_ms`` per call, ``frames``, ``ultralytics`` version; a format
        that cannot be exported or run has ``error`` instead of ``fps``.
    """
    import torch
    import ultralytics
    from ultralytics import YOLO

    from gatepose.runtime.metadata import default_export_path
    from gatepose.train.export import _offline, export_sizes

    paths = [str(p) for p in images]
    if not paths:
        raise InputError("no images for Ultralytics' predict")
    if not Path(model_pt).is_file():
        raise InputError(f"{model_pt}: .pt not found (--ultralytics-pt)")
    _offline()
    frames, warmup, conf = int(timing.frames), int(timing.warmup), timing.conf
    torch.set_num_threads(int(timing.threads))
    out = []
    for fmt in timing.formats:
        row = {"imgsz": int(imgsz), "format": fmt, "frames": int(frames), "ultralytics": ultralytics.__version__}
        try:
            export_sizes(model_pt, [imgsz], [fmt], export_dir)
            path = default_export_path(Path(export_dir) / Path(model_pt).name, imgsz, fmt)
            row["model"] = str(path)
            model = YOLO(str(path), task="pose")
            for i in range(warmup):
                model.predict(paths[i % len(paths)], imgsz=imgsz, conf=conf, device="cpu", verbose=False)
            ms = []
            t0 = time.perf_counter()
            for i in range(frames):
                t = time.perf_counter()
                model.predict(paths[i % len(paths)], imgsz=imgsz, conf=conf, device="cpu", verbose=False)
                ms.append((time.perf_counter() - t) * 1e3)
            row.update(fps=frames / (time.perf_counter() - t0), median_ms=float(np.median(ms)))
        except Exception as e:  # report the format and go on with the other one
            row["error"] = f"{type(e).__name__}: {e}"
        out.append(row)
    return out
