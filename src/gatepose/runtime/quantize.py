"""int8 post-training quantisation of the detector and the crop model, torch-free.

ONNX Runtime's static quantisation (``onnxruntime.quantization.quantize_static``, QDQ
format: int8 weights per output channel, uint8 activations calibrated by min/max on our own
images) writes an ``.onnx`` that both backends run in int8: ONNX Runtime fuses the QDQ
pairs into integer convolutions, OpenVINO turns them into its FakeQuantize and runs int8
kernels. Only convolutions are quantised: the pose head's decoding after them (box
distribution, grid offsets, sigmoid scores and keypoint visibilities concatenated into one
tensor whose rows span 0..1 and 0..imgsz) stays float, where one 8-bit scale would erase the
scores, and so do the convolutions without an activation after them (the raw outputs), the
DFL and the keypoint branch (:data:`FLOAT_SCOPES`): the backbone, neck and box/class
branches, most of the multiply-adds, run int8.

Calibration: :func:`detector_calibration` letterboxes images exactly as
:meth:`GateDetector.preprocess` does; :func:`crop_calibration` cuts the crop model's crops
around the labelled corners (with the shifts the network's corners have) as
:class:`CropRefiner` does. :func:`faster_model` times fp32 against int8 on a backend and
returns the faster file: int8 pays only where the CPU has fast int8 dot products.
"""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Sequence

import numpy as np

from gatepose.errors import InputError, MissingDependencyError

__all__ = ["quantize_model", "detector_calibration", "crop_calibration", "faster_model", "int8_path", "INT8_MODES",
           "resolve_int8",
           "FLOAT_SCOPES"]


def int8_path(model: str | Path) -> Path:
    """``<stem>_int8.onnx`` next to ``model`` (the naming of :mod:`gatepose.runtime.metadata`)."""
    p = Path(model)
    return p.with_name(p.stem + "_int8.onnx")


def detector_calibration(images: Sequence[np.ndarray], input_hw: tuple[int, int]) -> list[np.ndarray]:
    """(1, 3, H, W) float32 network inputs of BGR ``images``, letterboxed as the detector does."""
    from gatepose.runtime.letterbox import letterbox, to_input_tensor

    return [to_input_tensor(letterbox(im, input_hw)[0], np.float32) for im in images]


