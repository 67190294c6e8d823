"""Calibration lookup for TII flights: the camera preset and the camera-to-body transform
``T_b_c`` of ``drone_to_camera.json`` per flight name. Re-exported from :mod:`gatepose.dataset.tii`."""

from __future__ import annotations

import re
from importlib import resources
from pathlib import Path

import numpy as np

from gatepose import geometry as geo
from gatepose.errors import ConfigError, InputError
from gatepose.jsonio import read_json

__all__ = ["EXTRINSICS_KEYS", "extrinsics_key_for", "load_T_b_c", "camera_preset_for", "camera_for_flight"]

EXTRINSICS_KEYS = ("ellipse", "lemniscate", "trackRATM", "piloted")

_FLIGHT_RE = re.compile(r"flight-(\d+)([ap])-", re.IGNORECASE)


def extrinsics_key_for(flight_name: str) -> str:
    """Rotation key of ``drone_to_camera.json`` for a flight name.

    A piloted flight (``flight-03p-ellipse``, or ``piloted`` in the name) -> ``piloted``;
    else ``trackRATM``, ``lemniscate`` or ``ellipse`` by the name. ConfigError otherwise.
    """
    s = str(flight_name)
    m = _FLIGHT_RE.search(s)
    if (m and m.group(2).lower() == "p") or "piloted" in s.lower():
        return "piloted"
    low = s.lower()
    if "trackratm" in low:
        return "trackRATM"
    if "lemniscate" in low:
        return "lemniscate"
    if "ellipse" in low:
        return "ellipse"
    raise ConfigError(f"cannot tell the extrinsics key from flight name {s!r}: "
                      f"name one of {', '.join(EXTRINSICS_KEYS)} (--extrinsics-key)")


def load_T_b_c(path: str | Path | None = None, flight_name: str | None = None,
               key: str | None = None) -> np.ndarray:
    """Camera-to-body transform ``T_b_c`` (4, 4) from ``drone_to_camera.json``.

    ``path`` defaults to the packaged copy of the dataset's file. The rotation key is
    ``key`` if given, else chosen from ``flight_name`` (:func:`extrinsics_key_for`), else
    ``ellipse``. The quaternion (w, x, y, z) maps camera (RDF) vectors to the body (FLU):
    ``R_b_c``; the translation is the camera's position in the body frame (m).
    """
    if path is None:
        ref = resources.files("gatepose") / "data" / "calibration" / "drone_to_camera.json"
        with resources.as_file(ref) as p:
            return load_T_b_c(p, flight_name, key)
    path = Path(path)
    data = read_json(path, missing="extrinsics file not found", invalid="not valid JSON")
    if key is None:
        key = extrinsics_key_for(flight_name) if flight_name else "ellipse"
    try:
        tr = data["translation"]
        rot = data["rotation"]
    except (KeyError, TypeError):
        raise InputError(f"{path}: needs 'translation' and 'rotation' fields") from None
    if not isinstance(rot, dict) or key not in rot:
        have = sorted(rot) if isinstance(rot, dict) else []
        raise ConfigError(f"{path}: no rotation key {key!r} (has {', '.join(have)})")
    try:
        t = np.array([float(tr[a]) for a in "xyz"])
        q = np.array([float(rot[key][a]) for a in "wxyz"])
    except (KeyError, TypeError, ValueError) as e:
        raise InputError(f"{path}: field {e} missing or not a number under translation/rotation.{key}") from None
    if not (np.all(np.isfinite(t)) and np.all(np.isfinite(q))) or np.linalg.norm(q) < 1e-9:
        raise InputError(f"{path}: rotation.{key} / translation must be finite and non-zero")
    return geo.se3(geo.quat_wxyz_to_matrix(q), t)


def camera_preset_for(flight_name: str) -> str:
    """Camera preset name for a flight: ellipse/lemniscate -> ``tii-ellipse-lemniscate``,
    trackRATM -> ``tii-trackRATM-autonomous`` or ``-piloted``. ConfigError otherwise."""
    low = str(flight_name).lower()
    if "trackratm" in low:
        return "tii-trackRATM-piloted" if extrinsics_key_for(flight_name) == "piloted" else "tii-trackRATM-autonomous"
    if "ellipse" in low or "lemniscate" in low:
        return "tii-ellipse-lemniscate"
    raise ConfigError(f"cannot tell the camera from flight name {flight_name!r}: pass a calibration (--camera)")


def camera_for_flight(flight_name: str):
    """The built-in :class:`gatepose.camera.Camera` matching a flight's name."""
    from gatepose.camera import Camera

    return Camera.preset(camera_preset_for(flight_name))
