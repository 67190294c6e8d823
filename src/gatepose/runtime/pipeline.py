"""The per-frame pipeline: image -> detections -> (refined corners) -> PnP gate poses -> map update.

No torch, no Ultralytics: the detector is anything with ``detect(image_bgr) ->
list[Detection]`` (normally :class:`gatepose.runtime.detector.GateDetector`).
"""

from __future__ import annotations

import itertools
import time
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from gatepose.camera import Camera
from gatepose.containers import Detection, GateLabel, GatePose
from gatepose.errors import ConfigError
from gatepose.gate import GateModel
from gatepose.pose import PnPConfig, estimate_gate_poses
from gatepose.runtime.config import DetectorConfig, PipelineConfig, RefinementConfig
from gatepose.runtime.refine.modes import REFINE_MODES

__all__ = ["FramePipeline", "FrameResult", "labels_to_detections", "REFINE_MODES", "PipelineConfig"]


@dataclass(frozen=True)
class FrameResult:
    """One frame's output: ``detections``, one ``GatePose`` per detection (same order, rejected
    ones included with their reason) and the camera pose ``T_w_c`` (4, 4) used (NaN when the
    state estimate was missing)."""

    detections: list = field(default_factory=list)
    poses: list = field(default_factory=list)
    T_w_c: np.ndarray = field(default_factory=lambda: np.full((4, 4), np.nan))

    @property
    def accepted(self) -> list[GatePose]:
        return [p for p in self.poses if p.ok]


def labels_to_detections(labels: Sequence[GateLabel], min_visibility: int = 1) -> list[Detection]:
    """Ground-truth labels as detections (score 1; ``corner_conf`` 1 where visibility >= ``min_visibility``)."""
    out = []
    for lab in labels:
        conf = (np.asarray(lab.visibility) >= min_visibility).astype(float)
        out.append(Detection(lab.box_xyxy, 1.0, lab.corners_px, conf, class_id=lab.class_id))
    return out


