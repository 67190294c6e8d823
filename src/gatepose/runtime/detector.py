"""``GateDetector``: the gate-corner pose network without torch (ONNX Runtime or OpenVINO).

Pipeline per image, each step a public method so the speed benchmark can time it:

1. :meth:`GateDetector.preprocess`: letterbox to the network input (Ultralytics' predict
   geometry, pad 114), BGR -> RGB, HWC -> CHW, /255.
2. :meth:`GateDetector.infer`: the backend; raw output (B, 4 + nc + 3K, N): rows 0-3 box
   ``cx, cy, w, h`` in input pixels, then ``nc`` class scores after the sigmoid, then
   ``x, y, visibility`` per keypoint (visibility after the sigmoid). For the gate model
   nc = 1, K = 4: (B, 17, N), N = sum over strides 8/16/32 of (H/s)(W/s) (1029 at 224).
3. :meth:`GateDetector.postprocess`: score > ``conf``, greedy class-agnostic NMS at IoU
   ``iou`` (suppress when IoU > iou, as torchvision), at most ``max_det``, boxes and
   corners mapped back to original pixels and clipped to the image as Ultralytics does.

Corners come out in the order the model was trained with (gatepose: tl, tr, br, bl).
"""

from __future__ import annotations

from pathlib import Path
from typing import Sequence

import numpy as np

from gatepose.containers import Detection
from gatepose.errors import ConfigError, InputError
from gatepose.runtime.backends import open_backend, resolve_backend, resolve_model_file
from gatepose.runtime.metadata import read_metadata
from gatepose.runtime.letterbox import (LetterboxParams, boxes_to_original, letterbox,
                                        letterbox_params, points_to_original, to_input_tensor)

__all__ = ["GateDetector", "decode_pose_output", "nms_xyxy", "DEFAULT_CONF", "DEFAULT_IOU", "DEFAULT_THREADS"]

DEFAULT_CONF = 0.25  # Ultralytics' predict default
DEFAULT_IOU = 0.7    # Ultralytics' NMS default
DEFAULT_THREADS = 2  # the target machine's cores


def nms_xyxy(boxes_xyxy: np.ndarray, scores: np.ndarray, iou: float) -> np.ndarray:
    """Greedy NMS (torchvision semantics): indices kept, highest score first.

    Args:
        boxes_xyxy: (N, 4) boxes x1, y1, x2, y2.
        scores: (N,) scores.
        iou: a box is dropped when its IoU with a kept, higher-scored box is > ``iou``.
    """
    n = boxes_xyxy.shape[0]
    if n == 0:
        return np.zeros(0, dtype=np.int64)
    order = np.argsort(-scores, kind="stable")
    b = boxes_xyxy[order].astype(np.float64)
    area = (b[:, 2] - b[:, 0]) * (b[:, 3] - b[:, 1])
    keep = []
    if n <= 2048:
        # one IoU matrix, then a greedy pass that only touches numpy for kept boxes
        xx1 = np.maximum(b[:, None, 0], b[None, :, 0])
        yy1 = np.maximum(b[:, None, 1], b[None, :, 1])
        xx2 = np.minimum(b[:, None, 2], b[None, :, 2])
        yy2 = np.minimum(b[:, None, 3], b[None, :, 3])
        inter = np.clip(xx2 - xx1, 0, None) * np.clip(yy2 - yy1, 0, None)
        union = area[:, None] + area[None, :] - inter
        with np.errstate(divide="ignore", invalid="ignore"):
            over = np.where(union > 0, inter / union, 0.0) > iou
        alive = np.ones(n, dtype=bool)
        for i in range(n):
            if alive[i]:
                keep.append(i)
                alive[i + 1:] &= ~over[i, i + 1:]
        return order[np.array(keep, dtype=np.int64)]
    alive = np.ones(n, dtype=bool)
    for i in range(n):
        if not alive[i]:
            continue
        keep.append(i)
        rest = np.nonzero(alive[i + 1:])[0] + i + 1
        if rest.size == 0:
            break
        xx1 = np.maximum(b[i, 0], b[rest, 0])
        yy1 = np.maximum(b[i, 1], b[rest, 1])
        xx2 = np.minimum(b[i, 2], b[rest, 2])
        yy2 = np.minimum(b[i, 3], b[rest, 3])
        inter = np.clip(xx2 - xx1, 0, None) * np.clip(yy2 - yy1, 0, None)
        union = area[i] + area[rest] - inter
        with np.errstate(divide="ignore", invalid="ignore"):
            ov = np.where(union > 0, inter / union, 0.0)
        alive[rest[ov > iou]] = False
    return order[np.array(keep, dtype=np.int64)]


