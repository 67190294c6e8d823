"""The GLSL programs of the renderer: ``shaders/*.vert`` / ``*.frag`` beside this module
(package data), read on first use.

Lighting is per vertex (Gouraud) on tessellated surfaces: llvmpipe's per-fragment cost
dominates the frame time, and a 4-light Lambert per pixel cost more than the rest of a
frame together. misc = (texture layer, emissive flag, gate index + 1, part + 1).
"""

from __future__ import annotations

from functools import lru_cache
from pathlib import Path

__all__ = ["shader_source", "SHADERS"]

#: name -> file of each program stage under ``shaders/``.
SHADERS = {"scene": "scene.vert", "shade": "shade.frag", "quad": "quad.vert", "distort": "distort.frag",
           "id": "id.frag", "final": "final.frag"}


@lru_cache(maxsize=None)
def shader_source(name: str) -> str:
    """The GLSL source of shader ``name`` (a key of :data:`SHADERS`)."""
    return (Path(__file__).resolve().parent / "shaders" / SHADERS[name]).read_text(encoding="utf-8")
