"""The dataset's two autonomous trajectories, flown as TII's generators fly them, and a quadrotor attitude.

Paths (``../shared/spec/tii-dataset.md``; TII's ``trajectory_generation/ellipse.py`` and
``lemniscate.py``), in the world (MoCap) frame ``w``, centred at (0, 0, 0.7) m:

- **ellipse**: x = 9 cos u, y = 1.5 sin u, starting at u = -pi/2, i.e. (0, -1.5), with u
  increasing (counter-clockwise seen from above). Two laps; the speed profile is TII's:
  the angular rate du/dt ramps with a constant jerk from 0 to its top over the first
  lap and back to 0 over the second, so the path speed is du/dt |dp/du| (fast on the
  long sides, slow at the tips). The top rate is ``top_speed`` / 9 m (21.8 m/s on the
  long side: thesis Table 3.1; TII's generator asks for 22.8);
- **lemniscate** (Bernoulli): x = a cos u / (1 + sin^2 u), y = a b sin u cos u / (1 + sin^2 u),
  a = 6 m, b = 0.708, starting at the centre crossing (u = pi/2) with u decreasing (first
  to the +x tip over y > 0). Speeds at the half-lobe ends (tips and centre crossings),
  constant-jerk in arc length between them: 0, 4, 8, 6, 10 m/s over the first lap, the
  same reversed over the second (10, 6, 8, 4, 0).

That reference profile (speed over arc length) is then what a quadrotor can fly: capped
by an acceleration budget ``max_lateral_accel`` (4 g) on the lateral part v^2 kappa,
``max_tangential_accel`` on dv/dt, smoothed (the arc length over time, Gaussian sigma
0.1 s: continuous velocity and acceleration) and slowed again wherever the smoothed total
|acceleration| would exceed ``max_lateral_accel`` (iterated until it holds: the ellipse's
0.25 m tip radius would otherwise see 100 m/s^2). The attitude is a quadrotor's: thrust
axis (body z) along acceleration plus gravity, body x (forward, FLU) along the path
tangent projected onto the thrust plane.

Everything is sampled at arbitrary times ``t`` (s, 0 = start of the flight, which
begins and ends with a hover of ``hover_s`` seconds).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from gatepose.errors import ConfigError
from gatepose.geometry import se3

__all__ = [
    "GRAVITY",
    "TRAJECTORIES",
    "TrajectoryConfig",
    "TrajectorySample",
    "Trajectory",
    "make_trajectory",
    "path_points",
    "quadrotor_attitude",
]

GRAVITY = 9.81  # m/s^2
TRAJECTORIES = ("ellipse", "lemniscate")


@dataclass(frozen=True)
class TrajectoryConfig:
    """Parameters of one trajectory (defaults: the dataset's generator, thesis Table 3.1).

    Attributes:
        kind: ``"ellipse"`` or ``"lemniscate"``.
        centre: (3,) path centre in the world frame (m); spec: (0, 0, 0.7).
        laps: number of laps (2 in the dataset's generator).
        top_speed: ellipse top speed (m/s) on the long sides; thesis Table 3.1: 21.83 autonomous.
        knots: lemniscate speeds (m/s) at the ends of the first lap's half-lobes (TII's
            0, 4, 8, 6, 10); the last lap flies them reversed, laps between repeat them.
        speed_scale: multiplies every speed (short, slow test flights).
        max_lateral_accel: cap (m/s^2) on the flown |acceleration| (lateral v^2 kappa and
            tangential together, smoothing included, wobble excluded); 4 g, a racing quadrotor's.
        max_tangential_accel: cap on dv/dt (m/s^2) of the profile before smoothing.
        smooth_s: Gaussian sigma (s) applied to the arc length over time.
        hover_s: hover before and after the motion (s).
        wobble_m: amplitude (m) of a smooth position error added along the whole flight
            (a real quadrotor never hovers still nor tracks its reference exactly):
            three sinusoids per axis at 0.21-0.73 Hz with fixed phases.
        wobble_seed: None keeps those fixed phases (every flight of a kind flies the
            same path); an int draws the phases and +-20 % of the frequencies from it.
    """

    kind: str = "ellipse"
    centre: tuple = (0.0, 0.0, 0.7)
    laps: int = 2
    top_speed: float = 21.8
    knots: tuple = (0.0, 4.0, 8.0, 6.0, 10.0)
    speed_scale: float = 1.0
    max_lateral_accel: float = 40.0
    max_tangential_accel: float = 30.0
    smooth_s: float = 0.1
    hover_s: float = 1.0
    wobble_m: float = 0.02
    wobble_seed: int | None = None

    def __post_init__(self) -> None:
        if self.kind not in TRAJECTORIES:
            raise ConfigError(f"trajectory: unknown kind '{self.kind}', choose from {TRAJECTORIES}")
        if int(self.laps) < 1:
            raise ConfigError(f"trajectory.laps must be >= 1, got {self.laps}")
        for name in ("top_speed", "speed_scale", "max_lateral_accel", "max_tangential_accel", "smooth_s"):
            v = getattr(self, name)
            if not np.isfinite(v) or v <= 0:
                raise ConfigError(f"trajectory.{name} must be positive, got {v}")
        if not np.isfinite(self.wobble_m) or self.wobble_m < 0:
            raise ConfigError(f"trajectory.wobble_m must be >= 0, got {self.wobble_m}")
        if not np.isfinite(self.hover_s) or self.hover_s < 0:
            raise ConfigError(f"trajectory.hover_s must be >= 0, got {self.hover_s}")
        if len(self.centre) != 3:
            raise ConfigError("trajectory.centre must have 3 values (x, y, z)")


@dataclass(frozen=True)
class TrajectorySample:
    """Trajectory at ``N`` times, all in the world frame.

    Attributes:
        t: (N,) s.
        position: (N, 3) m; velocity (N, 3) m/s; acceleration (N, 3) m/s^2.
        R_w_b: (N, 3, 3) body (FLU) attitude; omega_b (N, 3) body angular rate (rad/s).
        s: (N,) arc length travelled (m); speed (N,) m/s.
    """

    t: np.ndarray
    position: np.ndarray
    velocity: np.ndarray
    acceleration: np.ndarray
    R_w_b: np.ndarray
    omega_b: np.ndarray
    s: np.ndarray
    speed: np.ndarray

    @property
    def T_w_b(self) -> np.ndarray:
        """Body poses (N, 4, 4) in the world frame."""
        return se3(self.R_w_b, self.position)

    @property
    def specific_force_b(self) -> np.ndarray:
        """What an ideal accelerometer reads (N, 3) in the body frame: R^T (a + g z)."""
        f = self.acceleration + np.array([0.0, 0.0, GRAVITY])
        return np.einsum("nji,nj->ni", self.R_w_b, f)


# ------------------------------------------------------------------ geometry
def _curve(kind: str, u: np.ndarray, centre) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Point, first and second derivative w.r.t. the parameter ``u`` (each (N, 3))."""
    u = np.asarray(u, dtype=float)
    z = np.zeros_like(u)
    if kind == "ellipse":
        A, B = 9.0, 1.5
        p = np.stack([A * np.cos(u), B * np.sin(u), z], -1)
        d1 = np.stack([-A * np.sin(u), B * np.cos(u), z], -1)
        d2 = np.stack([-A * np.cos(u), -B * np.sin(u), z], -1)
    else:
        a, b = 6.0, 0.708
        s, c = np.sin(u), np.cos(u)
        q = 1 + s * s
        x = a * c / q
        y = a * b * s * c / q
        # derivatives of x = a c / q and y = a b (s c) / q, q' = 2 s c, q'' = 2 cos 2u
        qp, qpp = 2 * s * c, 2 * np.cos(2 * u)
        xp = a * (-s * q - c * qp) / q**2
        num_y, num_yp, num_ypp = s * c, np.cos(2 * u), -2 * np.sin(2 * u)
        yp = a * b * (num_yp * q - num_y * qp) / q**2
        # second derivatives via the quotient rule applied twice
        n_x, n_xp, n_xpp = c, -s, -c
        xpp = a * (n_xpp / q - 2 * n_xp * qp / q**2 - n_x * qpp / q**2 + 2 * n_x * qp**2 / q**3)
        ypp = a * b * (num_ypp / q - 2 * num_yp * qp / q**2 - num_y * qpp / q**2
                       + 2 * num_y * qp**2 / q**3)
        p = np.stack([x, y, z], -1)
        d1 = np.stack([xp, yp, z], -1)
        d2 = np.stack([xpp, ypp, z], -1)
    return p + np.asarray(centre, dtype=float), d1, d2


def path_points(kind: str, n: int = 2000, centre=(0.0, 0.0, 0.7)) -> np.ndarray:
    """One lap of the path (n, 3) in the world frame (m), e.g. for plots and track layout."""
    u = np.linspace(0, 2 * np.pi, n, endpoint=False)
    return _curve(kind, u, centre)[0]


#: Start (curve parameter u) and direction of travel (+1: u increasing) of TII's generators.
_START = {"ellipse": (-np.pi / 2, 1.0), "lemniscate": (np.pi / 2, -1.0)}
_ELLIPSE_A = 9.0  # semi-major axis (m): the top angular rate is top_speed / A


@lru_cache(maxsize=8)
def _arc_table(kind: str) -> tuple[np.ndarray, np.ndarray]:
    """Travel parameter ``tau`` (M,) (u = u0 + dir tau, from the start point) and arc
    length ``s`` (M,) over one lap, fine enough for 0.1 mm."""
    tau = np.linspace(0, 2 * np.pi, 400001)
    u0, d = _START[kind]
    _, d1, _ = _curve(kind, u0 + d * tau, (0, 0, 0))
    speed = np.linalg.norm(d1, axis=1)
    s = np.concatenate([[0.0], np.cumsum(0.5 * (speed[1:] + speed[:-1]) * np.diff(tau))])
    return tau, s


def _scurve(v0: float, v1: float, length: float, n: int = 400) -> tuple[np.ndarray, np.ndarray]:
    """Constant-jerk transition from ``v0`` to ``v1`` over ``length`` (TII's profile).

    Jerk +j for the first half of the time, -j for the second (acceleration a triangle),
    so the mean speed is (v0 + v1) / 2 and the duration ``T = 2 length / (v0 + v1)``.
    Returns ``(s (n,), v (n,))`` from 0 to ``length``.
    """
    if v0 + v1 <= 0:
        return np.linspace(0, length, n), np.zeros(n)
    T = 2 * length / (v0 + v1)
    j = 4 * (v1 - v0) / T**2
    t = np.linspace(0, T, n)
    h = T / 2
    first = t <= h
    v = np.where(first, v0 + 0.5 * j * t**2, v1 - 0.5 * j * (T - t) ** 2)
    s_first = v0 * t + j * t**3 / 6
    tt = T - t
    s_second = length - (v1 * tt - j * tt**3 / 6)
    return np.where(first, s_first, s_second), v


def _lemniscate_knots(knots: tuple, laps: int) -> list[float]:
    """Speeds at the 4 * laps + 1 half-lobe ends: the first lap's knots, the last lap's
    reversed (TII's second lap), laps between repeating the first's."""
    up = [float(v) for v in knots][:5] + [float(knots[-1])] * max(0, 5 - len(knots))
    seq = list(up)
    for _ in range(laps - 2):
        seq += up[1:]
    if laps >= 2:
        seq += up[::-1][1:]
    else:
        seq[-1] = 0.0
    return seq


def _envelope(config: TrajectoryConfig, s: np.ndarray, lap: float) -> np.ndarray:
    """The generator's speed (N,) at arc lengths ``s`` (before any cap)."""
    kind, laps = config.kind, int(config.laps)
    tau_tab, s_tab = _arc_table(kind)
    if kind == "lemniscate":
        v_knots = _lemniscate_knots(config.knots, laps)
        segs = [(v_knots[k], v_knots[k + 1], lap / 4) for k in range(4 * laps)]
        ss, vv, off = [], [], 0.0
        for v0, v1, length in segs:
            a, v = _scurve(v0, v1, length)
            ss.append(off + a)
            vv.append(v)
            off += length
        return np.interp(s, np.concatenate(ss), np.concatenate(vv))
    # ellipse: the angular rate du/dt ramps over whole laps (tau-space constant jerk)
    w1 = float(config.top_speed) / _ELLIPSE_A
    if laps == 1:
        segs = [(0.0, w1, np.pi), (w1, 0.0, np.pi)]
    else:
        segs = [(0.0, w1, 2 * np.pi)] + [(w1, w1, 2 * np.pi)] * (laps - 2) + [(w1, 0.0, 2 * np.pi)]
    u0, d = _START[kind]
    ss, vv, off = [], [], 0.0
    for w0, w_end, dtau in segs:
        tau, om = _scurve(w0, w_end, dtau, n=4000)
        tau = off + tau
        _, d1, _ = _curve(kind, u0 + d * tau, (0, 0, 0))
        ss.append(np.interp(np.mod(tau, 2 * np.pi), tau_tab, s_tab) + lap * np.floor(tau / (2 * np.pi) + 1e-12))
        vv.append(om * np.linalg.norm(d1, axis=1))
        off += dtau
    s_e, v_e = np.concatenate(ss), np.concatenate(vv)
    order = np.argsort(s_e, kind="stable")
    return np.interp(s, s_e[order], v_e[order])


def _speed_limits(v_env: np.ndarray, kappa: np.ndarray, a_lat, a_tan: float, ds: float) -> np.ndarray:
    """``v_env`` capped by ``v^2 kappa <= a_lat`` (scalar or per sample) and ``|dv/dt| <= a_tan``."""
    v2 = np.minimum(v_env, np.sqrt(a_lat / np.maximum(kappa, 1e-9))) ** 2
    step = 2 * a_tan * ds * np.arange(len(v2))  # v^2 grows by at most 2 a ds per sample
    v2 = np.minimum.accumulate(v2 - step) + step
    v2 = (np.minimum.accumulate((v2[::-1] - step)) + step)[::-1]
    return np.sqrt(np.maximum(v2, 0.0))


def _timing(s: np.ndarray, v: np.ndarray, hover: float, smooth_s: float, dt: float):
    """Arc length on a fine time grid, Gaussian-smoothed: ``(t, s(t), v(t), a(t), motion_s)``."""
    ds = np.diff(s)
    vm = np.maximum(0.5 * (v[1:] + v[:-1]), 1e-3)  # midpoint speeds: finite at the v = 0 ends
    t_of_s = np.concatenate([[0.0], np.cumsum(ds / vm)])
    motion = float(t_of_s[-1])
    pad = 5 * smooth_s
    tg = np.arange(-pad, motion + 2 * hover + pad + dt, dt)
    sg = np.interp(tg - hover, t_of_s, s, left=0.0, right=float(s[-1]))
    sig = smooth_s / dt
    kx = np.arange(-int(4 * sig), int(4 * sig) + 1)
    kern = np.exp(-0.5 * (kx / sig) ** 2)
    kern /= kern.sum()
    padded = np.concatenate([np.full(len(kx) // 2, sg[0]), sg, np.full(len(kx) // 2, sg[-1])])
    sm = np.convolve(padded, kern, mode="valid")
    vg = np.gradient(sm, dt)
    return tg, sm, vg, np.gradient(vg, dt), motion


class Trajectory:
    """A flown trajectory: call :meth:`sample` at any times (s).

    Build with :func:`make_trajectory`. ``duration_s`` is hover + motion + hover.
    """

    def __init__(self, config: TrajectoryConfig, dt: float = 1e-3):
        self.config = config
        kind = config.kind
        tau_tab, s_tab = _arc_table(kind)
        lap = float(s_tab[-1])
        self.lap_length_m = lap
        L = lap * int(config.laps)
        self.length_m = L
        s = np.linspace(0.0, L, int(round(L / 0.002)) + 1)  # every sample inside [0, L]
        ds = float(s[1] - s[0])
        env = _envelope(config, s, lap) * float(config.speed_scale)
        _, d1, d2 = _curve(kind, self._u(np.mod(s, lap), tau_tab, s_tab), (0, 0, 0))
        kappa = np.abs(d1[:, 0] * d2[:, 1] - d1[:, 1] * d2[:, 0]) / np.maximum(np.linalg.norm(d1, axis=1) ** 3, 1e-12)
        budget, hover = float(config.max_lateral_accel), float(config.hover_s)
        slow = np.ones_like(s)
        # lateral and tangential shares of the budget (0.6^2 + 0.8^2 = 1): their sum fits it
        a_lat, a_tan = 0.6 * budget, min(float(config.max_tangential_accel), 0.8 * budget)
        for _ in range(30):  # smoothing can overshoot the caps: slow down where it does, again
            v = _speed_limits(env * slow, kappa, a_lat * slow**2, a_tan, ds)
            tg, sm, vg, ag, motion = _timing(s, v, hover, config.smooth_s, dt)
            a_tot = np.hypot(ag, vg**2 * np.interp(sm, s, kappa))
            over = np.flatnonzero(a_tot > budget)
            if len(over) == 0:
                break
            for i in over[:: max(1, len(over) // 200)]:
                w = abs(vg[i]) * 2 * config.smooth_s + 0.05  # what the smoothing reaches
                m = np.abs(s - sm[i]) <= w
                slow[m] = np.minimum(slow[m], 0.97 * np.sqrt(budget / a_tot[i]))
        self.motion_s = motion
        self.duration_s = motion + 2 * hover
        self._ref_s, self._ref_v = s, env
        self._t, self._s, self._v, self._a = tg, sm, vg, ag
        self._tau_tab, self._s_tab = tau_tab, s_tab
        self._wf, self._wp = self._WOBBLE_F, self._WOBBLE_P
        if config.wobble_seed is not None:
            rng = np.random.default_rng([int(config.wobble_seed), 11])
            self._wf = self._WOBBLE_F * rng.uniform(0.8, 1.2, self._WOBBLE_F.shape)
            self._wp = rng.uniform(0.0, 2 * np.pi, self._WOBBLE_P.shape)
        self.top_speed_m_s = float(self._v.max())

    def reference_speed(self, s: np.ndarray) -> np.ndarray:
        """The generator's speed (m/s) at arc lengths ``s`` (m, from the start point), before
        the acceleration caps and the smoothing (``speed_scale`` applied)."""
        return np.interp(np.asarray(s, dtype=float), self._ref_s, self._ref_v)

    def _u(self, s_lap: np.ndarray, tau_tab: np.ndarray, s_tab: np.ndarray) -> np.ndarray:
        """Curve parameter u at arc lengths (from the start point) within one lap."""
        u0, d = _START[self.config.kind]
        return u0 + d * np.interp(s_lap, s_tab, tau_tab)

    def _geometry(self, s: np.ndarray):
        lap = self.lap_length_m
        u = self._u(np.mod(s, lap), self._tau_tab, self._s_tab)
        p, d1, d2 = _curve(self.config.kind, u, self.config.centre)
        n1 = np.linalg.norm(d1, axis=1, keepdims=True)
        T = _START[self.config.kind][1] * d1 / n1  # along the direction of travel
        # curvature vector d^2p/ds^2 = (d2 - (d2.T) T) / |d1|^2
        k_vec = (d2 - np.sum(d2 * T, axis=1, keepdims=True) * T) / n1**2
        return p, T, k_vec

    def sample(self, t: np.ndarray) -> TrajectorySample:
        """Position, velocity, acceleration and attitude at times ``t`` (N,) s.

        Times outside ``[0, duration_s]`` hold the hover pose.
        """
        t = np.atleast_1d(np.asarray(t, dtype=float))
        s = np.interp(t, self._t, self._s)
        v = np.interp(t, self._t, self._v)
        a = np.interp(t, self._t, self._a)
        p, T, k_vec = self._geometry(s)
        wp, wv, wa = self._wobble(t)
        p = p + wp
        vel = v[:, None] * T + wv
        acc = a[:, None] * T + (v**2)[:, None] * k_vec + wa
        R = quadrotor_attitude(acc, T)
        # body rates from the attitude 1 ms either side (central difference)
        h = 1e-3
        Rm = self._attitude_at(t - h)
        Rp = self._attitude_at(t + h)
        dR = np.einsum("nji,njk->nik", Rm, Rp)  # R(t-h)^T R(t+h)
        omega = np.stack([dR[:, 2, 1] - dR[:, 1, 2], dR[:, 0, 2] - dR[:, 2, 0],
                          dR[:, 1, 0] - dR[:, 0, 1]], -1) / (4 * h)
        return TrajectorySample(t, p, vel, acc, R, omega, s, v)

    def _attitude_at(self, t: np.ndarray) -> np.ndarray:
        s = np.interp(t, self._t, self._s)
        v = np.interp(t, self._t, self._v)
        a = np.interp(t, self._t, self._a)
        _, T, k_vec = self._geometry(s)
        _, _, wa = self._wobble(t)
        return quadrotor_attitude(a[:, None] * T + (v**2)[:, None] * k_vec + wa, T)

    # frequencies (Hz) and phases (rad) of the wobble, per axis (fixed: part of the model)
    _WOBBLE_F = np.array([[0.21, 0.43, 0.67], [0.29, 0.51, 0.73], [0.23, 0.37, 0.61]])
    _WOBBLE_P = np.array([[0.3, 2.1, 4.0], [1.2, 5.1, 0.7], [2.6, 3.3, 5.9]])

    def _wobble(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Position, velocity, acceleration (each (N, 3)) of the smooth tracking error."""
        A = float(self.config.wobble_m) / np.sqrt(3.0)
        w = 2 * np.pi * self._wf  # (3 axes, 3 terms)
        ph = w[None] * t[:, None, None] + self._wp[None]
        z_scale = np.array([1.0, 1.0, 0.5])[None, :]  # height is held tighter
        p = A * np.sin(ph).sum(-1) * z_scale
        v = A * (w[None] * np.cos(ph)).sum(-1) * z_scale
        a = -A * (w[None] ** 2 * np.sin(ph)).sum(-1) * z_scale
        return p, v, a


def quadrotor_attitude(acceleration_w: np.ndarray, heading_w: np.ndarray) -> np.ndarray:
    """Body attitude R_w_b (N, 3, 3) of a quadrotor with acceleration (N, 3) in the world.

    Thrust axis body z along ``a + g`` (z up), body x along ``heading_w`` (N, 3) projected
    onto the plane orthogonal to body z (FLU: y = z x x).
    """
    f = np.asarray(acceleration_w, dtype=float) + np.array([0.0, 0.0, GRAVITY])
    zb = f / np.linalg.norm(f, axis=1, keepdims=True)
    h = np.asarray(heading_w, dtype=float)
    xb = h - np.sum(h * zb, axis=1, keepdims=True) * zb
    xb /= np.linalg.norm(xb, axis=1, keepdims=True)
    yb = np.cross(zb, xb)
    return np.stack([xb, yb, zb], axis=-1)


def make_trajectory(kind: str = "ellipse", speed_scale: float = 1.0, **overrides) -> Trajectory:
    """A :class:`Trajectory` of ``kind`` with the dataset's defaults (see :class:`TrajectoryConfig`)."""
    return Trajectory(TrajectoryConfig(kind=kind, speed_scale=speed_scale, **overrides))
