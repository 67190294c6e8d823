"""The pipeline's settings: one small frozen dataclass per stage and :class:`PipelineConfig`.

Every default is written here once; the CLI flags (``cli/_common.add_pipeline_flags``),
the ROS node parameters, ``gatepose map``/``bag process``/``bench speed`` and the
refinement report read them from these classes. A YAML file holds the same sections::

    detector: {conf: 0.25, iou: 0.7, kpt_conf: 0.5, imgsz: null, backend: null, threads: 2}
    refine: {mode: crop, crop_model: null, crop_backend: null, crop: {...}, edge: {...}}
    pnp: {min_corner_distance_px: 1.0, ...}
    mapper: {kind: track, paper: {alpha: 0.7, ...}, track: {...}}

and ``load_pipeline_config(path, **{"detector.conf": 0.3})`` (or
:func:`gatepose.config.load_config`) reads it with dotted overrides.

The defaults are the best measured path (``track`` mapper, ``crop`` refinement). The
thesis reproduction is a named preset, ``thesis`` (``paper`` mapper, no refinement), a
YAML file shipped as package data: ``gatepose map ... -c thesis`` (:data:`PRESETS`).
"""

from __future__ import annotations

import os
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

from gatepose.errors import ConfigError
from gatepose.mapping.base import MAPPERS
from gatepose.mapping.paper import PaperMapperConfig
from gatepose.mapping.track import TrackMapperConfig
from gatepose.pose import PnPConfig
from gatepose.runtime.backends import BACKENDS
from gatepose.runtime.detector import DEFAULT_CONF, DEFAULT_IOU, DEFAULT_THREADS, GateDetector
from gatepose.runtime.quantize import INT8_MODES
from gatepose.runtime.refine.edge import RefineConfig as EdgeRefineConfig
from gatepose.runtime.refine.crop import CropRefineConfig
from gatepose.runtime.refine.modes import REFINE_MODES

__all__ = ["DetectorConfig", "RefinementConfig", "MapperConfig", "PipelineConfig", "PnPConfig",
           "CropRefineConfig", "EdgeRefineConfig", "load_pipeline_config", "BACKENDS", "REFINE_MODES",
           "MAPPERS", "PRESETS", "preset_path"]

#: Named pipeline presets (``-c NAME``): YAML files shipped in ``gatepose/data/presets``.
#: ``thesis``: the thesis' pipeline (Algorithms 1-2 mapper, no corner refinement).
PRESETS = ("thesis",)

#: ``refine.crop_int8: auto`` times the crop model on this many crops: two gates' corners,
#: the test flights' usual frame.
CROP_INT8_PROBE_BATCH = 8


