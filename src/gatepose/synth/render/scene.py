"""What a frame shows: the picklable scene description (:class:`Scene` with its gates,
lights, arena, clutter boxes and :class:`Sensor`), :func:`look_at` and :class:`RenderResult`."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from gatepose.gate import GateModel
from gatepose.geometry import se3
from gatepose.synth.materials import Material

__all__ = ["SceneGate", "Light", "Box", "Arena", "Sensor", "Scene", "RenderResult", "look_at", "MAX_LIGHTS"]

MAX_LIGHTS = 4  # the thesis scenes have four lights


def _pose(T, name: str, owner: str) -> np.ndarray:
    T = np.array(T, dtype=float)
    if T.shape != (4, 4) or not np.all(np.isfinite(T)):
        raise ValueError(f"{owner}.{name} must be a finite (4, 4) transform, got shape {T.shape}")
    T.setflags(write=False)
    return T


def look_at(eye_w, target_w, up_w=(0.0, 0.0, 1.0), roll_rad: float = 0.0) -> np.ndarray:
    """Camera pose ``T_w_c`` (4, 4) at ``eye_w`` (3,) looking at ``target_w`` (3,).

    Camera frame OpenCV RDF: z towards the target, x to the right of ``up_w``, y down;
    then the camera is rolled by ``roll_rad`` about its z axis (the image content turns
    the opposite way: positive roll moves what is above the target to the left).
    """
    eye, tgt, up = (np.asarray(v, float).reshape(3) for v in (eye_w, target_w, up_w))
    z = tgt - eye
    if np.linalg.norm(z) < 1e-9:
        raise ValueError("look_at: eye and target coincide")
    z /= np.linalg.norm(z)
    x = np.cross(z, up)
    if np.linalg.norm(x) < 1e-9:  # looking straight along up: pick any right
        x = np.cross(z, [1.0, 0.0, 0.0] if abs(z[0]) < 0.9 else [0.0, 1.0, 0.0])
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    c, s = np.cos(roll_rad), np.sin(roll_rad)
    R = np.stack([c * x + s * y, -s * x + c * y, z], axis=1)
    return se3(R, eye)


# --------------------------------------------------------------------------- scene
@dataclass(frozen=True, eq=False)
class SceneGate:
    """A gate: pose ``T_w_g`` (4, 4) (gate frame -> world), its model and materials."""

    T_w_g: np.ndarray
    model: GateModel = GateModel()
    frame: Material = Material((0.9, 0.25, 0.02))
    stand: Material = Material((0.1, 0.1, 0.1))

    def __post_init__(self) -> None:
        object.__setattr__(self, "T_w_g", _pose(self.T_w_g, "T_w_g", "SceneGate"))


@dataclass(frozen=True, eq=False)
class Light:
    """A point light at ``position_w`` (3,) (world, m).

    Irradiance at distance d is ``intensity * color_rgb / d^2`` (linear units; an albedo
    0.5 surface facing a 50-intensity light 5 m away reflects 1.0). ``on=False`` keeps
    the light in the scene (and its pose in the NPZ) but dark.
    """

    position_w: np.ndarray
    intensity: float = 50.0
    color_rgb: tuple = (1.0, 1.0, 1.0)
    on: bool = True

    def __post_init__(self) -> None:
        p = np.array(self.position_w, dtype=float).reshape(3)
        p.setflags(write=False)
        object.__setattr__(self, "position_w", p)
        if not np.isfinite(self.intensity) or self.intensity < 0:
            raise ValueError(f"Light.intensity must be >= 0, got {self.intensity}")

    @property
    def T_w_l(self) -> np.ndarray:
        """The light's pose (4, 4): identity rotation at ``position_w``."""
        return se3(np.eye(3), self.position_w)

    @property
    def radiance_rgb(self) -> np.ndarray:
        """(3,) effective intensity per channel (0 when off)."""
        return np.asarray(self.color_rgb, float) * (self.intensity if self.on else 0.0)


@dataclass(frozen=True, eq=False)
class Box:
    """A clutter solid: a box of ``size_xyz`` (3,) m centred at pose ``T_w_o`` (4, 4)."""

    T_w_o: np.ndarray
    size_xyz: tuple = (1.0, 1.0, 1.0)
    material: Material = Material()

    def __post_init__(self) -> None:
        object.__setattr__(self, "T_w_o", _pose(self.T_w_o, "T_w_o", "Box"))
        s = tuple(float(v) for v in np.asarray(self.size_xyz, float).reshape(3))
        if min(s) <= 0:
            raise ValueError(f"Box.size_xyz must be positive, got {s}")
        object.__setattr__(self, "size_xyz", s)


