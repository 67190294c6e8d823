"""Motion blur, two kinds.

1. The thesis' augmentation (3.4.1): a random kernel of size 3x3, 5x5 or 7x7 convolved
   with the image. :func:`random_blur_kernel` draws a *linear motion* kernel: a line
   segment through the centre at a random angle and length, splatted bilinearly and
   normalised to sum 1 (what a straight camera shake does over the exposure).
2. Physically based blur: :func:`camera_motion_scenes` samples the camera pose over the
   exposure (constant linear and angular velocity around the mid-exposure pose) and
   :meth:`gatepose.synth.render.Renderer.render_motion` averages the sub-frames in
   linear light. The labels describe the mid-exposure instant.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from gatepose.geometry import axis_angle_to_matrix, se3

__all__ = ["KERNEL_SIZES", "random_blur_kernel", "linear_motion_kernel", "apply_kernel",
           "camera_motion_scenes", "motion_sample_times"]

#: Kernel sizes of the thesis (3.4.1).
KERNEL_SIZES = (3, 5, 7)


def linear_motion_kernel(size: int, length_px: float, angle_rad: float) -> np.ndarray:
    """A (size, size) float32 kernel: a centred segment of ``length_px`` at ``angle_rad``.

    The segment is sampled densely and each sample is splatted bilinearly, so the kernel
    is symmetric about its centre (no shift of the image) and sums to 1.
    """
    if size < 1 or size % 2 == 0:
        raise ValueError(f"kernel size must be odd and positive, got {size}")
    length_px = float(np.clip(length_px, 0.0, size - 1))
    k = np.zeros((size, size), np.float64)
    c = (size - 1) / 2
    n = max(2, int(np.ceil(length_px * 8)) + 1)
    t = np.linspace(-length_px / 2, length_px / 2, n)
    x = c + t * np.cos(angle_rad)
    y = c + t * np.sin(angle_rad)
    x0, y0 = np.floor(x).astype(int), np.floor(y).astype(int)
    fx, fy = x - x0, y - y0
    for dx, dy, w in ((0, 0, (1 - fx) * (1 - fy)), (1, 0, fx * (1 - fy)), (0, 1, (1 - fx) * fy),
                      (1, 1, fx * fy)):
        xi, yi = np.clip(x0 + dx, 0, size - 1), np.clip(y0 + dy, 0, size - 1)
        np.add.at(k, (yi, xi), w)
    return (k / k.sum()).astype(np.float32)


def random_blur_kernel(rng: np.random.Generator, sizes=KERNEL_SIZES) -> np.ndarray:
    """A random linear motion kernel (k, k) float32, k drawn from ``sizes``; sums to 1.

    Length uniform in [0.5 (k - 1), k - 1] px, angle uniform in [0, pi).
    """
    size = int(sizes[int(rng.integers(len(sizes)))])
    length = float(rng.uniform(0.5, 1.0) * (size - 1))
    return linear_motion_kernel(size, length, float(rng.uniform(0.0, np.pi)))


def apply_kernel(image: np.ndarray, kernel: np.ndarray) -> np.ndarray:
    """Convolve an image (H, W[, C]) with a kernel (k, k); same dtype, reflected borders."""
    import cv2

    return cv2.filter2D(image, -1, np.asarray(kernel, np.float32), borderType=cv2.BORDER_REFLECT)


def motion_sample_times(exposure_s: float, n: int) -> np.ndarray:
    """(n,) sub-frame times (s) relative to mid-exposure: centres of n equal slices."""
    if n < 1:
        raise ValueError("need at least one sub-frame")
    return (np.arange(n) + 0.5) / n * exposure_s - exposure_s / 2


def camera_motion_scenes(scene, velocity_w, omega_c=(0.0, 0.0, 0.0), exposure_s: float = 0.004,
                         n: int = 8) -> list:
    """Sub-frame scenes of ``scene`` for a camera moving during the exposure.

    Args:
        scene: a :class:`~gatepose.synth.render.Scene`; its ``T_w_c`` is the mid-exposure pose.
        velocity_w: (3,) camera velocity in the world frame (m/s).
        omega_c: (3,) angular velocity in the camera frame (rad/s).
        exposure_s: exposure time (s).
        n: number of sub-frames.

    Returns:
        n scenes (time order) for :meth:`Renderer.render_motion`.
    """
    v = np.asarray(velocity_w, float).reshape(3)
    w = np.asarray(omega_c, float).reshape(3)
    T = scene.T_w_c
    out = []
    for t in motion_sample_times(exposure_s, n):
        dR = axis_angle_to_matrix(w * t)
        T_t = se3(T[:3, :3] @ dR, T[:3, 3] + v * t)
        out.append(replace(scene, T_w_c=T_t))
    return out