def decode_pose_output(raw: np.ndarray, nc: int, nkpt: int, kdim: int = 3, conf: float = DEFAULT_CONF,
                       iou: float = DEFAULT_IOU, max_det: int = 300) -> dict[str, np.ndarray]:
    """Decode one image's raw head output (C, N) into NMS-filtered detections (input pixels).

    Returns a dict of arrays: ``box_xyxy`` (M, 4), ``score`` (M,), ``class_id`` (M,),
    ``kpts`` (M, nkpt, kdim) with x, y in input pixels (and visibility if kdim == 3).
    """
    if raw.ndim != 2 or raw.shape[0] != 4 + nc + nkpt * kdim:
        raise ValueError(f"raw output must be (4 + {nc} + {nkpt}*{kdim}, N), got {raw.shape}")
    cls = raw[4:4 + nc]
    score_all = cls.max(axis=0) if nc > 1 else cls[0]
    idx = np.nonzero(score_all > conf)[0]
    m = idx.size
    if m == 0:
        return {"box_xyxy": np.zeros((0, 4)), "score": np.zeros(0), "class_id": np.zeros(0, int),
                "kpts": np.zeros((0, nkpt, kdim))}
    cand = raw[:, idx].T.astype(np.float64)  # (m, C)
    xywh = cand[:, :4]
    boxes = np.empty_like(xywh)
    boxes[:, :2] = xywh[:, :2] - xywh[:, 2:] / 2
    boxes[:, 2:] = xywh[:, :2] + xywh[:, 2:] / 2
    score = score_all[idx].astype(np.float64)
    class_id = cand[:, 4:4 + nc].argmax(axis=1) if nc > 1 else np.zeros(m, int)
    keep = nms_xyxy(boxes, score, iou)[:max_det]  # class-agnostic
    kpts = cand[keep, 4 + nc:].reshape(-1, nkpt, kdim)
    return {"box_xyxy": boxes[keep], "score": score[keep], "class_id": class_id[keep],
            "kpts": kpts}


