"""``gatepose bench speed``: the per-frame pipeline timed through :class:`FramePipeline` itself.

Every frame goes through :meth:`gatepose.runtime.pipeline.FramePipeline.process_jpeg` (the
sequential run) or :meth:`~gatepose.runtime.pipeline.FramePipeline.stream` (the overlapped
run: decode + preprocess of frame i+1 in a background thread) with a
:class:`gatepose.runtime.timing.StageTimer`, so the numbers are those of the code a user
runs, not of a copy of the frame chain. What is reported (rows, ratios, tables, plot) is
:mod:`gatepose.evaluation.speed`.

With ``config.versus_ultralytics`` the same images are also run through Ultralytics'
``YOLO(...).predict`` on the same network exported to ONNX and OpenVINO
(:func:`gatepose.train.ultralytics_predict.time_predict`; Ultralytics is importable only
from ``gatepose.train``), and the result carries gatepose frames/s / Ultralytics frames/s.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

import numpy as np

from gatepose.containers import Detection
from gatepose.errors import InputError
from gatepose.evaluation.speed import (DEFAULT_BACKENDS, DEFAULT_SIZES, STAGES, SpeedConfig, SpeedResult, SpeedRow,
                                       StageStats, find_models, machine_info, plot_speed, synthetic_frames,
                                       truth_corners)
from gatepose.jsonio import write_json

__all__ = ["time_pipeline", "run_speed_benchmark", "SpeedModels"]


class _TruthFallback:
    """A detector whose empty frames get the frame's true corners (an untrained, speed-only
    model still gives PnP and the map one gate per frame to time)."""

    def __init__(self, detector, truth_px: np.ndarray | None):
        self.detector, self.truth_px = detector, truth_px
        self.frame, self.used = 0, 0

    def preprocess(self, image):
        return self.detector.preprocess(image)

    def infer(self, x):
        return self.detector.infer(x)

    def postprocess(self, raw, params, scale: float = 1.0):
        dets = self.detector.postprocess(raw, params, scale)
        if not dets and self.truth_px is not None:
            c = self.truth_px[self.frame % len(self.truth_px)]
            dets = [Detection(np.r_[c.min(0), c.max(0)], 1.0, c, np.ones(4))]
            self.used += 1
        return dets

    def detect(self, image):
        x, params = self.preprocess(image)
        return self.postprocess(self.infer(x)[0], params)


def _crop_model_for(detector) -> str | None:
    """An int8 detector refines with the int8 crop model beside it, where there is one
    (``gatepose bench int8`` writes both into one folder); else the shipped crop model."""
    from gatepose.runtime.metadata import CROP_MODEL
    from gatepose.runtime.quantize import int8_path

    if detector.metadata.get("precision") != "int8":
        return None
    cand = Path(detector.model_path).parent / int8_path(CROP_MODEL).name
    return str(cand) if cand.is_file() else None


def _pipeline(detector, camera, gate_model, T_b_c, config: SpeedConfig, truth_px):
    from gatepose.runtime.config import MapperConfig, RefinementConfig
    from gatepose.runtime.pipeline import FramePipeline

    crop_backend = config.crop_backend or detector.backend_name
    refine = RefinementConfig(mode=config.refine_mode, crop_backend=crop_backend, crop=config.crop,
                              crop_model=config.crop_model or _crop_model_for(detector))
    det = _TruthFallback(detector, truth_px)
    pipe = FramePipeline(det, camera, gate_model, T_b_c, MapperConfig(kind=config.mapper).make(), refine=refine)
    if config.refine_mode == "none":
        return pipe, det, None
    return pipe, det, f"{crop_backend} {Path(refine.crop_model).stem if refine.crop_model else 'fp32'}"


def _sequential(pipe, det: _TruthFallback, jpegs, T_w_b, frames: int, reduce: int, timer) -> list[tuple[int, int]]:
    """``frames`` frames one after another (cycling ``jpegs``); (gates, accepted poses) per frame."""
    from gatepose.runtime.stream import decode_jpeg

    gates = []
    for i in range(frames):
        k = i % len(jpegs)
        det.frame = k
        timer.start()
        if reduce == 1:
            res = pipe.process_jpeg(jpegs[k], T_w_b[k], timer)
        else:  # a DCT-reduced decode; detections mapped back to full-size pixels
            img = decode_jpeg(jpegs[k], reduce)
            timer.lap("decode")
            x, params = det.preprocess(img)
            timer.lap("preprocess")
            raw = det.infer(x)
            timer.lap("inference")
            dets = det.postprocess(raw[0], params, reduce)
            timer.lap("postprocess")
            res = pipe.process_detections(dets, T_w_b[k], None, timer)
        timer.end_frame()
        gates.append((len(res.detections), len(res.accepted)))
    return gates


def time_pipeline(detector, jpegs: Sequence[bytes], T_w_b: np.ndarray, T_b_c: np.ndarray, camera, gate_model,
                  config: SpeedConfig = SpeedConfig(), truth_corners_px: np.ndarray | None = None) -> SpeedRow:
    """Time ``config.frames`` frames (cycling ``jpegs``, poses ``T_w_b`` (n, 4, 4)) through a
    :class:`FramePipeline` on ``detector`` after ``config.warmup`` untimed ones.

    ``truth_corners_px`` (n, 4, 2): a frame where the detector finds no gate runs PnP and the
    map on the true corners instead (reported as ``pose_from_truth_share``).
    """
    from gatepose.runtime.stream import auto_reduce, decode_jpeg
    from gatepose.runtime.timing import StageTimer

    if len(jpegs) == 0:
        raise InputError("no frames to time")
    red = config.decode_reduce
    if red == 0:
        h0, w0 = decode_jpeg(jpegs[0]).shape[:2]
        red = auto_reduce((w0, h0), detector.input_hw)
    pipe, det, crop_backend = _pipeline(detector, camera, gate_model, T_b_c, config, truth_corners_px)
    _sequential(pipe, det, jpegs, T_w_b, config.warmup, red, StageTimer())
    pipe, det, _ = _pipeline(detector, camera, gate_model, T_b_c, config, truth_corners_px)  # a fresh map
    timer = StageTimer()
    gates = _sequential(pipe, det, jpegs, T_w_b, config.frames, red, timer)
    used = det.used
    fps_overlap = None
    if config.overlap and red == 1:
        pipe, det, _ = _pipeline(detector, camera, gate_model, T_b_c, config, truth_corners_px)
        idx = [i % len(jpegs) for i in range(config.frames)] + [0]
        t0 = time.perf_counter()
        det.frame = idx[0]
        for p, _res in enumerate(pipe.stream([jpegs[i] for i in idx[:-1]], T_w_b[idx[:-1]], overlap=True)):
            det.frame = idx[p + 1]  # postprocess runs in this thread, frame after frame
        fps_overlap = config.frames / (time.perf_counter() - t0)
        fps_auto, chosen = _auto_stream(detector, camera, gate_model, T_b_c, config, truth_corners_px, jpegs, T_w_b)
    row = _row(detector, timer, config, gates, used, red, fps_overlap, crop_backend)
    if config.overlap and red == 1:
        row.fps_auto, row.overlap_chosen = fps_auto, chosen
    return row


def _auto_stream(detector, camera, gate_model, T_b_c, config, truth_px, jpegs, T_w_b) -> tuple[float, bool]:
    """Frames/s of ``FramePipeline.stream(overlap="auto")`` (its probe frames included)."""
    pipe, det, _ = _pipeline(detector, camera, gate_model, T_b_c, config, truth_px)
    idx = [i % len(jpegs) for i in range(config.frames)] + [0]
    t0 = time.perf_counter()
    det.frame = idx[0]
    for p, _res in enumerate(pipe.stream([jpegs[i] for i in idx[:-1]], T_w_b[idx[:-1]], overlap="auto")):
        det.frame = idx[p + 1]
    return config.frames / (time.perf_counter() - t0), bool(pipe.overlap_chosen)


def _row(detector, timer, config: SpeedConfig, gates, used: int, red: int, fps_overlap, crop_backend) -> SpeedRow:
    stages = {k: StageStats.of(timer.ms(k)) for k in STAGES if k != "refine" or config.refine_mode != "none"}
    frame = StageStats.of(np.asarray(timer.frames))
    net = float(np.mean(timer.ms("inference")))
    outside = max(0.0, 1.0 - net / frame.mean_ms) if frame.mean_ms > 0 else 0.0
    med_sum = sum(v.median_ms for v in stages.values())  # robust to preemption spikes
    outside_med = 1.0 - stages["inference"].median_ms / med_sum if med_sum > 0 else 0.0
    desc = detector.describe()
    return SpeedRow(imgsz=int(detector.input_hw[0]), backend=detector.backend_name, model=str(detector.model_path),
                    precision=str(desc.get("precision")), stages=stages, frame=frame,
                    fps_sequential=1e3 / frame.median_ms, fps_overlapped=fps_overlap, outside_network_share=outside,
                    detections_per_frame=float(np.mean([g for g, _ in gates])),
                    poses_ok_per_frame=float(np.mean([k for _, k in gates])),
                    frames=config.frames, pose_from_truth_share=used / config.frames,
                    untrained=bool(detector.metadata.get("untrained", False)),
                    outside_network_share_median=outside_med, decode_reduce=red, crop_backend=crop_backend,
                    max_gates_per_frame=int(max(g for g, _ in gates)))


def _jobs(model_dir, imgsz, backends, models, extra_model_dir) -> tuple[list, list[str]]:
    skipped: list[str] = []
    if models:
        return [(None, b, Path(m)) for m in models for b in backends], skipped
    if model_dir is None:
        raise InputError("give --model-dir or --model")
    found, missing = find_models(model_dir, list(imgsz), backends)
    if missing and extra_model_dir is not None and Path(extra_model_dir).is_dir():
        extra, missing = find_models(extra_model_dir, list(imgsz), backends)
        found = {**extra, **found}
        missing = [m for m in missing if (int(m.split("/")[0]), m.split("/")[1]) not in found]
    skipped += [f"{m}: no model of that size in {model_dir}" for m in missing]
    return [(s, b, found[(s, b)]) for s in imgsz for b in backends if (s, b) in found], skipped


def _versus_ultralytics(result: SpeedResult, pt: str | Path | None, jpegs, images, out_dir, config) -> None:
    """Ultralytics' predict per timed size, on ``pt`` exported to ONNX and OpenVINO."""
    import tempfile

    from gatepose.runtime.metadata import shipped_model
    from gatepose.train.ultralytics_predict import PredictTiming, time_predict

    pt = Path(pt) if pt is not None else shipped_model("gatepose-yolov8n-pose.pt")
    with tempfile.TemporaryDirectory(prefix="gatepose-versus-") as tmp:
        if images:
            paths = [Path(p) for p in images]
        else:
            paths = []
            for i, b in enumerate(jpegs):
                paths.append(Path(tmp) / f"{i:04d}.jpg")
                paths[-1].write_bytes(b)
        cache = Path(out_dir) / "ultralytics" if out_dir is not None else Path(tmp) / "export"
        timing = PredictTiming(frames=config.frames, warmup=config.warmup, threads=config.threads,
                               conf=config.conf)
        for size in sorted({r.imgsz for r in result.rows}):
            result.ultralytics += time_predict(pt, paths, size, timing, export_dir=cache)


