"""Deprecated import path, kept for one release: use :mod:`gatepose.runtime.refine.pose`."""

# Deprecated (issue 16): refinement lives in the gatepose.runtime.refine subpackage.
from gatepose.runtime.refine.pose import (  # noqa: F401
    refine_gate_pose,
)

__all__ = ["refine_gate_pose"]
