"""Error-state Kalman filter: IMU propagation, gate-corner reprojection updates.

Nominal state: position ``p`` and velocity ``v`` of the body (IMU) in the world, attitude
``R_w_b``, accelerometer bias ``b_a`` and gyro bias ``b_g`` (body frame) and the camera
mount's rotation ``R_b_c`` (calibrated to a degree or two at best: a 2.5 deg error is
20 cm at 5 m from a gate). Error state (18,): ``[dp, dv, dtheta, db_a, db_g, dphi]``
with the rotation errors on the right, ``R_w_b = R_hat Exp(dtheta)``,
``R_b_c = R_hat_b_c Exp(dphi)`` (Sola, "Quaternion kinematics for the error-state Kalman
filter", 2017, sec. 7, local angular error).

- **Map gates in the state** (:meth:`Eskf.set_landmarks`): each known gate's pose error
  (world translation ``dt_g`` and a world rotation about the gate's origin ``dpsi_g``,
  ``t_g + dt_g``, ``Exp(dpsi_g) R_g``) joins the error state with the map's prior sigmas,
  six states per gate after the 18 above. A map that is 2 cm off is then a 2 cm *bias*
  the filter estimates from many views, not white noise on every corner (which either
  pulls the drone off when it is small or starves the filter of the gates when it is
  large); the IMU carries the state between gates, the gates' cross-covariances keep the
  relative geometry. Gates have no process noise (they do not move).
- :meth:`Eskf.propagate`: one IMU sample (specific force, body rate, both FLU) held over
  ``dt``; world gravity ``(0, 0, -g)``.
- :meth:`Eskf.update_corners`: ``M`` gate corners known in the world, measured in the
  image's (distorted) pixels through the lens model and its Jacobian; each corner is its own
  2-row measurement, so 2 corners of a gate still correct the state. Every corner is
  chi-square gated on its own innovation (2 DoF) before the joint update.
  :meth:`Eskf.measure` is its measurement model (pixels and Jacobian of many points in one
  vectorised pass) and :meth:`Eskf.update_measured` the update given it: the localiser
  measures every map corner once per frame for both the prediction and the update.

The hot loop (500 Hz propagation, a 120 Hz update) is written for small arrays, where
NumPy's per-call overhead is the cost: one pass for the pixels and their Jacobians, the
cross-product matrices of many vectors as one product, the transition matrix kept between
steps, scalar trigonometry (``math``) in the rotation exponential.

Frames per docs/frames.md: ``T_b_c`` maps camera (RDF) to body (FLU) coordinates.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from gatepose import geometry as geo
from gatepose.errors import ConfigError

__all__ = ["FilterConfig", "Eskf", "Measurement", "GRAVITY"]

GRAVITY = 9.81  # m/s^2, the simulator's and close enough for the arena
N_ERR = 18  # error-state size
_MEASURED = np.r_[0:3, 6:9, 15:18]  # error states a gate corner depends on: position, attitude, mount
_DIAG3 = np.arange(3)
_Z_MIN = 1e-6  # projected: this far in front of the optical centre (m), as gatepose.camera
_Z_UPDATE = 0.1  # measured: a corner closer than this to the camera does not update (m)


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
    """Rodrigues' formula for one rotation vector (3,), ``I + a K + b K^2`` written out in
    scalars (the hot loop calls it for every IMU sample and every update)."""
    x, y, z = float(w[0]), float(w[1]), float(w[2])
    xx, yy, zz = x * x, y * y, z * z
    th2 = xx + yy + zz
    if th2 < 1e-16:  # first order
        return np.array([[1.0, -z, y], [z, 1.0, -x], [-y, x, 1.0]])
    th = math.sqrt(th2)
    a, b = math.sin(th) / th, (1 - math.cos(th)) / th2
    bxy, bxz, byz = b * x * y, b * x * z, b * y * z
    return np.array([[1.0 - b * (yy + zz), bxy - a * z, bxz + a * y],
                     [bxy + a * z, 1.0 - b * (xx + zz), byz - a * x],
                     [bxz - a * y, byz + a * x, 1.0 - b * (xx + yy)]])


def _exp_so3_many(w: np.ndarray) -> np.ndarray:
    """Rodrigues' formula for rotation vectors (G, 3): (G, 3, 3)."""
    th2 = np.sum(w * w, axis=1)
    small = th2 < 1e-16
    th = np.sqrt(np.where(small, 1.0, th2))
    a = np.where(small, 1.0, np.sin(th) / th)
    b = np.where(small, 0.5, (1 - np.cos(th)) / np.where(small, 1.0, th2))
    Kx = (w @ _SKEW).reshape(-1, 3, 3)
    return np.eye(3) + a[:, None, None] * Kx + b[:, None, None] * (Kx @ Kx)


