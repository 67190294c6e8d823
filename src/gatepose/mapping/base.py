"""The mapper interface shared by :class:`~gatepose.mapping.paper.PaperMapper` and
:class:`~gatepose.mapping.track.TrackMapper`.

A mapper is fed once per image: ``update(T_w_c, gate_poses)`` with the camera pose in the
world ``T_w_c`` (4, 4) (``T_w_b @ T_b_c`` from the state estimate) and that image's
PnP results (a sequence of :class:`~gatepose.containers.GatePose`, rejected ones are
skipped). ``gates`` is the current map (list of :class:`~gatepose.containers.MapGate`,
``T_w_g`` (4, 4) each) and ``hits`` the detections merged into each map gate.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Sequence

import numpy as np

from gatepose.containers import GatePose, MapGate
from gatepose.geometry import upright_gate

__all__ = ["Mapper", "MAPPERS", "world_gate_poses"]

MAPPERS = ("paper", "track")


def world_gate_poses(T_w_c: np.ndarray, gate_poses: Sequence[GatePose]) -> list[tuple[np.ndarray, GatePose]]:
    """``(T_w_g (4, 4), pose)`` for every accepted pose: ``T_w_g = T_w_c @ T_c_g``, turned
    upright (:func:`gatepose.geometry.upright_gate`, world z up): corners named as they
    look in a rolled image give PnP poses turned by a multiple of 90 deg about the normal.

    Returns an empty list when ``T_w_c`` is not finite (no state estimate for this image).
    """
    T_w_c = np.asarray(T_w_c, dtype=float)
    if T_w_c.shape != (4, 4) or not np.all(np.isfinite(T_w_c)):
        return []
    return [(upright_gate(T_w_c @ p.T_c_g), p) for p in gate_poses if p.ok]


class Mapper(ABC):
    """One image at a time: ``update`` then read ``gates`` / ``hits``."""

    name: str = ""

    @abstractmethod
    def update(self, T_w_c: np.ndarray, gate_poses: Sequence[GatePose]) -> None:
        """Fold one image's gate poses (camera frame) into the map, camera pose ``T_w_c`` (4, 4)."""

    @property
    @abstractmethod
    def gates(self) -> list[MapGate]:
        """The current map: one :class:`MapGate` (``T_w_g`` (4, 4), hits) per gate."""

    @property
    def hits(self) -> list[int]:
        """Detections merged into each gate of :attr:`gates`, same order."""
        return [g.hits for g in self.gates]

    @abstractmethod
    def reset(self) -> None:
        """Forget the map."""
