"""Labels to gates: the square's symmetries, association from behind and turned, PnP voting."""

import numpy as np

from gatepose import geometry as geo
from gatepose.calibration.associate import PERMS, SYMMETRIES, Observations, associate, vote_rotation
from gatepose.calibration.model import PoseTrack
from gatepose.camera import Camera
from gatepose.dataset.tii import gate_poses, load_T_b_c, read_flight
from gatepose.gate import GateModel


def test_symmetry_rotations_permute_the_corners():
    inner = GateModel().inner_corners()
    for S, P in zip(SYMMETRIES, PERMS):
        # some symmetry maps corner k onto corner P[k] for every k, and each S is a rotation
        assert np.allclose(S @ S.T, np.eye(3)) and np.isclose(np.linalg.det(S), 1.0)
    got = {tuple(np.argmin(np.linalg.norm((inner @ S.T)[:, None] - inner[None], axis=2), axis=1)) for S in SYMMETRIES}
    assert got == {tuple(p) for p in PERMS}  # the 8 rotations are the 8 permutations


def _setup(flight_dir, key):
    fl = read_flight(flight_dir)
    tr = PoseTrack(fl)
    obs = Observations.from_labels(fl.labels)
    T_w_g = gate_poses(fl)
    h = GateModel().inner_side / 2
    inner = np.array([[0, h, h], [0, -h, h], [0, -h, -h], [0, h, -h]])
    corners_w = np.einsum("gij,kj->gki", T_w_g[:, :3, :3], inner) + T_w_g[:, None, :3, 3]
    return fl, tr, obs, T_w_g, corners_w, load_T_b_c(key=key)


def test_association_of_error_free_labels_is_exact(flights):
    fl, tr, obs, T_w_g, corners_w, T0 = _setup(flights["none"], "ellipse")
    full = np.zeros(11)
    full[3:6] = T0[:3, 3]
    a = associate(full, T0[:3, :3], Camera.preset("tii-ellipse-lemniscate"), tr, obs, corners_w, 5.0)
    assert a.matched.all()
    assert np.median(a.cost_px) < 0.02 and np.max(a.cost_px) < 0.5  # the labels are this projection
    # the association uses mirrored (seen from behind) and turned names too
    mirrored = {tuple(p) for p in PERMS[4:]}
    assert any(tuple(p) in mirrored for p in a.perm)


def test_vote_finds_a_mount_30_deg_off(flights):
    fl, tr, obs, T_w_g, corners_w, T0 = _setup(flights["piloted"], "piloted")
    truth = np.array(__import__("json").loads((flights["piloted"] / "sim_truth.json").read_text())["T_b_c"])
    R, n = vote_rotation(Camera.preset("tii-ellipse-lemniscate"), tr, obs, T_w_g, GateModel().inner_side, T0[:3, 3])
    assert np.degrees(geo.rotation_angle(T0[:3, :3].T @ truth[:3, :3])) > 25  # the file is far off
    assert np.degrees(geo.rotation_angle(R.T @ truth[:3, :3])) < 2.0 and n > 20
