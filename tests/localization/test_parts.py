"""Matching under the square's symmetries, maps from every source, evo scoring, the CLI."""

import json

import numpy as np
import pytest

from gatepose import geometry as geo
from gatepose.errors import InputError
from gatepose.evaluation.trajectory import trajectory_error
from gatepose.localization.gatemap import load_gate_map
from gatepose.localization.matching import DIHEDRAL, MatchConfig, match_detections


def test_dihedral_is_the_square_group():
    assert len({tuple(p) for p in DIHEDRAL}) == 8
    assert all(sorted(p) == [0, 1, 2, 3] for p in DIHEDRAL)


@pytest.mark.parametrize("s", range(8))
def test_a_detection_named_under_any_symmetry_matches_its_gate(s):
    rng = np.random.default_rng(s)
    pred = np.array([[[100, 100], [200, 100], [200, 200], [100, 200]],
                     [[400, 100], [500, 100], [500, 200], [400, 200]]], float)
    perm = DIHEDRAL[s]
    det = pred[1][perm] + rng.normal(0, 2, (4, 2))  # detection corner k is gate corner perm[k]
    m = match_detections(det[None], np.ones((1, 4), bool), pred, np.ones((2, 4), bool))
    assert len(m) == 1 and m[0].gate == 1 and list(m[0].perm) == list(perm)


def test_far_detection_is_spurious():
    pred = np.array([[[100, 100], [200, 100], [200, 200], [100, 200]]], float)
    det = pred + 300.0
    assert match_detections(det, np.ones((1, 4), bool), pred, np.ones((1, 4), bool), MatchConfig(max_px=40)) == []


def test_maps_from_a_map_result_a_track_file_and_errors(tmp_path):
    T = geo.se3(geo.rpy_to_matrix(np.array([0, 0, 0.5])), [1.0, 2.0, 1.15])
    (tmp_path / "m.json").write_text(json.dumps({"mapper": "track", "source": "x", "map_T_w_g": [T.tolist()]}))
    m = load_gate_map(tmp_path / "m.json")
    np.testing.assert_allclose(m.T_w_g[0], T)
    (tmp_path / "t.json").write_text(json.dumps({"gates": [{"id": 7, "position": [1, 2, 1.15],
                                                           "yaw_deg": float(np.degrees(0.5))}]}))
    t = load_gate_map(tmp_path / "t.json")
    assert t.gate_ids.tolist() == [7]
    np.testing.assert_allclose(t.T_w_g[0], T, atol=1e-12)
    (tmp_path / "bad.json").write_text(json.dumps({"gates": [{"id": 1, "position": [1, 2]}]}))
    with pytest.raises(InputError, match=r"gates\[0\]\.position"):
        load_gate_map(tmp_path / "bad.json")
    with pytest.raises(InputError, match="not found"):
        load_gate_map(tmp_path / "none.json")


