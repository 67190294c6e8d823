"""Textures for backgrounds, walls, floors and clutter: procedural ones and the sample
pictures that ship inside scikit-image (``skimage.data``; nothing is downloaded).

A texture is named by a string key, so a :class:`~gatepose.synth.render.Scene` stays a
small, picklable description and the same key always gives the same pixels:

- ``"skimage:<name>"``, a scikit-image sample (``astronaut``, ``coffee``, ``brick``...),
  see :data:`SKIMAGE_SAMPLES`;
- ``"checker:<seed>"``, ``"stripes:<seed>"``, ``"noise:<seed>"``, ``"bricks:<seed>"``,
  ``"blobs:<seed>"``, procedural patterns drawn from ``seed`` (int);
- the domain-randomisation kinds (gate prints, markers, hall floors/walls/ceilings,
  banners, backgrounds) of :mod:`gatepose.synth.domain_textures`.

:func:`get_texture` returns a (S, S, 3) uint8 sRGB image (S = :data:`TEXTURE_SIZE`).
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

from gatepose.synth.noise import value_noise as _value_noise

__all__ = ["TEXTURE_SIZE", "SKIMAGE_SAMPLES", "PROCEDURAL_KINDS", "get_texture", "texture_keys",
           "random_texture_key"]

TEXTURE_SIZE = 256

#: scikit-image samples that are bundled with the wheel (checked: they load offline).
SKIMAGE_SAMPLES = ("astronaut", "camera", "coffee", "chelsea", "rocket", "coins", "moon", "page",
                   "text", "brick", "grass", "gravel", "hubble_deep_field",
                   "immunohistochemistry", "retina", "colorwheel", "clock")

PROCEDURAL_KINDS = ("checker", "stripes", "noise", "bricks", "blobs")


def _resize(img: np.ndarray, size: int) -> np.ndarray:
    import cv2

    if img.dtype == bool:
        img = img.astype(np.uint8) * 255
    if img.ndim == 2:
        img = np.repeat(img[..., None], 3, axis=2)
    img = img[..., :3]
    h, w = img.shape[:2]
    s = min(h, w)  # centre square crop, then area resize
    y0, x0 = (h - s) // 2, (w - s) // 2
    return cv2.resize(np.ascontiguousarray(img[y0:y0 + s, x0:x0 + s]), (size, size),
                      interpolation=cv2.INTER_AREA)


def _procedural(kind: str, seed: int, size: int) -> np.ndarray:
    rng = np.random.default_rng([seed, PROCEDURAL_KINDS.index(kind)])
    c0, c1 = rng.integers(0, 256, 3), rng.integers(0, 256, 3)
    y, x = np.mgrid[0:size, 0:size]
    if kind == "checker":
        n = int(rng.choice([2, 4, 8, 16]))
        m = ((x * n // size) + (y * n // size)) % 2
    elif kind == "stripes":
        n = int(rng.choice([2, 4, 8, 16, 32]))
        m = ((x if rng.random() < 0.5 else y) * n // size) % 2
    elif kind == "bricks":
        rows = int(rng.choice([4, 8, 16]))
        h = size // rows
        shift = (y // h) % 2 * (size // rows)
        mortar = ((y % h) < max(1, h // 8)) | (((x + shift) % (2 * h)) < max(1, h // 8))
        m = mortar.astype(float)
    elif kind == "blobs":
        m = (_value_noise(rng, size, 3) > 0.5).astype(float)
    else:  # noise
        m = _value_noise(rng, size)
    m = m.astype(np.float32)[..., None]
    img = c0[None, None] * (1 - m) + c1[None, None] * m
    grain = _value_noise(rng, size, 5)[..., None] * 40 - 20  # break up flat areas
    return np.clip(img + grain, 0, 255).astype(np.uint8)


def _domain_kinds() -> tuple:
    from gatepose.synth.domain_textures import DOMAIN_KINDS

    return DOMAIN_KINDS


@lru_cache(maxsize=128)
def get_texture(key: str, size: int = TEXTURE_SIZE) -> np.ndarray:
    """The texture named ``key`` as a read-only (size, size, 3) uint8 sRGB array.

    Raises ValueError for an unknown key.
    """
    kind, _, arg = key.partition(":")
    if kind == "skimage":
        if arg not in SKIMAGE_SAMPLES:
            raise ValueError(f"unknown scikit-image sample '{arg}'; choose from {SKIMAGE_SAMPLES}")
        import skimage.data

        img = _resize(np.asarray(getattr(skimage.data, arg)()), size)
    elif kind in PROCEDURAL_KINDS:
        try:
            seed = int(arg)
        except ValueError:
            raise ValueError(f"texture key '{key}' needs an integer seed after ':'") from None
        img = _procedural(kind, seed, size)
    elif kind in _domain_kinds():
        from gatepose.synth.domain_textures import domain_texture

        img = domain_texture(kind, arg, size)
    else:
        raise ValueError(f"unknown texture key '{key}' (kinds: skimage, "
                         f"{', '.join(PROCEDURAL_KINDS + _domain_kinds())})")
    img = np.ascontiguousarray(img, dtype=np.uint8)
    img.setflags(write=False)
    return img


def texture_keys(n_procedural: int = 40, seed: int = 0) -> list[str]:
    """A bank of texture keys: every scikit-image sample plus ``n_procedural`` patterns."""
    keys = [f"skimage:{n}" for n in SKIMAGE_SAMPLES]
    keys += [f"{PROCEDURAL_KINDS[i % len(PROCEDURAL_KINDS)]}:{seed * 1000 + i}" for i in range(n_procedural)]
    return keys


def random_texture_key(rng: np.random.Generator, bank: list[str] | None = None) -> str:
    """One key drawn uniformly from ``bank`` (default :func:`texture_keys`)."""
    bank = bank or texture_keys()
    return bank[int(rng.integers(len(bank)))]
