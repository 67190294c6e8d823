"""The sensor model in linear light (blur kernel, gain, shot + read noise, gamma, 8 bit)
and JPEG encoding; the GL path (final pass) uses the same exposure grid, gain and noise."""

from __future__ import annotations

from functools import lru_cache

import numpy as np

from gatepose.synth.render.scene import Sensor

__all__ = ["sensor_response", "encode_jpeg"]

@lru_cache(maxsize=4)
def _noise_bank(h: int, w: int) -> np.ndarray:
    """A fixed (h + 64, w + 64, 3) float32 bank of unit Gaussian noise (seeded once)."""
    bank = np.random.default_rng(0x6A7E).standard_normal((h + 64, w + 64, 3), dtype=np.float32)
    bank.setflags(write=False)
    return bank


def sensor_response(linear_rgb: np.ndarray, sensor: Sensor, blur_kernel: np.ndarray | None = None
                    ) -> np.ndarray:
    """8-bit BGR image (H, W, 3) from linear RGB radiance (H, W, 3) float32.

    Order: blur kernel (in linear light, as optics/motion would), gain (auto: the mean
    luminance of a ~40x30 pixel grid -> ``auto_target``), shot + read noise, clip, gamma,
    round. The noise is a
    window of a fixed Gaussian bank at an offset and sign drawn from ``sensor.seed``
    (a fresh 921,600-sample draw per frame cost more than the rest of the sensor).
    """
    import cv2

    img = np.ascontiguousarray(linear_rgb, dtype=np.float32)
    if blur_kernel is not None:
        img = cv2.filter2D(img, -1, np.asarray(blur_kernel, np.float32), borderType=cv2.BORDER_REFLECT)
    if sensor.gain is None:
        ys, xs = _exposure_grid(*img.shape[:2])
        gain = _auto_gain(img[ys, xs].reshape(-1, 3).mean(axis=0, dtype=np.float64), sensor)
    else:
        gain = float(sensor.gain)
    img = cv2.multiply(img, (gain, gain, gain, 0.0))
    if sensor.read_noise > 0 or sensor.shot_noise > 0:
        h, w = img.shape[:2]
        dy, dx, flip = _noise_params(sensor)
        noise = _noise_bank(h, w)[dy:dy + h, dx:dx + w]
        if flip:
            noise = noise[::-1]
        var = cv2.add(cv2.multiply(cv2.max(img, (0.0,) * 4), (sensor.shot_noise,) * 3 + (0.0,)),
                      (sensor.read_noise ** 2,) * 3 + (0.0,))
        img = cv2.add(img, cv2.multiply(cv2.sqrt(var), np.ascontiguousarray(noise)))
    np.clip(img, 0.0, 1.0, out=img)  # (a bare cv2 scalar would only clip channel 0)
    img = cv2.pow(img, 1.0 / float(sensor.gamma))
    rgb = cv2.convertScaleAbs(img, alpha=255.0)  # rounds and saturates to uint8
    return cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR)


def encode_jpeg(image_bgr: np.ndarray, quality: int = 90) -> bytes:
    """JPEG bytes of an (H, W, 3) uint8 BGR image (OpenCV's encoder, deterministic)."""
    import cv2

    ok, buf = cv2.imencode(".jpg", np.ascontiguousarray(image_bgr), [cv2.IMWRITE_JPEG_QUALITY, int(quality)])
    if not ok:
        raise ValueError("JPEG encoding failed")
    return buf.tobytes()



def _exposure_grid(h: int, w: int) -> tuple[slice, slice]:
    """The pixels auto exposure averages: a ~40x30 grid of pixels (rows, cols slices)."""
    sy, sx = max(1, h // 30), max(1, w // 40)
    return slice(sy // 2, h, sy), slice(sx // 2, w, sx)


def _auto_gain(mean_rgb, sensor: "Sensor") -> float:
    luma = 0.2126 * mean_rgb[0] + 0.7152 * mean_rgb[1] + 0.0722 * mean_rgb[2]
    return float(np.clip(sensor.auto_target / max(float(luma), 1e-6), *sensor.gain_range))


def _noise_params(sensor: "Sensor") -> tuple[int, int, bool]:
    rng = np.random.default_rng(sensor.seed)
    dy, dx = (int(v) for v in rng.integers(0, 64, 2))
    return dy, dx, bool(rng.random() < 0.5)
