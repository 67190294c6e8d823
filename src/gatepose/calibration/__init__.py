"""gatepose.calibration: camera mount, time offset and intrinsic corrections from a flight.

- :mod:`gatepose.calibration.model`: parameters, continuous-time MoCap poses, projection;
- :mod:`gatepose.calibration.associate`: labels to gates and corners (the square's
  symmetries), a start for mounts far off their file (PnP voting);
- :mod:`gatepose.calibration.solve`: the robust least-squares fit and its uncertainty;
- :mod:`gatepose.calibration.result`: the result and its file (``drone_to_camera.json``
  and calibration JSON shapes plus the time offset);
- :mod:`gatepose.calibration.flight`: :func:`calibrate_flight` on a flight folder.

Names resolve lazily (importing the package loads nothing).
"""

from __future__ import annotations

import importlib

_EXPORTS = {
    "calibrate_flight": "gatepose.calibration.flight",
    "CalibrationInputs": "gatepose.calibration.flight",
    "CalibrationConfig": "gatepose.calibration.solve",
    "Calibration": "gatepose.calibration.result",
    "CalibrationResult": "gatepose.calibration.result",
    "read_calibration": "gatepose.calibration.result",
    "write_calibration": "gatepose.calibration.result",
}

__all__ = list(_EXPORTS)


def __getattr__(name: str):
    if name in _EXPORTS:
        return getattr(importlib.import_module(_EXPORTS[name]), name)
    raise AttributeError(f"module 'gatepose.calibration' has no attribute {name!r}")
