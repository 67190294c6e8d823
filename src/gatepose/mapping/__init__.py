"""Track mapping: gate poses in the camera frame + camera poses -> a map of gates in the world.

Two mappers behind one interface (:class:`gatepose.mapping.base.Mapper`):
:class:`PaperMapper` (thesis Algorithms 1 and 2, as published) and :class:`TrackMapper`
(SE(3) fusion with symmetry handling, weights, outlier rejection). Names are loaded
lazily so that importing the package costs nothing.
"""

from __future__ import annotations

import importlib

_EXPORTS = {
    "Mapper": "gatepose.mapping.base",
    "make_mapper": "gatepose.mapping.base",
    "MAPPERS": "gatepose.mapping.base",
    "PaperMapper": "gatepose.mapping.paper",
    "TrackMapper": "gatepose.mapping.track",
    "TrackMapperConfig": "gatepose.mapping.track",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str):
    if name in _EXPORTS:
        return getattr(importlib.import_module(_EXPORTS[name]), name)
    raise AttributeError(f"module 'gatepose.mapping' has no attribute {name!r}")
