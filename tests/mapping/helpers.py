"""Synthetic mapping sequences: a camera flying a circle through 4 gates, PnP on noisy corners."""

from __future__ import annotations

import numpy as np

from gatepose.camera import Camera
from gatepose.gate import GateModel
from gatepose.geometry import axis_angle_to_matrix, invert, se3
from gatepose.pose import estimate_gate_pose

CAM = Camera.preset("tii-ellipse-lemniscate")
GATE = GateModel()


def camera_on_circle(phase: float, radius: float, height: float, direction: int) -> np.ndarray:
    """``T_w_c`` (4, 4): camera on a circle, looking along the tangent (``direction`` +1 / -1)."""
    p = np.array([radius * np.cos(phase), radius * np.sin(phase), height])
    f = direction * np.array([-np.sin(phase), np.cos(phase), 0.0])
    # Look slightly inwards so the next gates stay in view.
    f = f - 0.25 * np.array([np.cos(phase), np.sin(phase), 0.0])
    f /= np.linalg.norm(f)
    r = np.cross(f, [0.0, 0.0, 1.0])
    r /= np.linalg.norm(r)
    return se3(np.stack([r, np.cross(f, r), f], axis=1), p)


def circle_gates(radius: float = 6.0, height: float = 1.5, n: int = 4) -> np.ndarray:
    """``T_w_g`` (n, 4, 4) on the circle, normal along the counter-clockwise tangent."""
    out = []
    for ph in 2 * np.pi * (np.arange(n) + 0.5) / n:
        x = np.array([-np.sin(ph), np.cos(ph), 0.0])
        z = np.array([0.0, 0.0, 1.0])
        out.append(se3(np.stack([x, np.cross(z, x), z], axis=1),
                       [radius * np.cos(ph), radius * np.sin(ph), height]))
    return np.asarray(out)


def synthetic_sequence(frames_per_lap: int = 150, laps=(1, -1), noise_px: float = 0.0,
                       outlier_rate: float = 0.0, cam_rot_noise_deg: float = 0.0, seed: int = 0,
                       max_range_m: float = 14.0):
    """Frames of a flight: ``(frames, T_w_g_true)``.

    ``frames`` is a list of ``(T_w_c (4, 4), poses list[GatePose], T_w_c_measured (4, 4))``;
    ``laps`` gives each lap's direction (+1 counter-clockwise, the gates' normal; -1 sees
    their backs). Corners get Gaussian ``noise_px``; with ``outlier_rate`` one corner of a
    detection is displaced by 25 px; the state estimate ``T_w_c_measured`` is rotated by
    ``cam_rot_noise_deg`` (Gaussian per axis) around the camera centre.
    """
    rng = np.random.default_rng(seed)
    gates = circle_gates()
    frames = []
    for direction in laps:
        for k in range(frames_per_lap):
            ph = direction * 2 * np.pi * k / frames_per_lap
            T_w_c = camera_on_circle(ph, 6.0, 1.5, direction)
            poses = []
            for T_w_g in gates:
                T_c_g = invert(T_w_c) @ T_w_g
                if np.linalg.norm(T_c_g[:3, 3]) > max_range_m:
                    continue
                # Labels name corners as seen: from behind, the gate appears flipped.
                if T_c_g[:3, 0] @ T_c_g[:3, 3] < 0:
                    T_c_g = T_c_g @ np.diag([-1.0, -1.0, 1.0, 1.0])
                pix, ok = CAM.project(GATE.inner_corners() @ T_c_g[:3, :3].T + T_c_g[:3, 3])
                if not ok.all():
                    continue
                pix = pix + rng.normal(0, noise_px, pix.shape) if noise_px > 0 else pix
                if outlier_rate > 0 and rng.random() < outlier_rate:
                    pix[rng.integers(4)] += rng.normal(0, 1, 2) / np.sqrt(2) * 25.0
                p = estimate_gate_pose(pix, CAM, GATE)
                if p.ok:
                    poses.append(p)
            T_meas = T_w_c
            if cam_rot_noise_deg > 0:
                dR = axis_angle_to_matrix(np.deg2rad(rng.normal(0, cam_rot_noise_deg, 3)))
                T_meas = se3(T_w_c[:3, :3] @ dR, T_w_c[:3, 3])
            frames.append((T_w_c, poses, T_meas))
    return frames, gates
