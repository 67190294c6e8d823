"""Calibrate a flight folder: read it, take its labels (or detect), solve, report.

:func:`calibrate_flight` is what ``gatepose calibrate FLIGHT_DIR (--labels | --model M)``
runs. The nominal camera and mount are the flight's (the built-in calibration and
``drone_to_camera.json`` key matching its name) unless :class:`CalibrationInputs` names
others; the gate poses are the MoCap's: by default from each gate's 4 markers (the dataset
spec's advice: the rigid body's axes are not trusted), from the rigid bodies where a flight
has no usable marker data (said in the result's notes) or where asked.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from gatepose.calibration.model import PoseTrack
from gatepose.calibration.result import Calibration, CalibrationResult
from gatepose.calibration.solve import CalibrationConfig, Observations, residual_stats, solve
from gatepose.errors import ConfigError, InputError

__all__ = ["CalibrationInputs", "calibrate_flight", "detected_labels", "flight_gate_poses"]


@dataclass(frozen=True)
class CalibrationInputs:
    """Where the nominal values and the gates come from.

    Attributes:
        camera: calibration JSON/NPZ (None: the built-in one matching the flight's name).
        extrinsics: ``drone_to_camera.json`` (None: the built-in copy).
        extrinsics_key: its rotation key (None: from the flight's name).
        gate_source: ``"markers"`` (the default; the rigid bodies for a flight where a
            gate has no finite marker row, with a note) or ``"rigid-body"``.
        gate_side: inner opening side (m).
    """

    camera: str | None = None
    extrinsics: str | None = None
    extrinsics_key: str | None = None
    gate_source: str = "markers"
    gate_side: float = 1.524

    def __post_init__(self) -> None:
        if self.gate_source not in ("rigid-body", "markers"):
            raise ConfigError(f"gate_source must be 'rigid-body' or 'markers', got {self.gate_source!r}")
        if not (np.isfinite(self.gate_side) and self.gate_side > 0):
            raise ConfigError(f"gate_side must be a positive number of metres, got {self.gate_side}")


def flight_gate_poses(flight, source: str) -> tuple[np.ndarray, str, list[str]]:
    """The flight's static gate poses ``T_w_g`` (G, 4, 4) from ``source``, the source used
    and the notes: ``"markers"`` falls back to the rigid bodies (for every gate, one source
    per flight) when a gate has no row with all 4 markers finite (columns missing or NaN)."""
    from gatepose.dataset.tii import gate_poses

    if source == "markers":
        m = np.asarray(flight.gate_markers, dtype=float).reshape(len(flight), flight.n_gates, -1)
        usable = np.all(np.isfinite(m), axis=2).any(axis=0)
        if not usable.all():
            ids = ", ".join(str(int(i)) for i in np.asarray(flight.gate_ids)[~usable])
            return gate_poses(flight, "rigid-body"), "rigid-body", [
                f"gate poses from the rigid bodies, not the markers: no marker data for gate(s) {ids}"]
    return gate_poses(flight, source), source, []


def detected_labels(flight, model, pipeline, camera, T_b_c, stride: int = 1, progress: bool = False) -> list:
    """Per row the detector's (refined, with ``pipeline.refine``) corners as GateLabels
    (visibility 2 where the corner confidence reaches ``pipeline.detector.kpt_conf``, else 0);
    None for rows not processed (invalid MoCap, no image, off the stride)."""
    import cv2

    from gatepose.containers import GateLabel
    from gatepose.gate import GateModel
    from gatepose.runtime.pipeline import FramePipeline

    pipe = FramePipeline.from_config(pipeline, camera, GateModel(), T_b_c, model=model, mapper=False)
    rows = [r for r in range(0, len(flight), stride)
            if flight.valid[r] and flight.image_paths and flight.image_paths[r] is not None]
    if progress:
        from tqdm import tqdm

        rows = tqdm(rows, desc=f"detect {flight.name}", unit="img")
    out: list = [None] * len(flight)
    for r in rows:
        image = cv2.imread(str(flight.image_paths[r]), cv2.IMREAD_COLOR)
        if image is None:
            continue
        dets, _ = pipe.estimate_poses(pipe.detector.detect(image), image)
        out[r] = [GateLabel(np.r_[(d.box_xyxy[:2] + d.box_xyxy[2:]) / 2, d.box_xyxy[2:] - d.box_xyxy[:2]],
                            d.corners_px, np.where(d.corner_conf >= pipe.kpt_conf, 2, 0)) for d in dets]
    return out


def calibrate_flight(flight_dir: str | Path, config: CalibrationConfig | None = None, *,
                     inputs: CalibrationInputs | None = None, model: str | Path | None = None,
                     pipeline=None, stride: int = 1, progress: bool = False) -> CalibrationResult:
    """Estimate a flight's camera mount, time offset and intrinsic corrections.

    Args:
        flight_dir: a TII flight folder.
        config: the estimator's settings (:class:`CalibrationConfig`).
        inputs: nominal camera / extrinsics / gates (:class:`CalibrationInputs`).
        model: an exported detector: its refined corners instead of the flight's labels.
        pipeline: a :class:`~gatepose.runtime.config.PipelineConfig` for ``model``
            (detector thresholds, refinement); None: the defaults.
        stride: with ``model``, detect on every ``stride``-th image.

    Returns:
        :class:`CalibrationResult`; write it with :func:`write_calibration`.
    """
    from gatepose.camera import Camera, CameraError
    from gatepose.dataset.tii import camera_for_flight, extrinsics_key_for, load_T_b_c, read_flight

    t0 = time.perf_counter()
    cfg = config or CalibrationConfig()
    inp = inputs or CalibrationInputs()
    flight_dir = Path(flight_dir)
    if not flight_dir.is_dir():
        raise InputError(f"{flight_dir}: not a flight folder")
    flight = read_flight(flight_dir, read_labels=model is None)
    try:
        camera0 = camera_for_flight(flight.name) if inp.camera is None else Camera.from_file(inp.camera)
    except CameraError as e:
        raise InputError(str(e)) from None
    key = inp.extrinsics_key or extrinsics_key_for(flight.name)
    T_b_c0 = load_T_b_c(inp.extrinsics, flight.name, key)
    if model is None:
        labels = flight.labels
        if labels is None or not any(labels):
            raise InputError(f"{flight_dir}: no labels to calibrate from (label_{flight.name}/ is empty)")
        source = "labels"
    else:
        from gatepose.runtime.config import PipelineConfig

        labels = detected_labels(flight, model, pipeline or PipelineConfig(), camera0, T_b_c0, stride, progress)
        source = str(model)
    obs = Observations.from_labels(labels, cfg.min_visibility)
    track = PoseTrack(flight, smooth_s=cfg.smooth_ms / 1000.0)
    T_w_g, gate_source, notes = flight_gate_poses(flight, inp.gate_source)
    fit = solve(obs, track, T_w_g, camera0, T_b_c0, inp.gate_side, cfg,
                gate_cov=gate_definition_cov(flight, T_w_g, gate_source, cfg))
    std = _user_units(fit.names, fit.std)
    return CalibrationResult(
        flight=flight.name, source=source, key=key,
        calibration=Calibration(fit.camera, fit.T_b_c, float(fit.full[6]), key),
        T_b_c_nominal=T_b_c0, camera_nominal=camera0, std=std, nominal_px=residual_stats(fit.nominal_px),
        calibrated_px=residual_stats(fit.residuals_px), n_frames=fit.n_frames, n_labels=fit.n_labels,
        n_matched=fit.n_matched, n_outliers=fit.n_outliers, init=fit.init,
        rotation_change_deg=fit.rotation_change_deg, flagged=bool(fit.flagged),
        seconds=time.perf_counter() - t0, std_source=dict(zip(fit.names, fit.std_source)),
        gate_source=gate_source, notes=notes,
        std_parts={part: _user_units(fit.names, v) for part, v in fit.std_parts.items()})


def _user_units(names, values) -> dict:
    """``{name: value}`` with rotations in deg (the fit's are rad)."""
    return {n: float(np.degrees(v)) if n.startswith("rot_") else float(v) for n, v in zip(names, values)}


def gate_definition_cov(flight, T_w_g: np.ndarray, source: str, cfg: CalibrationConfig) -> np.ndarray:
    """The gate poses' definition covariance (G, 6, 6) (:mod:`gatepose.calibration.gate_prior`)
    of ``source``: markers at ``cfg.gate_marker_mm`` per coordinate at their median positions
    (as :func:`~gatepose.dataset.tii.gate_poses` takes them), rigid bodies at
    ``cfg.gate_rigid_mm`` / ``cfg.gate_rigid_deg``."""
    from gatepose.calibration.gate_prior import marker_pose_cov, rigid_pose_cov

    if source != "markers":
        return rigid_pose_cov(len(T_w_g), cfg.gate_rigid_mm / 1000.0, cfg.gate_rigid_deg)
    rows = flight.valid if np.any(flight.valid) else np.ones(len(flight), bool)
    med = np.full((flight.n_gates, 4, 3), np.nan)
    for k in range(flight.n_gates):
        for sel in (rows, slice(None)):
            m = flight.gate_markers[sel, k]
            m = m[np.all(np.isfinite(m.reshape(len(m), -1)), axis=1)]
            if len(m):
                med[k] = np.median(m, axis=0)
                break
    return marker_pose_cov(med, T_w_g, cfg.gate_marker_mm / 1000.0)
