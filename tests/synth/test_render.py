"""Renderer: sub-pixel agreement of rendered edges and corners with Camera.project, masks,
depth, determinism. References: Camera.project / undistort (the label geometry), and a
hand-computed ray-plane depth."""

from __future__ import annotations

import numpy as np
import pytest

from gatepose.camera import Camera
from gatepose.gate import PART_FRAME, GateModel
from gatepose.geometry import invert, rpy_to_matrix, se3, transform_points
from gatepose.synth.materials import Material
from gatepose.synth.render import Renderer, Scene, SceneGate, Sensor, look_at

CAM = Camera.preset("tii-ellipse-lemniscate")
WHITE = Material((1.0, 1.0, 1.0), emissive=True)


@pytest.fixture(scope="module")
def renderers():
    rs = {s: Renderer(CAM, supersample=s) for s in (1, 2)}
    yield rs
    for r in rs.values():
        r.close()


def _big_gate_scene(model: GateModel) -> Scene:
    # A generic pose: tilted, yawed and off-centre, so edges are slanted and curved by the lens.
    T_w_g = se3(rpy_to_matrix([0.25, -0.1, 0.35]), [0.0, 0.0, 2.0])
    eye = T_w_g[:3, 3] + T_w_g[:3, :3] @ np.array([-2.6, 0.25, 0.15])
    T_w_c = look_at(eye, T_w_g[:3, 3] + np.array([0.0, 0.1, 0.1]), roll_rad=0.1)
    gate = SceneGate(T_w_g, model, frame=WHITE, stand=WHITE)
    return Scene(T_w_c, (gate,), (), None, sensor=Sensor(gain=1.0))


def _edge_crossings(img: np.ndarray, T_c_g: np.ndarray, model: GateModel, n: int = 60):
    """Per inner edge: (signed offsets (n,) px along the outward image normal of the
    rendered 50 % crossing from the projected edge, crossing pixels (n, 2))."""
    import cv2

    C = model.inner_corners()
    out = []
    for i in range(4):
        a, b = C[i], C[(i + 1) % 4]
        ts = np.linspace(0.12, 0.88, n)
        P = a + ts[:, None] * (b - a)
        mid = (a + b) / 2
        outward = mid / np.linalg.norm(mid)  # from the opening into the frame bar
        uv, ok = CAM.project(transform_points(T_c_g, P))
        assert ok.all()
        uv_t, _ = CAM.project(transform_points(T_c_g, P + 1e-3 * (b - a)))
        uv_o, _ = CAM.project(transform_points(T_c_g, P + 1e-3 * outward))
        t = (uv_t - uv) / np.linalg.norm(uv_t - uv, axis=1, keepdims=True)
        nrm = np.stack([-t[:, 1], t[:, 0]], axis=1)
        nrm *= np.sign(np.sum(nrm * (uv_o - uv), axis=1))[:, None]
        s = np.arange(-4.0, 4.0001, 0.05)
        pts = uv[:, None, :] + s[None, :, None] * nrm[:, None, :]
        prof = cv2.remap(img, pts[..., 0].astype(np.float32), pts[..., 1].astype(np.float32),
                         cv2.INTER_LINEAR)
        offs = np.empty(n)
        for k in range(n):
            p = prof[k]
            j = int(np.argmax(p >= 0.5))
            assert p[0] < 0.1 and p[-1] > 0.9 and j > 0
            offs[k] = s[j - 1] + (0.5 - p[j - 1]) / (p[j] - p[j - 1]) * (s[j] - s[j - 1])
        out.append((offs, uv + offs[:, None] * nrm))
    return out


@pytest.mark.parametrize("ss, scale, msaa, tol_rms", [(2, 1.0, 0, 0.15), (1, 1.0, 0, 0.35), (2, 0.7, 0, 0.2),
                                                     (1, 1.0, 4, 0.15)])
def test_inner_edges_agree_with_projection_to_a_tenth_of_a_pixel(renderers, ss, scale, msaa, tol_rms):
    model = GateModel(depth=0.0002)  # thin: front and back edges coincide with the label plane
    scene = _big_gate_scene(model)
    r = renderers[ss] if (scale, msaa) == (1.0, 0) else Renderer(CAM, supersample=ss, pinhole_scale=scale,
                                                                 msaa=msaa)
    res = r.render_linear(scene)
    img = res.linear_rgb[..., 1].copy()
    T_c_g = invert(scene.T_w_c) @ scene.gates[0].T_w_g
    for offs, _ in _edge_crossings(img, T_c_g, model):
        # no bias: measured <= 0.025 px; a LINE_AA-style 0.65 px growth would fail by far
        assert abs(offs.mean()) < 0.05, offs.mean()
        assert np.sqrt(np.mean(offs ** 2)) < tol_rms


