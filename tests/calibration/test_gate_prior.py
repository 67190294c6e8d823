"""The gates' definition uncertainty (gatepose.calibration.gate_prior) against independent
references: a marker-defined gate's pose covariance against its closed form, the
propagated shift against exact linear re-fits, and the propagated std of a calibration
against the spread of Monte-Carlo re-fits with perturbed gates."""

from dataclasses import replace

import numpy as np
import pytest

from gatepose import geometry as geo
from gatepose.calibration.gate_prior import gate_sensitivities, marker_pose_cov, propagated_cov, rigid_pose_cov


def test_marker_pose_cov_of_a_vertical_gate_is_the_closed_form():
    # 4 markers at (0, +-r, +-r) in the gate frame: the centre is their mean (sigma^2 / 4 per
    # axis); the normal is the plane fit's, tilting about y or z with sigma^2 / sum(z^2 or
    # y^2) = sigma^2 / (4 r^2); the turn about the normal comes from world up: 0.
    r, sigma = 0.8, 0.001
    R = geo.axis_angle_to_matrix(np.array([0.0, 0.0, 0.7]))  # vertical gate, yawed
    T = geo.se3(R, np.array([3.0, -1.0, 1.5]))
    local = np.array([[0, r, r], [0, -r, r], [0, -r, -r], [0, r, -r]], float)
    markers = local @ R.T + T[:3, 3]
    cov = marker_pose_cov(markers[None], T[None], sigma)[0]
    expect = np.diag([0.0, sigma ** 2 / (4 * r ** 2), sigma ** 2 / (4 * r ** 2)] + [sigma ** 2 / 4] * 3)
    assert np.allclose(cov, expect, atol=1e-3 * sigma ** 2)


def test_rigid_pose_cov_is_diagonal():
    c = rigid_pose_cov(2, 0.002, 0.2)
    assert c.shape == (2, 6, 6) and np.allclose(np.diag(c[1]), [np.radians(0.2) ** 2] * 3 + [4e-6] * 3)


def test_sensitivity_matches_exact_linear_refits():
    # residuals linear in the parameters and in the points: the least-squares estimate's
    # exact shift for a gate error is the re-fit's, which the propagation must reproduce
    rng = np.random.default_rng(3)
    M, P = 24, 4
    T_w_g = np.stack([geo.se3(geo.axis_angle_to_matrix(rng.normal(size=3)), rng.normal(size=3)) for _ in range(3)])
    gate_of = np.repeat(np.arange(3), 8)
    pts0 = rng.normal(size=(M, 3))
    A = rng.normal(size=(2 * M, P))
    C = rng.normal(size=(2 * M, 3 * M))
    y = rng.normal(size=2 * M)

    def refit(pts):
        return np.linalg.lstsq(A, y - C @ (pts - pts0).ravel(), rcond=None)[0]

    x0 = refit(pts0)
    sens = gate_sensitivities(A, lambda pts: A @ x0 - y + C @ (pts - pts0).ravel(), pts0, gate_of, T_w_g)
    for g in range(3):
        d = 1e-4 * rng.normal(size=6)
        Tg = T_w_g[g] @ geo.se3(geo.axis_angle_to_matrix(d[:3]), d[3:])
        pts = pts0.copy()
        sel = gate_of == g
        pts[sel] = (pts0[sel] - T_w_g[g, :3, 3]) @ T_w_g[g, :3, :3] @ Tg[:3, :3].T + Tg[:3, 3]
        assert np.allclose(refit(pts) - x0, sens[g] @ d, rtol=1e-3, atol=1e-9)
    cov = rng.normal(size=(3, 6, 6))
    cov = cov @ cov.transpose(0, 2, 1)
    expect = sum(sens[g] @ cov[g] @ sens[g].T for g in range(3))
    assert np.allclose(propagated_cov(sens, cov), expect)


@pytest.mark.slow
def test_propagated_std_matches_monte_carlo_refits(flights):
    """Exact labels (no errors), gates perturbed by draws of their prior and re-fitted:
    the estimates' spread is the gates' propagated std (within ~25 % for 40 draws)."""
    from gatepose.calibration.model import PoseTrack
    from gatepose.calibration.solve import CalibrationConfig, Observations, solve
    from gatepose.camera import Camera
    from gatepose.dataset.tii import gate_poses, load_T_b_c, read_flight

    fl = read_flight(flights["none"])
    tr, obs = PoseTrack(fl), Observations.from_labels(fl.labels)
    T_w_g = gate_poses(fl)
    T0, cam = load_T_b_c(key="ellipse"), Camera.preset("tii-ellipse-lemniscate")
    cfg = replace(CalibrationConfig(), gate_jackknife=False, rounds=1, max_frames=120, time_offset=False)
    prior = rigid_pose_cov(len(T_w_g), 0.003, 0.3)
    fit = solve(obs, tr, T_w_g, cam, T0, 1.524, cfg, gate_cov=prior)
    rng = np.random.default_rng(0)
    est = []
    for _ in range(40):
        d = rng.normal(size=(len(T_w_g), 6)) * np.sqrt(np.diagonal(prior, axis1=1, axis2=2))
        Tp = np.stack([T @ geo.se3(geo.axis_angle_to_matrix(e[:3]), e[3:]) for T, e in zip(T_w_g, d)])
        est.append(solve(obs, tr, Tp, cam, T0, 1.524, cfg).full)
    mc = np.std(np.array(est), axis=0, ddof=1)
    prop = fit.std_parts["gate_prior"]
    for j, name in enumerate(fit.names[:6]):  # the mount: rotations (rad) and translations (m)
        assert 0.75 < mc[j] / prop[j] < 1.33, (name, mc[j], prop[j])
    assert np.all(fit.std_parts["frames"][:6] < 0.2 * prop[:6])  # exact labels: the gates dominate
