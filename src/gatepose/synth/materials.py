"""Surface materials of rendered solids (gates, arena, clutter) and random palettes.

A :class:`Material` is a Lambertian albedo in *linear* RGB (0..1), optionally
modulated by a texture (a key of :func:`gatepose.synth.textures.get_texture`, tiled
every ``texture_scale_m`` metres), or emissive (unlit, e.g. a background picture).
Pure numpy; nothing computed at import.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["Material", "GATE_COLOURS_RGB", "random_gate_material", "random_stand_material",
           "random_surface_material"]

#: Typical racing-gate frame colours (linear RGB): orange, red, blue, white, black,
#: yellow, green, magenta. The TII arena gates are dark frames with bright inner edges;
#: variety keeps a detector from learning one colour.
GATE_COLOURS_RGB = np.array([
    [0.90, 0.25, 0.02], [0.70, 0.03, 0.02], [0.02, 0.10, 0.60], [0.80, 0.80, 0.78],
    [0.03, 0.03, 0.03], [0.85, 0.65, 0.02], [0.05, 0.45, 0.08], [0.60, 0.05, 0.45],
])


@dataclass(frozen=True)
class Material:
    """Albedo ``albedo_rgb`` (3,) linear RGB; ``texture`` key or None; tile size (m)."""

    albedo_rgb: tuple = (0.6, 0.6, 0.6)
    texture: str | None = None
    texture_scale_m: float = 1.0
    emissive: bool = False

    def __post_init__(self) -> None:
        a = tuple(float(x) for x in np.asarray(self.albedo_rgb, dtype=float).reshape(3))
        if not all(np.isfinite(a)) or min(a) < 0:
            raise ValueError(f"Material.albedo_rgb must be 3 non-negative values, got {a}")
        if not np.isfinite(self.texture_scale_m) or self.texture_scale_m <= 0:
            raise ValueError("Material.texture_scale_m must be positive")
        object.__setattr__(self, "albedo_rgb", a)


def _jitter(rgb: np.ndarray, rng: np.random.Generator, amount: float) -> tuple:
    return tuple(np.clip(rgb * rng.uniform(1 - amount, 1 + amount, 3), 0.0, 1.0).tolist())


def random_gate_material(rng: np.random.Generator, texture_keys: list[str] | None = None) -> Material:
    """A gate frame material: a palette colour with +-25 % jitter, 25 % with a texture."""
    rgb = GATE_COLOURS_RGB[rng.integers(len(GATE_COLOURS_RGB))]
    tex = None
    if texture_keys and rng.random() < 0.25:
        tex = texture_keys[rng.integers(len(texture_keys))]
    return Material(_jitter(rgb, rng, 0.25), tex, float(rng.uniform(0.3, 1.5)))


def random_stand_material(rng: np.random.Generator) -> Material:
    """A stand/base material: grey to black metal."""
    g = float(rng.uniform(0.02, 0.5))
    return Material((g, g, g * rng.uniform(0.9, 1.1)))


def random_surface_material(rng: np.random.Generator, texture_keys: list[str]) -> Material:
    """A floor/wall/clutter material: a texture tinted by a random pastel albedo."""
    tint = rng.uniform(0.3, 1.0, 3)
    tex = texture_keys[rng.integers(len(texture_keys))] if texture_keys else None
    return Material(tuple(tint.tolist()), tex, float(rng.uniform(0.5, 4.0)))
