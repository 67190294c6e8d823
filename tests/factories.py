"""Shared test factories: synthetic flights in memory and on disk (``from tests.factories import ...``).

``make_flight`` flies a drone once (``laps``) around an ellipse at gate height through
``n_gates`` upright gates standing on the floor, placed on the same ellipse with their
normal (x) along the direction of travel. The drone is pitched forward so that the
up-tilted camera (``drone_to_camera.json``, ellipse key) looks ahead at the next gates.
Everything is deterministic for ``seed`` (which only adds optional pose noise).
"""

from __future__ import annotations

from pathlib import Path
from typing import Sequence

import numpy as np

from gatepose import geometry as geo
from gatepose.containers import Flight
from gatepose.gate import GateModel

__all__ = ["make_flight", "make_flight_dir", "gate_layout", "ellipse_pose"]


def ellipse_pose(phase: np.ndarray, semi_axes=(8.0, 3.0), height: float = 1.95) -> tuple[np.ndarray, np.ndarray]:
    """Points (N, 3) on the ellipse at angles ``phase`` (N,) and unit tangents (N, 3) (counter-clockwise)."""
    a, b = semi_axes
    ph = np.asarray(phase, dtype=float)
    p = np.stack([a * np.cos(ph), b * np.sin(ph), np.full_like(ph, height)], axis=1)
    t = np.stack([-a * np.sin(ph), b * np.cos(ph), np.zeros_like(ph)], axis=1)
    return p, t / np.linalg.norm(t, axis=1, keepdims=True)


def gate_layout(n_gates: int = 4, semi_axes=(8.0, 3.0), gate_model: GateModel | None = None,
                phase0: float = 0.0) -> np.ndarray:
    """Static upright gate poses ``T_w_g`` (G, 4, 4) on the ellipse, normal along the travel direction."""
    gm = gate_model or GateModel()
    height = gm.stand_height + gm.outer_side / 2  # gate stands on the floor z = 0
    phases = phase0 + 2 * np.pi * np.arange(n_gates) / n_gates
    p, t = ellipse_pose(phases, semi_axes, height)
    yaw = np.arctan2(t[:, 1], t[:, 0])
    R = geo.rpy_to_matrix(np.stack([np.zeros(n_gates), np.zeros(n_gates), yaw], axis=1))
    return geo.se3(R, p)


def make_flight(n_frames: int = 120, n_gates: int = 4, seed: int = 0, *, name: str = "flight-01a-ellipse",
                fps: float = 120.0, laps: float = 1.0, semi_axes=(8.0, 3.0), pitch_deg: float = 35.0,
                start_phase: float = -0.35, gate_model: GateModel | None = None, noise_m: float = 0.0,
                nan_rows: Sequence[int] = (), frozen_rows: Sequence[int] = (),
                t0_us: int = 1_700_000_000_000_000) -> Flight:
    """An in-memory flight (``Flight``) with ``n_frames`` rows at ``fps`` and ``n_gates`` static gates.

    ``nan_rows`` get a NaN drone pose (MoCap dropout), ``frozen_rows`` repeat the previous
    row's pose exactly (frozen MoCap); ``valid`` is False on both. ``T_w_g_rigid`` is the
    static layout per row, ``gate_markers`` its outer frame corners (tl, tr, br, bl).
    ``noise_m`` adds Gaussian noise (m) to the drone positions (seeded). ``laps < 0``
    flies clockwise, through every gate from its back side.
    """
    from gatepose.dataset.tii import markers_from_gate_pose

    gm = gate_model or GateModel()
    rng = np.random.default_rng(seed)
    n = int(n_frames)
    ts = t0_us + np.round(np.arange(n) * 1e6 / fps).astype(np.int64)
    height = gm.stand_height + gm.outer_side / 2
    phase = start_phase + 2 * np.pi * laps * np.arange(n) / max(n, 1)
    p, t = ellipse_pose(phase, semi_axes, height)
    p[:, 2] += 0.1 * np.sin(3 * phase)  # a little climb and descent
    if noise_m > 0:
        p += rng.normal(0, noise_m, p.shape)
    if laps < 0:
        t = -t  # flying clockwise: gates are passed from behind
    yaw = np.arctan2(t[:, 1], t[:, 0])
    rpy = np.stack([np.zeros(n), np.full(n, np.deg2rad(pitch_deg)), yaw], axis=1)
    T_w_b = geo.se3(geo.rpy_to_matrix(rpy), p)
    valid = np.ones(n, dtype=bool)
    for r in frozen_rows:
        if r <= 0:
            raise ValueError("a frozen row repeats the previous one: row must be >= 1")
        T_w_b[r] = T_w_b[r - 1]
        valid[r] = False
    for r in nan_rows:
        T_w_b[r] = np.nan
        valid[r] = False
    T_w_g = gate_layout(n_gates, semi_axes, gm)
    T_w_g_rigid = np.broadcast_to(T_w_g, (n, n_gates, 4, 4)).copy()
    markers = np.broadcast_to(markers_from_gate_pose(T_w_g, gm), (n, n_gates, 4, 3)).copy()
    return Flight(name=name, timestamps_us=ts, T_w_b=T_w_b, valid=valid,
                  gate_ids=np.arange(1, n_gates + 1), T_w_g_rigid=T_w_g_rigid, gate_markers=markers)


def make_flight_dir(tmp_path, name: str = "flight-01a-ellipse", n_frames: int = 120,
                    with_images: bool = False, write_500hz: bool = False, with_labels: bool = False,
                    **kwargs) -> Path:
    """Write ``make_flight(n_frames, name=name, **kwargs)`` under ``tmp_path`` with ``write_flight``.

    Returns the flight folder ``tmp_path/name``. ``with_images`` writes a plain gray
    640x480 JPEG per frame (same name as ``img_filename``) so image paths exist;
    ``with_labels`` writes the projection labels (real ellipse calibration and extrinsics
    chosen from ``name``) into ``label_<name>/`` (none for dropout rows).
    """
    import dataclasses

    from gatepose.dataset.tii import write_flight

    flight = make_flight(n_frames, name=name, **kwargs)
    if with_labels:
        from gatepose.dataset.tii import camera_for_flight, load_T_b_c
        from gatepose.gate import GateModel
        from gatepose.labelling.projection import ProjectionConfig, project_flight

        cfg = ProjectionConfig(gate_model=kwargs.get("gate_model") or GateModel(), mocap_smoothing_ms=0.0)  # truth
        p = project_flight(flight, camera_for_flight(name), load_T_b_c(flight_name=name), cfg)
        flight = dataclasses.replace(flight, labels=[lb if ok else None for lb, ok in zip(p.labels, p.frame_ok)])
    # fixed, name-independent image names (readers take whatever img_filename holds);
    # the released {IMG_NUM:05d}_{TIMESTAMP}.jpg naming is tested in tests/dataset
    cam_dir = Path(tmp_path) / name / f"camera_{name}"
    flight = dataclasses.replace(flight, image_paths=[cam_dir / f"frame_{k:06d}.jpg" for k in range(n_frames)])
    layout = write_flight(flight, Path(tmp_path), write_500hz=write_500hz)
    if with_images:
        import cv2

        ok, buf = cv2.imencode(".jpg", np.full((480, 640, 3), 128, np.uint8))
        assert ok
        data = buf.tobytes()
        layout.camera_dir.mkdir(parents=True, exist_ok=True)
        for k in range(n_frames):
            (layout.camera_dir / f"frame_{k:06d}.jpg").write_bytes(data)
    return layout.dir
