"""Camera and image effects of the domain-randomised scenes, applied to the rendered 8-bit
frame before JPEG encoding: white balance / colour cast, bloom around over-exposed
lights, vignetting, saturation and contrast, resolution loss, sharpening and extra
sensor (chroma) noise. None of them moves an edge (all are point-wise or symmetric
filters centred on each pixel), so the labels stay exact; the one exception is bloom,
which (as in a real lens) spreads light from pixels above its threshold (0.8-0.97 of
full scale: lamps, windows, over-exposed areas) into their neighbours.

:class:`EffectsConfig` holds the ranges (frozen, documented), :func:`sample_effects` draws
one :class:`ImageEffects` from a numpy Generator and :func:`apply_effects` applies it;
both are pure functions (same parameters, same bytes).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["EffectsConfig", "ImageEffects", "sample_effects", "apply_effects", "disk_kernel"]


@dataclass(frozen=True)
class EffectsConfig:
    """Ranges of the image effects (each drawn independently per scene).

    Attributes:
        wb_sigma: std of the log of each channel's white-balance gain (0.12: casts of
            about +-12 %, up to ~+-35 %).
        bloom_prob, bloom_threshold, bloom_sigma_px, bloom_strength: glow around pixels
            brighter than the threshold (0..1 of full scale): a Gaussian of that sigma,
            added with that strength.
        vignette_prob, vignette_strength: darkening at the image corners (fraction lost
            at the corner radius).
        saturation, contrast: multiplicative ranges (1 = unchanged).
        lowres_prob, lowres_scale: down- then up-sampling by that linear factor (the
            soft look of small, processed onboard frames).
        sharpen_prob, sharpen_amount: unsharp mask (sigma 1 px).
        noise_prob, noise_sigma: extra Gaussian chroma noise, 8-bit levels.
        defocus_prob, defocus_radius_px: a disk blur kernel (used by the scene sampler as
            the frame's blur kernel, in place of the motion kernel).
    """

    wb_sigma: float = 0.12
    bloom_prob: float = 0.6
    bloom_threshold: tuple = (0.8, 0.97)
    bloom_sigma_px: tuple = (3.0, 25.0)
    bloom_strength: tuple = (0.2, 1.2)
    vignette_prob: float = 0.6
    vignette_strength: tuple = (0.1, 0.6)
    saturation: tuple = (0.6, 1.6)
    contrast: tuple = (0.75, 1.3)
    lowres_prob: float = 0.3
    lowres_scale: tuple = (0.4, 0.9)
    sharpen_prob: float = 0.25
    sharpen_amount: tuple = (0.3, 1.5)
    noise_prob: float = 0.5
    noise_sigma: tuple = (1.0, 8.0)
    defocus_prob: float = 0.15
    defocus_radius_px: tuple = (1.0, 3.5)


@dataclass(frozen=True)
class ImageEffects:
    """One frame's effects (0 / 1 means off / unchanged). ``seed`` seeds the noise."""

    wb_gain_rgb: tuple = (1.0, 1.0, 1.0)
    bloom_threshold: float = 1.0
    bloom_sigma_px: float = 0.0
    bloom_strength: float = 0.0
    vignette_strength: float = 0.0
    vignette_centre: tuple = (0.5, 0.5)
    saturation: float = 1.0
    contrast: float = 1.0
    lowres_scale: float = 1.0
    sharpen_amount: float = 0.0
    noise_sigma: float = 0.0
    seed: int = 0

    def as_array(self) -> np.ndarray:
        """(15,) float64 of every parameter (for the NPZ): wb (3), bloom (3), vignette (3),
        saturation, contrast, lowres, sharpen, noise, seed."""
        return np.array([*self.wb_gain_rgb, self.bloom_threshold, self.bloom_sigma_px, self.bloom_strength,
                         self.vignette_strength, *self.vignette_centre, self.saturation, self.contrast,
                         self.lowres_scale, self.sharpen_amount, self.noise_sigma, float(self.seed)], float)


def sample_effects(rng: np.random.Generator, config: EffectsConfig = EffectsConfig()) -> ImageEffects:
    """Draw one :class:`ImageEffects` (pure function of ``rng``'s state)."""
    c = config
    wb = np.exp(rng.normal(0.0, c.wb_sigma, 3))
    wb = wb / np.exp(np.mean(np.log(wb)))  # a cast, not an exposure change
    out = dict(wb_gain_rgb=tuple(float(v) for v in wb))
    if rng.random() < c.bloom_prob:
        out.update(bloom_threshold=float(rng.uniform(*c.bloom_threshold)),
                   bloom_sigma_px=float(rng.uniform(*c.bloom_sigma_px)),
                   bloom_strength=float(rng.uniform(*c.bloom_strength)))
    if rng.random() < c.vignette_prob:
        out.update(vignette_strength=float(rng.uniform(*c.vignette_strength)),
                   vignette_centre=tuple(float(v) for v in rng.uniform(0.4, 0.6, 2)))
    out.update(saturation=float(rng.uniform(*c.saturation)), contrast=float(rng.uniform(*c.contrast)))
    if rng.random() < c.lowres_prob:
        out["lowres_scale"] = float(rng.uniform(*c.lowres_scale))
    if rng.random() < c.sharpen_prob:
        out["sharpen_amount"] = float(rng.uniform(*c.sharpen_amount))
    if rng.random() < c.noise_prob:
        out["noise_sigma"] = float(rng.uniform(*c.noise_sigma))
    out["seed"] = int(rng.integers(2 ** 31))
    return ImageEffects(**out)


def disk_kernel(radius_px: float) -> np.ndarray:
    """A defocus kernel (k, k) float32: a disk of ``radius_px``, anti-aliased by 4x4
    sub-sampling, symmetric about its centre, sum 1 (k = 2 ceil(r) + 1)."""
    r = float(radius_px)
    h = int(np.ceil(r))
    sub = (np.arange(4) + 0.5) / 4 - 0.5
    g = np.arange(-h, h + 1, dtype=float)
    x = (g[:, None] + sub[None, :]).reshape(-1)
    inside = (x[:, None] ** 2 + x[None, :] ** 2) <= r * r
    k = inside.reshape(2 * h + 1, 4, 2 * h + 1, 4).mean(axis=(1, 3))
    return (k / k.sum()).astype(np.float32)


def _lut(gamma: float = 2.2) -> tuple[np.ndarray, float]:
    return (np.arange(256, dtype=np.float32) / 255.0) ** gamma, 1.0 / gamma


def apply_effects(image_bgr: np.ndarray, fx: ImageEffects) -> np.ndarray:
    """The frame (H, W, 3) uint8 BGR with ``fx`` applied; a new array.

    Order: to linear light (gamma 2.2), white balance, bloom (in linear light, from the
    over-threshold part), vignetting, back to 8-bit gamma; then contrast and saturation,
    resolution loss, unsharp mask, chroma noise.
    """
    import cv2

    lut, inv = _lut()
    lin = lut[image_bgr]  # (H, W, 3) float32 linear
    wb = np.asarray(fx.wb_gain_rgb, np.float32)[::-1]  # RGB gains -> BGR order
    lin = lin * wb
    if fx.bloom_strength > 0 and fx.bloom_sigma_px > 0:
        thr = np.float32(fx.bloom_threshold ** 2.2)
        bright = np.maximum(lin - thr, 0.0) / max(1.0 - float(thr), 1e-3)
        if np.any(bright > 0):
            glow = cv2.GaussianBlur(bright, (0, 0), fx.bloom_sigma_px, borderType=cv2.BORDER_REFLECT)
            lin = lin + np.float32(fx.bloom_strength) * glow
    h, w = image_bgr.shape[:2]
    if fx.vignette_strength > 0:
        y, x = np.ogrid[0:h, 0:w]
        cx, cy = fx.vignette_centre[0] * (w - 1), fx.vignette_centre[1] * (h - 1)
        r2 = ((x - cx) ** 2 + (y - cy) ** 2) / (0.25 * (w * w + h * h))
        lin = lin * (1.0 - fx.vignette_strength * np.clip(r2, 0, 1.5) ** 1.5).astype(np.float32)[..., None]
    img = np.clip(lin, 0.0, 1.0) ** np.float32(inv)  # display values 0..1
    if fx.contrast != 1.0:
        img = (img - 0.5) * np.float32(fx.contrast) + 0.5
    if fx.saturation != 1.0:
        grey = img @ np.array([0.114, 0.587, 0.299], np.float32)
        img = grey[..., None] + (img - grey[..., None]) * np.float32(fx.saturation)
    out = np.clip(img * 255.0 + 0.5, 0, 255).astype(np.uint8)
    if fx.lowres_scale < 1.0:
        sw, sh = max(8, int(round(w * fx.lowres_scale))), max(8, int(round(h * fx.lowres_scale)))
        out = cv2.resize(cv2.resize(out, (sw, sh), interpolation=cv2.INTER_AREA), (w, h),
                         interpolation=cv2.INTER_LINEAR)
    if fx.sharpen_amount > 0:
        soft = cv2.GaussianBlur(out, (0, 0), 1.0)
        out = cv2.addWeighted(out, 1.0 + fx.sharpen_amount, soft, -fx.sharpen_amount, 0.0)
    if fx.noise_sigma > 0:
        noise = np.random.default_rng(fx.seed).standard_normal((h, w, 3), dtype=np.float32)
        out = np.clip(out.astype(np.float32) + noise * np.float32(fx.noise_sigma) + 0.5, 0, 255).astype(np.uint8)
    return out
