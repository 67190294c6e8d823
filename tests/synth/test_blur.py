"""Blur: thesis kernels (shape, normalisation, a line of the drawn length) and physical
motion blur (the edge spread equals the camera's image-plane travel, hand-computed)."""

from __future__ import annotations

import numpy as np
import pytest

from gatepose.camera import Camera
from gatepose.geometry import se3
from gatepose.synth.blur import (KERNEL_SIZES, apply_kernel, camera_motion_scenes, linear_motion_kernel,
                                 motion_sample_times, random_blur_kernel)
from gatepose.synth.materials import Material
from gatepose.synth.render import Box, Renderer, Scene, Sensor, look_at, Arena


def test_random_kernels_sizes_sum_and_determinism():
    rng = np.random.default_rng(0)
    seen = set()
    for _ in range(60):
        k = random_blur_kernel(rng)
        assert k.shape[0] == k.shape[1] and k.shape[0] in KERNEL_SIZES
        assert k.dtype == np.float32 and np.all(k >= 0) and abs(k.sum() - 1) < 1e-5
        seen.add(k.shape[0])
    assert seen == set(KERNEL_SIZES)
    a = random_blur_kernel(np.random.default_rng(5))
    b = random_blur_kernel(np.random.default_rng(5))
    assert np.array_equal(a, b)


@pytest.mark.parametrize("angle", [0.0, 0.4, np.pi / 2, 2.0])
def test_linear_kernel_is_a_centred_segment_of_the_given_length(angle):
    k = linear_motion_kernel(7, 6.0, angle).astype(float)
    y, x = np.mgrid[0:7, 0:7] - 3.0
    assert abs((k * x).sum()) < 1e-6 and abs((k * y).sum()) < 1e-6  # centred: no image shift
    cov = np.array([[(k * x * x).sum(), (k * x * y).sum()], [(k * x * y).sum(), (k * y * y).sum()]])
    ev, vec = np.linalg.eigh(cov)
    # uniform segment of length L: variance L^2 / 12 along it (+ bilinear splat ~1/6 px^2)
    assert abs(ev[1] - 36 / 12) < 0.35 and ev[0] < 0.35
    d = vec[:, 1]
    assert abs(abs(d @ [np.cos(angle), np.sin(angle)]) - 1) < 1e-3


def test_apply_kernel_identity():
    img = np.random.default_rng(1).integers(0, 255, (20, 30, 3)).astype(np.uint8)
    k = np.zeros((3, 3), np.float32)
    k[1, 1] = 1
    assert np.array_equal(apply_kernel(img, k), img)


def test_physical_blur_spreads_an_edge_by_the_camera_travel():
    cam = Camera.preset("tii-ellipse-lemniscate")
    r = Renderer(cam, supersample=2)
    # A bright wall 4 m ahead with a vertical edge at the image centre; the camera moves right.
    Z = 4.0
    T_w_c = look_at([0.0, 0.0, 1.0], [Z, 0.0, 1.0])  # camera x (right) = world -y
    wall = Box(se3(np.eye(3), [Z + 0.05, -2.0, 1.0]), (0.1, 4.0, 4.0), Material((1, 1, 1), emissive=True))
    scene = Scene(T_w_c, (), (), Arena(size_xyz=(40, 40, 20), floor=Material((0, 0, 0)),
                                       walls=Material((0, 0, 0)), ceiling=Material((0, 0, 0)),
                                       clutter=(wall,)),
                  ambient_rgb=(0, 0, 0), sensor=Sensor(gain=1.0))
    v, exposure = 10.0, 0.008  # 8 cm of travel
    subs = camera_motion_scenes(scene, velocity_w=[0.0, -v, 0.0], exposure_s=exposure, n=32)
    sharp = r.render_linear(scene).linear_rgb[..., 1]
    blurred = r.render_motion(subs, keep_linear=True).linear_rgb[..., 1]
    row = int(round(cam.K[1, 2]))
    u0 = int(round(cam.K[0, 2]))

    def spread_var(p):  # variance of the edge's derivative: adds up under convolution
        seg = p[u0 - 30:u0 + 30].astype(float)
        d = np.diff(seg)
        d = d / d.sum()
        x = np.arange(len(d))
        return (d * x * x).sum() - (d * x).sum() ** 2

    travel_px = cam.K[0, 0] * v * exposure / Z  # hand-computed image-plane travel: 5.8 px
    var_s, var_b = spread_var(sharp[row]), spread_var(blurred[row])
    assert var_s < 0.5  # the static edge is sharp
    length = np.sqrt(12 * (var_b - var_s))  # a box of length L has variance L^2 / 12
    assert abs(length - travel_px) < 0.1 * travel_px, (length, travel_px)
    assert np.array_equal(motion_sample_times(1.0, 4), np.array([-0.375, -0.125, 0.125, 0.375]))
    r.close()
