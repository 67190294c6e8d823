"""PaperMapper: thesis Algorithms 1 and 2 against a sequence traced by hand."""

from __future__ import annotations

import numpy as np
import pytest

from gatepose.containers import GatePose
from gatepose.errors import ConfigError
from gatepose.geometry import rotation_angle, rpy_to_matrix, se3
from gatepose.mapping import PaperMapper, make_mapper
from gatepose.mapping.paper import closest_gate

RZ90 = rpy_to_matrix([0.0, 0.0, np.pi / 2])


def gp(x: float, R=np.eye(3)) -> GatePose:
    return GatePose(se3(R, [x, 0.0, 0.0]), 0.5)


def xs(m: PaperMapper) -> list[float]:
    return [float(T[0, 3]) for T in m.matrices]


def test_hand_traced_sequence():
    """Camera at the world origin (T_w_c = I), so gate_world = gate_camera.

    image 1: gate at x=0 -> map [0], hits [1]
    image 2: refinement (N=1: nothing); x=2.5 is 2.5 m from 0 (>= 2) -> append: [0, 2.5], [1, 1]
             (this one carries a 90 deg yaw)
    image 3: refinement: |0 - 2.5| = 2.5 -> no merge.
             x=1.2: nearest is index 0 (1.2 < 1.3) -> 0.7*0 + 0.3*1.2 = 0.36, hits [2, 1]
             x=1.3 (same image, sees the updated map): |0.36-1.3| = 0.94 < |2.5-1.3| = 1.2
             -> 0.7*0.36 + 0.3*1.3 = 0.642, hits [3, 1]
    image 4: refinement: |0.642 - 2.5| = 1.858 < 2 -> merge with weights 3/4, 1/4:
             x = 0.75*0.642 + 0.25*2.5 = 1.1065, R block = 0.75*I + 0.25*Rz90, hits [4]
             then x=10 -> append: [1.1065, 10], hits [4, 1]
    image 5: no detection; refinement: 8.89 apart -> unchanged.
    """
    m = PaperMapper()
    I = np.eye(4)
    m.update(I, [gp(0.0)])
    assert xs(m) == [0.0] and m.hits == [1]
    m.update(I, [gp(2.5, RZ90)])
    assert xs(m) == [0.0, 2.5] and m.hits == [1, 1]
    m.update(I, [gp(1.2), gp(1.3)])
    np.testing.assert_allclose(xs(m), [0.642, 2.5], atol=1e-12)
    assert m.hits == [3, 1]
    m.update(I, [gp(10.0)])
    np.testing.assert_allclose(xs(m), [1.1065, 10.0], atol=1e-12)
    assert m.hits == [4, 1]
    np.testing.assert_allclose(m.matrices[0][:3, :3], 0.75 * np.eye(3) + 0.25 * RZ90, atol=1e-12)
    m.update(I, [])
    np.testing.assert_allclose(xs(m), [1.1065, 10.0], atol=1e-12)
    assert m.hits == [4, 1]
    # Reported gates: nearest rotation of the averaged block (here a yaw of atan2(0.25, 0.75)).
    g0 = m.gates[0]
    assert np.isclose(np.rad2deg(rotation_angle(g0.T_w_g[:3, :3])), np.rad2deg(np.arctan2(0.25, 0.75)))
    assert g0.T_w_g[0, 3] == pytest.approx(1.1065)


def test_literal_bounds_never_merge_last_pair():
    m = PaperMapper(refinement_bounds="literal")
    I = np.eye(4)
    for batch in ([gp(0.0)], [gp(2.5)], [gp(1.2), gp(1.3)], [gp(10.0)]):
        m.update(I, batch)
    # The print's 1-based "for i <- 1 to N - 2" with N = 2 compares nothing.
    np.testing.assert_allclose(xs(m), [0.642, 2.5, 10.0], atol=1e-12)
    assert m.hits == [3, 1, 1]


def test_three_way_merge_and_index_shift():
    # Gates at 0, 3.9, 1.9 appended (each >= 2 m from all earlier ones at the time).
    m = PaperMapper()
    I = np.eye(4)
    m.update(I, [gp(0.0), gp(3.9)])
    m._map.append(se3(np.eye(3), [1.9, 0, 0]))  # a gate added between them
    m._hits.append(2)
    m.update(I, [])
    # i=0: nearest later gate to 0 is 1.9 (index 2) -> merged (1/3, 2/3): 1.2667; removed index 2.
    # i=1: only gate 3.9 left after it -> loop ends (length re-evaluated).
    np.testing.assert_allclose(xs(m), [1.9 * 2 / 3, 3.9], atol=1e-12)
    assert m.hits == [3, 1]
    m.update(I, [])  # next pass: |1.2667 - 3.9| = 2.63 -> nothing
    assert m.hits == [3, 1]


def test_camera_pose_composition():
    T_w_c = se3(rpy_to_matrix([0.0, 0.0, np.pi / 2]), [1.0, 2.0, 3.0])
    m = PaperMapper()
    m.update(T_w_c, [gp(4.0)])
    np.testing.assert_allclose(m.gates[0].T_w_g[:3, 3], [1.0, 6.0, 3.0], atol=1e-12)


def test_rejected_poses_and_missing_state_skipped():
    m = PaperMapper()
    m.update(np.eye(4), [GatePose.rejected("collinear corners")])
    m.update(np.full((4, 4), np.nan), [gp(1.0)])
    assert m.gates == [] and m.hits == []


def test_closest_gate_threshold_is_strict():
    mp = [se3(np.eye(3), [0.0, 0, 0]), se3(np.eye(3), [5.0, 0, 0])]
    assert closest_gate(mp, se3(np.eye(3), [2.0, 0, 0]), 2.0) is None
    assert closest_gate(mp, se3(np.eye(3), [1.99, 0, 0]), 2.0) == 0
    assert closest_gate(mp, se3(np.eye(3), [4.0, 0, 0]), 2.0) == 1
    assert closest_gate([], se3(np.eye(3), [0.0, 0, 0]), 2.0) is None


@pytest.mark.parametrize("kwargs", [{"alpha": 1.5}, {"threshold_m": 0}, {"refinement_bounds": "x"}])
def test_bad_config(kwargs):
    with pytest.raises(ConfigError):
        PaperMapper(**kwargs)


def test_make_mapper():
    assert isinstance(make_mapper("paper"), PaperMapper)
    with pytest.raises(ConfigError):
        make_mapper("nope")
