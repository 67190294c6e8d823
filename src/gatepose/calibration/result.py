"""The calibration's result and its file.

The file (``gatepose calibrate --out CALIB.json``) is one JSON object that the dataset's
own readers take as it is:

- ``translation`` {x, y, z} and ``rotation`` {<key>: {w, x, y, z}}: the shape of
  ``drone_to_camera.json`` (:func:`gatepose.dataset.tii.load_T_b_c` with the flight's
  extrinsics key), the quaternion mapping camera (RDF) vectors into the body (FLU);
- ``mtx`` (3 x 3) and ``dist`` ([[k1, k2, p1, p2, k3]]), ``width``, ``height``: the
  shape of the dataset's camera calibration (:meth:`gatepose.camera.Camera.from_file`);
- ``time_offset_s``: frame t is labelled with the CSV pose at ``t + time_offset_s``
  (``label project --time-offset-ms`` / 1000);
- for reading by people and scripts, the same estimate as ``T_b_c`` (4 x 4), ``K``
  (3 x 3), ``dist`` and their standard deviations (``T_b_c_std``: rotation about the
  camera's axes in deg and translation in m; ``time_offset_s_std``; ``K_std`` 3 x 3),
  the names of ``sim_truth.json``; plus the fit's statistics.

:func:`read_calibration` gives back a :class:`Calibration` (camera, ``T_b_c``, offset)
that ``label project``, ``map``, ``bag`` and the ROS nodes take (``--calibration``).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from gatepose import geometry as geo
from gatepose.camera import Camera, CameraError
from gatepose.errors import InputError
from gatepose.jsonio import read_json

__all__ = ["Calibration", "CalibrationResult", "read_calibration", "write_calibration"]


@dataclass(frozen=True, eq=False)
class Calibration:
    """What the commands apply: ``camera`` (intrinsics), ``T_b_c`` (4, 4), ``time_offset_s``
    (frame t uses the CSV pose at ``t + time_offset_s``), ``key`` (the rotation key) and
    ``path`` (the file it came from, if any)."""

    camera: Camera
    T_b_c: np.ndarray
    time_offset_s: float = 0.0
    key: str = "ellipse"
    path: Path | None = None


@dataclass(eq=False)
class CalibrationResult:
    """What :func:`gatepose.calibration.calibrate_flight` estimated, and how well.

    Attributes:
        flight, source: the flight's name; ``"labels"`` or the model file.
        key: the extrinsics key the nominal mount came from (and the file's rotation key).
        calibration: the estimate (:class:`Calibration`).
        T_b_c_nominal: (4, 4) the file's mount; camera_nominal: the file's camera.
        std: per free parameter its standard deviation (rotations in deg about the
            camera's axes, translations in m, the offset in s, focal scales relative,
            principal-point shifts in px).
        nominal_px, calibrated_px: ``{"median", "p95", "rms", "n"}`` of the corner
            reprojection error (px) at the file's values and after the calibration.
        n_frames, n_labels, n_matched, n_outliers: what the fit used.
        init: ``"nominal"`` or ``"vote"`` (started from the labels' own mount rotation).
        rotation_change_deg: the estimate's rotation against the file's.
        flagged: the change exceeds the flag threshold: the file's mount is wrong.
        seconds: wall time.
        gate_source: where the gate poses came from (``"markers"`` or ``"rigid-body"``).
        notes: what the user should know about the inputs (e.g. a fallback to the rigid bodies).
        std_parts: where the uncertainty comes from: ``{part: {name: std}}`` (units of
            ``std``) for ``"frames"`` (the clustered Jacobian), ``"gate_prior"`` (the gates'
            definition error, propagated), ``"jacobian"`` (the two combined),
            ``"gate_jackknife"`` and ``"bootstrap"`` where run; ``std`` is the largest.
    """

    flight: str
    source: str
    key: str
    calibration: Calibration
    T_b_c_nominal: np.ndarray
    camera_nominal: Camera
    std: dict
    nominal_px: dict
    calibrated_px: dict
    n_frames: int
    n_labels: int
    n_matched: int
    n_outliers: int
    init: str
    rotation_change_deg: float
    flagged: bool
    seconds: float
    std_source: dict = field(default_factory=dict)
    gate_source: str = ""
    notes: list = field(default_factory=list)
    std_parts: dict = field(default_factory=dict)

    @property
    def T_b_c(self) -> np.ndarray:
        return self.calibration.T_b_c

    @property
    def time_offset_s(self) -> float:
        return self.calibration.time_offset_s

    def _std_blocks(self) -> dict:
        s = self.std
        K = self.calibration.camera.K
        K_std = np.zeros((3, 3))
        K_std[0, 0] = s.get("fx_scale", s.get("focal_scale", 0.0)) * K[0, 0]
        K_std[1, 1] = s.get("fy_scale", s.get("focal_scale", 0.0)) * K[1, 1]
        K_std[0, 2], K_std[1, 2] = s.get("cx_shift_px", 0.0), s.get("cy_shift_px", 0.0)
        return {"T_b_c_std": {"rotation_deg": [s.get(f"rot_{a}", 0.0) for a in "xyz"],
                              "translation_m": [s.get(f"t_{a}", 0.0) for a in "xyz"]},
                "time_offset_s_std": s.get("time_offset_s", 0.0), "K_std": K_std.tolist()}

    def to_dict(self) -> dict:
        cal = self.calibration
        return {"flight": self.flight, "source": self.source, "key": self.key,
                "T_b_c": cal.T_b_c.tolist(), "time_offset_s": cal.time_offset_s,
                "K": cal.camera.K.tolist(), "dist": cal.camera.dist.tolist(), **self._std_blocks(),
                "T_b_c_nominal": np.asarray(self.T_b_c_nominal).tolist(), "K_nominal": self.camera_nominal.K.tolist(),
                "std": self.std, "std_source": self.std_source, "nominal_px": self.nominal_px,
                "calibrated_px": self.calibrated_px, "n_frames": self.n_frames, "n_labels": self.n_labels,
                "n_matched": self.n_matched, "n_outliers": self.n_outliers, "init": self.init,
                "rotation_change_deg": self.rotation_change_deg, "flagged": self.flagged, "seconds": self.seconds,
                "gate_source": self.gate_source, "notes": list(self.notes), "std_parts": self.std_parts}

    def summary(self) -> str:
        cal, s = self.calibration, self.std
        dR = np.degrees(geo.matrix_to_axis_angle(np.asarray(self.T_b_c_nominal)[:3, :3].T @ cal.T_b_c[:3, :3]))
        dt = (cal.T_b_c[:3, 3] - np.asarray(self.T_b_c_nominal)[:3, 3]) * 1000
        K, K0 = cal.camera.K, self.camera_nominal.K
        r_std = " ".join(f"{s.get('rot_' + a, 0.0):.3f}" for a in "xyz")
        t_std = " ".join(f"{1000 * s.get('t_' + a, 0.0):.1f}" for a in "xyz")
        lines = [f"{self.flight}: calibrated from {self.n_matched}/{self.n_labels} labels in {self.n_frames} frames "
                 f"({self.source}; gates: {self.gate_source}; {self.n_outliers} corners rejected) "
                 f"[{self.seconds:.1f} s]",
                 f"  mount rotation vs '{self.key}' file: {self.rotation_change_deg:.3f} deg "
                 f"(about camera x y z: {dR[0]:+.3f} {dR[1]:+.3f} {dR[2]:+.3f} deg, "
                 f"std {r_std})",
                 f"  mount translation change: {dt[0]:+.1f} {dt[1]:+.1f} {dt[2]:+.1f} mm "
                 f"(std {t_std})",
                 f"  time offset: {1000 * cal.time_offset_s:+.2f} ms (std {1000 * s.get('time_offset_s', 0.0):.2f})",
                 f"  fx fy: {K[0, 0]:.2f} {K[1, 1]:.2f} (file {K0[0, 0]:.2f} {K0[1, 1]:.2f}); "
                 f"cx cy: {K[0, 2]:.2f} {K[1, 2]:.2f} (file {K0[0, 2]:.2f} {K0[1, 2]:.2f})",
                 f"  reprojection: file median {self.nominal_px['median']:.2f} / p95 {self.nominal_px['p95']:.2f} px"
                 f" -> calibrated {self.calibrated_px['median']:.2f} / {self.calibrated_px['p95']:.2f} px"]
        lines += [f"  note: {n}" for n in self.notes]
        if self.flagged:
            lines.append(f"  WARNING: the file's mount rotation is off by {self.rotation_change_deg:.1f} deg for "
                         f"this flight (key '{self.key}'): use this calibration, not the file")
        return "\n".join(lines)


def write_calibration(path: str | Path, result: CalibrationResult) -> Path:
    """Write the calibration file (the layout of this module's docstring), atomically."""
    from gatepose.jsonio import write_json

    cal = result.calibration
    q = geo.matrix_to_quat_wxyz(cal.T_b_c[:3, :3])
    t = cal.T_b_c[:3, 3]
    data = {"translation": {a: float(v) for a, v in zip("xyz", t)},
            "rotation": {result.key: {a: float(v) for a, v in zip("wxyz", q)}},
            "mtx": cal.camera.K.tolist(), "dist": [cal.camera.dist.tolist()],
            "width": cal.camera.width, "height": cal.camera.height, **result.to_dict()}
    data["dist"] = [cal.camera.dist.tolist()]  # the dataset's shape wins over to_dict's flat list
    return write_json(path, data)


def read_calibration(path: str | Path) -> Calibration:
    """The :class:`Calibration` of a file written by :func:`write_calibration` (or any file
    holding both a ``drone_to_camera.json`` and a camera calibration, plus an optional
    ``time_offset_s``). InputError naming the file and the field otherwise."""
    from gatepose.dataset.tii import load_T_b_c

    p = Path(path)
    data = read_json(p, missing="calibration file not found", invalid="not valid JSON")
    if not isinstance(data, dict) or not isinstance(data.get("rotation"), dict) or len(data["rotation"]) != 1:
        raise InputError(f"{p}: field 'rotation' must hold exactly one key (the flight's extrinsics key)")
    key = next(iter(data["rotation"]))
    T_b_c = load_T_b_c(p, key=key)
    try:
        camera = Camera.from_file(p)
    except CameraError as e:
        raise InputError(str(e)) from None
    off = data.get("time_offset_s", 0.0)
    if isinstance(off, bool) or not isinstance(off, (int, float)) or not np.isfinite(off):
        raise InputError(f"{p}: field 'time_offset_s' must be a finite number of seconds, got {off!r}")
    return Calibration(camera=camera, T_b_c=T_b_c, time_offset_s=float(off), key=key, path=p)
