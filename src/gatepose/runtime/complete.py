"""Deprecated import path, kept for one release: use :mod:`gatepose.runtime.refine.complete`."""

# Deprecated (issue 16): refinement lives in the gatepose.runtime.refine subpackage.
from gatepose.runtime.refine.complete import (  # noqa: F401
    corner_candidates,
    predict_missing_corner,
    complete_corners,
)

__all__ = ["corner_candidates", "predict_missing_corner", "complete_corners"]
