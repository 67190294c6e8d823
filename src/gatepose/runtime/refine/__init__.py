"""gatepose.runtime.refine: sub-pixel corner refinement before PnP, one module per job.

- :mod:`~gatepose.runtime.refine.modes`: ``make_refiner(mode, ...)``, the one place that
  turns a ``--refine`` mode (:data:`REFINE_MODES`) into ``(image, detections) -> detections``.
- :mod:`~gatepose.runtime.refine.edge`: the edge fit (lines fitted to the gate's inner
  edges, intersected; ``refine_corners``, ``refine_detection``), in steps:
  :mod:`~gatepose.runtime.refine.edge_sampling` (edge points per side),
  :mod:`~gatepose.runtime.refine.edge_lines` (a robust line per side) and
  :mod:`~gatepose.runtime.refine.edge_pose` (the gate's pose fitted to the edges);
  settings in :mod:`~gatepose.runtime.refine.edge_config`.
- :mod:`~gatepose.runtime.refine.crop`: the learned crop model (``CropRefiner``).
- :mod:`~gatepose.runtime.refine.complete`: a fourth corner predicted from three (P3P).
- :mod:`~gatepose.runtime.refine.pose`: the gate pose fitted to the image's edges.

The modules import only numpy here (OpenCV and ONNX Runtime inside the functions that use
them), so importing this package is cheap.
"""

from gatepose.runtime.refine.complete import complete_corners, corner_candidates, predict_missing_corner
from gatepose.runtime.refine.crop import (DEFAULT_CROP_MODEL, PREDICTED_QUALITY, CropRefineConfig, CropRefiner,
                                          corner_confidence, corner_crops, crop_flips, crop_input, to_crop, uncrop)
from gatepose.runtime.refine.edge import (RefineConfig, RefineResult, refine_corners, refine_corners_full,
                                          refine_detection, refine_detections)
from gatepose.runtime.refine.modes import REFINE_MODES, Refiner, make_refiner
from gatepose.runtime.refine.pose import refine_gate_pose

__all__ = ["REFINE_MODES", "Refiner", "make_refiner",
           "RefineConfig", "RefineResult", "refine_corners", "refine_corners_full", "refine_detection",
           "refine_detections",
           "DEFAULT_CROP_MODEL", "PREDICTED_QUALITY", "CropRefineConfig", "CropRefiner", "corner_confidence",
           "corner_crops", "crop_flips", "crop_input", "to_crop", "uncrop",
           "complete_corners", "corner_candidates", "predict_missing_corner",
           "refine_gate_pose"]
