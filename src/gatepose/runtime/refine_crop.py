"""Deprecated import path, kept for one release: use :mod:`gatepose.runtime.refine.crop`."""

# Deprecated (issue 16): refinement lives in the gatepose.runtime.refine subpackage.
from gatepose.runtime.refine.crop import (  # noqa: F401
    CropRefineConfig,
    CropRefiner,
    PREDICTED_QUALITY,
    corner_confidence,
    corner_crops,
    crop_flips,
    crop_input,
    to_crop,
    uncrop,
    DEFAULT_CROP_MODEL,
)

__all__ = ["CropRefineConfig", "CropRefiner", "PREDICTED_QUALITY", "corner_confidence", "corner_crops", "crop_flips",
           "crop_input", "to_crop", "uncrop", "DEFAULT_CROP_MODEL"]
