"""OpenGL (moderngl, headless EGL) renderer of racing-gate scenes through the real camera.

A :class:`Scene` is a small picklable description: the camera pose ``T_w_c``, gates
(:class:`SceneGate`, solids from :meth:`GateModel.mesh`), point lights (:class:`Light`),
an optional :class:`Arena` (floor, walls, ceiling, clutter :class:`Box` es), an optional
background picture behind everything, and the sensor (:class:`Sensor`: exposure, noise).
:class:`Renderer` turns it into a :class:`RenderResult`: the 8-bit BGR image, a per-pixel
gate-index mask and part mask, and the camera-frame depth, all from the same geometry.

How a frame is made (why: sub-pixel honesty, see ``docs/synthesis.md``):

1. Pass 1 rasterises the scene into an *undistorted pinhole* image with the camera's
   own ``K`` (principal point shifted) that is wider than 640x480, so that it holds
   every ray of the distorted image, at ``supersample`` x its resolution. The projection matrix puts a camera-frame point that
   :meth:`Camera.project` (no distortion) sends to pinhole pixel ``(u, v)`` (OpenCV:
   pixel centres at integers) at GL window position ``s * (u + 0.5, v + 0.5)``, the
   centre of that pixel's ``s x s`` block (GL: centres at +0.5). Rows are not flipped:
   GL row ``j`` is image row ``j``.
2. The colour is box-averaged to pinhole resolution (an exact 2x2 mip level, symmetric,
   so an edge keeps its position), then pass 2 applies the lens distortion with one
   precomputed map per camera: for each output pixel, the pinhole pixel of the same ray
   (:meth:`Camera.undistort_points`), sampled bilinearly. Masks and depth are point
   samples of the nearest super-sample (no blending across objects).
3. Sensor model in numpy (linear light): optional blur kernel, gain (fixed or auto),
   shot + read noise, gamma 2.2, 8-bit BGR.

Pixels beyond the radius where the distortion polynomial is monotonic
(``Camera.r2_max``) have no ray in the model; they get a radial continuation of the
rays at that radius so the picture has no black corners (labels there are visibility 0).

The modules, by job: :mod:`~gatepose.synth.render.scene` (the description),
:mod:`~gatepose.synth.render.mesh` (tessellated solids), :mod:`~gatepose.synth.render.sensor`
(the sensor model, JPEG), :mod:`~gatepose.synth.render.shaders` (the GLSL files) and
:mod:`~gatepose.synth.render.renderer` (:class:`Renderer`). This package re-exports
their public names (``from gatepose.synth.render import Renderer, Scene`` as before).
"""

from __future__ import annotations

from gatepose.synth.render.renderer import Renderer
from gatepose.synth.render.scene import MAX_LIGHTS, Arena, Box, Light, RenderResult, Scene, SceneGate, Sensor, look_at
from gatepose.synth.render.sensor import encode_jpeg, sensor_response

__all__ = ["SceneGate", "Light", "Box", "Arena", "Sensor", "Scene", "RenderResult", "Renderer",
           "encode_jpeg", "sensor_response", "look_at", "MAX_LIGHTS"]