@dataclass(frozen=True)
class SpeedModels:
    """Which models :func:`run_speed_benchmark` times.

    Attributes:
        model_dir: folder searched by :func:`find_models` (ignored when ``models`` given).
        imgsz: input sizes to time.
        backends: ``ort`` and/or ``openvino``.
        models: explicit model files instead of a folder (each timed with every backend).
        extra_model_dir: a second folder searched for the sizes ``model_dir`` lacks.
        ultralytics_pt: the ``.pt`` Ultralytics predicts with (``config.versus_ultralytics``;
            default the shipped one, the network the shipped ONNX was exported from).
    """

    model_dir: str | Path | None = None
    imgsz: Sequence[int] = DEFAULT_SIZES
    backends: Sequence[str] = DEFAULT_BACKENDS
    models: Sequence[str | Path] | None = None
    extra_model_dir: str | Path | None = None
    ultralytics_pt: str | Path | None = None


def run_speed_benchmark(models: SpeedModels = SpeedModels(), config: SpeedConfig = SpeedConfig(),
                        images: Sequence[str | Path] | None = None, out_dir: str | Path | None = None,
                        progress: bool = True) -> SpeedResult:
    """Run the speed benchmark over sizes x backends and write JSON + plot to ``out_dir``.

    Args:
        models: the models, sizes and backends to time (:class:`SpeedModels`).
        config: frames, warm-up, threads, OpenVINO precision, mapper, refinement, overlap.
        images: JPEG files to use instead of the synthetic frames (T_w_b = identity).
        out_dir: where ``speed.json`` and ``speed.png`` go (None: nothing written).
        progress: draw a tqdm bar over the timed models.
    """
    from gatepose.camera import Camera
    from gatepose.gate import GateModel
    from gatepose.runtime.backends import resolve_backend
    from gatepose.runtime.detector import GateDetector

    t_start = time.perf_counter()
    backends = [resolve_backend(".", b) for b in models.backends]
    jobs, skipped = _jobs(models.model_dir, models.imgsz, backends, models.models, models.extra_model_dir)
    if not jobs:  # an empty table with exit 0 would look like a result
        raise InputError(f"nothing to time: {'; '.join(skipped)}")
    camera, gate_model, truth = Camera.preset("tii-ellipse-lemniscate"), GateModel(), None
    if images:
        jpegs = [Path(p).read_bytes() for p in images]
        T_w_b, T_b_c = np.repeat(np.eye(4)[None], len(jpegs), axis=0), np.eye(4)
    else:
        jpegs, T_w_b, T_b_c = synthetic_frames(min(config.frames, 120), camera, gate_model,
                                               seed=config.seed, jpeg_quality=config.jpeg_quality)
        truth = truth_corners(T_w_b, T_b_c, camera, gate_model)
    rows: list[SpeedRow] = []
    try:
        from tqdm import tqdm

        it = tqdm(jobs, desc="speed", disable=not progress)
    except ImportError:  # pragma: no cover
        it = jobs
    for _, backend, path in it:
        try:
            det = GateDetector(path, backend=backend, threads=config.threads, conf=config.conf,
                               precision=config.precision if backend == "openvino" else None)
        except Exception as e:  # report and go on with the other models
            skipped.append(f"{path}/{backend}: {e}")
            continue
        det.warmup(3)
        rows.append(time_pipeline(det, jpegs, T_w_b, T_b_c, camera, gate_model, config, truth_corners_px=truth))
    if not rows:
        raise InputError(f"no model could be timed: {'; '.join(skipped)}")
    result = SpeedResult(rows=rows, config=config, machine=machine_info(), skipped=skipped)
    if config.versus_ultralytics:
        _versus_ultralytics(result, models.ultralytics_pt, jpegs, images, out_dir, config)
    if out_dir is not None:
        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        result.plot_path = plot_speed(result, out / "speed.png")
        result.json_path = out / "speed.json"
    result.seconds = time.perf_counter() - t_start
    if result.json_path is not None:
        write_json(result.json_path, result.to_dict())
    return result
