"""Gate-based localisation on a known map, fused with the IMU (docs/localization.md).

| module | concept |
| --- | --- |
| `gatemap` | the known map: MoCap gates, a `gatepose map` result or a track file |
| `eskf` | error-state Kalman filter: IMU propagation, per-corner reprojection updates |
| `matching` | detections matched to the predicted gates, modulo the square's symmetries |
| `localizer` | the online localiser (filter + matching + missed-gate recovery) |
| `resection` | multi-gate PnP of all visible corners in the world (filter-free baseline) |
| `flight` | a whole flight offline: filter, resection, IMU-only dead reckoning |

Names load lazily: importing the package costs nothing.
"""

from __future__ import annotations

import importlib

_EXPORTS = {
    "GateMap": "gatepose.localization.gatemap",
    "load_gate_map": "gatepose.localization.gatemap",
    "map_from_flight": "gatepose.localization.gatemap",
    "Eskf": "gatepose.localization.eskf",
    "FilterConfig": "gatepose.localization.eskf",
    "MatchConfig": "gatepose.localization.matching",
    "match_detections": "gatepose.localization.matching",
    "GateLocalizer": "gatepose.localization.localizer",
    "LocalizerConfig": "gatepose.localization.localizer",
    "resect": "gatepose.localization.resection",
    "ImuLog": "gatepose.localization.flight",
    "read_imu": "gatepose.localization.flight",
    "initial_state": "gatepose.localization.flight",
    "run_filter": "gatepose.localization.flight",
    "run_resection": "gatepose.localization.flight",
    "run_dead_reckoning": "gatepose.localization.flight",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str):
    if name in _EXPORTS:
        return getattr(importlib.import_module(_EXPORTS[name]), name)
    raise AttributeError(f"module 'gatepose.localization' has no attribute {name!r}")
