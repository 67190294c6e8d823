"""Error-state Kalman filter: IMU propagation, gate-corner reprojection updates.

Nominal state: position ``p`` and velocity ``v`` of the body (IMU) in the world, attitude
``R_w_b``, accelerometer bias ``b_a`` and gyro bias ``b_g`` (body frame) and the camera
mount's rotation ``R_b_c`` (calibrated to a degree or two at best: a 2.5 deg error is
20 cm at 5 m from a gate). Error state (18,): ``[dp, dv, dtheta, db_a, db_g, dphi]``
with the rotation errors on the right, ``R_w_b = R_hat Exp(dtheta)``,
``R_b_c = R_hat_b_c Exp(dphi)`` (Sola, "Quaternion kinematics for the error-state Kalman
filter", 2017, sec. 7, local angular error).

- :meth:`Eskf.propagate`: one IMU sample (specific force, body rate, both FLU) held over
  ``dt``; world gravity ``(0, 0, -g)``.
- :meth:`Eskf.update_corners`: ``M`` gate corners known in the world, measured in the
  image's (distorted) pixels through the lens model and its Jacobian; each corner is its own
  2-row measurement, so 2 corners of a gate still correct the state. Every corner is
  chi-square gated on its own innovation (2 DoF) before the joint update.

Frames per docs/frames.md: ``T_b_c`` maps camera (RDF) to body (FLU) coordinates.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from gatepose import geometry as geo
from gatepose.errors import ConfigError

__all__ = ["FilterConfig", "Eskf", "GRAVITY"]

GRAVITY = 9.81  # m/s^2, the simulator's and close enough for the arena
N_ERR = 18  # error-state size
_MEASURED = np.r_[0:3, 6:9, 15:18]  # error states a gate corner depends on: position, attitude, mount


@dataclass(frozen=True)
class FilterConfig:
    """Noise model of the filter (continuous-time densities; sigmas at start).

    The process noise is the filter's: the sensor's (``gatepose.synth.imu.ImuNoise``: 0.04,
    3e-3, 1e-3, 4e-5) rounded up for what the model leaves out (the undone low-pass
    filter amplifies the noise it had removed; the IMU is sampled, not averaged).

    Attributes:
        accel_noise: m/s^2/sqrt(Hz); gyro_noise: rad/s/sqrt(Hz).
        accel_bias_walk: m/s^3/sqrt(Hz); gyro_bias_walk: rad/s^2/sqrt(Hz).
        pixel_sigma: corner measurement noise (px).
        chi2_gate: per-corner Mahalanobis threshold (2 DoF; 13.8 = 99.9 %).
        init_pos_sigma (m), init_vel_sigma (m/s), init_att_sigma_deg,
        init_accel_bias_sigma (m/s^2), init_gyro_bias_sigma (rad/s): initial sigmas.
        init_mount_sigma_deg: initial sigma of the camera mount's rotation (deg per axis).
    """

    accel_noise: float = 0.1
    gyro_noise: float = 5e-3
    accel_bias_walk: float = 2e-3
    gyro_bias_walk: float = 5e-4
    pixel_sigma: float = 2.0
    chi2_gate: float = 13.8
    init_pos_sigma: float = 0.05
    init_vel_sigma: float = 0.1
    init_att_sigma_deg: float = 2.0
    init_accel_bias_sigma: float = 0.3
    init_gyro_bias_sigma: float = 0.02
    init_mount_sigma_deg: float = 3.0

    def __post_init__(self) -> None:
        for name, v in self.__dict__.items():
            if not (np.isfinite(v) and v > 0):
                raise ConfigError(f"filter.{name} must be positive, got {v}")


def _exp_so3(w: np.ndarray) -> np.ndarray:
    """Rodrigues' formula for one rotation vector (3,) (fast path of the hot loop)."""
    th2 = float(w @ w)
    K = geo.skew(w)
    if th2 < 1e-16:
        return np.eye(3) + K
    th = np.sqrt(th2)
    return np.eye(3) + (np.sin(th) / th) * K + ((1 - np.cos(th)) / th2) * (K @ K)


