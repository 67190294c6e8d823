"""A simulated flight without images: the true trajectory, its IMU, and labels made by
projecting the true gates through the true camera (``labelling.projection``)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from gatepose.camera import Camera
from gatepose.containers import Flight
from gatepose.dataset.tii import load_T_b_c
from gatepose.labelling.projection import ProjectionConfig, project_flight
from gatepose.localization.flight import ImuLog
from gatepose.localization.gatemap import GateMap
from gatepose.runtime.pipeline import labels_to_detections
from gatepose.synth.imu import ImuNoise, simulate_imu
from gatepose.synth.track import FLIGHT_GATE_MODEL, default_track
from gatepose.synth.trajectories import make_trajectory


@dataclass
class SimFlight:
    t_s: np.ndarray          # (N,) camera times
    T_w_b: np.ndarray        # (N, 4, 4) truth
    valid: np.ndarray
    detections: list         # per frame
    imu: ImuLog
    gate_map: GateMap
    camera: Camera
    T_b_c: np.ndarray
    gate_model: object
    velocity: np.ndarray     # (N, 3)


def sim_flight(start_s: float = 2.0, duration_s: float = 3.0, kind: str = "ellipse",
               noise: ImuNoise = ImuNoise.none(), seed: int = 0) -> SimFlight:
    tr = make_trajectory(kind, hover_s=0.5)
    track = default_track()
    cam = Camera.preset("tii-ellipse-lemniscate")
    T_b_c = load_T_b_c(key=kind)
    t = np.arange(int(duration_s * 120)) / 120.0
    s = tr.sample(t + start_s)
    n, G = len(t), track.n_gates
    fl = Flight("sim", (t * 1e6).astype(np.int64), s.T_w_b, np.ones(n, bool), track.gate_ids,
                np.broadcast_to(track.T_w_g, (n, G, 4, 4)), np.full((n, G, 4, 3), np.nan))
    truth = ProjectionConfig(gate_model=FLIGHT_GATE_MODEL, mocap_smoothing_ms=0.0)  # true poses: nothing to smooth
    proj = project_flight(fl, cam, T_b_c, truth, T_w_g=track.T_w_g)
    dets = [labels_to_detections(lab) for lab in proj.labels]
    t_imu = np.arange(0.0, duration_s, 0.002)
    imu = simulate_imu(tr, t_imu + start_s, noise, seed=seed)
    return SimFlight(t, s.T_w_b, np.ones(n, bool), dets, ImuLog(t_imu, imu.accel_b, imu.gyro_b),
                     GateMap(track.T_w_g, track.gate_ids, "truth"), cam, T_b_c, FLIGHT_GATE_MODEL, s.velocity)