@dataclass(frozen=True)
class DetectorConfig:
    """The gate detector (:class:`gatepose.runtime.detector.GateDetector`).

    Attributes:
        conf: minimum gate score (Ultralytics' predict default 0.25).
        iou: NMS IoU threshold (Ultralytics' default 0.7).
        kpt_conf: a corner counts as visible for PnP at this confidence (Ultralytics'
            keypoint-drawing default 0.5).
        imgsz: network input size (None: the model's own, from its metadata).
        backend: ``"ort"`` or ``"openvino"`` (None: by the model file, .onnx -> ort).
        threads: inference threads (2: the target machine's cores).
        int8: ``off``, ``on`` (the ``<stem>_int8.onnx`` beside the model, from ``gatepose
            bench int8``) or ``auto`` (that file where it runs >= 1.1 x faster on this
            machine and backend, timed when the detector is built;
            :func:`gatepose.runtime.quantize.resolve_int8`).
    """

    conf: float = DEFAULT_CONF
    iou: float = DEFAULT_IOU
    kpt_conf: float = 0.5
    imgsz: int | None = None
    backend: str | None = None
    threads: int = DEFAULT_THREADS
    int8: str = "off"

    def __post_init__(self) -> None:
        if self.int8 not in INT8_MODES:
            raise ConfigError(f"detector.int8 must be one of {list(INT8_MODES)}, got {self.int8!r}")
        for name in ("conf", "iou", "kpt_conf"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise ConfigError(f"detector.{name} must be in [0, 1], got {getattr(self, name)}")
        if self.imgsz is not None and (self.imgsz < 32 or self.imgsz % 32):
            raise ConfigError(f"detector.imgsz must be a multiple of 32 (>= 32), got {self.imgsz}")
        if self.backend is not None and self.backend not in BACKENDS:
            raise ConfigError(f"detector.backend must be one of {list(BACKENDS)}, got {self.backend!r}")
        if self.threads < 1:
            raise ConfigError(f"detector.threads must be >= 1, got {self.threads}")

    def make_detector(self, model: str | os.PathLike):
        """A :class:`~gatepose.runtime.detector.GateDetector` on ``model`` (or its int8 copy,
        as ``int8`` says) with these settings."""
        return GateDetector.from_config(self.model_file(model), self)

    def model_file(self, model: str | os.PathLike) -> Path:
        """The file the detector runs: ``model``, or its int8 copy as ``int8`` says."""
        if self.int8 == "off":
            return Path(model)
        from gatepose.runtime.quantize import resolve_int8

        from gatepose.runtime.metadata import read_metadata

        hw = tuple(read_metadata(model)["imgsz"]) if self.int8 == "auto" else (0, 0)  # the export's input
        path, note = resolve_int8(model, self.int8, self.backend, hw, self.threads)
        if note:
            import logging

            logging.getLogger(__name__).info(note)
        return path


@dataclass(frozen=True)
class RefinementConfig:
    """Corner refinement before PnP (:func:`gatepose.runtime.refine.modes.make_refiner`).

    Attributes:
        mode: one of :data:`REFINE_MODES` (``none``, ``edge``, ``crop`` (default: the
            learned crop model), ``crop+edge``).
        crop_model: the crop model's ``.onnx`` (None: the shipped one).
        crop_backend: the crop model's backend (None: ``ort``).
        crop_int8: ``off``, ``on`` (the crop model's ``<stem>_int8.onnx`` beside it, from
            ``gatepose bench int8``) or ``auto`` (that file where it runs >= 1.1 x faster on
            this machine and backend for a batch of :data:`CROP_INT8_PROBE_BATCH` crops,
            timed when the refiner is built), as ``detector.int8`` for the detector.
        crop: when the crop model's corner is used (:class:`CropRefineConfig`).
        edge: the edge fit's settings (:class:`EdgeRefineConfig`).
    """

    mode: str = "crop"
    crop_model: str | None = None
    crop_backend: str | None = None
    crop_int8: str = "off"
    crop: CropRefineConfig = field(default_factory=CropRefineConfig)
    edge: EdgeRefineConfig = field(default_factory=EdgeRefineConfig)

    def __post_init__(self) -> None:
        if self.mode not in REFINE_MODES:
            raise ConfigError(f"refine.mode must be one of {list(REFINE_MODES)}, got {self.mode!r}")
        if self.crop_int8 not in INT8_MODES:
            raise ConfigError(f"refine.crop_int8 must be one of {list(INT8_MODES)}, got {self.crop_int8!r}")
        if self.crop_backend is not None and self.crop_backend not in BACKENDS:
            raise ConfigError(f"refine.crop_backend must be one of {list(BACKENDS)}, got {self.crop_backend!r}")
        if self.crop_model is not None:
            object.__setattr__(self, "crop_model", str(self.crop_model))

    def crop_model_file(self, threads: int = DEFAULT_THREADS) -> str | None:
        """The crop model the refiner runs: :attr:`crop_model` (None: the shipped one), or
        its int8 copy as :attr:`crop_int8` says (timed on ``threads`` threads for ``auto``)."""
        if self.crop_int8 == "off" or "crop" not in self.mode:
            return self.crop_model
        import json
        import logging

        from gatepose.runtime.metadata import CROP_MODEL, shipped_model
        from gatepose.runtime.quantize import resolve_int8

        model = Path(self.crop_model) if self.crop_model else shipped_model(CROP_MODEL)
        hw = (0, 0)
        if self.crop_int8 == "auto":
            side = model.with_name(model.name + ".json")
            px = int((json.loads(side.read_text()).get("crop_px") if side.is_file() else None) or 64)
            hw = (px, px)
        path, note = resolve_int8(model, self.crop_int8, self.crop_backend, hw, threads,
                                  batch=CROP_INT8_PROBE_BATCH, setting="refine.crop_int8")
        if note:
            logging.getLogger(__name__).info("crop model: %s", note)
        return str(path)

    def with_crop_model_chosen(self, threads: int = DEFAULT_THREADS) -> "RefinementConfig":
        """This config with :meth:`crop_model_file`'s choice made once (``crop_int8`` then
        ``off``), for callers that build several refiners from it (one per image size or
        flight) and must neither time again nor mix fp32 and int8."""
        return replace(self, crop_model=self.crop_model_file(threads), crop_int8="off")


@dataclass(frozen=True)
class MapperConfig:
    """The track mapper: ``kind`` (``track``: SE(3) fusion, the default; ``paper``: thesis
    Algorithms 1-2) and each kind's settings."""

    kind: str = "track"
    paper: PaperMapperConfig = field(default_factory=PaperMapperConfig)
    track: TrackMapperConfig = field(default_factory=TrackMapperConfig)

    def __post_init__(self) -> None:
        if self.kind not in MAPPERS:
            raise ConfigError(f"mapper.kind must be one of {list(MAPPERS)}, got {self.kind!r}")

    def make(self, kind: str | None = None):
        """A fresh mapper of ``kind`` (default :attr:`kind`) with that kind's settings."""
        from gatepose.mapping import make_mapper

        kind = kind or self.kind
        if kind == "track":
            return make_mapper("track", config=self.track)
        return make_mapper(kind, **asdict(self.paper)) if kind == "paper" else make_mapper(kind)


@dataclass(frozen=True)
class PipelineConfig:
    """Everything :meth:`gatepose.runtime.pipeline.FramePipeline.from_config` needs besides
    the camera, gate and extrinsics: detector, refinement, PnP and mapper settings."""

    detector: DetectorConfig = field(default_factory=DetectorConfig)
    refine: RefinementConfig = field(default_factory=RefinementConfig)
    pnp: PnPConfig = field(default_factory=PnPConfig)
    mapper: MapperConfig = field(default_factory=MapperConfig)


def preset_path(name: str) -> Path:
    """The YAML file of the named preset ``name`` (one of :data:`PRESETS`)."""
    if name not in PRESETS:
        raise ConfigError(f"unknown pipeline preset {name!r} (presets: {', '.join(PRESETS)})")
    return Path(__file__).resolve().parent.parent / "data" / "presets" / f"{name}.yaml"


def load_pipeline_config(path: str | os.PathLike | None = None, **overrides) -> PipelineConfig:
    """:class:`PipelineConfig` from a YAML file or a preset name of :data:`PRESETS` (None:
    the defaults) with dotted overrides."""
    from gatepose.config import load_config

    if isinstance(path, str) and path in PRESETS and not Path(path).exists():
        path = preset_path(path)
    return load_config(PipelineConfig, path, **overrides)
