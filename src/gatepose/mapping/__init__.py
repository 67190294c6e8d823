"""Track mapping: gate poses in the camera frame + camera poses -> a map of gates in the world.

Two mappers behind one interface (:class:`gatepose.mapping.base.Mapper`):
:class:`PaperMapper` (thesis Algorithms 1 and 2, as published) and :class:`TrackMapper`
(SE(3) fusion with symmetry handling, weights, outlier rejection). Names are loaded
lazily so that importing the package costs nothing; :func:`make_mapper` builds one by name.
"""

from __future__ import annotations

import importlib

_EXPORTS = {
    "Mapper": "gatepose.mapping.base",
    "MAPPERS": "gatepose.mapping.base",
    "PaperMapper": "gatepose.mapping.paper",
    "PaperMapperConfig": "gatepose.mapping.paper",
    "TrackMapper": "gatepose.mapping.track",
    "TrackMapperConfig": "gatepose.mapping.track",
}

__all__ = sorted(_EXPORTS) + ["make_mapper"]


def make_mapper(name: str, **kwargs):
    """A fresh :class:`~gatepose.mapping.base.Mapper` by name: ``"paper"`` or ``"track"``
    (kwargs go to its constructor)."""
    if name == "paper":
        from gatepose.mapping.paper import PaperMapper

        return PaperMapper(**kwargs)
    if name == "track":
        from gatepose.mapping.track import TrackMapper

        return TrackMapper(**kwargs)
    from gatepose.errors import ConfigError
    from gatepose.mapping.base import MAPPERS

    raise ConfigError(f"unknown mapper '{name}'; choose from {list(MAPPERS)}")


def __getattr__(name: str):
    if name in _EXPORTS:
        return getattr(importlib.import_module(_EXPORTS[name]), name)
    raise AttributeError(f"module 'gatepose.mapping' has no attribute {name!r}")
