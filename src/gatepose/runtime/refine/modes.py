"""One place that turns a ``--refine`` mode into a function ``(image, detections) -> detections``.

| mode        | what it does                                                                 |
| ----------- | ---------------------------------------------------------------------------- |
| `none`      | the network's corners                                                        |
| `edge`      | line fits to the gate's edges (:mod:`gatepose.runtime.refine.edge`)                |
| `crop`      | the learned crop model on full-resolution crops (:mod:`gatepose.runtime.refine.crop`) |
| `crop+edge` | the crop model, then the edge fit from its corners where the edges are clean |

Used by the runtime pipeline, ``gatepose val``, ``map``, ``report``, ``label model``, the
ROS 2 logic and the refinement benchmark, so every mode means the same everywhere.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np

from gatepose.camera import Camera
from gatepose.containers import Detection
from gatepose.errors import ConfigError
from gatepose.gate import GateModel

__all__ = ["REFINE_MODES", "make_refiner", "Refiner"]

REFINE_MODES = ("none", "edge", "crop", "crop+edge")

Refiner = Callable[[np.ndarray, Sequence[Detection]], list]


def make_refiner(mode: str, camera: Camera, gate_model: GateModel | None = None, *,
                 crop_model: str | Path | None = None, edge_config=None, crop_config=None,
                 threads: int = 2, crop_backend: str | None = None) -> Refiner:
    """The refinement step of ``mode`` (:data:`REFINE_MODES`) for images of ``camera``.

    Returns ``refine(image_bgr (H, W, 3) uint8, detections) -> list[Detection]`` (new
    objects; ``corner_quality`` (4,) set by the refining modes, 0 where a corner kept
    the position it came with; the crop modes may lower ``score`` by the corners' quality,
    :attr:`~gatepose.runtime.refine.crop.CropRefineConfig.rescore`). ``crop_model``: the
    crop model's ``.onnx`` (default the committed one); it is loaded once, here, on ``crop_backend`` (``"ort"`` default, or
    ``"openvino"``: :class:`gatepose.runtime.refine.crop.CropRefiner`).
    """
    if mode not in REFINE_MODES:
        raise ConfigError(f"refine must be one of {list(REFINE_MODES)}, got {mode!r}")
    gm = gate_model or GateModel()
    if mode == "none":
        return lambda image, dets: list(dets)
    edge = crop = None
    if "edge" in mode:
        from gatepose.runtime.refine.edge import refine_detection

        def edge(image, dets):
            return [refine_detection(image, d, camera, gm, edge_config) for d in dets]
    if "crop" in mode:
        from gatepose.runtime.refine.crop import CropRefiner

        crop = CropRefiner(crop_model, threads=threads, config=crop_config, backend=crop_backend,
                           camera=camera, gate_model=gm).refine
    if edge is not None and crop is None:
        return edge
    if edge is None:
        return crop

    def crop_then_edge(image, dets):
        first = crop(image, dets)
        second = edge(image, first)
        out = []
        for a, b in zip(first, second):
            qa = np.nan_to_num(np.asarray(a.corner_quality, float))
            qb = np.nan_to_num(np.asarray(b.corner_quality, float))
            use_b = qb > 0  # the edge fit where it found clean lines, else the crop model
            corners = np.where(use_b[:, None], b.corners_px, a.corners_px)
            out.append(a.with_corners(corners, np.where(use_b, np.maximum(qa, qb), qa)))
        return out

    return crop_then_edge