def test_rendered_corners_within_half_pixel_of_camera_project(renderers):
    model = GateModel(depth=0.0002)
    scene = _big_gate_scene(model)
    res = renderers[2].render_linear(scene)
    T_c_g = invert(scene.T_w_c) @ scene.gates[0].T_w_g
    edges = _edge_crossings(res.linear_rgb[..., 1].copy(), T_c_g, model)
    lines = []
    for _, pts in edges:  # straight in the pinhole image: fit there (total least squares)
        q = CAM.undistort(pts)
        c = q.mean(axis=0)
        _, _, vt = np.linalg.svd(q - c)
        lines.append((c, vt[0]))
    want, ok = CAM.project(transform_points(T_c_g, model.inner_corners()))
    assert ok.all()
    Kinv = np.linalg.inv(CAM.K)
    for i in range(4):  # corner i joins edge i-1 (from corner i-1) and edge i (to corner i+1)
        (c0, d0), (c1, d1) = lines[i - 1], lines[i]
        st = np.linalg.solve(np.stack([d0, -d1], axis=1), c1 - c0)
        x = c0 + st[0] * d0
        xn = Kinv @ np.array([x[0], x[1], 1.0])
        got, _ = CAM.project(xn[None], require_in_image=False)
        assert np.linalg.norm(got[0] - want[i]) < 0.5, (i, got[0], want[i])


@pytest.mark.parametrize("msaa", [0, 4])
def test_mask_pixels_around_corners_belong_to_the_gate_frame(renderers, msaa):
    model = GateModel()
    scene = _big_gate_scene(model)
    res = (renderers[2] if msaa == 0 else Renderer(CAM, supersample=1, msaa=4)).render(scene)
    T_c_g = invert(scene.T_w_c) @ scene.gates[0].T_w_g
    C = model.inner_corners()
    for c in C:
        diag = c / np.linalg.norm(c)
        for d in (0.06, 0.15, 0.3):  # into the frame (outside the opening)
            uv, ok = CAM.project(transform_points(T_c_g, (c + d * diag)[None]))
            u, v = np.rint(uv[0]).astype(int)
            assert ok[0] and res.gate_mask[v, u] == 0 and res.part_mask[v, u] == PART_FRAME
        uv, _ = CAM.project(transform_points(T_c_g, (c - 0.15 * diag)[None]))  # in the opening
        u, v = np.rint(uv[0]).astype(int)
        assert res.gate_mask[v, u] == -1 and np.isinf(res.depth_m[v, u])


@pytest.mark.parametrize("msaa", [0, 4])
def test_depth_is_camera_z_of_the_front_face(renderers, msaa):
    model = GateModel()
    scene = _big_gate_scene(model)
    res = (renderers[1] if msaa == 0 else Renderer(CAM, supersample=1, msaa=4)).render(scene)
    T_g_c = invert(scene.gates[0].T_w_g) @ scene.T_w_c
    vs, us = np.nonzero(res.gate_mask == 0)
    rays_c = CAM.rays(np.stack([us, vs], axis=1).astype(float))
    o = T_g_c[:3, 3]
    d = rays_c @ T_g_c[:3, :3].T
    t = (-model.depth / 2 - o[0]) / d[:, 0]  # the front face x = -depth/2 (camera on -x side)
    hit = o + t[:, None] * d
    a, b = model.inner_side / 2 + 0.02, model.outer_side / 2 - 0.02
    ay, az = np.abs(hit[:, 1]), np.abs(hit[:, 2])
    on_face = (ay < b) & (az < b) & ((ay > a) | (az > a))
    assert on_face.sum() > 1000
    z_want = (t[:, None] * rays_c)[:, 2]
    assert np.max(np.abs(res.depth_m[vs, us][on_face] - z_want[on_face])) < 0.01


