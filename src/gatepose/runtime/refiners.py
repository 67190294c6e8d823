"""Deprecated import path, kept for one release: use :mod:`gatepose.runtime.refine.modes`."""

# Deprecated (issue 16): refinement lives in the gatepose.runtime.refine subpackage.
from gatepose.runtime.refine.modes import (  # noqa: F401
    REFINE_MODES,
    Refiner,
    make_refiner,
)

__all__ = ["REFINE_MODES", "Refiner", "make_refiner"]
