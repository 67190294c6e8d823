"""The estimator: robust least squares of the gate corners' reprojection error over a flight.

:func:`solve` takes labelled image corners (labels or a detector's refined corners),
the flight's MoCap and the nominal camera and mount, and

1. starts at the nominal values, or, when the labels agree on a mount rotation far
   from the file's (:func:`~gatepose.calibration.associate.vote_rotation`), there (flagged);
2. associates labels to gates and corners (:func:`~gatepose.calibration.associate.associate`);
3. runs ``scipy.optimize.least_squares`` with a robust loss (``soft_l1``), then rejects
   corners whose residual exceeds ``max(outlier_px, 4 x the median)``, re-associates with
   a tighter gate and fits again (``rounds`` times);
4. fits the inliers once more with a plain quadratic loss and reports each parameter's
   standard deviation from the Jacobian, cluster-robust over blocks of ``block_s``
   seconds (corners of one frame, and of neighbouring frames, share the MoCap's pose
   error, so a plain ``inv(J^T J) s^2`` is too optimistic), and optionally from a block
   bootstrap (``bootstrap`` resamples), and a leave-one-gate-out jackknife; to the
   Jacobian's and the bootstrap's covariance it adds the gates' definition uncertainty
   (``gate_cov``, propagated linearly: :mod:`gatepose.calibration.gate_prior`), which
   no number of frames averages out; the largest is reported, and every part in
   :attr:`Fit.std_parts`.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from gatepose import geometry as geo
from gatepose.calibration.associate import Observations, associate, vote_rotation
from gatepose.calibration.model import (FOCAL_MODES, ParamLayout, PoseTrack, T_b_c_of, camera_of, camera_points,
                                        pixels_of, project_points)
from gatepose.camera import Camera
from gatepose.errors import ConfigError, InputError

__all__ = ["CalibrationConfig", "Observations", "Fit", "solve", "residual_stats"]


@dataclass(frozen=True)
class CalibrationConfig:
    """Settings of :func:`solve` (YAML-loadable with :func:`gatepose.config.load_config`).

    Attributes:
        time_offset: estimate the camera-MoCap time offset.
        max_offset_ms: the offset searched lies within ± this (frames whose MoCap cannot be
            interpolated over that whole window are not used).
        focal: ``"none"``, ``"common"`` (one scale) or ``"per-axis"`` (fx and fy).
        principal_point: estimate a principal-point shift.
        min_visibility: label corners used (2: visible only; 1: also occluded ones).
        associate_px: a label matches a gate within this mean corner distance (first round).
        inlier_px: the same after the first fit (and the floor of the outlier threshold is
            ``outlier_px``).
        outlier_px: corners with a residual above ``max(outlier_px, 4 x median)`` are dropped.
        loss, f_scale_px: SciPy's robust loss and its scale (px) in the robust rounds.
        rounds: robust fit + rejection rounds.
        block_s: cluster length (s) of the uncertainty.
        bootstrap: block-bootstrap resamples for the uncertainty (0: Jacobian only).
        gate_jackknife: also a leave-one-gate-out jackknife (the gates' own MoCap errors,
            which the Jacobian does not see; needs the gate corners fitted and 3+ gates);
            each parameter reports the largest of its standard deviations.
        flag_deg: a result whose mount rotation differs from the file's by more than this
            is flagged (the file's quaternion is wrong for this camera).
        max_frames: use at most this many labelled frames, evenly spread (None: all).
        smooth_ms: half-width of the MoCap smoothing
            (:class:`~gatepose.calibration.model.PoseTrack`; 0: the rows as they are).
            Interpolating noisy rows in time gives the offset a noisy velocity (the
            secant of two rows' attitude noise over 8 ms), which biased the offset by up
            to 0.27 ms (3.5 sigma) depending on where it falls between rows; 45 ms (a 90-ms
            window, as ``label project``'s) removes that bias and leaves the mount as it was.
        attitude_noise_deg, pixel_noise_px: the MoCap's per-frame attitude noise and the
            corners' pixel noise: their ratio weighs the per-frame rotations that are
            profiled out (:class:`_Problem`); ``attitude_noise_deg: 0`` fits plain least squares.
        gate_corner_mm: each gate corner may sit off the square in the gate's plane by
            about this much (a prior): its offset is fitted too (real frames are not rigid
            squares; a fixed per-gate shape error otherwise leaks into the principal point
            and the mount). 0: the gates are exact squares.
        gate_marker_mm: the gates' definition prior for gates from their markers: each
            marker coordinate's error (mm; Qualisys: sub-mm to about 1 mm), the same in
            every frame (:func:`~gatepose.calibration.gate_prior.marker_pose_cov`).
        gate_rigid_mm, gate_rigid_deg: the same for gates from their rigid bodies: the
            definition's position (mm) and rotation (deg) error per axis.
            0 for all three: no gate prior (the Jacobian sees the frames' noise only).
        seed: seed of the bootstrap.
    """

    time_offset: bool = True
    max_offset_ms: float = 40.0
    focal: str = "per-axis"
    principal_point: bool = True
    min_visibility: int = 2
    associate_px: float = 40.0
    inlier_px: float = 15.0
    outlier_px: float = 3.0
    loss: str = "soft_l1"
    f_scale_px: float = 1.0
    rounds: int = 3
    block_s: float = 0.5
    bootstrap: int = 0
    flag_deg: float = 5.0
    max_frames: int | None = None
    smooth_ms: float = 45.0
    attitude_noise_deg: float = 0.2
    pixel_noise_px: float = 0.5
    gate_corner_mm: float = 5.0
    gate_jackknife: bool = True
    gate_marker_mm: float = 1.0
    gate_rigid_mm: float = 2.0
    gate_rigid_deg: float = 0.2
    seed: int = 0

    def __post_init__(self) -> None:
        if self.focal not in FOCAL_MODES:
            raise ConfigError(f"focal must be one of {', '.join(FOCAL_MODES)}, got {self.focal!r}")
        if self.min_visibility not in (1, 2):
            raise ConfigError(f"min_visibility must be 1 or 2, got {self.min_visibility}")
        for name in ("max_offset_ms", "associate_px", "inlier_px", "outlier_px", "f_scale_px", "block_s",
                     "flag_deg"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v > 0):
                raise ConfigError(f"{name} must be a positive number, got {v}")
        if self.loss not in ("linear", "soft_l1", "huber", "cauchy", "arctan"):
            raise ConfigError(f"loss must be one of linear, soft_l1, huber, cauchy, arctan, got {self.loss!r}")
        if int(self.rounds) < 1 or int(self.bootstrap) < 0:
            raise ConfigError("rounds must be >= 1 and bootstrap >= 0")
        if not (np.isfinite(self.attitude_noise_deg) and self.attitude_noise_deg >= 0):
            raise ConfigError(f"attitude_noise_deg must be >= 0, got {self.attitude_noise_deg}")
        for name in ("gate_corner_mm", "gate_marker_mm", "gate_rigid_mm", "gate_rigid_deg"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v >= 0):
                raise ConfigError(f"{name} must be >= 0, got {v}")
        if not (np.isfinite(self.pixel_noise_px) and self.pixel_noise_px > 0):
            raise ConfigError(f"pixel_noise_px must be positive, got {self.pixel_noise_px}")
        if not (np.isfinite(self.smooth_ms) and self.smooth_ms >= 0):
            raise ConfigError(f"smooth_ms must be >= 0, got {self.smooth_ms}")
        if self.max_frames is not None and int(self.max_frames) < 1:
            raise ConfigError(f"max_frames must be >= 1, got {self.max_frames}")


@dataclass(frozen=True, eq=False)
class _Model:
    """What every residual evaluation shares: the free parameters' layout, the base vector
    (11,), the rotation the mount is solved around (3, 3), the nominal camera, the poses."""

    layout: ParamLayout
    base: np.ndarray
    R_b_c0: np.ndarray
    camera0: Camera
    track: PoseTrack


@dataclass(frozen=True, eq=False)
class Fit:
    """What :func:`solve` found (arrays in the conventions of :mod:`gatepose.calibration.model`).

    ``full`` (11,) the parameters; ``names`` the free ones, ``std`` (n,) their standard
    deviations, ``cov`` (n, n); ``T_b_c`` (4, 4); ``camera``; ``residuals_px`` (M,) the
    inliers' final residual norms; ``nominal_px`` (M,) the same corners' distance at the
    nominal parameters; ``n_labels``, ``n_matched``, ``n_frames``, ``n_outliers``;
    ``init`` (``"nominal"`` or ``"vote"``); ``rotation_change_deg``; ``flagged``;
    ``seconds``; ``std_source`` (``"jacobian"``, ``"gates"`` or ``"bootstrap"`` per parameter: which won);
    ``std_parts`` ``{part: (n,)}``: ``"frames"`` (the clustered Jacobian), ``"gate_prior"``
    (the gates' propagated definition error), ``"jacobian"`` (the two combined, ``cov``),
    ``"gate_jackknife"``, ``"bootstrap"`` (frames resampled, plus the gate prior) where run.
    """

    full: np.ndarray
    names: tuple
    std: np.ndarray
    cov: np.ndarray
    T_b_c: np.ndarray
    camera: Camera
    residuals_px: np.ndarray
    nominal_px: np.ndarray
    n_labels: int
    n_matched: int
    n_frames: int
    n_outliers: int
    init: str
    rotation_change_deg: float
    flagged: bool
    seconds: float
    std_source: tuple
    std_parts: dict


def residual_stats(d: np.ndarray) -> dict:
    """``{"median", "p95", "rms", "n"}`` (px) of residual norms (M,)."""
    d = np.asarray(d, float)
    if d.size == 0:
        return {"median": float("nan"), "p95": float("nan"), "rms": float("nan"), "n": 0}
    return {"median": float(np.median(d)), "p95": float(np.percentile(d, 95)),
            "rms": float(np.sqrt(np.mean(d ** 2))), "n": int(d.size)}


class _Problem:
    """The residual function over a fixed set of corner observations.

    With ``lam`` (``(pixel noise / attitude noise)^2``, px^2 / rad^2) each frame also gets a
    small camera rotation ``phi_f`` (3,) with a zero-mean prior, solved in closed form
    (Gauss-Newton, one step) for every parameter value and profiled out: the residuals are
    ``r + J_phi phi_f`` and ``sqrt(lam) phi_f``. That is generalised least squares for
    the MoCap's attitude noise, which moves all corners of a frame alike: the fit then
    leans on what a per-frame rotation cannot explain (how a principal-point shift differs
    from a mount rotation) instead of averaging that noise out slowly.
    """

    def __init__(self, model: _Model, rows, points_w, pixels, lam: float | None = None, gates: tuple | None = None):
        self.model = model
        self.layout, self.base, self.R_b_c0 = model.layout, model.base, model.R_b_c0
        self.camera0, self.track = model.camera0, model.track
        self.rows, self.points_w, self.pixels, self.lam = rows, points_w, pixels, lam
        # gates: (corner id (M,), in-plane axes (C, 3, 2) in the world, prior weight px/m) or None
        self.gates = gates
        self.frames, self.frame_of = np.unique(rows, return_inverse=True)

    @property
    def n_corner_params(self) -> int:
        return 0 if self.gates is None else 2 * len(self.gates[1])

    def subset(self, keep: np.ndarray) -> "_Problem":
        g = None if self.gates is None else (self.gates[0][keep],) + tuple(self.gates[1:])
        return _Problem(self.model, self.rows[keep], self.points_w[keep], self.pixels[keep], self.lam, g)

    def _points(self, u: np.ndarray | None) -> np.ndarray:
        if u is None or self.gates is None:
            return self.points_w
        cid, axes, _ = self.gates
        return self.points_w + np.einsum("mij,mj->mi", axes[cid], u.reshape(-1, 2)[cid])

    def pixels_at(self, full: np.ndarray, u: np.ndarray | None = None) -> np.ndarray:
        return project_points(full, self.R_b_c0, self.camera0, self.track, self.rows, self._points(u))

    def residuals(self, full: np.ndarray, u: np.ndarray | None = None) -> np.ndarray:
        """The stacked residual vector at a full parameter vector (11,) and corner offsets (2 C,)."""
        pc = camera_points(full, self.R_b_c0, self.track, self.rows, self._points(u))
        pix = pixels_of(full, self.camera0, pc)
        r = pix - self.pixels
        prior = [] if u is None or self.gates is None else [self.gates[2] * u]
        if not self.lam:
            return np.concatenate([r.ravel(), *prior])
        eps = 1e-6
        J = np.stack([(pixels_of(full, self.camera0, pc @ geo.axis_angle_to_matrix(eps * e)) - pix) / eps
                      for e in np.eye(3)], axis=-1)  # (M, 2, 3): d pix / d phi (R_w_c exp(phi))
        F = len(self.frames)
        A = _frame_sums(np.einsum("mki,mkj->mij", J, J).reshape(-1, 9), self.frame_of, F).reshape(F, 3, 3)
        b = _frame_sums(np.einsum("mki,mk->mi", J, r), self.frame_of, F)
        phi = -np.linalg.solve(A + self.lam * np.eye(3), b[..., None])[..., 0]
        r = r + np.einsum("mki,mi->mk", J, phi[self.frame_of])
        return np.concatenate([r.ravel(), np.sqrt(self.lam) * phi.ravel(), *prior])

    def entry_frames(self) -> np.ndarray:
        """The frame row of every residual entry (for the clustered covariance); a corner
        offset's prior entry gets a cluster of its own (-1 - index)."""
        per = [np.repeat(self.rows, 2)] + ([np.repeat(self.frames, 3)] if self.lam else [])
        return np.concatenate(per)

    def entry_clusters(self, block_s: float) -> np.ndarray:
        c = _clusters(self.track, self.entry_frames(), block_s)
        return np.concatenate([c, -1 - np.arange(self.n_corner_params)])

    def _split(self, x: np.ndarray):
        n = len(self.layout.groups)
        return self.layout.expand(x[:n], self.base), (x[n:] if self.n_corner_params else None)

    def __call__(self, x: np.ndarray) -> np.ndarray:
        return self.residuals(*self._split(x))

    def jac(self, x: np.ndarray) -> np.ndarray:
        """The Jacobian (E, n + 2 C) of :meth:`residuals` by forward differences of the plain
        projection (one projection per global parameter, two for all corner offsets: each
        corner moves only its own pixels), then projected per frame like the residuals
        (Kaufman's variable projection: the per-frame rotations' own change is neglected)."""
        full, u = self._split(x)
        pts = self._points(u)
        pc = camera_points(full, self.R_b_c0, self.track, self.rows, pts)
        pix = pixels_of(full, self.camera0, pc)
        M, n, C2 = len(pix), len(self.layout.groups), self.n_corner_params
        J = np.zeros((M, 2, n + C2))
        for j, g in enumerate(self.layout.groups):
            h = 1e-4 if g[0] >= 9 else 1e-7
            f2 = full.copy()
            f2[list(g)] += h
            pc2 = pc if g[0] >= 7 else camera_points(f2, self.R_b_c0, self.track, self.rows, pts)
            J[:, :, j] = (pixels_of(f2, self.camera0, pc2) - pix) / h
        if C2:
            cid, axes, w = self.gates
            for k in range(2):
                d = np.zeros(C2)
                d[k::2] = 1e-6
                pc2 = camera_points(full, self.R_b_c0, self.track, self.rows, self._points(u + d))
                J[np.arange(M), :, n + 2 * cid + k] = (pixels_of(full, self.camera0, pc2) - pix) / 1e-6
        prior = [np.hstack([np.zeros((C2, n)), w * np.eye(C2)])] if C2 else []
        if not self.lam:
            return np.vstack([J.reshape(2 * M, -1), *prior])
        eps = 1e-6
        Jp = np.stack([(pixels_of(full, self.camera0, pc @ geo.axis_angle_to_matrix(eps * e)) - pix) / eps
                       for e in np.eye(3)], axis=-1)  # (M, 2, 3)
        F, P = len(self.frames), J.shape[2]
        A = _frame_sums(np.einsum("mki,mkj->mij", Jp, Jp).reshape(-1, 9), self.frame_of, F).reshape(F, 3, 3)
        B = _frame_sums(np.einsum("mki,mkp->mip", Jp, J).reshape(M, -1), self.frame_of, F).reshape(F, 3, P)
        G = np.linalg.solve(A + self.lam * np.eye(3), B)  # (F, 3, P): d phi / d x = -G
        Jr = J - np.einsum("mki,mip->mkp", Jp, G[self.frame_of])
        return np.vstack([Jr.reshape(2 * M, P), -np.sqrt(self.lam) * G.reshape(3 * F, P), *prior])

    def fit(self, free0: np.ndarray, loss: str, f_scale: float, bounds, exact: bool = False):
        """SciPy's least squares from ``free0``; ``exact``: finite differences of the
        profiled residuals themselves (slower) instead of :meth:`jac`."""
        from scipy.optimize import least_squares

        return least_squares(self, free0, jac="2-point" if exact and self.lam else self.jac, loss=loss, f_scale=f_scale, x_scale="jac", bounds=bounds,
                             method="trf", max_nfev=200)


def _frame_sums(values: np.ndarray, frame_of: np.ndarray, n: int) -> np.ndarray:
    """Per-frame sums (n, k) of per-corner values (M, k)."""
    return np.stack([np.bincount(frame_of, values[:, j], minlength=n) for j in range(values.shape[1])], axis=1)


def _observations(obs: Observations, assoc, corners_w: np.ndarray):
    """Flat corner observations ``(rows (M,), points_w (M, 3), pixels (M, 2), corner id (M,))``
    (corner id: ``gate * 4 + gate corner``)."""
    li, k = np.nonzero(obs.mask & assoc.matched[:, None])
    g = assoc.gate[li]
    c = assoc.perm[li, k]
    return obs.label_rows[li], corners_w[g, c], obs.corners_px[li, k], g * 4 + c


def _bounds(layout: ParamLayout, base: np.ndarray, max_offset_s: float):
    lo = np.full(len(layout.groups), -np.inf)
    hi = np.full(len(layout.groups), np.inf)
    for j, g in enumerate(layout.groups):
        if g[0] == 6:
            lo[j], hi[j] = -max_offset_s, max_offset_s
        elif g[0] < 3:
            lo[j], hi[j] = -0.5, 0.5  # rad about the starting rotation
        elif g[0] < 6:
            lo[j], hi[j] = base[g[0]] - 0.3, base[g[0]] + 0.3  # m
        elif g[0] in (7, 8):
            lo[j], hi[j] = -0.3, 0.3  # log focal scale
    return lo, hi


def _clusters(track: PoseTrack, rows: np.ndarray, block_s: float) -> np.ndarray:
    return np.floor(track.t[rows] / block_s).astype(int)


def _sandwich_cov(J: np.ndarray, r: np.ndarray, clusters: np.ndarray) -> np.ndarray:
    """Cluster-robust covariance ``A^-1 B A^-1`` of a least-squares fit (J: (E, n), r: (E,),
    the cluster of every residual entry (E,)), small-sample corrected."""
    A_inv = np.linalg.pinv(J.T @ J)
    uniq, inv = np.unique(clusters, return_inverse=True)
    S = np.zeros((len(uniq), J.shape[1]))
    np.add.at(S, inv, J * r[:, None])
    C = len(uniq)
    B = S.T @ S * (C / max(C - 1, 1))
    return A_inv @ B @ A_inv


def _initial_rotation(cfg, model: _Model, obs, T_w_g, corners_w, gate_side) -> tuple:
    """``(R_b_c start (3, 3), "nominal" | "vote")``: the vote wins when it matches more labels."""
    R_b_c0, base = model.R_b_c0, model.base
    R_vote, _ = vote_rotation(model.camera0, model.track, obs, T_w_g, gate_side, base[3:6])
    if R_vote is None or geo.rotation_angle(R_b_c0.T @ R_vote) < np.radians(1.0):
        return R_b_c0, "nominal"
    n_nom, n_vote = (associate(base, R, model.camera0, model.track, obs, corners_w, cfg.associate_px).matched.sum()
                     for R in (R_b_c0, R_vote))
    return (R_vote, "vote") if n_vote > 1.2 * n_nom else (R_b_c0, "nominal")


def solve(obs: Observations, track: PoseTrack, T_w_g: np.ndarray, camera0: Camera, T_b_c0: np.ndarray,
          gate_side: float, config: CalibrationConfig = CalibrationConfig(), gate_cov: np.ndarray | None = None) -> Fit:
    """Calibrate mount, time offset and intrinsics from labelled corners (see the module doc).

    Args:
        obs: the labelled corners (:class:`Observations`, rows of ``track``'s flight).
        track: the flight's body poses (:class:`~gatepose.calibration.model.PoseTrack`).
        T_w_g: (G, 4, 4) the static gate poses (MoCap).
        camera0, T_b_c0: (4, 4) the nominal camera and mount (the files').
        gate_side: inner opening side (m).
        config: :class:`CalibrationConfig`.
        gate_cov: (G, 6, 6) the gate poses' definition covariance
            (:mod:`gatepose.calibration.gate_prior`; None: no gate prior).
    """
    t0 = time.perf_counter()
    cfg = config
    T_w_g = np.asarray(T_w_g, float)
    good = np.all(np.isfinite(T_w_g.reshape(len(T_w_g), -1)), axis=1)
    h = gate_side / 2
    inner = np.array([[0, h, h], [0, -h, h], [0, -h, -h], [0, h, -h]], float)
    corners_w = np.einsum("gij,kj->gki", T_w_g[:, :3, :3], inner) + T_w_g[:, None, :3, 3]
    corners_w[~good] = np.nan
    max_off = cfg.max_offset_ms / 1000.0 if cfg.time_offset else 0.0
    obs = obs.subset(track.usable(obs.label_rows, max_off))
    obs = _limit_frames(obs, cfg.max_frames)
    if len(obs.label_rows) == 0:
        raise InputError("no labelled corners in frames with usable MoCap: nothing to calibrate from")
    layout = ParamLayout.make(time_offset=cfg.time_offset, focal=cfg.focal, principal_point=cfg.principal_point)
    base = np.zeros(11)
    base[3:6] = T_b_c0[:3, 3]
    R0, init = _initial_rotation(cfg, _Model(layout, base, T_b_c0[:3, :3], camera0, track), obs, T_w_g, corners_w,
                                 gate_side)
    model = _Model(layout, base, R0, camera0, track)
    lo, hi = _bounds(layout, base, max_off)
    lam = (cfg.pixel_noise_px / np.radians(cfg.attitude_noise_deg)) ** 2 if cfg.attitude_noise_deg > 0 else None
    n = len(layout.groups)
    axes = np.repeat(T_w_g[:, :3, 1:3], 4, axis=0)  # (4 G, 3, 2): each corner's gate y and z in the world
    u = np.zeros(2 * len(axes) if cfg.gate_corner_mm > 0 else 0)
    lo = np.concatenate([lo, np.full(len(u), -0.05)])
    hi = np.concatenate([hi, np.full(len(u), 0.05)])
    full = base.copy()
    reach = cfg.associate_px
    for rnd in range(int(cfg.rounds) + 1):  # robust rounds, then plain least squares on the inliers
        assoc = associate(full, R0, camera0, track, obs, corners_w, reach)
        rows, pts, pix, cid = _observations(obs, assoc, corners_w)
        if len(rows) < 2 * n:
            raise InputError(f"only {len(rows)} labelled corners match a MoCap gate (within {reach:g} px): "
                             "too few to calibrate; is the flight's camera / extrinsics key right?")
        final = rnd == int(cfg.rounds)
        gates = (cid, axes, cfg.pixel_noise_px / (cfg.gate_corner_mm / 1000.0)) if len(u) else None
        prob = _Problem(model, rows, pts, pix, lam, gates)
        keep = np.ones(len(rows), bool)
        if rnd > 0:  # reject with the previous fit's residuals
            d = np.linalg.norm(prob.pixels_at(full, u) - pix, axis=1)
            keep = d <= max(cfg.outlier_px, 4 * float(np.median(d)))
            prob = prob.subset(keep)
        x0 = np.r_[layout.pick(full), u] if gates else layout.pick(full)
        b = (lo, hi) if gates else (lo[:n], hi[:n])
        res = prob.fit(np.clip(x0, b[0] + 1e-12, b[1] - 1e-12), "linear" if final else cfg.loss, cfg.f_scale_px, b,
                       exact=final)
        full = layout.expand(res.x[:n], base)
        u = res.x[n:] if gates else u
        reach = cfg.inlier_px
    n_out = int(np.sum(~keep))
    cov, std, source, parts = _uncertainty(prob, res, cfg, b, n, cid[keep] // 4, T_w_g, gate_cov)
    # the rotation was solved around R0: express it around the file's rotation
    T_b_c = T_b_c_of(full, R0)
    full_out = full.copy()
    full_out[:3] = geo.matrix_to_axis_angle(T_b_c0[:3, :3].T @ T_b_c[:3, :3])
    change = float(np.degrees(geo.rotation_angle(T_b_c0[:3, :3].T @ T_b_c[:3, :3])))
    nominal = np.linalg.norm(project_points(base, T_b_c0[:3, :3], camera0, track, prob.rows, prob.points_w)
                             - prob.pixels, axis=1)
    return Fit(full=full_out, names=layout.names, std=std, cov=cov, T_b_c=T_b_c, camera=camera_of(full, camera0),
               residuals_px=np.linalg.norm(prob.pixels_at(full, u) - prob.pixels, axis=1), nominal_px=nominal,
               n_labels=len(obs.label_rows), n_matched=int(assoc.matched.sum()),
               n_frames=len(np.unique(obs.label_rows)), n_outliers=n_out, init=init, rotation_change_deg=change,
               flagged=change > cfg.flag_deg, seconds=time.perf_counter() - t0, std_source=source, std_parts=parts)


def _uncertainty(prob: _Problem, res, cfg: CalibrationConfig, bounds, n: int, gate_of, T_w_g, gate_cov) -> tuple:
    """``(cov (n, n), std (n,), source per parameter, parts)`` of the final fit: the clustered
    Jacobian covariance plus the gates' propagated prior, and the largest of it, the gate
    jackknife and the bootstrap (plus the prior)."""
    frames = _sandwich_cov(res.jac, res.fun, prob.entry_clusters(cfg.block_s))[:n, :n]
    prior = _gate_prior_cov(prob, res, gate_of, T_w_g, gate_cov)[:n, :n]
    cov = frames + prior
    var_prior = np.clip(np.diag(prior), 0, None)
    parts = {"frames": np.sqrt(np.clip(np.diag(frames), 0, None)), "gate_prior": np.sqrt(var_prior),
             "jacobian": np.sqrt(np.clip(np.diag(cov), 0, None))}
    std = parts["jacobian"].copy()
    source = ["jacobian"] * len(std)
    if cfg.gate_jackknife:
        j_std = parts["gate_jackknife"] = _gate_jackknife(prob, res.x, bounds)[:n]
        source = ["gates" if j > s else "jacobian" for j, s in zip(j_std, std)]
        std = np.maximum(std, j_std)
    if cfg.bootstrap > 0:
        b_std = _bootstrap(prob, res.x, _clusters(prob.track, prob.rows, cfg.block_s), bounds, int(cfg.bootstrap),
                           int(cfg.seed))[:n]
        b_std = parts["bootstrap"] = np.sqrt(b_std ** 2 + var_prior)
        source = ["bootstrap" if bs > s else src for bs, s, src in zip(b_std, std, source)]
        std = np.maximum(std, b_std)
    return cov, std, tuple(source), parts


def _gate_prior_cov(prob: _Problem, res, gate_of: np.ndarray, T_w_g: np.ndarray, gate_cov) -> np.ndarray:
    """The gates' definition covariance (P, P) propagated onto all fitted parameters
    (:mod:`gatepose.calibration.gate_prior`; finite differences of the residuals)."""
    from gatepose.calibration.gate_prior import gate_sensitivities, propagated_cov

    P = len(res.x)
    if gate_cov is None or not np.any(gate_cov):
        return np.zeros((P, P))

    def residuals_at(points_w):
        return _Problem(prob.model, prob.rows, points_w, prob.pixels, prob.lam, prob.gates)(res.x)

    sens = gate_sensitivities(res.jac, residuals_at, prob.points_w, gate_of, T_w_g)
    return propagated_cov(sens, np.asarray(gate_cov, float))


def _limit_frames(obs: Observations, max_frames: int | None) -> Observations:
    if max_frames is None:
        return obs
    frames = np.unique(obs.label_rows)
    if len(frames) <= max_frames:
        return obs
    pick = frames[np.round(np.linspace(0, len(frames) - 1, int(max_frames))).astype(int)]
    return obs.subset(np.isin(obs.label_rows, pick))


def _gate_jackknife(prob: _Problem, x: np.ndarray, bounds) -> np.ndarray:
    """Jackknife std (n,) over the gates: refits leaving each gate out. The MoCap's gate
    poses carry fixed errors of their own (a rigid body not centred on the opening) that
    no amount of frames averages out; how the estimate moves between gates measures them."""
    from scipy.optimize import least_squares

    if prob.gates is None:
        return np.zeros(len(x))
    gate = prob.gates[0] // 4
    ids = np.unique(gate)
    if len(ids) < 3:
        return np.zeros(len(x))
    est = []
    for g in ids:
        sub = prob.subset(gate != g)
        est.append(least_squares(sub, x, jac=sub.jac, x_scale="jac", bounds=bounds, method="trf", max_nfev=30).x)
    est = np.array(est)
    k = len(ids)
    return np.sqrt((k - 1) / k * np.sum((est - est.mean(axis=0)) ** 2, axis=0))


def _bootstrap(prob: _Problem, x: np.ndarray, clusters: np.ndarray, bounds, n: int, seed: int) -> np.ndarray:
    """Std (n_free,) over ``n`` fits to resampled clusters (blocks of frames), from ``x``."""
    from scipy.optimize import least_squares

    rng = np.random.default_rng(seed)
    uniq, inv = np.unique(clusters, return_inverse=True)
    members = [np.flatnonzero(inv == i) for i in range(len(uniq))]
    est = []
    for _ in range(n):
        pick = np.concatenate([members[i] for i in rng.integers(0, len(uniq), len(uniq))])
        sub = prob.subset(pick)
        est.append(least_squares(sub, x, jac=sub.jac, x_scale="jac", bounds=bounds, method="trf", max_nfev=30).x)
    return np.std(np.array(est), axis=0, ddof=1) if n > 1 else np.zeros(len(x))
