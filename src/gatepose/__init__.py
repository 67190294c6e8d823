"""gatepose: racing-gate corner keypoints, PnP gate poses and track mapping.

The public API is re-exported here lazily: importing ``gatepose`` loads nothing heavy
(no OpenCV, no ONNX Runtime, never torch) until a name is used.
"""

from __future__ import annotations

import importlib

__version__ = "0.1.0"

# public name -> module that defines it
_EXPORTS = {
    "Camera": "gatepose.camera",
    "GateModel": "gatepose.gate",
    "GateLabel": "gatepose.containers",
    "Detection": "gatepose.containers",
    "GatePose": "gatepose.containers",
    "MapGate": "gatepose.containers",
    "Flight": "gatepose.containers",
    "GateposeError": "gatepose.errors",
    "InputError": "gatepose.errors",
    "read_flight": "gatepose.dataset.tii",
    "write_flight": "gatepose.dataset.tii",
    "load_T_b_c": "gatepose.dataset.tii",
    "read_labels": "gatepose.dataset.labels",
    "write_labels": "gatepose.dataset.labels",
    "project_labels": "gatepose.labelling.projection",
    "estimate_gate_pose": "gatepose.pose",
    "GateDetector": "gatepose.runtime.detector",
    "refine_corners": "gatepose.runtime.refine.edge",
    "PaperMapper": "gatepose.mapping.paper",
    "TrackMapper": "gatepose.mapping.track",
}

__all__ = sorted(_EXPORTS) + ["__version__"]


def __getattr__(name: str):
    if name in _EXPORTS:
        value = getattr(importlib.import_module(_EXPORTS[name]), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'gatepose' has no attribute {name!r}")