class GateDetector:
    """Gate corner detector on an exported model, torch-free.

    Args:
        model_path: ``.onnx``, OpenVINO ``.xml`` or an OpenVINO model folder (with the
            gatepose sidecar ``<file>.json`` or Ultralytics' embedded metadata).
        backend: ``"ort"`` or ``"openvino"``; None picks from the file (.onnx -> ort).
            OpenVINO also runs a ``.onnx`` directly.
        imgsz: network input size (int or (h, w)); None reads it from the metadata. Must
            match a fixed-shape model.
        conf: minimum gate score (Ultralytics predict default 0.25).
        iou: NMS IoU threshold (Ultralytics default 0.7).
        threads: backend intra-op threads (2 = the target machine's cores).
        precision: OpenVINO ``INFERENCE_PRECISION_HINT`` (None: device default, which is
            bf16 on AMX CPUs; ``"f32"`` exact).

    :meth:`from_config` builds one from a :class:`gatepose.runtime.config.DetectorConfig`.
    Class attributes (set on an instance to change them): ``max_det``, the most
    detections kept per image (Ultralytics' 300); ``clip_corners``, clip corners to the
    image like Ultralytics (True, for parity).

    ``detect(image_bgr (h, w, 3) uint8) -> list[Detection]`` in original-image pixels;
    ``detect_batch(images) -> list[list[Detection]]``; ``metadata`` dict.
    """

    max_det: int = 300
    clip_corners: bool = True

    def __init__(self, model_path: str | Path, backend: str | None = None,
                 imgsz: int | tuple[int, int] | None = None, conf: float = DEFAULT_CONF, iou: float = DEFAULT_IOU,
                 threads: int = DEFAULT_THREADS, precision: str | None = None):
        if not 0.0 <= conf <= 1.0:
            raise ConfigError(f"conf must be in [0, 1], got {conf}")
        if not 0.0 <= iou <= 1.0:
            raise ConfigError(f"iou must be in [0, 1], got {iou}")
        self.model_path = Path(model_path)
        self.backend_name = resolve_backend(model_path, backend)
        self.metadata = read_metadata(model_path)
        self.backend = open_backend(model_path, self.backend_name, threads=threads,
                                    precision=precision)
        kpt_shape = self.metadata.get("kpt_shape") or [4, 3]
        self.nkpt, self.kdim = int(kpt_shape[0]), int(kpt_shape[1])
        names = self.metadata.get("names") or {0: "gate"}
        self.names = {int(k): v for k, v in names.items()}
        self.nc = len(self.names)
        self._check_shapes()
        self.input_hw = self._input_hw(imgsz)
        self.conf, self.iou = float(conf), float(iou)

    @classmethod
    def from_config(cls, model_path: str | Path, config, precision: str | None = None) -> "GateDetector":
        """A detector on ``model_path`` with a :class:`gatepose.runtime.config.DetectorConfig`'s
        backend, imgsz, conf, iou and threads (its ``kpt_conf`` is PnP's, not the detector's)."""
        return cls(model_path, backend=config.backend, imgsz=config.imgsz, conf=config.conf, iou=config.iou,
                   threads=config.threads, precision=precision)

    def _check_shapes(self) -> None:
        """InputError naming the file when its input is not (B, 3, H, W) or its output not
        the pose head (B, 4 + nc + K * kdim, N): e.g. the crop model passed as the detector."""
        def fmt(shape):
            return "(" + ", ".join("?" if v is None else str(v) for v in shape) + ")"

        inp = tuple(getattr(self.backend, "input_shape", (None, 3, None, None)))
        out = tuple(getattr(self.backend, "output_shape", (None, None, None)))
        want_c = 4 + self.nc + self.nkpt * self.kdim
        expected = (f"a gate detector needs input (B, 3, H, W) and output "
                    f"(B, 4 + {self.nc} + {self.nkpt}*{self.kdim} = {want_c}, N)")
        if len(out) == 2 and out[-1] in (4, None):
            raise InputError(f"{self.model_path}: looks like a crop model (input {fmt(inp)}, "
                             f"output {fmt(out)}), not a detector; pass it as --crop-model")
        if len(inp) == 4 and inp[1] not in (3, None):
            raise InputError(f"{self.model_path}: model input {fmt(inp)} has {inp[1]} channels; "
                             f"{expected}")
        if len(out) != 3 or out[1] not in (want_c, None):
            raise InputError(f"{self.model_path}: model output {fmt(out)} is not a pose head; "
                             f"{expected}")

    def _input_hw(self, imgsz) -> tuple[int, int]:
        fixed = self.backend.input_hw
        meta = self.metadata.get("imgsz")
        want = None
        if imgsz is not None:
            want = (int(imgsz), int(imgsz)) if isinstance(imgsz, (int, np.integer)) else tuple(map(int, imgsz))
        if fixed is not None:
            if want is not None and tuple(want) != tuple(fixed):
                raise ConfigError(f"{self.model_path}: model input is fixed at {fixed[0]}x{fixed[1]}, "
                                  f"imgsz {want[0]}x{want[1]} requested")
            return tuple(fixed)
        if want is not None:
            return want
        if meta:
            return (int(meta[0]), int(meta[1]))
        raise ConfigError(f"{self.model_path}: dynamic input size and no imgsz in metadata; pass imgsz")

    # ------------------------------------------------------------ stages
    def preprocess(self, image_bgr: np.ndarray) -> tuple[np.ndarray, LetterboxParams]:
        """(h, w, 3) uint8 BGR -> ((1, 3, H, W) network input, LetterboxParams)."""
        if not isinstance(image_bgr, np.ndarray) or image_bgr.ndim != 3 or image_bgr.shape[2] != 3:
            shape = getattr(image_bgr, "shape", None)
            raise InputError(f"image must be an (h, w, 3) uint8 BGR array, got shape {shape}")
        if image_bgr.dtype != np.uint8:
            raise InputError(f"image must be uint8, got {image_bgr.dtype}")
        lb, params = letterbox(image_bgr, self.input_hw)  # fresh buffers: thread-safe
        return to_input_tensor(lb, self.backend.input_dtype), params

    def infer(self, x: np.ndarray) -> np.ndarray:
        """(B, 3, H, W) -> raw head output (B, 4 + nc + 3K, N) float32."""
        fixed_b = self.backend.batch
        if fixed_b is not None and x.shape[0] != fixed_b:
            if fixed_b != 1:
                raise ConfigError(f"{self.model_path}: model batch is fixed at {fixed_b}")
            return np.concatenate([self.backend.run(x[i:i + 1]) for i in range(x.shape[0])])
        return self.backend.run(x)

    def postprocess(self, raw_one: np.ndarray, params: LetterboxParams, scale: float = 1.0
                    ) -> list[Detection]:
        """One image's raw output (C, N) -> detections in original pixels, best first.

        ``scale``: original pixels per pixel of the image that was preprocessed (e.g. 2
        for a JPEG decoded at half size): ``x_orig = scale * x``, clipped to the original
        image. No half-pixel offset: a DCT-reduced decode followed by the letterbox gives
        (up to resampling) the same network input as the full-size letterbox, and the
        full-size path maps back by the overall scale alone (Ultralytics' convention).
        """
        d = decode_pose_output(raw_one, self.nc, self.nkpt, self.kdim, self.conf, self.iou,
                               self.max_det)
        if d["score"].size == 0:
            return []
        boxes = boxes_to_original(d["box_xyxy"], params)
        pts = points_to_original(d["kpts"][..., :2], params, clip=self.clip_corners)
        vis = d["kpts"][..., 2] if self.kdim == 3 else np.ones(pts.shape[:2])
        if scale != 1.0:
            h, w = params.orig_hw
            boxes = boxes * scale
            boxes[:, [0, 2]] = boxes[:, [0, 2]].clip(0, w * scale)
            boxes[:, [1, 3]] = boxes[:, [1, 3]].clip(0, h * scale)
            pts = pts * scale
            if self.clip_corners:
                pts[..., 0] = pts[..., 0].clip(0, w * scale)
                pts[..., 1] = pts[..., 1].clip(0, h * scale)
        return [Detection(boxes[i], d["score"][i], pts[i], vis[i], class_id=int(d["class_id"][i]))
                for i in range(boxes.shape[0])]

    # ------------------------------------------------------------ calls
    def detect(self, image_bgr: np.ndarray, scale: float = 1.0) -> list[Detection]:
        """Detect gates in one (h, w, 3) uint8 BGR image; detections in its pixels, best first.

        ``scale`` > 1 when ``image_bgr`` is a reduced decode of the real frame (see
        :meth:`postprocess`); detections are then in the real frame's pixels.
        """
        x, params = self.preprocess(image_bgr)
        raw = self.infer(x)
        return self.postprocess(raw[0], params, scale)

    def detect_batch(self, images_bgr: Sequence[np.ndarray]) -> list[list[Detection]]:
        """Detect in several images (any sizes); one list of detections per image."""
        if len(images_bgr) == 0:
            return []
        xs, ps = [], []
        for im in images_bgr:
            x, p = self.preprocess(im)
            xs.append(x)
            ps.append(p)
        raw = self.infer(np.concatenate(xs))
        return [self.postprocess(raw[i], ps[i]) for i in range(len(ps))]

    def warmup(self, n: int = 3) -> None:
        """Run ``n`` inferences on a grey image (first calls allocate and JIT)."""
        x = np.full((1, 3, *self.input_hw), 114 / 255, self.backend.input_dtype)
        for _ in range(n):
            self.infer(x)

    def describe(self) -> dict:
        """Backend, precision (``int8`` for a quantised model, by its sidecar), threads,
        input size and model file (for reports)."""
        d = {**self.backend.describe(), "imgsz": list(self.input_hw), "conf": self.conf,
             "iou": self.iou, "model_file": str(resolve_model_file(self.model_path))}
        if self.metadata.get("precision") == "int8":
            d["precision"] = "int8"
        return d

    def letterbox_params(self, image_hw: tuple[int, int]) -> LetterboxParams:
        """Letterbox geometry this detector uses for an image of ``image_hw`` (h, w)."""
        return letterbox_params(image_hw, self.input_hw)

    def __repr__(self) -> str:
        h, w = self.input_hw
        return f"GateDetector({self.model_path.name}, {self.backend_name}, {h}x{w}, conf={self.conf})"
