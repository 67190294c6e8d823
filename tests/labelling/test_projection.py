"""Projection labels: hand-built occlusion, gates seen from behind, grazing self-occlusion,
the distortion fold-back guard, cv2.projectPoints as the reference, time offset, dropouts."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from gatepose import geometry as geo
from gatepose.camera import Camera
from gatepose.containers import Flight
from gatepose.dataset.tii import load_T_b_c, camera_for_flight
from gatepose.errors import ConfigError
from gatepose.gate import GateModel
from gatepose.labelling.projection import ProjectionConfig, project_flight, project_labels

H = 1.524 / 2
# Camera (OpenCV RDF) on a body (FLU) without tilt: camera z = body x, camera x = body -y, camera y = body -z.
T_B_C = geo.se3(np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]]), np.zeros(3))
PINHOLE = Camera(np.array([[300.0, 0, 320], [0, 300.0, 240], [0, 0, 1]]), np.zeros(5), 640, 480, name="pinhole")


def one_frame(T_w_b, gates_T_w_g):
    g = len(gates_T_w_g)
    return Flight(name="flight-01a-ellipse", timestamps_us=[0], T_w_b=[T_w_b], valid=[True],
                  gate_ids=np.arange(1, g + 1), T_w_g_rigid=np.asarray(gates_T_w_g)[None],
                  gate_markers=np.full((1, g, 4, 3), np.nan))


def gate_at(x, y, z, yaw=0.0):
    return geo.se3(geo.rpy_to_matrix([0.0, 0.0, yaw]), [x, y, z])


def body_looking_from(p, target):
    d = np.asarray(target, float) - p
    return geo.se3(geo.rpy_to_matrix([0.0, 0.0, np.arctan2(d[1], d[0])]), p)


def pinhole_px(p_w):
    """Hand projection for a camera at the origin looking along world +x (T_w_b = I)."""
    x, y, z = p_w
    return np.array([320 + 300 * (-y / x), 240 + 300 * (-z / x)])


def test_far_gate_corner_behind_near_frame_is_occluded():
    # Near gate at x = 5 (opening |y|, |z| < 0.762; left bar y in [0.762, 1.35]).
    # Far gate at x = 10 shifted 1.2 m left: the rays to its left corners (y = 1.962) cross
    # x = 5 at y = 0.981, inside the near gate's left bar -> 1; the rays to its right
    # corners (y = 0.438) cross at y = 0.219, inside the near opening -> 2.
    near, far = gate_at(5, 0, 0), gate_at(10, 1.2, 0)
    p = project_flight(one_frame(np.eye(4), [near, far]), PINHOLE, T_B_C, ProjectionConfig())
    assert p.kept[0].tolist() == [True, True]
    assert p.visibility[0, 1].tolist() == [1, 2, 2, 1]  # tl tr br bl of the far gate
    assert p.visibility[0, 0].tolist() == [2, 2, 2, 2]
    np.testing.assert_allclose(p.corners_px[0, 1, 0], pinhole_px([10, 1.2 + H, H]), atol=1e-9)
    # control: without the near gate all far corners are visible
    alone = project_flight(one_frame(np.eye(4), [far]), PINHOLE, T_B_C, ProjectionConfig())
    assert alone.visibility[0, 0].tolist() == [2, 2, 2, 2]


def test_stand_of_a_near_gate_occludes():
    # The near gate's stand post (|x|, |y| < 0.04 m, below z = -1.35) hides a far gate's corner
    # on the same line of sight: far gate at x = 10 with its tl corner on the ray through (5, 0, -1.6).
    near = gate_at(5, 0, 0)
    far = gate_at(10, -H, -3.2 - H)  # tl corner (0, +h, +h) -> world (10, 0, -3.2)
    p = project_flight(one_frame(np.eye(4), [near, far]), PINHOLE, T_B_C,
                       ProjectionConfig(min_corners_in_image=1))
    assert p.visibility[0, 1, 0] == 1
    alone = project_flight(one_frame(np.eye(4), [far]), PINHOLE, T_B_C, ProjectionConfig())
    assert alone.visibility[0, 0, 0] == 2


def test_gate_seen_from_behind_swaps_left_and_right():
    front = project_flight(one_frame(np.eye(4), [gate_at(5, 0, 0)]), PINHOLE, T_B_C, ProjectionConfig())
    back = project_flight(one_frame(np.eye(4), [gate_at(5, 0, 0, yaw=np.pi)]), PINHOLE, T_B_C, ProjectionConfig())
    assert not front.behind[0, 0] and back.behind[0, 0]
    for p in (front, back):
        c = p.corners_px[0, 0]
        tl, tr, br, bl = c
        # image order: tl left of tr, bl left of br, top above bottom
        assert tl[0] < tr[0] and bl[0] < br[0] and tl[1] < bl[1] and tr[1] < br[1]
        np.testing.assert_allclose(tl, pinhole_px([5, H, H]), atol=1e-9)
    # seen from behind, the image's tl is the gate's (0, -s/2, +s/2)
    T = gate_at(5, 0, 0, yaw=np.pi)
    gate_tr = geo.transform_points(T, GateModel().inner_corners()[1:2])[0]
    np.testing.assert_allclose(back.corners_px[0, 0, 0], pinhole_px(gate_tr), atol=1e-9)


@pytest.mark.parametrize("theta_deg, expected", [(30, [2, 2, 2, 2]), (70, [1, 2, 2, 1])])
def test_grazing_view_self_occlusion(theta_deg, expected):
    # Camera 6 m from a gate at the origin, theta off its normal towards the gate's +y (left)
    # side. At 70 deg the rays to the near-side corners (tl, bl) run through the left bar's
    # front half for 0.05 / cos(~66 deg) = 0.13 m > the frame depth (0.10 m) -> 1; at 30 deg
    # for 0.055 m -> 2. The far-side corners are seen through the opening -> 2.
    th = np.deg2rad(theta_deg)
    cam = np.array([-6 * np.cos(th), 6 * np.sin(th), 0.0])
    p = project_flight(one_frame(body_looking_from(cam, [0, 0, 0]), [np.eye(4)]), PINHOLE, T_B_C, ProjectionConfig())
    assert p.visibility[0, 0].tolist() == expected


def test_distortion_fold_back_guard():
    cv2 = pytest.importorskip("cv2")
    cam = Camera.preset("tii-ellipse-lemniscate")
    # Gate at x = 2.54, y = -3.81: its right corners sit at normalised x = 1.8, y = -+0.3
    # (r^2 = 3.33, beyond the monotonic r^2 = 2.26), its left ones at x = 1.2 (r^2 = 1.53).
    T = gate_at(2.54, -3.81, 0.0)
    corners_w = geo.transform_points(T, GateModel().inner_corners())
    pc = corners_w @ T_B_C[:3, :3]  # T_c_w = inv(T_B_C) for T_w_b = I
    px_cv, _ = cv2.projectPoints(pc.reshape(-1, 1, 3), np.zeros(3), np.zeros(3), cam.K, cam.dist)
    px_cv = px_cv.reshape(-1, 2)
    r2 = np.sum((pc[:, :2] / pc[:, 2:]) ** 2, axis=1)
    assert np.all(r2[[1, 2]] > cam.r2_max) and np.all(r2[[0, 3]] < cam.r2_max)
    # OpenCV folds the right corners back INTO the image: the wrapped pixels the guard rejects
    assert np.all((px_cv[[1, 2], 0] >= 0) & (px_cv[[1, 2], 0] < 640) & (px_cv[[1, 2], 1] >= 0)
                  & (px_cv[[1, 2], 1] < 480))
    p = project_flight(one_frame(np.eye(4), [T]), cam, T_B_C, ProjectionConfig())
    assert p.visibility[0, 0].tolist() == [2, 0, 0, 2]
    np.testing.assert_allclose(p.corners_px[0, 0, [1, 2]], 0.0)
    np.testing.assert_allclose(p.corners_px[0, 0, [0, 3]], px_cv[[0, 3]], atol=1e-6)


def test_labels_match_cv2_projectPoints_on_a_flight():
    cv2 = pytest.importorskip("cv2")
    from tests.factories import make_flight

    f = make_flight(120)
    cam = camera_for_flight(f.name)
    T_b_c = load_T_b_c(flight_name=f.name)
    p = project_flight(f, cam, T_b_c, ProjectionConfig(mocap_smoothing_ms=0.0))  # the rows as they are
    assert p.kept.sum() > 50 and np.sum(p.visibility == 2) > 100
    inner = GateModel().inner_corners()
    checked = 0
    for n in range(0, 120, 7):
        T_c_w = np.linalg.inv(f.T_w_b[n] @ T_b_c)
        rvec, _ = cv2.Rodrigues(T_c_w[:3, :3])
        for g in range(f.n_gates):
            if not p.kept[n, g]:
                continue
            pw = geo.transform_points(f.T_w_g_rigid[n, g], inner)
            ref, _ = cv2.projectPoints(pw.reshape(-1, 1, 3), rvec, T_c_w[:3, 3], cam.K, cam.dist)
            ref = ref.reshape(4, 2)
            order = [1, 0, 3, 2] if p.behind[n, g] else [0, 1, 2, 3]
            vis = p.visibility[n, g] > 0
            np.testing.assert_allclose(p.corners_px[n, g][vis], ref[order][vis], atol=1e-6)
            x1, y1, x2, y2 = p.box_xyxy[n, g]
            c = p.corners_px[n, g][vis]
            assert np.all((c[:, 0] >= x1) & (c[:, 0] <= x2) & (c[:, 1] >= y1) & (c[:, 1] <= y2))
            assert 0 <= x1 <= x2 <= 640 and 0 <= y1 <= y2 <= 480
            checked += 1
    assert checked > 5


def test_box_covers_the_outer_frame():
    p = project_flight(one_frame(np.eye(4), [gate_at(6, 0.3, 0.2)]), PINHOLE, T_B_C, ProjectionConfig())
    x1, y1, x2, y2 = p.box_xyxy[0, 0]
    outer = geo.transform_points(gate_at(6, 0.3, 0.2), GateModel().outer_corners())
    d = GateModel().depth / 2
    # the nearest face (x = 6 - d) gives the extreme pixels for a centred pinhole view
    px = np.array([pinhole_px(q - [d, 0, 0]) for q in outer])
    np.testing.assert_allclose([x1, y1, x2, y2], [px[:, 0].min(), px[:, 1].min(), px[:, 0].max(),
                                                  px[:, 1].max()], atol=1e-6)


def test_gate_behind_the_camera_is_dropped_and_min_corners():
    # gate 2 at 3 m, 2.5 m up: top corners at z = 3.262 -> v = 240 - 300 * 3.262 / 3 < 0 (out),
    # bottom corners at z = 1.738 -> v = 66 (in)
    f = one_frame(np.eye(4), [gate_at(-5, 0, 0), gate_at(3, 0, 2.5)])
    p = project_flight(f, PINHOLE, T_B_C, ProjectionConfig())
    assert not p.kept[0, 0] and p.visibility[0, 0].tolist() == [0, 0, 0, 0]
    assert p.visibility[0, 1].tolist() == [0, 0, 2, 2] and p.kept[0, 1]
    np.testing.assert_allclose(p.corners_px[0, 1, :2], 0.0)
    assert p.box_xyxy[0, 1, 1] == 0.0  # box clipped at the image's top edge
    p3 = project_flight(f, PINHOLE, T_B_C, ProjectionConfig(min_corners_in_image=3))
    assert not p3.kept[0].any()
    labels = project_labels(f, PINHOLE, T_B_C, ProjectionConfig())
    assert len(labels) == 1 and [lb.gate_id for lb in labels[0]] == [2]


def test_time_offset_interpolates_mocap():
    from tests.factories import make_flight

    f = make_flight(60, fps=125.0)  # 8000 us: an exact period, so t_n + dt is the next row
    cam = camera_for_flight(f.name)
    T_b_c = load_T_b_c(flight_name=f.name)
    base = project_flight(f, cam, T_b_c)
    dt = (f.timestamps_us[1] - f.timestamps_us[0]) / 1e6
    shifted = project_flight(f, cam, T_b_c, ProjectionConfig(time_offset_s=dt))
    # frame n with the pose at t_n + one period == frame n + 1 without offset
    np.testing.assert_allclose(shifted.corners_px[:-1], base.corners_px[1:], atol=1e-6)
    np.testing.assert_array_equal(shifted.visibility[:-1], base.visibility[1:])
    assert not shifted.frame_ok[-1] and shifted.frame_ok[:-1].all()  # beyond the last MoCap row
    half = project_flight(f, cam, T_b_c, ProjectionConfig(time_offset_s=dt / 2))
    m = (half.visibility[:-1] == 2) & (base.visibility[:-1] == 2) & (base.visibility[1:] == 2)
    mid = 0.5 * (base.corners_px[:-1] + base.corners_px[1:])
    assert np.median(np.abs(half.corners_px[:-1] - mid)[m]) < 0.5  # between the two frames


def test_markers_source_and_dropouts():
    from tests.factories import make_flight

    f = make_flight(60, nan_rows=[4], frozen_rows=[9])
    cam = camera_for_flight(f.name)
    T_b_c = load_T_b_c(flight_name=f.name)
    a = project_flight(f, cam, T_b_c, ProjectionConfig(gate_source="rigid-body"))
    b = project_flight(f, cam, T_b_c, ProjectionConfig(gate_source="markers"))
    np.testing.assert_allclose(a.corners_px, b.corners_px, atol=1e-6)
    assert a.frame_ok.tolist() == [k not in (4, 9) for k in range(60)]
    assert a.labels[4] == [] and a.labels[9] == [] and not a.kept[[4, 9]].any()


def test_labels_survive_the_txt_round_trip(tmp_path):
    from gatepose.dataset.tii import read_flight
    from tests.factories import make_flight, make_flight_dir

    d = make_flight_dir(tmp_path, n_frames=40, with_labels=True, nan_rows=[5])
    back = read_flight(d)
    f = make_flight(40, nan_rows=[5])
    ref = project_labels(f, camera_for_flight(f.name), load_T_b_c(flight_name=f.name),
                         ProjectionConfig(mocap_smoothing_ms=0.0))  # as the factory's labels
    assert back.labels[5] is None  # dropout: no TXT
    for got, want in zip(back.labels[:5] + back.labels[6:], ref[:5] + ref[6:]):
        assert len(got) == len(want)
        for a, b in zip(sorted(got, key=lambda x: x.box_xywh[0]), sorted(want, key=lambda x: x.box_xywh[0])):
            np.testing.assert_allclose(a.corners_px, b.corners_px, atol=1e-3)
            np.testing.assert_allclose(a.box_xywh, b.box_xywh, atol=1e-3)
            np.testing.assert_array_equal(a.visibility, b.visibility)


def test_chunked_projection_is_identical(monkeypatch):
    from gatepose.labelling import projection
    from tests.factories import make_flight

    f = make_flight(50, nan_rows=[7])
    cam, T_b_c = camera_for_flight(f.name), load_T_b_c(flight_name=f.name)
    whole = project_flight(f, cam, T_b_c)
    monkeypatch.setattr(projection, "_CHUNK", 8)
    parts = project_flight(f, cam, T_b_c)
    for name in ("corners_px", "visibility", "kept", "behind", "box_xyxy"):
        np.testing.assert_array_equal(getattr(parts, name), getattr(whole, name))


def _raster_box(T_w_g, cam_K, W=640, H=480, pad=3000):
    """Reference box: rasterise the outer outline (front and back faces, pinhole) with OpenCV."""
    cv2 = pytest.importorskip("cv2")
    gm = GateModel()
    m = np.zeros((H, W), bool)

    def quad(corners, dx):
        c = geo.transform_points(T_w_g, corners + [dx, 0, 0]) @ T_B_C[:3, :3]  # camera frame, T_w_b = I
        assert np.all(c[:, 2] > 0)
        uv = (c[:, :2] / c[:, 2:]) * [cam_K[0, 0], cam_K[1, 1]] + [cam_K[0, 2], cam_K[1, 2]]
        return [np.round((uv + pad) * 16).astype(np.int32)]

    for dx in (-gm.depth / 2, gm.depth / 2):  # each face: the outer square minus the opening
        face = np.zeros((H + 2 * pad, W + 2 * pad), np.uint8)
        cv2.fillPoly(face, quad(gm.outer_corners(), dx), 255, shift=4)
        cv2.fillPoly(face, quad(gm.inner_corners(), dx), 0, shift=4)
        m |= face[pad:pad + H, pad:pad + W] > 0
    ys, xs = np.nonzero(m)
    return np.array([xs.min(), ys.min(), xs.max() + 1, ys.max() + 1], float)


@pytest.mark.parametrize("T_w_g", [
    geo.se3(geo.rpy_to_matrix([0.5, 0.2, 0.3]), [5.0, 4.6, 0.3]),  # rolled, crossing the left border
    gate_at(1.6, 0.0, 0.0),                                        # outline beyond top and bottom
    gate_at(1.6, 0.5, 0.5),                                        # covers the image's top-left corner
    gate_at(1.0, -0.5, 0.0),  # 1 m away, looking through the opening: only the left bar is in view
])
def test_box_matches_a_rasterised_outline(T_w_g):
    p = project_flight(one_frame(np.eye(4), [T_w_g]), PINHOLE, T_B_C, ProjectionConfig())
    assert p.kept[0, 0]
    np.testing.assert_allclose(p.box_xyxy[0, 0], _raster_box(T_w_g, PINHOLE.K), atol=1.5)


def test_box_of_a_frame_surrounding_the_view():
    # A narrow camera (fx 5000) looking straight at the inner tl corner: the outer outline lies
    # outside the image on every side, so the gate covers the whole image.
    narrow = Camera(np.array([[5000.0, 0, 320], [0, 5000.0, 240], [0, 0, 1]]), np.zeros(5), 640, 480)
    p = project_flight(one_frame(np.eye(4), [gate_at(4.0, -H, -H)]), narrow, T_B_C, ProjectionConfig())
    assert p.kept[0, 0] and p.visibility[0, 0, 0] == 2
    np.testing.assert_allclose(p.corners_px[0, 0, 0], [320, 240], atol=1e-9)
    np.testing.assert_allclose(p.box_xyxy[0, 0], [0, 0, 640, 480])


def test_boxes_match_the_renderers_gate_mask():
    """Independent reference: the OpenGL renderer's per-pixel gate mask (frame parts only).

    Frames include the drone flying through a gate (the frame surrounds the view) and
    gates cut by the image border; a gate partly hidden by a nearer gate is skipped
    (its label box is amodal, the mask is not).
    """
    pytest.importorskip("moderngl")
    from gatepose.dataset.tii import gate_poses
    from gatepose.gate import PART_FRAME
    from tests.factories import make_flight

    try:
        from gatepose.synth.render import Renderer, Scene, SceneGate
        f = make_flight(240)
        cam = camera_for_flight(f.name)
        r = Renderer(cam, supersample=1)
        T_b_c = load_T_b_c(flight_name=f.name)
        G = gate_poses(f)
        frames = [4, 8, 20, 52, 90, 124, 128, 150]
        results = [r.render(Scene(T_w_c=f.T_w_b[n] @ T_b_c, gates=tuple(SceneGate(T) for T in G))) for n in frames]
    except Exception as e:  # no GL context on this machine
        pytest.skip(f"renderer unavailable: {e}")
    p = project_flight(f, cam, T_b_c)
    checked = []
    for n, res in zip(frames, results):
        for g in range(f.n_gates):
            m = (res.gate_mask == g) & (res.part_mask == PART_FRAME)
            if not p.kept[n, g] or m.sum() < 30:
                continue
            x1, y1, x2, y2 = np.round(p.box_xyxy[n, g]).astype(int)
            if np.any((res.gate_mask[y1:y2, x1:x2] >= 0) & (res.gate_mask[y1:y2, x1:x2] != g)):
                continue  # partly behind another gate
            ys, xs = np.nonzero(m)
            ref = [xs.min(), ys.min(), xs.max() + 1, ys.max() + 1]
            np.testing.assert_allclose(p.box_xyxy[n, g], ref, atol=2.5, err_msg=f"frame {n} gate {g}")
            checked.append(n)
    assert len(checked) >= 6 and {4, 8, 124, 128} <= set(checked), checked  # incl. flying through gates


def test_time_offset_never_bridges_a_long_dropout():
    from tests.factories import make_flight

    f = make_flight(60, fps=125.0, nan_rows=[20, 21, 22, 23, 24])  # a 48 ms gap of valid rows
    cam, T_b_c = camera_for_flight(f.name), load_T_b_c(flight_name=f.name)
    p = project_flight(f, cam, T_b_c, ProjectionConfig(time_offset_s=0.004))  # half a period
    ok = p.frame_ok
    assert not ok[19]  # t_19 + 4 ms falls inside the gap 19 -> 25
    assert ok[18] and ok[25] and not ok[20:25].any()


# ------------------------------------------------------------- corner names
def _rolled_view(roll_deg, yaw_deg=0.0, behind=False, rng=None):
    """T_c_g of a gate 4-6 m in front of a camera rolled by ``roll_deg`` about its axis."""
    rng = rng or np.random.default_rng(0)
    R0 = np.array([[0.0, -1, 0], [0, 0, -1], [1, 0, 0]])  # gate x -> cam z, y -> -x, z -> -y
    R = geo.axis_angle_to_matrix(np.array([0, 0, np.deg2rad(roll_deg)])) @ R0 \
        @ geo.rpy_to_matrix([0.0, 0.0, np.deg2rad(yaw_deg) + (np.pi if behind else 0.0)])
    t = np.array([rng.uniform(-0.5, 0.5), rng.uniform(-0.5, 0.5), rng.uniform(4, 6)])
    return geo.se3(R, t)


@pytest.mark.parametrize("seed", range(12))
def test_image_corner_names_follow_the_look_of_the_gate(seed):
    """Reference: cv2.projectPoints of the gate's corners; the corner named tl is the one
    lying farthest up-left of the quad's centroid (the rolls avoid the 45 deg ties)."""
    import cv2

    from gatepose.labelling.projection import image_corner_order

    rng = np.random.default_rng(seed)
    roll = rng.uniform(5, 30) * rng.choice([-1, 1]) + 90 * rng.integers(0, 4)
    T = _rolled_view(roll, yaw_deg=rng.uniform(-25, 25), behind=bool(seed % 2), rng=rng)
    perm = image_corner_order(T)
    corners_g = GateModel().inner_corners()
    px, _ = cv2.projectPoints(corners_g, cv2.Rodrigues(T[:3, :3])[0], T[:3, 3], PINHOLE.K, None)
    px = px.reshape(4, 2)[perm]  # in label order
    rel = px - px.mean(axis=0)
    for k, target in enumerate([(-1, -1), (1, -1), (1, 1), (-1, 1)]):
        assert int(np.argmax(rel @ np.asarray(target, float))) == k, (roll, perm, px)
    # a cyclic shift of the behind swap: still clockwise in the image (y down)
    area = 0.5 * np.sum(px[:, 0] * np.roll(px[:, 1], -1) - np.roll(px[:, 0], -1) * px[:, 1])
    assert area > 0