class Eskf:
    """The filter's state and covariance; see the module docstring.

    Args:
        T_b_c: (4, 4) camera pose in the body frame.
        config: :class:`FilterConfig`.
        camera: the image's :class:`~gatepose.camera.Camera` (corners are measured in its
            distorted pixels: no undistortion, the lens' Jacobian in the measurement model).
    """

    def __init__(self, T_b_c: np.ndarray, camera, config: FilterConfig = FilterConfig()):
        self.cfg = config
        self.camera = camera
        self.R_b_c = np.asarray(T_b_c, float)[:3, :3].copy()
        self.t_b_c = np.asarray(T_b_c, float)[:3, 3].copy()
        self.g = np.array([0.0, 0.0, -GRAVITY])
        self.p = np.zeros(3)
        self.v = np.zeros(3)
        self.R = np.eye(3)
        self.ba = np.zeros(3)
        self.bg = np.zeros(3)
        self.P = np.eye(N_ERR)

    def initialize(self, T_w_b: np.ndarray, v_w: np.ndarray | None = None,
                   accel_bias: np.ndarray | None = None, gyro_bias: np.ndarray | None = None) -> None:
        """Set the state (pose (4, 4), velocity (3,), biases (3,)) and the initial covariance;
        the mount keeps its current estimate."""
        T = np.asarray(T_w_b, float)
        self.p = T[:3, 3].copy()
        self.R = geo.project_to_so3(T[:3, :3])
        self.v = np.zeros(3) if v_w is None else np.asarray(v_w, float).copy()
        self.ba = np.zeros(3) if accel_bias is None else np.asarray(accel_bias, float).copy()
        self.bg = np.zeros(3) if gyro_bias is None else np.asarray(gyro_bias, float).copy()
        c = self.cfg
        sig = np.repeat([c.init_pos_sigma, c.init_vel_sigma, np.radians(c.init_att_sigma_deg),
                         c.init_accel_bias_sigma, c.init_gyro_bias_sigma, np.radians(c.init_mount_sigma_deg)], 3)
        self.P = np.diag(sig**2)

    @property
    def T_w_b(self) -> np.ndarray:
        """Current body pose (4, 4)."""
        return geo.se3(self.R, self.p)

    def propagate(self, dt: float, accel_b: np.ndarray, gyro_b: np.ndarray) -> None:
        """Integrate one IMU sample (specific force (3,) m/s^2, rate (3,) rad/s) held over ``dt`` s."""
        if dt <= 0:
            return
        a_b = np.asarray(accel_b, float) - self.ba
        w_b = np.asarray(gyro_b, float) - self.bg
        R = self.R
        a_w = R @ a_b + self.g
        self.p = self.p + self.v * dt + 0.5 * a_w * dt * dt
        self.v = self.v + a_w * dt
        dR = _exp_so3(w_b * dt)
        self.R = R @ dR
        # error-state transition (first order in dt) and process noise
        F = np.eye(N_ERR)
        F[0:3, 3:6] = np.eye(3) * dt
        F[3:6, 6:9] = -R @ geo.skew(a_b) * dt
        F[3:6, 9:12] = -R * dt
        F[6:9, 6:9] = dR.T
        F[6:9, 12:15] = -np.eye(3) * dt
        c = self.cfg
        q = np.repeat([0.0, c.accel_noise**2 * dt, c.gyro_noise**2 * dt, c.accel_bias_walk**2 * dt,
                       c.gyro_bias_walk**2 * dt, 0.0], 3)
        P = F @ self.P @ F.T
        P[np.diag_indices(N_ERR)] += q
        self.P = P

    def camera_points(self, points_w: np.ndarray) -> np.ndarray:
        """World points (M, 3) in the camera frame of the current state (M, 3)."""
        q_b = (np.asarray(points_w, float) - self.p) @ self.R  # R^T (X - p), row-wise
        return (q_b - self.t_b_c) @ self.R_b_c

    def _lens_jacobian(self, xy: np.ndarray) -> np.ndarray:
        """d pixel / d (x/z, y/z) (M, 2, 2) of the plumb-bob model at normalised points (M, 2)."""
        k1, k2, p1, p2, k3 = self.camera.dist
        K = self.camera.K
        x, y = xy[:, 0], xy[:, 1]
        r2 = x * x + y * y
        radial = 1 + r2 * (k1 + r2 * (k2 + r2 * k3))
        dr = k1 + r2 * (2 * k2 + 3 * k3 * r2)  # d radial / d r2
        J = np.empty((len(xy), 2, 2))
        J[:, 0, 0] = radial + 2 * x * x * dr + 2 * p1 * y + 6 * p2 * x
        J[:, 0, 1] = J[:, 1, 0] = 2 * x * y * dr + 2 * p1 * x + 2 * p2 * y
        J[:, 1, 1] = radial + 2 * y * y * dr + 6 * p1 * y + 2 * p2 * x
        return K[:2, :2] @ J

    def update_corners(self, points_w: np.ndarray, corners_px: np.ndarray, map_sigma_m: float = 0.0) -> np.ndarray:
        """Correct the state with ``M`` corners: world points (M, 3) seen at pixels (M, 2).

        ``map_sigma_m``: the world points' own uncertainty (m, per axis), added to the pixel
        noise as ``fx sigma / depth`` (a map from our mapper is good to ~5 cm, MoCap to mm).

        Returns the (M,) mask of corners that passed the chi-square gate and were used.
        """
        X = np.asarray(points_w, float).reshape(-1, 3)
        z = np.asarray(corners_px, float).reshape(-1, 2)
        M = len(X)
        used = np.zeros(M, bool)
        if M == 0:
            return used
        q_b = (X - self.p) @ self.R
        pc = (q_b - self.t_b_c) @ self.R_b_c
        zc = np.where(pc[:, 2] > 0.1, pc[:, 2], 1.0)
        xy = pc[:, :2] / zc[:, None]
        # in front, and inside the radius where the lens model is monotonic
        ok = (pc[:, 2] > 0.1) & (np.sum(xy * xy, axis=1) < self.camera.r2_max) & np.all(np.isfinite(z), axis=1)
        if not np.any(ok):
            return used
        Jp = np.zeros((M, 2, 3))
        Jp[:, 0, 0] = Jp[:, 1, 1] = 1.0 / zc
        Jp[:, :, 2] = -xy / zc[:, None]
        Jc = self._lens_jacobian(xy) @ Jp  # d pixel / d pc (M, 2, 3)
        # d pc / d [p, theta (right perturbation), phi]: the only error states a corner sees
        B = np.empty((M, 3, 9))
        RcbT = self.R_b_c.T
        B[:, :, 0:3] = -RcbT @ self.R.T
        B[:, :, 3:6] = RcbT @ geo.skew(q_b)
        B[:, :, 6:9] = geo.skew(pc)
        H9 = Jc @ B  # (M, 2, 9), the columns _MEASURED of H
        r = z - self.camera.distort_normalized(xy)
        s2 = self.cfg.pixel_sigma ** 2 + (float(self.camera.K[0, 0]) * map_sigma_m / zc) ** 2  # (M,)
        P_m = self.P[:, _MEASURED]  # (18, 9)
        HP9 = H9 @ P_m[_MEASURED]
        S = HP9 @ H9.transpose(0, 2, 1)  # the per-corner 2x2 blocks of H P H^T
        s2 = np.broadcast_to(s2, (M,))
        a, b, d = S[:, 0, 0] + s2, S[:, 0, 1], S[:, 1, 1] + s2
        d2 = (d * r[:, 0] ** 2 - 2 * b * r[:, 0] * r[:, 1] + a * r[:, 1] ** 2) / (a * d - b * b)
        used = ok & (d2 < self.cfg.chi2_gate)
        if not np.any(used):
            return used
        # one joint update of every gated-in corner (all gates of the frame)
        Hs = H9[used].reshape(-1, 9)
        rs = r[used].reshape(-1)
        Rn = np.repeat(s2[used], 2)
        PHt = P_m @ Hs.T  # P H^T (18, 2m)
        Sa = Hs @ PHt[_MEASURED]
        Sa[np.diag_indices(len(rs))] += Rn
        K = np.linalg.solve(Sa, PHt.T).T
        dx = K @ rs
        IKH = np.eye(N_ERR)
        IKH[:, _MEASURED] -= K @ Hs
        self.P = IKH @ self.P @ IKH.T + (K * Rn) @ K.T  # Joseph form: stays symmetric positive
        self._inject(dx)
        return used

    def _inject(self, dx: np.ndarray) -> None:
        self.p = self.p + dx[0:3]
        self.v = self.v + dx[3:6]
        self.R = self.R @ _exp_so3(dx[6:9])
        self.ba = self.ba + dx[9:12]
        self.bg = self.bg + dx[12:15]
        self.R_b_c = self.R_b_c @ _exp_so3(dx[15:18])