def test_same_scene_same_bytes_and_motion_of_identical_frames(renderers):
    scene = _big_gate_scene(GateModel())
    scene = Scene(scene.T_w_c, scene.gates, (), None, sensor=Sensor(read_noise=0.02, shot_noise=0.01, seed=7))
    r = renderers[2]
    a, b = r.render(scene), r.render(scene)
    assert np.array_equal(a.image_bgr, b.image_bgr) and np.array_equal(a.gate_mask, b.gate_mask)
    m = r.render_motion([scene] * 3)  # linear path: numpy sensor on the average
    lin = r.render(scene, keep_linear=True)
    assert np.array_equal(m.image_bgr, lin.image_bgr) and np.array_equal(m.gate_mask, a.gate_mask)
    # the fast path (sensor in the GL pass) and the numpy sensor agree up to rounding
    diff = np.abs(a.image_bgr.astype(int) - lin.image_bgr.astype(int))
    assert diff.max() <= 2 and diff.mean() < 0.1, (diff.max(), diff.mean())


def test_sensor_response_gain_gamma_and_channels_hand_computed():
    from gatepose.synth.render import sensor_response

    lin = np.zeros((4, 5, 3), np.float32)
    lin[..., 0], lin[..., 1], lin[..., 2] = 0.1, 0.25, 0.6  # R, G, B
    out = sensor_response(lin, Sensor(gain=1.5, gamma=2.2))
    want_rgb = np.round(255 * np.clip(np.array([0.1, 0.25, 0.6]) * 1.5, 0, 1) ** (1 / 2.2))
    assert out.dtype == np.uint8 and out.shape == (4, 5, 3)
    assert np.all(np.abs(out.reshape(-1, 3).astype(int) - want_rgb[::-1]) <= 1)  # BGR order
    auto = sensor_response(lin, Sensor(gain=None, auto_target=0.3))
    luma = 0.2126 * 0.1 + 0.7152 * 0.25 + 0.0722 * 0.6
    want_auto = np.round(255 * np.clip(np.array([0.1, 0.25, 0.6]) * 0.3 / luma, 0, 1) ** (1 / 2.2))
    assert np.all(np.abs(auto[0, 0].astype(int) - want_auto[::-1]) <= 1)
    noisy = sensor_response(lin, Sensor(gain=1.5, read_noise=0.02, seed=3)).astype(float)
    assert 0.5 < np.std(noisy[..., 1] - out[..., 1]) < 6 and abs(np.mean(noisy - out)) < 1.0


def test_textures_keys_and_background_picture_mapping(renderers):
    """A background picture fills the canvas: each output pixel shows the texel of its ray
    (canvas position / canvas size), decoded as t^2 (the shader's sRGB approximation)."""
    import cv2

    from gatepose.synth.textures import get_texture, texture_keys

    keys = texture_keys(10)
    assert any(k.startswith("skimage:") for k in keys) and len(set(keys)) == len(keys)
    for k in keys[:3] + ["checker:3", "noise:3", "bricks:3", "stripes:3", "blobs:3"]:
        t = get_texture(k)
        assert t.shape == (256, 256, 3) and t.dtype == np.uint8
    assert np.array_equal(get_texture("noise:11"), get_texture.__wrapped__("noise:11"))
    with pytest.raises(ValueError):
        get_texture("nope:1")
    with pytest.raises(ValueError):
        get_texture("skimage:not_a_sample")
    r = renderers[1]
    scene = Scene(look_at([0, 0, 0], [1, 0, 0]), (), (), None, background="skimage:astronaut",
                  background_gain=1.0, sensor=Sensor(gain=1.0))
    lin = r.render_linear(scene).linear_rgb
    tex = get_texture("skimage:astronaut").astype(np.float32) / 255.0
    Wp, Hp = r.pinhole_size
    ys, xs = np.mgrid[100:380:40, 100:540:40]
    m = r.map_px[ys, xs]
    # texel coordinates of the ray: uv * 256 - 0.5 (GL texel centres)
    tu = ((m[..., 0] + 0.5) / Wp * 256 - 0.5).astype(np.float32)
    tv = ((m[..., 1] + 0.5) / Hp * 256 - 0.5).astype(np.float32)
    want = cv2.remap(tex, tu, tv, cv2.INTER_LINEAR) ** 2
    got = lin[ys, xs]
    assert np.median(np.abs(got - want)) < 0.003 and np.max(np.abs(got - want)) < 0.04  # flipped: 0.17