@pytest.mark.parametrize("roll, behind, expected", [
    (0, False, [0, 1, 2, 3]), (30, False, [0, 1, 2, 3]), (80, False, [3, 0, 1, 2]), (-80, False, [1, 2, 3, 0]),
    (180, False, [2, 3, 0, 1]), (0, True, [1, 0, 3, 2]), (80, True, [2, 1, 0, 3])])
def test_image_corner_order_table(roll, behind, expected):
    from gatepose.labelling.projection import BEHIND_PERM, image_corner_order

    T = _rolled_view(roll, behind=behind)
    assert image_corner_order(T).tolist() == expected
    assert image_corner_order(T, "upright").tolist() == (BEHIND_PERM.tolist() if behind else [0, 1, 2, 3])


def test_corner_order_error_and_rolled_flight_labels():
    """A banked camera: "image" names turn, "upright" names keep the gate's own; the
    labelled positions are the same set of corners either way."""
    from gatepose.errors import ConfigError
    from gatepose.labelling.projection import image_corner_order

    with pytest.raises(ConfigError, match="corner_order"):
        image_corner_order(np.eye(4), "physical")
    T_w_b = geo.se3(geo.rpy_to_matrix([np.deg2rad(75), 0.0, 0.0]), [0.0, 0.0, 0.0])  # rolled 75 deg
    fl = one_frame(T_w_b, [gate_at(5.0, 0.0, 0.0)])
    img = project_flight(fl, PINHOLE, T_B_C, ProjectionConfig(corner_order="image")).labels[0][0]
    upr = project_flight(fl, PINHOLE, T_B_C, ProjectionConfig(corner_order="upright")).labels[0][0]
    assert np.allclose(np.sort(img.corners_px, axis=0), np.sort(upr.corners_px, axis=0))
    assert not np.allclose(img.corners_px, upr.corners_px)
    c = np.asarray(img.corners_px)
    assert np.argmin(c.sum(axis=1)) == 0  # tl: smallest x + y in the image
    with pytest.raises(ConfigError, match="corner_order"):
        project_flight(fl, PINHOLE, T_B_C, ProjectionConfig(corner_order="gate"))