def crop_calibration(images: Sequence[np.ndarray], corners_px: Sequence[np.ndarray], crop_px: int,
                     shift_px: float = 6.0, seed: int = 0) -> list[np.ndarray]:
    """(n, 3, S, S) float32 crop batches, one per image, around its corners (k, 4, 2) px,
    shifted by N(0, ``shift_px``) like the network's coarse corners."""
    from gatepose.runtime.refine.crop import corner_crops

    rng = np.random.default_rng(seed)
    out = []
    for im, c in zip(images, corners_px):
        c = np.asarray(c, float).reshape(-1, 4, 2)
        if len(c) == 0:
            continue
        pts = c.reshape(-1, 2) + rng.normal(0, shift_px, (c.size // 2, 2))
        crops, _ = corner_crops(im, pts, np.tile(np.arange(4), len(c)), crop_px)
        out.append(np.ascontiguousarray(crops.transpose(0, 3, 1, 2), dtype=np.float32) / np.float32(255.0))
    return out


#: Convolutions kept float by name: the detector's DFL (fixed 0..15 weights on a softmax) and
#: the pose head's keypoint branch (Ultralytics' ``Pose.cv4``): int8 there cost 1.3 mAP50-95
#: points at sigma 0.025 on the test flights, float there costs nothing measurable.
FLOAT_SCOPES = ("dfl/conv/Conv", "/cv4.")


def _excluded_nodes(model_path: Path, linear_outputs: bool = True) -> list[str]:
    """Convolutions kept float: those named in :data:`FLOAT_SCOPES` and, with
    ``linear_outputs``, every convolution no activation follows (the raw head outputs:
    box distributions, class logits, the crop model's heatmap), where 8 bits over the
    whole range cost the corners most."""
    import onnx

    graph = onnx.load(str(model_path), load_external_data=False).graph
    users: dict[str, list[str]] = {}
    for n in graph.node:
        for i in n.input:
            users.setdefault(i, []).append(n.op_type)
    out = []
    for n in graph.node:
        if n.op_type != "Conv":
            continue
        after = users.get(n.output[0], [])
        linear = not any(u in ("Sigmoid", "Relu", "Mul", "LeakyRelu", "HardSwish") for u in after)
        if any(k in n.name for k in FLOAT_SCOPES) or (linear_outputs and linear):
            out.append(n.name)
    return out


def quantize_model(model: str | Path, batches: Sequence[np.ndarray], out: str | Path | None = None,
                   linear_outputs_float: bool = True) -> Path:
    """Write an int8 (QDQ) copy of the fp32 ``.onnx`` ``model`` calibrated on ``batches``.

    Args:
        model: fp32 ONNX (the detector or the crop model).
        batches: inputs the model sees in use (:func:`detector_calibration`,
            :func:`crop_calibration`); dozens of images are enough for min/max.
        out: output ``.onnx`` (default :func:`int8_path`); its sidecar ``.json`` is the
            fp32 model's with ``precision: int8`` and the calibration size.
        linear_outputs_float: keep the convolutions without an activation after them float
            (:func:`_excluded_nodes`).

    Returns:
        The written path.
    """
    try:
        import onnxruntime as ort
        from onnxruntime.quantization import (CalibrationDataReader, CalibrationMethod, QuantFormat, QuantType,
                                              quantize_static)
        from onnxruntime.quantization.shape_inference import quant_pre_process
    except ImportError as e:  # pragma: no cover - onnxruntime is a core dependency
        raise MissingDependencyError(f"int8 quantisation needs onnxruntime.quantization ({e})") from None
    src = Path(model)
    if not src.is_file() or src.suffix != ".onnx":
        raise InputError(f"{src}: an fp32 .onnx model is needed to quantise")
    if not batches:
        raise InputError("no calibration data")
    dst = Path(out) if out is not None else int8_path(src)
    name = ort.InferenceSession(str(src), providers=["CPUExecutionProvider"]).get_inputs()[0].name

    class Reader(CalibrationDataReader):
        def __init__(self):
            self._it = iter(batches)

        def get_next(self):
            x = next(self._it, None)
            return None if x is None else {name: x}

    tmp = dst.with_name(dst.stem + ".pre.onnx")
    dst.parent.mkdir(parents=True, exist_ok=True)
    try:
        quant_pre_process(str(src), str(tmp), skip_symbolic_shape=True)
        quantize_static(str(tmp), str(dst), Reader(), quant_format=QuantFormat.QDQ, per_channel=True,
                        activation_type=QuantType.QUInt8, weight_type=QuantType.QInt8,
                        op_types_to_quantize=["Conv"],
                        nodes_to_exclude=_excluded_nodes(tmp, linear_outputs_float),
                        calibrate_method=CalibrationMethod.MinMax)
    finally:
        tmp.unlink(missing_ok=True)
    _write_sidecar(src, dst, len(batches))
    return dst


def _write_sidecar(src: Path, dst: Path, n: int) -> None:
    from gatepose.atomic import atomic_write_text

    side = src.with_name(src.name + ".json")
    meta = json.loads(side.read_text()) if side.is_file() else {}
    meta.update(precision="int8", quantized_from=src.name, calibration_batches=int(n),
                quantization="onnxruntime static QDQ, per-channel int8 weights, uint8 activations, Conv only",
                float_convs=_excluded_nodes(src))
    atomic_write_text(dst.with_name(dst.name + ".json"), json.dumps(meta, indent=2) + "\n")


def _interleaved_median_ms(paths: Sequence[Path], backend: str, x: np.ndarray, threads: int, n: int) -> list[float]:
    """Median latency (ms) of each model in ``paths`` over ``n`` rounds that run them in
    turn (ABBA order), so a drift of the machine (clock, a neighbour's load) hits both alike;
    timed in blocks, one model after the other, the choice flipped between runs on a
    2-core machine (docs/results.md, "int8 auto")."""
    from gatepose.runtime.backends import open_backend

    runners = [open_backend(p, backend, threads=threads) for p in paths]
    for b in runners:
        for _ in range(3):
            b.run(x)
    ms: list[list[float]] = [[] for _ in runners]
    for i in range(n):
        order = range(len(runners)) if i % 2 == 0 else reversed(range(len(runners)))
        for k in order:
            t = time.perf_counter()
            runners[k].run(x)
            ms[k].append((time.perf_counter() - t) * 1e3)
    return [float(np.median(m)) for m in ms]


def faster_model(fp32: str | Path, int8: str | Path, backend: str, x: np.ndarray, threads: int = 2,
                 runs: int = 30, min_gain: float = 1.1) -> tuple[Path, dict]:
    """The int8 model where it runs at least ``min_gain`` x faster than fp32 on ``backend``
    for input ``x`` (else fp32), and both median latencies (ms) over ``runs`` interleaved rounds."""
    t32, t8 = _interleaved_median_ms([Path(fp32), Path(int8)], backend, x, threads, runs)
    pick = Path(int8) if t32 / t8 >= min_gain else Path(fp32)
    return pick, {"fp32_ms": t32, "int8_ms": t8, "speedup": t32 / t8, "chosen": pick.name}


#: ``detector.int8``: ``off`` (the model as given), ``on`` (its ``<stem>_int8.onnx``),
#: ``auto`` (that file where it runs faster here, :func:`faster_model`).
INT8_MODES = ("off", "auto", "on")


def resolve_int8(model: str | Path, mode: str, backend: str | None, input_hw: tuple[int, int],
                 threads: int = 2, batch: int = 1, setting: str = "detector.int8") -> tuple[Path, str]:
    """The model file ``mode`` asks for, and a one-line note of the choice.

    ``on``: the int8 copy beside ``model`` (:func:`int8_path`, as ``gatepose bench int8``
    names it; InputError naming it when absent). ``auto``: that copy where it runs at least
    1.1 x faster than ``model`` on ``backend`` (None: ``ort``) for a (``batch``, 3,
    *input_hw*) input (30 interleaved timed runs each), else ``model``; without the copy, ``model``.
    Outputs then depend on the machine, so ``auto`` is opt-in. ``setting``: the config field
    an error names (``detector.int8``, ``refine.crop_int8``)."""
    src = Path(model)
    if mode not in INT8_MODES:
        from gatepose.errors import ConfigError

        raise ConfigError(f"{setting} must be one of {list(INT8_MODES)}, got {mode!r}")
    q = int8_path(src)
    if mode == "off" or src.suffix.lower() != ".onnx" or src.stem.endswith("_int8"):
        return src, ""
    if not q.is_file():
        if mode == "on":
            raise InputError(f"{q}: no int8 model beside {src.name} ({setting} on): `gatepose bench int8 --out DIR` "
                             f"writes it to DIR; copy {src.name} (+ .json) there and pass that copy")
        return src, f"int8 auto: no {q.name} beside the model, fp32"
    if mode == "on":
        return q, f"int8: {q.name}"
    x = np.zeros((int(batch), 3, *input_hw), np.float32)
    pick, t = faster_model(src, q, backend or "ort", x, threads=threads)
    return pick, (f"int8 auto on {backend or 'ort'}: fp32 {t['fp32_ms']:.2f} ms, int8 {t['int8_ms']:.2f} ms "
                  f"-> {pick.name}")
