"""The solver's pieces against independent references: its Jacobian against central
differences of its own residuals, the clustered covariance against the textbook OLS one."""

import numpy as np

from gatepose.calibration.associate import associate
from gatepose.calibration.model import ParamLayout, PoseTrack
from gatepose.calibration.solve import Observations, _Model, _observations, _Problem, _sandwich_cov
from gatepose.camera import Camera
from gatepose.dataset.tii import gate_poses, load_T_b_c, read_flight


def _problem(flight_dir, lam, with_gates):
    fl = read_flight(flight_dir)
    tr = PoseTrack(fl)
    obs = Observations.from_labels(fl.labels)
    T_w_g = gate_poses(fl)
    h = 1.524 / 2
    inner = np.array([[0, h, h], [0, -h, h], [0, -h, -h], [0, h, -h]])
    cw = np.einsum("gij,kj->gki", T_w_g[:, :3, :3], inner) + T_w_g[:, None, :3, 3]
    T0, cam = load_T_b_c(key="ellipse"), Camera.preset("tii-ellipse-lemniscate")
    base = np.zeros(11)
    base[3:6] = T0[:3, 3]
    keep = tr.usable(obs.label_rows, 0.02)
    obs = obs.subset(keep & (obs.label_rows < obs.label_rows[keep].min() + 60))  # ~0.5 s
    a = associate(base, T0[:3, :3], cam, tr, obs, cw, 40.0)
    rows, pts, pix, cid = _observations(obs, a, cw)
    gates = (cid, np.repeat(T_w_g[:, :3, 1:3], 4, axis=0), 100.0) if with_gates else None
    return _Problem(_Model(ParamLayout.make(), base, T0[:3, :3], cam, tr), rows, pts, pix, lam, gates)


def test_jacobian_matches_central_differences(flights):
    for lam, gates in ((None, False), ((0.5 / np.radians(0.2)) ** 2, True)):
        prob = _problem(flights["default"], lam, gates)
        x = np.r_[prob.layout.pick(prob.base) + [0.01, -0.005, 0.002, 0, 0, 0, -0.004, 0.005, -0.01, 1.0, -1.5],
                  np.full(prob.n_corner_params, 0.002)]
        J = prob.jac(x)
        num = np.empty_like(J)
        for j in range(len(x)):
            h = 1e-3 if j in (9, 10) else 1e-6
            d = np.zeros(len(x))
            d[j] = h
            num[:, j] = (prob(x + d) - prob(x - d)) / (2 * h)
        scale = np.abs(num).max(axis=0) + 1e-9
        if lam is None:
            assert np.max(np.abs(J - num) / scale) < 1e-4
        else:  # Kaufman's approximation drops the per-frame rotations' own change: near, not equal
            cos = np.einsum("ij,ij->j", J, num) / (np.linalg.norm(J, axis=0) * np.linalg.norm(num, axis=0) + 1e-12)
            assert np.all(cos[np.linalg.norm(num, axis=0) > 0] > 0.7)


def test_clustered_covariance_with_one_entry_per_cluster_is_hc0():
    rng = np.random.default_rng(0)
    J = rng.normal(size=(200, 3))
    r = rng.normal(size=200)
    A_inv = np.linalg.inv(J.T @ J)
    hc0 = A_inv @ (J.T * r ** 2) @ J @ A_inv * (200 / 199)  # White's estimator, small-sample factor
    assert np.allclose(_sandwich_cov(J, r, np.arange(200)), hc0)