@pytest.mark.parametrize("body, sigma_m, sigma_deg, error", [
    ({"map_T_w_g": "TWO"}, [0.02, 0.02], [3.0, 3.0], None),  # a gatepose map result: the defaults
    ({"map_T_w_g": "TWO", "map_sigma_m": [0.01, 0.04], "map_sigma_deg": [1.0, 2.0]}, [0.01, 0.04], [1.0, 2.0], None),
    ({"map_T_w_g": "TWO", "map_sigma_m": 0.05}, [0.05, 0.05], [3.0, 3.0], None),
    ({"map_T_w_g": "TWO", "map_sigma_m": [0.01]}, None, None, "map_sigma_m: must be a number > 0 or a list of 2"),
    ({"map_T_w_g": "TWO", "map_sigma_deg": [1.0, -2.0]}, None, None, "map_sigma_deg"),
    ({"gates": "TWO", "sigma_m": 0.03}, [0.03, 0.03], [1.0, 1.0], None),  # a track file: top level
    ({"gates": "TWO", "sigma_m": 0.03, "per_gate": {"sigma_m": 0.01, "sigma_deg": 0.5}}, [0.01, 0.03], [0.5, 1.0], None),
    ({"gates": "TWO", "sigma_deg": "big"}, None, None, "sigma_deg: must be a number > 0"),
    ({"gates": "TWO", "per_gate": {"sigma_m": 0}}, None, None, r"gates\[0\]\.sigma_m"),
])
def test_map_sigmas_per_gate_and_their_errors(tmp_path, body, sigma_m, sigma_deg, error):
    Ts = [geo.se3(np.eye(3), [1.0 * i, 2.0, 1.15]).tolist() for i in range(2)]
    body = dict(body)
    per_gate = body.pop("per_gate", {})
    if body.get("map_T_w_g") == "TWO":
        body["map_T_w_g"] = Ts
    else:
        body["gates"] = [{"T_w_g": T, **(per_gate if i == 0 else {})} for i, T in enumerate(Ts)]
    (tmp_path / "m.json").write_text(json.dumps(body))
    if error:
        with pytest.raises(InputError, match=error):
            load_gate_map(tmp_path / "m.json")
        return
    m = load_gate_map(tmp_path / "m.json")
    np.testing.assert_allclose(m.sigma_m, sigma_m)
    np.testing.assert_allclose(m.sigma_deg, sigma_deg)
    (tmp_path / "back.json").write_text(json.dumps(m.to_dict()))  # a map written back is a track file
    back = load_gate_map(tmp_path / "back.json")
    np.testing.assert_allclose(back.sigma_m, sigma_m)
    np.testing.assert_allclose(back.T_w_g, m.T_w_g)


def test_evo_scores_an_offset_trajectory_zero_after_alignment():
    t = np.linspace(0, 10, 200)
    T = np.stack([geo.se3(geo.rpy_to_matrix(np.array([0, 0, a])), [3 * np.cos(a), np.sin(a), 1.0])
                  for a in t * 0.6])
    shifted = T.copy()
    shifted[:, :3, 3] += [0.3, -0.2, 0.1]  # a constant world offset: SE(3) alignment removes it
    e = trajectory_error("x", t, shifted, T)
    assert e.ape_rms_m < 1e-9 and e.frames == 200
    raw = trajectory_error("x", t, shifted, T, align=False)
    assert raw.ape_rms_m == pytest.approx(np.linalg.norm([0.3, -0.2, 0.1]))
    shifted[50:60] = np.nan
    assert trajectory_error("x", t, shifted, T).coverage == pytest.approx(0.95)


def test_cli_localize_on_a_labels_only_flight(tmp_path):
    from gatepose.cli.main import main
    from gatepose.synth.flight import FlightErrors, FlightSimConfig, simulate_flight

    res = simulate_flight(tmp_path, FlightSimConfig(duration_s=1.0, start_s=3.5, render=False, seed=1,
                                                    errors=FlightErrors.none(), progress=False))
    out = tmp_path / "out"
    assert main(["localize", str(res.flight_dir), "--labels", "--camera-delay-ms", "0", "--out", str(out), "--json"]) == 0
    d = json.loads((out / "localize.json").read_text())
    rows = {r["name"]: r for r in d["rows"]}
    assert rows["filter"]["ape_max_m"] < 0.05
    assert (out / "localize.png").stat().st_size > 1000


def test_lens_jacobian_against_opencv_finite_differences():
    import cv2

    from gatepose.camera import Camera
    from gatepose.localization.eskf import Eskf

    cam = Camera.preset("tii-ellipse-lemniscate")
    ekf = Eskf(np.eye(4), cam)
    xy = np.array([[0.0, 0.0], [0.4, -0.3], [-0.7, 0.5], [0.9, 0.6]])
    pix, J = ekf._lens(xy)
    h = 1e-6

    def px(p):
        out, _ = cv2.projectPoints(np.c_[p, np.ones(len(p))], np.zeros(3), np.zeros(3), cam.K, cam.dist)
        return out.reshape(-1, 2)
    np.testing.assert_allclose(pix, px(xy), atol=1e-9)
    num = np.stack([(px(xy + [h, 0]) - px(xy - [h, 0])) / (2 * h), (px(xy + [0, h]) - px(xy - [0, h])) / (2 * h)], -1)
    np.testing.assert_allclose(J, num, rtol=1e-5, atol=1e-3)


