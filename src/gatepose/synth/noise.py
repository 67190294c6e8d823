"""Fractal value noise shared by the texture generators (``textures``, ``domain_textures``)."""

from __future__ import annotations

import numpy as np

__all__ = ["value_noise"]


def value_noise(rng: np.random.Generator, size: int, octaves: int = 5) -> np.ndarray:
    """Fractal value noise (size, size) in [0, 1], tileable (wrap-around upsampling)."""
    import cv2

    out = np.zeros((size, size), np.float32)
    amp, total = 1.0, 0.0
    for o in range(octaves):
        n = 2 ** (o + 2)
        grid = rng.random((n, n)).astype(np.float32)
        grid = np.pad(grid, 1, mode="wrap")
        up = cv2.resize(grid, ((n + 2) * size // n, (n + 2) * size // n), interpolation=cv2.INTER_CUBIC)
        off = size // n
        out += amp * up[off:off + size, off:off + size]
        total += amp
        amp *= 0.55
    out /= total
    return (out - out.min()) / max(float(np.ptp(out)), 1e-6)
