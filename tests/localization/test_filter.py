"""The ESKF on simulated flights without images (labels projected through the true camera):
truth followed within 1 cm when nothing is noisy, a 2 s gap coasted on the IMU and recovered,
2 corners of a gate correcting the state, and the filter-free baselines."""

import numpy as np
import pytest

from gatepose.localization.eskf import FilterConfig
from gatepose.localization.flight import make_localizer, run_dead_reckoning, run_filter, run_resection
from gatepose.localization.localizer import LocalizerConfig
from gatepose.synth.imu import ImuNoise

from tests.localization.helpers import sim_flight

EXACT = LocalizerConfig(filter=FilterConfig(pixel_sigma=0.5), camera_delay_s=0.0, imu_lowpass_hz=(0.0, 0.0))


def _err(T, f):
    return np.linalg.norm(T[:, :3, 3] - f.T_w_b[:, :3, 3], axis=1)


@pytest.fixture(scope="module")
def exact_flight():
    return sim_flight(start_s=3.5, duration_s=3.0)  # gates in view over the whole window


def test_noise_free_flight_followed_within_1cm(exact_flight):
    f = exact_flight
    loc = make_localizer(f.gate_map, f.camera, f.T_b_c, f.gate_model, EXACT)
    T, counts, _ = run_filter(loc, f.t_s, f.detections, f.imu, (0, f.T_w_b[0], f.velocity[0]))
    assert _err(T, f).max() < 0.01
    assert counts.gated == 0 and counts.spurious == 0 and counts.matched > 500
    # the attitude too (deg)
    R_err = np.einsum("nji,njk->nik", T[:, :3, :3], f.T_w_b[:, :3, :3])
    ang = np.degrees(np.arccos(np.clip((np.trace(R_err, axis1=1, axis2=2) - 1) / 2, -1, 1)))
    assert ang.max() < 0.2


def test_gap_of_2s_coasts_on_the_imu_and_recovers():
    f = sim_flight(start_s=1.5, duration_s=5.0, noise=ImuNoise(), seed=3)
    gap = (f.t_s >= 1.5) & (f.t_s < 3.5)
    dets = [[] if g else d for d, g in zip(f.detections, gap)]
    loc = make_localizer(f.gate_map, f.camera, f.T_b_c, f.gate_model, LocalizerConfig(camera_delay_s=0.0))
    T, counts, _ = run_filter(loc, f.t_s, dets, f.imu, (0, f.T_w_b[0], f.velocity[0]))
    e = _err(T, f)
    before = e[f.t_s < 1.5]
    during = e[gap]
    after = e[f.t_s >= 4.0]
    assert before.max() < 0.1
    assert during.max() < 2.0          # coasting: drifts, does not diverge
    assert during[-1] > 3 * before.mean()  # it did drift on the IMU alone
    assert after.max() < 0.1           # re-acquired the gates by its prediction and recovered


def test_two_corners_correct_the_state(exact_flight):
    f = exact_flight
    loc = make_localizer(f.gate_map, f.camera, f.T_b_c, f.gate_model, EXACT)
    k = next(k for k, d in enumerate(f.detections) if any(x.corner_conf.sum() == 4 for x in d))
    T_true = f.T_w_b[k]
    T0 = T_true.copy()
    T0[:3, 3] += [0.05, -0.04, 0.03]
    loc.initialize(f.t_s[k], T0)
    det = next(x for x in f.detections[k] if x.corner_conf.sum() == 4)
    two = type(det)(det.box_xyxy, 1.0, det.corners_px, np.array([1.0, 1.0, 0.0, 0.0]))

    def pixel_error():  # of the two corners, against where they are
        px, _ = loc.predict(margin_px=np.inf)
        return min(np.abs(px[g][perm][:2] - det.corners_px[:2]).max()
                   for g in range(len(px)) for perm in __import__("gatepose.localization.matching",
                                                                fromlist=["DIHEDRAL"]).DIHEDRAL)
    before = pixel_error()
    rep = loc.update(f.t_s[k], [two])
    assert rep.matched == 1 and rep.corners_used == 2
    # 4 measurement rows cannot fix all 6 pose DoF, but what they see they correct
    assert pixel_error() < 0.2 * before and before > 1.0
    assert np.linalg.norm(loc.T_w_b[:3, 3] - T_true[:3, 3]) < np.linalg.norm(T0[:3, 3] - T_true[:3, 3])


def _border_distance(px, camera):
    return np.minimum(np.minimum(px[:, 0], camera.width - 1 - px[:, 0]),
                      np.minimum(px[:, 1], camera.height - 1 - px[:, 1]))


