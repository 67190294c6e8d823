"""The simulator's error sources (:class:`FlightErrors`), their YAML file and ``sim_truth.json``.

``gatepose synth flight --errors ERRORS.yaml`` reads every source from a file whose keys
are :class:`FlightErrors`' fields, the MoCap model's under ``mocap:``::

    time_offset_s: 0.008          # the CSV row at camera time t holds the MoCap state at t + 8 ms
    extrinsic_rot_deg_ellipse: 1.5
    extrinsic_trans_m: 0.01
    focal_error: 0.02
    calibration_seed: 7           # seed of the mount, lens and gate-shape errors
    mocap_seed: 3                 # seed of the MoCap noise and dropouts (default: the flight's)
    mocap: {drone_rot_sigma_deg: 0.1, dropout_rate_hz: 0.0}

Keys left out keep their defaults; an unknown key is one ConfigError naming the file and
the key. Every simulated flight folder gets ``sim_truth.json`` (:func:`write_sim_truth`):
the true mount ``T_b_c`` (4 x 4), ``time_offset_s``, the true ``K`` (3 x 3) and ``dist``,
the names and conventions of ``gatepose calibrate``'s result, so the two compare key by key.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from gatepose import geometry as geo
from gatepose.errors import ConfigError
from gatepose.synth.mocap import MocapConfig

__all__ = ["FlightErrors", "load_flight_errors", "write_sim_truth", "SIM_TRUTH_NAME"]

#: File name of the simulator's truth in each flight folder.
SIM_TRUTH_NAME = "sim_truth.json"


@dataclass(frozen=True)
class FlightErrors:
    """The error sources between image truth and CSV (thesis 4.6), each a parameter.

    Defaults (physical reasoning; see ``docs/simulator.md``):

    Attributes:
        time_offset_s: camera-MoCap clock offset (s): the CSV row of a frame holds the
            MoCap state ``time_offset_s`` later than the exposure: USB/driver
            latency of a 120 Hz camera stamped on arrival (5 ms; one frame is 8.3 ms).
        extrinsic_rot_deg_ellipse, extrinsic_rot_deg_lemniscate: rotation error (deg)
            of the true camera mount against ``drone_to_camera.json`` about a random
            axis, fixed per trajectory (one mount each; the thesis measured only the
            translation and *assumed* the axes aligned but for the tilt): 0.75 deg for
            the 50 deg ellipse mount, 2.5 deg for the re-mounted 40 deg lemniscate camera
            (the thesis' label baseline is twice as large on the lemniscate).
        extrinsic_trans_m: translation error (m) of the true mount, random direction in
            the camera frame, fixed per trajectory (0: the thesis measured it).
        mount_tilt_deg: an extra up-tilt (deg, about the camera's x axis) of the true
            camera on top of the random-axis error: a mount that is not the file's angle
            (a 60 deg quaternion for a 30 deg camera is ``mount_tilt_deg: -30``).
        focal_error: relative error of the true fx, fy against the calibration (1 %,
            a typical wide-angle calibration; random sign per axis, same camera always).
        principal_point_px: principal-point error (px, random direction).
        gate_nonsquare_m: RMS corner displacement (m) of the true gates from the
            1.524 m square (5 mm: frames are not rigid; same gates in every flight).
        mocap: the MoCap noise/dropout model.
        calibration_seed: seed of the calibration-type errors (mount, lens, gate shapes),
            which are the same across flights (not the flight's seed).
        mocap_seed: seed of the MoCap noise and dropouts (None: the flight's seed).
    """

    time_offset_s: float = 0.005
    extrinsic_rot_deg_ellipse: float = 0.75
    extrinsic_rot_deg_lemniscate: float = 2.5
    extrinsic_trans_m: float = 0.0
    mount_tilt_deg: float = 0.0
    focal_error: float = 0.01
    principal_point_px: float = 2.0
    gate_nonsquare_m: float = 0.005
    mocap: MocapConfig = field(default_factory=MocapConfig)
    calibration_seed: int = 2024
    mocap_seed: int | None = None

    def __post_init__(self) -> None:
        for name in ("time_offset_s", "extrinsic_rot_deg_ellipse", "extrinsic_rot_deg_lemniscate",
                     "extrinsic_trans_m", "mount_tilt_deg", "focal_error", "principal_point_px",
                     "gate_nonsquare_m"):
            if not np.isfinite(getattr(self, name)):
                raise ConfigError(f"errors.{name} must be finite, got {getattr(self, name)}")
        for name in ("extrinsic_rot_deg_ellipse", "extrinsic_rot_deg_lemniscate", "extrinsic_trans_m",
                     "focal_error", "principal_point_px", "gate_nonsquare_m"):
            if getattr(self, name) < 0:
                raise ConfigError(f"errors.{name} must be >= 0, got {getattr(self, name)}")
        if not self.focal_error < 0.5:
            raise ConfigError(f"errors.focal_error must be < 0.5, got {self.focal_error}")

    @classmethod
    def none(cls) -> "FlightErrors":
        """Every error source off: labels == project_labels of the CSV."""
        return cls(time_offset_s=0.0, extrinsic_rot_deg_ellipse=0.0, extrinsic_rot_deg_lemniscate=0.0,
                   focal_error=0.0, principal_point_px=0.0, gate_nonsquare_m=0.0, mocap=MocapConfig.perfect())

    def extrinsic_rot_deg(self, trajectory: str) -> float:
        """The mount's rotation error (deg) for a trajectory kind."""
        return float(getattr(self, f"extrinsic_rot_deg_{trajectory}"))

    def mount_error(self, trajectory: str, R_err: np.ndarray) -> np.ndarray:
        """``T_c_ctrue`` (4, 4): the true camera in the file's camera frame, so that
        ``T_b_c_true = T_b_c_file @ mount_error``. ``R_err`` (3, 3) is the random-axis
        rotation error; the tilt turns about the camera's x axis (positive: further up),
        the translation error has its own seed stream (same mount for every flight)."""
        from gatepose.synth.trajectories import TRAJECTORIES

        rng = np.random.default_rng([int(self.calibration_seed), 4, TRAJECTORIES.index(trajectory)])
        d = rng.normal(size=3)
        d *= float(self.extrinsic_trans_m) / np.linalg.norm(d)
        # camera x right, y down, z forward: a positive turn about x moves the optical axis up
        R_tilt = geo.axis_angle_to_matrix(np.array([np.radians(self.mount_tilt_deg), 0.0, 0.0]))
        return geo.se3(R_tilt @ np.asarray(R_err, dtype=float), d)

    def to_dict(self) -> dict:
        return asdict(self)


def load_flight_errors(path: str | Path) -> FlightErrors:
    """:class:`FlightErrors` from a YAML file (keys = its fields, ``mocap:`` a section of
    :class:`~gatepose.synth.mocap.MocapConfig`'s); ConfigError naming the file and an
    unknown or bad key."""
    from gatepose.config import load_config

    return load_config(FlightErrors, path)


def write_sim_truth(flight_dir: str | Path, T_b_c: np.ndarray, mocap_lag_s: float, camera,
                    errors: FlightErrors | None = None) -> Path:
    """Write ``<flight_dir>/sim_truth.json``: what a calibration of the flight should find.

    Args:
        flight_dir: the flight folder.
        T_b_c: (4, 4) the true camera pose in the body frame.
        mocap_lag_s: :attr:`FlightErrors.time_offset_s` (the CSV row at camera time t
            holds the MoCap state at ``t + mocap_lag_s``).
        camera: the true :class:`~gatepose.camera.Camera` (``K`` (3, 3), ``dist`` (5,)).
        errors: the flight's error sources, recorded as they were.

    ``time_offset_s`` is written in the calibration's convention (label frame t with the
    CSV pose at ``t + time_offset_s``, as ``label project --time-offset-ms``), i.e.
    ``-mocap_lag_s``.
    """
    from gatepose.jsonio import write_json

    data = {
        "T_b_c": np.asarray(T_b_c, dtype=float).tolist(),
        "time_offset_s": -float(mocap_lag_s),
        "K": np.asarray(camera.K, dtype=float).tolist(),
        "dist": np.asarray(camera.dist, dtype=float).tolist(),
        "width": int(camera.width), "height": int(camera.height),
        "convention": "T_b_c maps camera (RDF) to body (FLU); frame t is labelled with the CSV pose at "
                      "t + time_offset_s",
        "errors": None if errors is None else errors.to_dict(),
    }
    return write_json(Path(flight_dir) / SIM_TRUTH_NAME, data)