_ARANGE6 = np.arange(6)

#: ``(q @ _SKEW).reshape(-1, 3, 3) == skew(q)`` for rows q (M, 3): the cross-product
#: matrices of many vectors in one product
_SKEW = np.zeros((3, 3, 3))
_SKEW[2, 0, 1], _SKEW[1, 0, 2], _SKEW[2, 1, 0] = -1.0, 1.0, 1.0
_SKEW[0, 1, 2], _SKEW[1, 2, 0], _SKEW[0, 2, 1] = -1.0, -1.0, 1.0
_SKEW = _SKEW.reshape(3, 9)


class Measurement(NamedTuple):
    """:meth:`Eskf.measure` of M world points.

    ``px`` (M, 2) predicted pixels (finite where ``projected``), ``H`` (M, 2, 9) their
    Jacobian with respect to the error states a corner depends on (``dp``, ``dtheta``,
    ``dphi``: columns ``[0:3, 6:9, 15:18]`` of the full H), ``depth`` (M,) (1 where not in
    front), ``ok`` (M,) usable by an update (at least 0.1 m in front, inside the lens
    model's monotonic radius), ``projected`` (M,) in front and inside that radius (as
    :meth:`gatepose.camera.Camera.project`: where a detector may see the point).
    Points on map gates in the state (:meth:`Eskf.measure_landmarks`) also carry ``gate``
    (M,) their gate's index and ``H_gate`` (M, 2, 6) the Jacobian with respect to its pose
    error ``[dt_g, dpsi_g]``; otherwise both are None.
    """

    px: np.ndarray
    H: np.ndarray
    depth: np.ndarray
    ok: np.ndarray
    projected: np.ndarray
    gate: np.ndarray | None = None
    H_gate: np.ndarray | None = None

    def take(self, idx: np.ndarray) -> "Measurement":
        """The measurement of the points ``idx``."""
        return Measurement(*(None if a is None else a[idx] for a in self))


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
        # constants of the hot loop (the camera and the noise model are fixed at construction)
        self._dist = tuple(float(k) for k in camera.dist)
        self._K2 = np.array(camera.K, float)[:2, :2]
        self._c = (float(camera.K[0, 2]), float(camera.K[1, 2]))
        c = config
        self._q_density = np.repeat([0.0, c.accel_noise**2, c.gyro_noise**2, c.accel_bias_walk**2,
                                     c.gyro_bias_walk**2, 0.0], 3)
        self._F = np.eye(N_ERR)
        self.gate_R = np.zeros((0, 3, 3))  # map gates in the state (set_landmarks)
        self.gate_t = np.zeros((0, 3))
        self._gate_prior = np.zeros(0)

    @property
    def n_states(self) -> int:
        """Error-state size: 18 plus 6 per map gate in the state."""
        return N_ERR + 6 * len(self.gate_t)

    def set_landmarks(self, T_w_g: np.ndarray, sigma_t_m, sigma_r_rad) -> None:
        """Put map gates ``T_w_g`` (G, 4, 4) into the state with prior sigmas per axis:
        translation ``sigma_t_m`` (m) and rotation ``sigma_r_rad`` (rad), scalars or (G,).
        Their covariance starts uncorrelated with the drone's (re-done by :meth:`initialize`)."""
        T = np.asarray(T_w_g, float).reshape(-1, 4, 4)
        G = len(T)
        st = np.broadcast_to(np.asarray(sigma_t_m, float), (G,))
        sr = np.broadcast_to(np.asarray(sigma_r_rad, float), (G,))
        if not (np.all(np.isfinite(st)) and np.all(st > 0) and np.all(np.isfinite(sr)) and np.all(sr > 0)):
            raise ConfigError("map gate sigmas must be positive and finite")
        self.gate_R = np.array([geo.project_to_so3(R) for R in T[:, :3, :3]]).reshape(G, 3, 3)
        self.gate_t = T[:, :3, 3].copy()
        self._gate_prior = np.column_stack([np.repeat(st[:, None], 3, 1), np.repeat(sr[:, None], 3, 1)]).reshape(-1) ** 2
        P = np.zeros((self.n_states, self.n_states))
        P[:N_ERR, :N_ERR] = self.P[:N_ERR, :N_ERR]
        P.reshape(-1)[N_ERR * (self.n_states + 1)::self.n_states + 1] = self._gate_prior
        self.P = P
        self._q_full = np.r_[self._q_density, np.zeros(6 * G)]

    @property
    def T_w_g(self) -> np.ndarray:
        """The map gates' current estimates (G, 4, 4)."""
        T = np.zeros((len(self.gate_t), 4, 4))
        T[:, :3, :3], T[:, :3, 3], T[:, 3, 3] = self.gate_R, self.gate_t, 1.0
        return T

    def landmark_points(self, points_g: np.ndarray) -> np.ndarray:
        """Points given in every gate's frame (K, 3) in the world, per gate's current
        estimate (G * K, 3), gate-major."""
        c = np.asarray(points_g, float).reshape(-1, 3)
        return (np.einsum("gij,kj->gki", self.gate_R, c) + self.gate_t[:, None, :]).reshape(-1, 3)

    def measure_landmarks(self, points_g: np.ndarray) -> "Measurement":
        """:meth:`measure` of the points ``points_g`` (K, 3) of every map gate in the state
        (G * K points, gate-major), with each point's gate and its Jacobian ``H_gate``."""
        c = np.asarray(points_g, float).reshape(-1, 3)
        G, K = len(self.gate_t), len(c)
        arm = np.einsum("gij,kj->gki", self.gate_R, c).reshape(-1, 3)  # X - t_g
        meas = self.measure(arm + np.repeat(self.gate_t, K, axis=0))
        # X = t_g + dt + Exp(dpsi) R_g c: dX/d dt = I, dX/d dpsi = -skew(X - t_g); the
        # pixel's derivative with respect to X is minus that with respect to p
        Hp = meas.H[:, :, 0:3]
        Hg = np.empty((G * K, 2, 6))
        Hg[:, :, 0:3] = -Hp
        Hg[:, :, 3:6] = Hp @ (arm @ _SKEW).reshape(-1, 3, 3)
        return meas._replace(gate=np.repeat(np.arange(G), K), H_gate=Hg)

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
        self.P = np.diag(np.r_[sig**2, self._gate_prior])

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
        # error-state transition (first order in dt) and process noise; F's identity and
        # zero blocks are kept between calls, the blocks below rewritten every time
        F = self._F
        F[_DIAG3, _DIAG3 + 3] = dt
        F[3:6, 6:9] = (R @ (a_b @ _SKEW).reshape(3, 3)) * -dt  # -R skew(a_b) dt
        F[3:6, 9:12] = R * -dt
        F[6:9, 6:9] = dR.T
        F[_DIAG3 + 6, _DIAG3 + 12] = -dt
        if len(self.gate_t):  # F is the identity on the gates: only the drone's rows and columns move
            P = self.P
            P[:N_ERR] = F @ P[:N_ERR]
            P[:, :N_ERR] = P[:, :N_ERR] @ F.T
            P.reshape(-1)[::self.n_states + 1] += self._q_full * dt
            return
        P = F @ self.P @ F.T
        P.reshape(-1)[::N_ERR + 1] += self._q_density * dt
        self.P = P

    def camera_points(self, points_w: np.ndarray) -> np.ndarray:
        """World points (M, 3) in the camera frame of the current state (M, 3)."""
        q_b = (np.asarray(points_w, float) - self.p) @ self.R  # R^T (X - p), row-wise
        return (q_b - self.t_b_c) @ self.R_b_c

    def _lens(self, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Pixels (M, 2) (``camera.distort_normalized``) and their Jacobian d pixel / d (x/z, y/z)
        (M, 2, 2) of the plumb-bob model at normalised points (M, 2), in one pass."""
        k1, k2, p1, p2, k3 = self._dist
        x, y = xy[:, 0], xy[:, 1]
        xx, yy, xy2 = x * x, y * y, 2 * x * y
        r2 = xx + yy
        radial = 1 + r2 * (k1 + r2 * (k2 + r2 * k3))
        dr = 2 * (k1 + r2 * (2 * k2 + 3 * k3 * r2))  # 2 d radial / d r2
        xd = x * radial + p1 * xy2 + p2 * (r2 + 2 * xx)
        yd = y * radial + p1 * (r2 + 2 * yy) + p2 * xy2
        j01 = x * y * dr + 2 * p1 * x + 2 * p2 * y
        J = np.empty((len(xy), 2, 2))
        J[:, 0, 0] = radial + xx * dr + 2 * p1 * y + 6 * p2 * x
        J[:, 0, 1] = J[:, 1, 0] = j01
        J[:, 1, 1] = radial + yy * dr + 6 * p1 * y + 2 * p2 * x
        px = np.empty((len(xy), 2))
        px[:, 0] = self._K2[0, 0] * xd + self._K2[0, 1] * yd + self._c[0]
        px[:, 1] = self._K2[1, 1] * yd + self._c[1]
        return px, self._K2 @ J

    def measure(self, points_w: np.ndarray) -> "Measurement":
        """The measurement model of world points (M, 3) at the current state (:class:`Measurement`)."""
        X = np.asarray(points_w, float).reshape(-1, 3)
        q_b = (X - self.p) @ self.R
        pc = (q_b - self.t_b_c) @ self.R_b_c
        z = pc[:, 2]
        front = z > _Z_MIN
        zc = np.where(front, z, 1.0)
        xy = pc[:, :2] / zc[:, None]
        projected = front & (np.sum(xy * xy, axis=1) < self.camera.r2_max)
        px, L = self._lens(xy)
        M = len(X)
        # d pixel / d pc = L [[1, 0, -x], [0, 1, -y]] / z, then the chain through
        # pc = R_b_c^T (R^T (X - p) - t_b_c) with R Exp(dtheta), R_b_c Exp(dphi):
        # d pc / d p = -R_b_c^T R^T, d pc / d theta = R_b_c^T skew(q_b), d pc / d phi = skew(pc)
        Jc = np.empty((M, 2, 3))
        Jc[:, :, :2] = L
        Jc[:, :, 2] = -(L @ xy[:, :, None])[:, :, 0]
        Jc /= zc[:, None, None]
        A = Jc @ self.R_b_c.T  # d pixel / d q_b
        H = np.empty((M, 2, 9))
        H[:, :, 0:3] = A @ -self.R.T
        H[:, :, 3:6] = A @ (q_b @ _SKEW).reshape(M, 3, 3)
        H[:, :, 6:9] = Jc @ (pc @ _SKEW).reshape(M, 3, 3)
        return Measurement(px, H, zc, projected & (z > _Z_UPDATE), projected)

    def update_corners(self, points_w: np.ndarray, corners_px: np.ndarray, map_sigma_m: float = 0.0) -> np.ndarray:
        """Correct the state with ``M`` corners: world points (M, 3) seen at pixels (M, 2).

        ``map_sigma_m``: the world points' own uncertainty (m, per axis), added to the pixel
        noise as ``fx sigma / depth`` (a map from our mapper is good to ~5 cm, MoCap to mm).

        Returns the (M,) mask of corners that passed the chi-square gate and were used.
        """
        z = np.asarray(corners_px, float).reshape(-1, 2)
        if len(z) == 0:
            return np.zeros(0, bool)
        return self.update_measured(self.measure(points_w), z, map_sigma_m)

    def update_measured(self, meas: "Measurement", corners_px: np.ndarray, map_sigma_m: float = 0.0) -> np.ndarray:
        """:meth:`update_corners` with the corners' :meth:`measure` made at the current state
        (the localiser measures every map corner once per frame: the prediction and the update)."""
        z = np.asarray(corners_px, float).reshape(-1, 2)
        ok = meas.ok & np.isfinite(z).all(axis=1)
        if not ok.any():
            return ok
        if meas.gate is not None:
            return self._update_with_gates(meas, z, ok, map_sigma_m)
        H9 = meas.H
        r = z - meas.px
        s2 = self.cfg.pixel_sigma ** 2 + (self._K2[0, 0] * map_sigma_m / meas.depth) ** 2  # (M,)
        P_m = self.P[:, _MEASURED]  # (18, 9)
        HP9 = H9 @ P_m[_MEASURED]  # (M, 2, 9)
        used = self._gated(HP9 @ H9.transpose(0, 2, 1), s2, r, ok)  # the per-corner 2x2 blocks of H P H^T
        if not used.any():
            return used
        # one joint update of every gated-in corner (all gates of the frame)
        Hs = H9[used].reshape(-1, 9)
        rs = r[used].reshape(-1)
        Rn = np.repeat(s2[used], 2)
        PHt = P_m @ Hs.T  # P H^T (18, 2m)
        Sa = HP9[used].reshape(-1, 9) @ Hs.T  # H P H^T (H P_mm = (P_mm H^T)^T: P is symmetric)
        Sa.reshape(-1)[::len(rs) + 1] += Rn
        K = np.linalg.solve(Sa, PHt.T).T
        IKH = np.eye(N_ERR)
        IKH[:, _MEASURED] -= K @ Hs
        self.P = IKH @ self.P @ IKH.T + (K * Rn) @ K.T  # Joseph form: stays symmetric positive
        self._inject(K @ rs)
        return used

    def _gated(self, S: np.ndarray, s2: np.ndarray, r: np.ndarray, ok: np.ndarray) -> np.ndarray:
        """Corners whose innovation ``r`` (M, 2) passes the chi-square gate given the 2x2
        blocks ``S`` (M, 2, 2) of H P H^T and the noise variance ``s2`` (M,)."""
        a, b, d = S[:, 0, 0] + s2, S[:, 0, 1], S[:, 1, 1] + s2
        r0, r1 = r[:, 0], r[:, 1]
        d2 = (d * r0 * r0 - 2 * b * r0 * r1 + a * r1 * r1) / (a * d - b * b)
        return ok & (d2 < self.cfg.chi2_gate)

    def _update_with_gates(self, meas: "Measurement", z: np.ndarray, ok: np.ndarray, map_sigma_m) -> np.ndarray:
        """:meth:`update_measured` for corners of map gates in the state: each corner depends
        on the drone's 9 measured states and its gate's 6."""
        M, gate = len(z), meas.gate
        cols = np.empty((M, 15), dtype=np.intp)
        cols[:, :9] = _MEASURED
        cols[:, 9:] = (N_ERR + 6 * gate)[:, None] + _ARANGE6
        H15 = np.concatenate([meas.H, meas.H_gate], axis=2)  # (M, 2, 15)
        r = z - meas.px
        s2 = self.cfg.pixel_sigma ** 2 + (self._K2[0, 0] * map_sigma_m / meas.depth) ** 2
        Pb = self.P[cols[:, :, None], cols[:, None, :]]  # (M, 15, 15)
        used = self._gated(H15 @ Pb @ H15.transpose(0, 2, 1), s2, r, ok)
        m = int(np.count_nonzero(used))
        if not m:
            return used
        # the columns this update touches: the drone's 9, then 6 per gate seen
        g_used = gate[used]
        seen = np.flatnonzero(np.bincount(g_used, minlength=len(self.gate_t)))
        rank = np.empty(len(self.gate_t), dtype=np.intp)
        rank[seen] = np.arange(len(seen))
        act = np.concatenate([_MEASURED, ((N_ERR + 6 * seen)[:, None] + _ARANGE6).reshape(-1)])
        Ha = np.zeros((m, 2, 9 + 6 * len(seen)))
        Ha[:, :, :9] = meas.H[used]
        one_hot = np.arange(len(seen)) == rank[g_used][:, None]  # (m, k)
        Ha[:, :, 9:] = (meas.H_gate[used][:, :, None, :] * one_hot[:, None, :, None]).reshape(m, 2, -1)
        Ha = Ha.reshape(2 * m, -1)
        rs = r[used].reshape(-1)
        Rn = np.repeat(s2[used], 2)
        PHt = self.P[:, act] @ Ha.T  # (N, 2m)
        Sa = Ha @ PHt[act]
        Sa.reshape(-1)[::2 * m + 1] += Rn
        K = np.linalg.solve(Sa, PHt.T).T
        IKH = np.eye(self.n_states)
        IKH[:, act] -= K @ Ha
        self.P = IKH @ self.P @ IKH.T + (K * Rn) @ K.T
        self._inject(K @ rs)
        return used

    def _inject(self, dx: np.ndarray) -> None:
        self.p = self.p + dx[0:3]
        self.v = self.v + dx[3:6]
        self.R = self.R @ _exp_so3(dx[6:9])
        self.ba = self.ba + dx[9:12]
        self.bg = self.bg + dx[12:15]
        self.R_b_c = self.R_b_c @ _exp_so3(dx[15:18])
        if len(dx) > N_ERR:
            d = dx[N_ERR:].reshape(-1, 6)
            self.gate_t = self.gate_t + d[:, :3]
            self.gate_R = _exp_so3_many(d[:, 3:]) @ self.gate_R
