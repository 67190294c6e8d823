"""Gate model: corner order, solids, ray-box intersections against hand-computed cases."""

import numpy as np
import pytest

from gatepose.gate import PART_BASE, PART_FRAME, PART_STAND, GateModel


def test_inner_corners_order_and_size():
    g = GateModel()
    c = g.inner_corners()
    h = 1.524 / 2
    np.testing.assert_allclose(c, [[0, h, h], [0, -h, h], [0, -h, -h], [0, h, -h]])
    assert np.linalg.norm(c[0] - c[1]) == pytest.approx(1.524)


def test_boxes_and_mesh():
    g = GateModel(inner_side=1.5, outer_side=2.7, stand_height=0.5)
    boxes, part = g.boxes()
    assert part.tolist() == [PART_FRAME] * 4 + [PART_STAND, PART_BASE]
    assert np.all(boxes[:, 1] > boxes[:, 0])
    v, f, fp = g.mesh()
    assert v.shape == (6 * 8, 3) and f.shape == (6 * 12, 3) and fp.shape == (72,)
    assert g.floor_z() == pytest.approx(-1.35 - 0.5)
    assert boxes[-1, 0, 2] == pytest.approx(g.floor_z())


@pytest.mark.parametrize("kwargs", [dict(inner_side=0), dict(outer_side=1.0), dict(depth=-1),
                                    dict(stand_height=-0.1)])
def test_invalid_models(kwargs):
    with pytest.raises(ValueError):
        GateModel(**kwargs)


def test_ray_hits_hand_cases():
    g = GateModel(inner_side=1.5, outer_side=2.7, depth=0.1, stand_height=0.5)
    origins = np.array([[-5.0, 0, 0], [-5.0, 0, 1.0], [-5.0, 0, 1.0], [-5.0, 0, 0]])
    dirs = np.array([[1.0, 0, 0], [1.0, 0, 0], [1.0, 0, 0], [0.0, 0, 1]])
    # through the opening: no hit; at z = 1.0 the top bar (0.75..1.35): hit at t = 4.95;
    # the same ray stopped before the bar: no hit; a ray parallel to the gate: no hit.
    t_max = np.array([10.0, 10.0, 4.9, 10.0])
    assert g.ray_hits(origins, dirs, t_max).tolist() == [False, True, False, False]
    # the stand, straight below the centre
    below = np.array([[-5.0, 0, -1.6]])
    assert g.ray_hits(below, np.array([[1.0, 0, 0]]), 10.0).tolist() == [True]


def test_corner_names_and_their_mirror():
    from gatepose.gate import CORNER_NAMES, FLIP_LR

    mirror = {"l": "r", "r": "l"}
    assert CORNER_NAMES == ("tl", "tr", "br", "bl")
    assert list(FLIP_LR) == [CORNER_NAMES.index(n[0] + mirror[n[1]]) for n in CORNER_NAMES]