class FramePipeline:
    """Detection, optional corner refinement, PnP and mapping for one frame at a time.

    :meth:`from_config` builds one from a :class:`~gatepose.runtime.config.PipelineConfig`.

    Args:
        detector: object with ``detect(image_bgr (H, W, 3) uint8) -> list[Detection]``
            (may be None when only :meth:`process_detections` is used).
        camera: the image's intrinsics/distortion.
        gate_model: gate geometry (inner side for PnP).
        T_b_c: (4, 4) camera pose in the body frame.
        mapper: a :class:`gatepose.mapping.base.Mapper` or None (no mapping).
        refine: a mode of :data:`gatepose.runtime.refine.modes.REFINE_MODES` (``"none"``,
            ``"edge"``, ``"crop"``, ``"crop+edge"``) or a
            :class:`~gatepose.runtime.config.RefinementConfig` (mode, crop model and backend,
            crop and edge settings).
        kpt_conf: a corner counts as visible when its confidence is >= this
            (default :attr:`DetectorConfig.kpt_conf <gatepose.runtime.config.DetectorConfig>`).
        pnp_config: thresholds of :func:`gatepose.pose.estimate_gate_pose`.
    """

    def __init__(self, detector, camera: Camera, gate_model: GateModel, T_b_c: np.ndarray, mapper=None,
                 refine: str | RefinementConfig = "none", kpt_conf: float = DetectorConfig.kpt_conf,
                 pnp_config: PnPConfig | None = None):
        if isinstance(refine, str):
            if refine not in REFINE_MODES:
                raise ConfigError(f"refine must be one of {list(REFINE_MODES)}, got {refine!r}")
            refine = RefinementConfig(mode=refine)
        T_b_c = np.asarray(T_b_c, dtype=float)
        if T_b_c.shape != (4, 4) or not np.all(np.isfinite(T_b_c)):
            raise ConfigError("T_b_c must be a finite (4, 4) transform")
        self.detector = detector
        self.camera = camera
        self.gate_model = gate_model
        self.T_b_c = T_b_c
        self.mapper = mapper
        self.kpt_conf = float(kpt_conf)
        self.pnp_config = pnp_config
        self.overlap_chosen: bool | None = None  # what the last stream(overlap="auto") ran
        self._set_refinement(refine)

    def _set_refinement(self, refine: RefinementConfig, threads: int = DetectorConfig.threads) -> None:
        """The refinement step of ``refine``, its crop model on ``threads`` intra-op threads."""
        self.refine = refine.mode
        self._refine_fn = None
        if refine.mode != "none":
            from gatepose.runtime.refine.modes import make_refiner  # lazy: only when asked for

            self._refine_fn = make_refiner(refine.mode, self.camera, self.gate_model,
                                           crop_model=refine.crop_model_file(threads),
                                           edge_config=refine.edge, crop_config=refine.crop,
                                           crop_backend=refine.crop_backend, threads=threads)

    @classmethod
    def from_config(cls, config: PipelineConfig, camera: Camera, gate_model: GateModel, T_b_c: np.ndarray, *,
                    detector=None, model=None, mapper: bool = True) -> "FramePipeline":
        """The pipeline of ``config``: the detector is ``detector`` (an object with ``detect``)
        or a ``GateDetector`` on the exported ``model`` with ``config.detector``'s settings (or
        none), the crop refiner on ``config.detector.threads`` too; the mapper
        ``config.mapper.make()`` unless ``mapper`` is False."""
        if detector is None and model is not None:
            detector = config.detector.make_detector(model)
        pipe = cls(detector, camera, gate_model, T_b_c, config.mapper.make() if mapper else None,
                   kpt_conf=config.detector.kpt_conf, pnp_config=config.pnp)
        pipe._set_refinement(config.refine, config.detector.threads)
        return pipe

    def process(self, image_bgr: np.ndarray, T_w_b: np.ndarray, timer=None) -> FrameResult:
        """Run the detector on ``image_bgr`` (H, W, 3) uint8, then :meth:`process_detections`.

        ``timer``: a :class:`gatepose.runtime.timing.StageTimer` that gets a lap after every
        stage (``preprocess``, ``inference``, ``postprocess``, ``refine``, ``pnp``, ``map``).
        """
        if self.detector is None:
            raise ConfigError("FramePipeline.process needs a detector")
        if timer is None or not hasattr(self.detector, "preprocess"):
            return self.process_detections(self.detector.detect(image_bgr), T_w_b, image_bgr, timer)
        x, params = self.detector.preprocess(image_bgr)
        timer.lap("preprocess")
        return self.process_prepared(image_bgr, x, params, T_w_b, timer)

    def process_jpeg(self, data: bytes, T_w_b: np.ndarray, timer=None) -> FrameResult:
        """Decode encoded image bytes (:func:`gatepose.runtime.stream.decode_jpeg`), then :meth:`process`."""
        from gatepose.runtime.stream import decode_jpeg

        image = decode_jpeg(data)
        if timer is not None:
            timer.lap("decode")
        return self.process(image, T_w_b, timer)

    def process_prepared(self, image_bgr: np.ndarray, x: np.ndarray, params, T_w_b: np.ndarray,
                         timer=None) -> FrameResult:
        """The frame from its network input ``x`` (1, 3, H, W) and letterbox ``params`` (from
        ``detector.preprocess(image_bgr)``, e.g. made ahead in a background thread): inference,
        postprocess, then :meth:`process_detections`."""
        raw = self.detector.infer(x)
        if timer is not None:
            timer.lap("inference")
        dets = self.detector.postprocess(raw[0], params)
        if timer is not None:
            timer.lap("postprocess")
        return self.process_detections(dets, T_w_b, image_bgr, timer)

    def stream(self, sources, T_w_b, overlap: bool | str = "auto", depth: int = 2, timer=None,
               probe: int = 10):
        """:class:`FrameResult` per source (image paths or encoded bytes), in order, with
        ``T_w_b`` (n, 4, 4) per source.

        ``overlap``: True decodes and preprocesses frame i+1 in a background thread while
        frame i runs (:class:`gatepose.runtime.stream.ImageStream`); False runs each frame
        start to end; ``"auto"`` times ``probe`` frames each way and keeps the faster (on
        a machine whose cores the network's threads already fill, the background decode
        preempts them and overlap can lose: then this is sequential). :attr:`overlap_chosen`
        says what ran. With overlap the ``timer`` sees only the main thread's stages
        (``wait``: time blocked on the background thread).
        """
        src, poses = iter(sources), iter(T_w_b)
        if overlap == "auto":
            t0 = time.perf_counter()
            n_seq = 0
            for res in self._sequential_stream(itertools.islice(src, probe), poses, timer):
                n_seq += 1
                yield res
            t1 = time.perf_counter()
            n_ovl = 0
            for res in self._overlapped_stream(itertools.islice(src, probe), poses, depth, timer):
                n_ovl += 1
                yield res
            t2 = time.perf_counter()
            overlap = n_ovl > 0 and n_seq > 0 and (t2 - t1) / n_ovl < (t1 - t0) / n_seq
        self.overlap_chosen = bool(overlap)
        if overlap:
            yield from self._overlapped_stream(src, poses, depth, timer)
        else:
            yield from self._sequential_stream(src, poses, timer)

    def _sequential_stream(self, sources, poses, timer):
        from gatepose.runtime.stream import decode_jpeg, read_image

        for src in sources:
            if timer is not None:
                timer.start()
            image = decode_jpeg(src) if isinstance(src, (bytes, bytearray, memoryview)) else read_image(src)
            if timer is not None:
                timer.lap("decode")
            yield self.process(image, next(poses), timer)
            if timer is not None:
                timer.end_frame()

    def _overlapped_stream(self, sources, poses, depth: int, timer):
        from gatepose.runtime.stream import ImageStream

        def prep(image):
            return (image, *self.detector.preprocess(image))

        with ImageStream(sources, transform=prep, depth=depth) as frames:
            if timer is not None:
                timer.start()
            for _, (image, x, params) in frames:
                if timer is not None:
                    timer.lap("wait")
                yield self.process_prepared(image, x, params, next(poses), timer)
                if timer is not None:
                    timer.end_frame()

    def estimate_poses(self, detections: Sequence[Detection], image_bgr: np.ndarray | None = None,
                       timer=None) -> tuple[list[Detection], list[GatePose]]:
        """Refine (if enabled and an image is given) and PnP every detection."""
        dets = list(detections)
        if self._refine_fn is not None and image_bgr is not None:
            dets = self._refine_fn(image_bgr, dets)
        if timer is not None:
            timer.lap("refine")
        poses = self.poses_of(dets)
        if timer is not None:
            timer.lap("pnp")
        return dets, poses

    def poses_of(self, detections: Sequence[Detection]) -> list[GatePose]:
        """PnP of every detection in one pass (:func:`gatepose.pose.estimate_gate_poses`); a
        corner is visible when its confidence is >= ``kpt_conf``."""
        if not detections:
            return []
        corners = np.array([d.corners_px for d in detections], dtype=float).reshape(-1, 4, 2)
        vis = np.array([d.corner_conf for d in detections], dtype=float).reshape(-1, 4) >= self.kpt_conf
        return estimate_gate_poses(corners, self.camera, self.gate_model, vis.astype(float), self.pnp_config)

    def camera_pose(self, T_w_b: np.ndarray) -> np.ndarray:
        """``T_w_c = T_w_b @ T_b_c`` (4, 4); NaN when ``T_w_b`` is missing or not finite."""
        T_w_b = np.asarray(T_w_b, dtype=float) if T_w_b is not None else np.full((4, 4), np.nan)
        if T_w_b.shape != (4, 4) or not np.all(np.isfinite(T_w_b)):
            return np.full((4, 4), np.nan)
        return T_w_b @ self.T_b_c

    def process_detections(self, detections: Sequence[Detection], T_w_b: np.ndarray,
                           image_bgr: np.ndarray | None = None, timer=None) -> FrameResult:
        """PnP the given detections (e.g. labels via :func:`labels_to_detections`) and update the map."""
        dets, poses = self.estimate_poses(detections, image_bgr, timer)
        T_w_c = self.camera_pose(T_w_b)
        if self.mapper is not None:
            self.mapper.update(T_w_c, poses)  # NaN T_w_c: the mapper only runs its own bookkeeping
        if timer is not None:
            timer.lap("map")
        return FrameResult(dets, poses, T_w_c)
