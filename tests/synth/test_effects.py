"""Image effects of the random domain: they never move an edge (labels stay exact; bloom
only spreads light from over-threshold pixels, as a lens does), are deterministic, and do
what they say (cast, bloom, vignetting, noise); the defocus disk."""

from __future__ import annotations

import numpy as np
import pytest

from gatepose.synth.effects import EffectsConfig, ImageEffects, apply_effects, disk_kernel, sample_effects


def _edge_image(x0: float = 100.3, w: int = 200, h: int = 60) -> np.ndarray:
    """Grey 40 left of x0, 200 right of it (anti-aliased), BGR uint8 (h, w, 3)."""
    x = np.arange(w) - x0
    cover = np.clip(x + 0.5, 0, 1)
    row = 40 + 160 * cover
    return np.repeat(np.repeat(row[None, :, None], h, 0), 3, 2).round().astype(np.uint8)


def _crossing(img: np.ndarray) -> float:
    """Sub-pixel 50 % crossing of the mean row profile between its local plateaus
    (5-8 px either side of the edge at 100), linear interpolation."""
    p = img.astype(float).mean(axis=(0, 2))
    mid = (p[92:96].mean() + p[105:109].mean()) / 2
    k = int(np.nonzero(p >= mid)[0][0])
    return k - 1 + (mid - p[k - 1]) / (p[k] - p[k - 1])


@pytest.mark.parametrize("fx", [
    ImageEffects(wb_gain_rgb=(1.2, 1.0, 0.8)),
    ImageEffects(bloom_threshold=0.85, bloom_sigma_px=6.0, bloom_strength=0.8),  # edge below threshold
    ImageEffects(vignette_strength=0.5, vignette_centre=(0.5, 0.5)),
    ImageEffects(saturation=1.5, contrast=1.3),
    ImageEffects(lowres_scale=0.5),
    ImageEffects(sharpen_amount=1.0),
])
def test_effects_keep_edges_in_place(fx):
    """Over ten sub-pixel edge phases: no bias (mean < 0.06 px), each within 0.3 px
    (resolution loss resamples, so a single phase may move a little)."""
    err = []
    for x0 in 100.05 + np.arange(10) / 10:
        img = _edge_image(x0)
        err.append(_crossing(apply_effects(img, fx)) - _crossing(img))
    assert abs(np.mean(err)) < 0.06 and np.max(np.abs(err)) < 0.3


def test_effects_deterministic_and_effective():
    rng_img = np.random.default_rng(0).integers(0, 200, (48, 64, 3)).astype(np.uint8)
    fx = sample_effects(np.random.default_rng(3), EffectsConfig(noise_prob=1.0, bloom_prob=1.0))
    assert fx == sample_effects(np.random.default_rng(3), EffectsConfig(noise_prob=1.0, bloom_prob=1.0))
    a, b = apply_effects(rng_img, fx), apply_effects(rng_img, fx)
    assert np.array_equal(a, b) and a.shape == rng_img.shape and a.dtype == np.uint8
    assert not np.array_equal(a, rng_img)
    grey = np.full((40, 40, 3), 128, np.uint8)
    cast = apply_effects(grey, ImageEffects(wb_gain_rgb=(1.3, 1.0, 0.7)))  # RGB gains on BGR pixels
    assert cast[0, 0, 2] > 128 > cast[0, 0, 0]
    vig = apply_effects(grey, ImageEffects(vignette_strength=0.6))
    assert vig[20, 20, 0] > vig[0, 0, 0] + 20
    spot = np.zeros((41, 41, 3), np.uint8)
    spot[20, 20] = 255
    glow = apply_effects(spot, ImageEffects(bloom_threshold=0.9, bloom_sigma_px=4.0, bloom_strength=1.0))
    assert glow[20, 26, 1] > 0 == spot[20, 26, 1]
    noisy = apply_effects(grey, ImageEffects(noise_sigma=5.0, seed=1))
    assert 3 < noisy.astype(float).std() < 7
    assert len(fx.as_array()) == 15


@pytest.mark.parametrize("r", [1.0, 2.3, 3.5])
def test_disk_kernel_is_a_centred_disk(r):
    k = disk_kernel(r)
    assert k.shape[0] == k.shape[1] == 2 * int(np.ceil(r)) + 1
    assert abs(k.sum() - 1) < 1e-5 and np.allclose(k, k[::-1]) and np.allclose(k, k.T)
    c = k.shape[0] // 2
    assert k[c, c] == k.max()