def test_mocap_smoothing_projects_the_smoothed_rows_and_removes_noise(tmp_path):
    from gatepose.config import load_config
    from gatepose.labelling.flight_labels import LabelConfig
    from gatepose.pose_smoothing import smooth_poses
    from tests.factories import make_flight

    clean = make_flight(240, laps=0.5)
    noisy = make_flight(240, laps=0.5, noise_m=0.01)
    cam = camera_for_flight(clean.name)
    T_b_c = load_T_b_c(flight_name=clean.name)
    ref = project_flight(clean, cam, T_b_c, ProjectionConfig(mocap_smoothing_ms=0.0))
    raw = project_flight(noisy, cam, T_b_c, ProjectionConfig(mocap_smoothing_ms=0.0))
    smooth = project_flight(noisy, cam, T_b_c, ProjectionConfig())  # default: 90 ms, quadratic
    # the same as projecting the rows smoothed by hand
    t = (noisy.timestamps_us - noisy.timestamps_us[0]) / 1e6
    by_hand = dataclasses.replace(noisy, T_w_b=smooth_poses(t, noisy.T_w_b, noisy.valid, 0.09, 2))
    np.testing.assert_allclose(smooth.corners_px, project_flight(by_hand, cam, T_b_c, ProjectionConfig(
        mocap_smoothing_ms=0.0)).corners_px, atol=1e-9)
    both = (ref.visibility > 0) & (raw.visibility > 0) & (smooth.visibility > 0)
    e_raw = np.linalg.norm(raw.corners_px - ref.corners_px, axis=-1)[both]
    e_smooth = np.linalg.norm(smooth.corners_px - ref.corners_px, axis=-1)[both]
    assert both.sum() > 200 and np.median(e_smooth) < 0.6 * np.median(e_raw)
    yaml = tmp_path / "label.yaml"
    yaml.write_text("projection:\n  mocap_smoothing_ms: 60\n  mocap_smoothing_order: 3\n")
    cfg = load_config(LabelConfig, yaml)
    assert cfg.projection.mocap_smoothing_ms == 60 and cfg.projection.mocap_smoothing_order == 3
    for bad in ({"mocap_smoothing_ms": -1}, {"mocap_smoothing_order": 9}):
        with pytest.raises(ConfigError, match="mocap_smoothing"):
            ProjectionConfig(**bad)