@dataclass(frozen=True, eq=False)
class Arena:
    """An indoor hall in the world frame: floor at z = 0, walls at x = +-sx/2, y = +-sy/2,
    ceiling at z = sz (m), plus clutter boxes. Surfaces are seen from inside."""

    size_xyz: tuple = (30.0, 15.0, 8.0)
    floor: Material = Material((0.4, 0.4, 0.4))
    walls: Material = Material((0.6, 0.6, 0.6))
    ceiling: Material = Material((0.5, 0.5, 0.5))
    clutter: tuple = ()


@dataclass(frozen=True)
class Sensor:
    """Exposure and noise of the camera (applied in linear light).

    Attributes:
        gain: fixed exposure gain (linear multiplier) or None for auto exposure, which
            scales the mean luminance to ``auto_target`` (clamped to ``gain_range``).
        read_noise: std of additive Gaussian noise (fraction of full scale).
        shot_noise: photon-noise factor: variance ``shot_noise * signal``.
        gamma: display gamma of the 8-bit output.
        seed: seed of the noise (same seed, same noise).
    """

    gain: float | None = None
    auto_target: float = 0.35
    gain_range: tuple = (0.02, 50.0)
    read_noise: float = 0.0
    shot_noise: float = 0.0
    gamma: float = 2.2
    seed: int = 0


@dataclass(frozen=True, eq=False)
class Scene:
    """Everything one frame shows.

    Attributes:
        T_w_c: camera pose (4, 4), camera frame OpenCV RDF (x right, y down, z forward).
        gates: the gates; ``RenderResult.gate_mask`` holds indices into this tuple.
        lights: up to :data:`MAX_LIGHTS` point lights.
        arena: optional hall (floor, walls, ceiling, clutter).
        background: optional texture key drawn, unlit, behind everything (like the
            thesis' COCO backgrounds); ``background_gain`` scales it (linear).
        ambient_rgb: (3,) ambient irradiance (linear).
        blur_kernel: optional (k, k) float kernel (sum 1) convolved in linear light.
        sensor: exposure and noise.
    """

    T_w_c: np.ndarray
    gates: tuple = ()
    lights: tuple = ()
    arena: Arena | None = None
    background: str | None = None
    background_gain: float = 1.0
    ambient_rgb: tuple = (0.05, 0.05, 0.05)
    blur_kernel: np.ndarray | None = None
    sensor: Sensor = field(default_factory=Sensor)

    def __post_init__(self) -> None:
        object.__setattr__(self, "T_w_c", _pose(self.T_w_c, "T_w_c", "Scene"))
        object.__setattr__(self, "gates", tuple(self.gates))
        object.__setattr__(self, "lights", tuple(self.lights))
        if len(self.lights) > MAX_LIGHTS:
            raise ValueError(f"Scene supports at most {MAX_LIGHTS} lights, got {len(self.lights)}")
        if self.blur_kernel is not None:
            k = np.array(self.blur_kernel, dtype=np.float32)
            if k.ndim != 2 or not np.all(np.isfinite(k)):
                raise ValueError("Scene.blur_kernel must be a finite 2-D array")
            k.setflags(write=False)
            object.__setattr__(self, "blur_kernel", k)

    def with_camera(self, T_w_c: np.ndarray) -> "Scene":
        """The same scene seen from another camera pose (4, 4)."""
        from dataclasses import replace

        return replace(self, T_w_c=T_w_c)


@dataclass(frozen=True, eq=False)
class RenderResult:
    """One rendered frame through the distorted camera (all (H, W), H x W = camera size).

    Attributes:
        image_bgr: (H, W, 3) uint8, OpenCV channel order.
        gate_mask: (H, W) int16, index into ``Scene.gates`` of the gate solid seen at
            each pixel centre, -1 where no gate.
        depth_m: (H, W) float32, camera-frame z (m) of the surface at each pixel centre,
            inf where nothing (background).
        part_mask: (H, W) int8, the gate part seen (``gatepose.gate.PART_FRAME`` /
            ``PART_STAND`` / ``PART_BASE``), -1 elsewhere.
        linear_rgb: (H, W, 3) float32 scene radiance before the sensor model, or None.
    """

    image_bgr: np.ndarray
    gate_mask: np.ndarray
    depth_m: np.ndarray
    part_mask: np.ndarray
    linear_rgb: np.ndarray | None = None