@pytest.mark.parametrize("border_px, used", [(20.0, 3), (1.0, 4)])
def test_a_corner_near_the_image_border_is_not_used(border_px, used):
    """A cut-off gate's unseen corner comes back clamped near the edge: within
    ``border_px`` of it a corner is not measured (the others are)."""
    from gatepose.localization.matching import MatchConfig

    f = sim_flight(start_s=1.5, duration_s=5.0)
    cfg = LocalizerConfig(filter=EXACT.filter, camera_delay_s=0.0, imu_lowpass_hz=(0.0, 0.0),
                          match=MatchConfig(border_px=border_px))
    loc = make_localizer(f.gate_map, f.camera, f.T_b_c, f.gate_model, cfg)
    def one_corner_near(x):  # one corner 2-15 px from the edge, the others > 25 px
        d = np.sort(_border_distance(x.corners_px, f.camera))
        return x.corner_conf.sum() == 4 and 2.0 < d[0] < 15.0 and d[1] > 25.0

    k, det = next((k, x) for k, d in enumerate(f.detections) for x in d if one_corner_near(x))
    loc.initialize(f.t_s[k], f.T_w_b[k])
    rep = loc.update(f.t_s[k], [det])
    assert rep.matched == 1 and rep.corners_used == used


def _biased_map(f, seed: int = 0, sigma_m: float = 0.05, sigma_deg: float = 3.0):
    """The true gates moved by 4 cm and turned by 1.5 deg (random directions), given with
    the prior ``sigma_m`` / ``sigma_deg``."""
    import cv2

    from gatepose.localization.gatemap import GateMap

    rng = np.random.default_rng(seed)
    T = f.gate_map.T_w_g.copy()
    for Tg in T:
        u, w = rng.normal(size=3), rng.normal(size=3)
        Tg[:3, 3] += 0.04 * u / np.linalg.norm(u)
        Tg[:3, :3] = cv2.Rodrigues(np.radians(1.5) * w / np.linalg.norm(w))[0] @ Tg[:3, :3]
    return GateMap(T, f.gate_map.gate_ids, "biased", sigma_m, sigma_deg)


def test_a_biased_map_in_the_state_is_estimated_not_followed(exact_flight):
    """Gates 4 cm / 1.5 deg off: with the map in the state the filter follows the drone
    closer than with the map's sigma as white pixel noise, and its gates move towards
    the truth (the noise-free flight: every corner is exact)."""
    f = exact_flight
    gm = _biased_map(f)
    start = (0, f.T_w_b[0], f.velocity[0])
    err = {}
    for in_state in (True, False):
        cfg = LocalizerConfig(filter=FilterConfig(pixel_sigma=0.5), camera_delay_s=0.0, imu_lowpass_hz=(0.0, 0.0),
                              map_in_state=in_state)
        loc = make_localizer(gm, f.camera, f.T_b_c, f.gate_model, cfg)
        T, counts, _ = run_filter(loc, f.t_s, f.detections, f.imu, start)
        err[in_state] = _err(T, f)
        if in_state:
            seen = counts.matched > 0
            before = np.linalg.norm(gm.T_w_g[:, :3, 3] - f.gate_map.T_w_g[:, :3, 3], axis=1)
            after = np.linalg.norm(loc.ekf.T_w_g[:, :3, 3] - f.gate_map.T_w_g[:, :3, 3], axis=1)
            moved = after < 0.5 * before
    assert seen and moved.all()  # every gate (all are seen) at least halved its error
    assert np.sqrt(np.mean(err[True] ** 2)) < 0.3 * np.sqrt(np.mean(err[False] ** 2))  # 1.8 against 8.4 cm
    assert np.sqrt(np.mean(err[True] ** 2)) < 0.025


def test_resection_and_dead_reckoning_baselines(exact_flight):
    f = exact_flight
    start = (0, f.T_w_b[0], f.velocity[0])
    T, _, reports = run_filter(make_localizer(f.gate_map, f.camera, f.T_b_c, f.gate_model, EXACT), f.t_s,
                               f.detections, f.imu, start)
    assoc = [r.matches if r is not None else [] for r in reports]
    Tr = run_resection(make_localizer(f.gate_map, f.camera, f.T_b_c, f.gate_model, EXACT), f.t_s, f.detections,
                       start, associations=assoc)
    ok = np.isfinite(Tr[:, 0, 3])
    assert ok.mean() > 0.4 and _err(Tr[ok], type("F", (), {"T_w_b": f.T_w_b[ok]})).max() < 1e-6
    Ts = run_resection(make_localizer(f.gate_map, f.camera, f.T_b_c, f.gate_model, EXACT), f.t_s, f.detections,
                       start)  # its own association
    ok2 = np.isfinite(Ts[:, 0, 3])
    assert np.median(np.linalg.norm(Ts[ok2, :3, 3] - f.T_w_b[ok2, :3, 3], axis=1)) < 1e-6
    Td = run_dead_reckoning(make_localizer(f.gate_map, f.camera, f.T_b_c, f.gate_model, EXACT), f.t_s, f.imu, start)
    assert _err(Td, f)[-1] > _err(T, f)[-1]  # no gates: drifts (ideal IMU, integration error only)