def test_pairing_is_the_hungarian_optimum():
    from scipy.optimize import linear_sum_assignment

    from gatepose.localization.matching import _assign

    rng = np.random.default_rng(4)
    fast = 0
    for _ in range(300):
        D, G = rng.integers(1, 5), rng.integers(1, 7)
        cost = rng.uniform(0, 50, size=(D, G))
        cost[rng.random((D, G)) < 0.5] = np.inf
        finite = np.isfinite(cost)
        if not finite.any():
            continue
        rows, cols = _assign(cost, finite)
        r0, c0 = linear_sum_assignment(np.where(finite, cost, 1e9))
        got = [(r, c) for r, c in zip(rows, cols) if finite[r, c]]
        want = [(r, c) for r, c in zip(r0, c0) if finite[r, c]]
        assert len(got) == len(want) and len({c for _, c in got}) == len(got)
        assert sum(cost[r, c] for r, c in got) == pytest.approx(sum(cost[r, c] for r, c in want))
        fast += len(set(cost[finite.any(axis=1)].argmin(axis=1).tolist())) == finite.any(axis=1).sum()
    assert 50 < fast < 250  # both paths ran


@pytest.mark.parametrize("s", range(8))
def test_a_gate_with_one_corner_in_the_lens_model_is_matched_by_that_corner(s):
    rng = np.random.default_rng(10 + s)
    full = np.array([[100, 100], [200, 100], [200, 200], [100, 200]], float)
    edge = np.array([[560, 200], [640, 190], [650, 330], [575, 340]], float)  # gate 1, corners 1-3 beyond the model
    k = s % 4                                    # the gate corner inside the model
    pred = np.stack([full, np.where(np.arange(4)[:, None] == k, edge, np.nan)])
    ok = np.stack([np.ones(4, bool), np.arange(4) == k])
    perm = DIHEDRAL[s]                           # detection corner i is gate corner perm[i]
    dets = np.stack([full + rng.normal(0, 1, (4, 2)), edge[perm] + rng.normal(0, 1, (4, 2))])
    vis = np.ones((2, 4), bool)
    assert [m.gate for m in match_detections(dets, vis, pred, ok)] == [0]  # off by default: spurious
    m = match_detections(dets, vis, pred, ok, MatchConfig(single_corner=True))
    assert sorted((x.det, x.gate) for x in m) == [(0, 0), (1, 1)]
    m1 = next(x for x in m if x.gate == 1)
    i = int(np.flatnonzero(perm == k)[0])        # the detection's corner that is gate corner k
    assert m1.perm[i] == k and sorted(m1.perm) == [0, 1, 2, 3]
    assert m1.cost_px == pytest.approx(np.linalg.norm(dets[1, i] - edge[k]))


def test_single_corner_matching_refuses_a_guess_and_pairs_one_to_one():
    from gatepose.localization.matching import single_corner_matches

    pred = np.full((1, 4, 2), np.nan)
    pred[0, 2] = [300, 300]
    ok = np.array([[False, False, True, False]])
    near = np.array([[[305, 300], [400, 300], [400, 400], [305, 400]],    # corner 0 at 5 px, the rest > 10
                     [[290, 300], [400, 300], [400, 400], [300, 400]],    # corner 0 at 10 px
                     [[303, 300], [304, 300], [400, 400], [300, 400]]], float)  # 3 and 4 px: a guess
    vis = np.ones((3, 4), bool)
    got = single_corner_matches(near, vis, pred, ok, np.ones(3, bool), np.ones(1, bool), 40.0)
    assert [(m.det, m.gate, int(m.perm[0])) for m in got] == [(0, 0, 2)]
    got = single_corner_matches(near, vis, pred, ok, np.array([False, True, True]), np.ones(1, bool), 40.0)
    assert [m.det for m in got] == [1]
    assert single_corner_matches(near, vis, pred, ok, np.ones(3, bool), np.ones(1, bool), 4.0) == []
    vis[0, 0] = False  # its near corner not usable: corner 3 (5 px off in x, 100 in y) is far
    got = single_corner_matches(near, vis, pred, ok, np.array([True, False, False]), np.ones(1, bool), 40.0)
    assert got == []
