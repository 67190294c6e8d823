"""Learned corner refinement: a small top-down crop model on the full-resolution image.

The network sees the frame at 224 px, so its corners are ~3 px coarse, and the edge
refinement (:mod:`gatepose.runtime.refine.edge`) needs clean, straight edges near each corner.
This stage, the thesis' top-down idea (its labels came from RTMPose on crops), cuts a
``crop_px`` square of the full-resolution image around every coarse corner and lets a
small CNN place the corner in it (soft-argmax of a heatmap, so the output is already a
sub-pixel position). Torch-free: the model is an ONNX file run by ONNX Runtime (exact) or
OpenVINO (``backend="openvino"``: bf16 on CPUs with AMX, ~2.5x faster, corners within
0.07 px of ONNX Runtime's); :mod:`gatepose.train.crop_model` trains and exports it.

Every corner is shown to the network as a top-left corner: the crop of tr is mirrored
left-right, br both ways, bl top-bottom (the opening then always lies to the lower
right). The flips are exact, so one network serves all four corners.

Model file contract: input ``crops`` (N, 3, S, S) float32 BGR / 255, output ``corner``
(N, 3) or (N, 4): the corner's (u, v) in crop pixels (pixel centres at integers), the
spread (px, the heatmap's standard deviation: small = confident) and, from the models of
2026-12-17 on, a learned quality (the probability that the corner is within ~2 px of the
truth; trained on crops with no corner and occluded ones too). A JSON sidecar
``<model>.json`` holds ``crop_px`` and the training record.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from gatepose.containers import Detection
from gatepose.gate import CORNER_NAMES, GateModel
from gatepose.errors import ConfigError, InputError
from gatepose.runtime.metadata import CROP_MODEL, PACKAGE_MODEL_DIR, shipped_model

__all__ = ["CropRefineConfig", "CropRefiner", "PREDICTED_QUALITY", "corner_confidence", "corner_crops", "crop_flips",
           "crop_input", "to_crop", "uncrop", "DEFAULT_CROP_MODEL"]

#: The committed crop model as package data (models/README.md); :class:`CropRefiner`
#: looks it up with :func:`gatepose.runtime.metadata.shipped_model` (``$GATEPOSE_MODEL_DIR`` first).
DEFAULT_CROP_MODEL = PACKAGE_MODEL_DIR / CROP_MODEL

# (flip x, flip y) per corner tl, tr, br, bl: each looks like a top-left corner after it.
_FLIPS = np.array([[name[1] == "r", name[0] == "b"] for name in CORNER_NAMES])


def crop_flips(corner_index: np.ndarray) -> np.ndarray:
    """(N, 2) bool (flip x, flip y) that shows corner ``corner_index`` (N,) in 0..3 as a tl."""
    return _FLIPS[np.asarray(corner_index, dtype=int) % 4]


def _crop_frame(image: np.ndarray, centres_px: np.ndarray, crop_px: int) -> tuple[np.ndarray, np.ndarray]:
    """``(image (H, W, 3), origin (N, 2) int)`` of :func:`corner_crops`: the image checked (a
    grey one repeated to 3 channels) and every crop's top-left pixel before flipping."""
    img = np.asarray(image)
    if img.ndim == 2:
        img = np.repeat(img[:, :, None], 3, axis=2)
    if img.ndim != 3 or img.shape[2] < 3:
        raise ValueError(f"image must be (H, W, 3) or (H, W), got {img.shape}")
    img = img[:, :, :3]
    S = int(crop_px)
    c = np.asarray(centres_px, dtype=float).reshape(-1, 2)
    H, W = img.shape[:2]
    origin = np.round(np.nan_to_num(c, nan=-1e6)).astype(np.int64) - S // 2
    return img, np.clip(origin, -10 * S, np.array([W, H]) + 10 * S)


def _crop_windows(shape: tuple, origin: np.ndarray, corner_index: np.ndarray, S: int):
    """Per crop ``(image rows, image cols, crop rows, crop cols, flip x, flip y)`` as slices:
    the part of the ``S`` x ``S`` window at ``origin`` inside an image of ``shape`` and where it
    lands in the crop after the flip (None where the window misses the image)."""
    H, W = shape[:2]
    for (x0, y0), (fx, fy) in zip(origin.tolist(), crop_flips(corner_index).tolist()):
        xa, ya, xb, yb = max(x0, 0), max(y0, 0), min(x0 + S, W), min(y0 + S, H)
        if not (xa < xb and ya < yb):
            yield None
            continue
        c0, c1, r0, r1 = xa - x0, xb - x0, ya - y0, yb - y0
        if fx:
            c0, c1 = S - c1, S - c0
        if fy:
            r0, r1 = S - r1, S - r0
        yield slice(ya, yb), slice(xa, xb), slice(r0, r1), slice(c0, c1), fx, fy


def corner_crops(image: np.ndarray, centres_px: np.ndarray, corner_index: np.ndarray,
                 crop_px: int) -> tuple[np.ndarray, np.ndarray]:
    """Square crops around points, flipped so each corner looks like a top-left one.

    Args:
        image: (H, W, 3) uint8 BGR (or (H, W) grey, repeated to 3 channels).
        centres_px: (N, 2) pixel positions (x, y) the crops are centred on (rounded).
        corner_index: (N,) 0..3 = tl, tr, br, bl (which flip each crop gets).
        crop_px: side S of the crops (even).

    Returns:
        ``crops`` (N, S, S, 3) uint8 (zeros outside the image) and ``origin`` (N, 2) int:
        the image pixel of crop pixel (0, 0) before flipping. A crop point (u, v) after the
        flip is image point ``origin + (S - 1 - u if flip x else u, ...)``.
    """
    return _cut(image, centres_px, corner_index, crop_px, channels_first=False)


def crop_input(image: np.ndarray, centres_px: np.ndarray, corner_index: np.ndarray,
               crop_px: int) -> tuple[np.ndarray, np.ndarray]:
    """The crop model's input for :func:`corner_crops`' crops: ``(x (N, 3, S, S) float32, origin
    (N, 2) int)``, ``x`` the crops as NCHW BGR / 255, bit for bit: each crop is written flipped
    and channel-first into one uint8 block (no flip of a whole crop, no transposed float
    copy), converted and divided in place."""
    x8, origin = _cut(image, centres_px, corner_index, crop_px, channels_first=True)
    x = x8.astype(np.float32)
    np.divide(x, np.float32(255.0), out=x)
    return x, origin


def _cut(image, centres_px, corner_index, crop_px: int, channels_first: bool) -> tuple[np.ndarray, np.ndarray]:
    """The uint8 crops of :func:`corner_crops` ((N, S, S, 3), or (N, 3, S, S) with
    ``channels_first``), each window written flipped straight into its place, and the origins."""
    img, origin = _crop_frame(image, centres_px, crop_px)
    S = int(crop_px)
    out = np.zeros((len(origin), 3, S, S) if channels_first else (len(origin), S, S, 3), dtype=np.uint8)
    for i, win in enumerate(_crop_windows(img.shape, origin, corner_index, S)):
        if win is not None:
            rows, cols, r, c, fx, fy = win
            part = img[rows, cols][::-1 if fy else 1, ::-1 if fx else 1]
            if channels_first:
                out[i, :, r, c] = part.transpose(2, 0, 1)
            else:
                out[i, r, c] = part
    return out, origin


def _flip_uv(uv: np.ndarray, corner_index: np.ndarray, crop_px: int) -> np.ndarray:
    """Crop coordinates (N, 2) mirrored as corner ``corner_index``'s crop is (its own inverse)."""
    uv = np.asarray(uv, dtype=float).reshape(-1, 2)
    return np.where(crop_flips(corner_index), crop_px - 1 - uv, uv)


def uncrop(uv: np.ndarray, origin: np.ndarray, corner_index: np.ndarray, crop_px: int) -> np.ndarray:
    """Crop coordinates (N, 2) after the flip -> image pixels (N, 2) (inverse of :func:`to_crop`)."""
    return _flip_uv(uv, corner_index, crop_px) + np.asarray(origin, dtype=float)


def to_crop(points_px: np.ndarray, origin: np.ndarray, corner_index: np.ndarray, crop_px: int) -> np.ndarray:
    """Image pixels (N, 2) -> coordinates (N, 2) in the flipped crops of :func:`corner_crops`."""
    return _flip_uv(np.asarray(points_px, dtype=float) - np.asarray(origin, dtype=float), corner_index, crop_px)


def _in_image(points_px: np.ndarray, width: int, height: int) -> np.ndarray:
    """(...,) True where ``points_px`` (..., 2) lie on the image's pixel centres' span."""
    x, y = points_px[..., 0], points_px[..., 1]
    return (x >= 0) & (x <= width - 1) & (y >= 0) & (y <= height - 1)


def gate_span_x(corners_px: np.ndarray, visible: np.ndarray | None = None) -> np.ndarray:
    """(D,) extent in x (px) of each gate's finite corners ``corners_px`` (D, 4, 2), only
    those with ``visible`` (D, 4) > 0 when given; +inf for a gate with none (never small).
    The gates under :attr:`CropRefineConfig.zoom_below_px` are the ones enlarged, at
    inference and in training (:mod:`gatepose.train.crop_patches`)."""
    x = np.asarray(corners_px, dtype=float).reshape(-1, 4, 2)[..., 0]
    keep = np.isfinite(x)
    if visible is not None:
        keep &= np.asarray(visible).reshape(-1, 4) > 0
    span = np.where(keep, x, -np.inf).max(axis=1) - np.where(keep, x, np.inf).min(axis=1)
    return np.where(keep.any(axis=1), span, np.inf)


def zoomed_px(points_px: np.ndarray, zoom: float) -> np.ndarray:
    """``points_px`` (..., 2) in the image enlarged ``zoom`` x by ``cv2.resize`` (pixel
    centres at integers: ``(p + 0.5) * zoom - 0.5``)."""
    return (np.asarray(points_px, dtype=float) + 0.5) * zoom - 0.5


def corner_confidence(corner_quality: np.ndarray) -> float:
    """The geometric mean of the placed corners' quality (``corner_quality`` (4,); 0 or NaN
    = not placed, left out); 1.0 when no corner was placed."""
    q = np.asarray(corner_quality, dtype=float)
    q = q[np.isfinite(q) & (q > 0)]
    return float(np.exp(np.mean(np.log(q)))) if q.size else 1.0


#: The :class:`CropRefineConfig` fields a crop model's sidecar may set (``inference``): each
#: one's value when neither sets it, its check, and what the error says it must be.
SIDECAR_SETTINGS = {"zoom_below_px": (0.0, lambda v: isinstance(v, (int, float)) and v >= 0, "a number >= 0"),
                    "looks": (1, lambda v: not isinstance(v, bool) and v in (1, 2), "1 or 2"),
                    "rescore": (False, lambda v: isinstance(v, bool), "true or false")}


#: Crop-centre offsets (px, x y) per :attr:`CropRefineConfig.tta`: 2 = the crop one pixel
#: right (what the left-right mirrored image gives), 4 = the 2 x 2 pixel grid.
TTA_OFFSETS_PX = {1: ((0, 0),), 2: ((0, 0), (1, 0)), 4: ((0, 0), (1, 0), (0, 1), (1, 1))}


@dataclass(frozen=True)
class CropRefineConfig:
    """When the crop model's corner is used.

    Attributes:
        max_shift_px: a corner moves at most this far from the network's (else coarse kept);
            32 = half the crop: the models trained on the network's own corners bring
            back corners the network put 20-30 px off (16 for the 2026-12-14 model).
        max_spread_px: for a model without a learned quality (3 outputs, the 2026-12-14
            model): the heatmap's spread must be under this (else coarse kept).
        min_quality: for a model with a learned quality (4 outputs): it must be at least
            this (else coarse kept); it is then the corner's ``corner_quality``. Low,
            because a corner the model doubts is still nearer than the network's on
            average (training flight 03a: 0.05 gave mAP50-95 64.6, 0.3 62.8, 0.5 61.3).
        min_corner_conf: corners whose pose-head visibility score is below this keep
            their coarse position (outside the image, occluded).
        complete: a gate with exactly three placed corners gets its fourth predicted from
            them (:mod:`gatepose.runtime.refine.complete`, P3P on the gate's square) and the crop
            model looks again there. Off by default: measured without a net gain on the
            benchmark (docs/refinement.md); needs the refiner's ``camera``.
        complete_max_shift_px: the second look may move at most this far from the prediction.
        complete_fallback: where the second look fails: ``"prediction"`` (the predicted
            corner, quality :data:`PREDICTED_QUALITY`) or ``"coarse"`` (the network's).
        tta: test-time augmentation, crops per corner (1, 2 or 4; see :data:`TTA_OFFSETS_PX`):
            the answers, each mapped back to the image, are averaged (position, spread,
            quality). A flipped image is no new view for a model that sees every corner
            mirrored to a top-left one: it is the same crop one pixel over, so the views
            are the crops at the 2 or 2 x 2 whole-pixel offsets (the image mirrored
            left-right, and top-bottom). Costs ``tta`` x the crop model's time; measured
            on real images in docs/results.md (off by default).
        zoom_below_px: gates whose corners span less than this in x (image px) are
            refined on the image around them enlarged ``zoom`` x (bilinear), so the crop
            window holds one corner of a small gate, not half the gate and its checker
            border; 0 turns it off; None (default): the crop model's own setting, its
            sidecar's ``inference.zoom_below_px`` (``gatepose finetune`` writes 60 for the
            crop models it trains on a few real images), else 0. The shift limit then
            applies in the enlarged crop's pixels. Measured in docs/results.md ("Small
            gates enlarged"): it helps crop models fine-tuned on a few real images, and
            costs the shipped (simulation-trained) one 1.4 points on the test flights.
        zoom: the enlargement of those gates (> 1).
        rescore: a refined gate's ``score`` becomes the detector's score times the
            geometric mean of the learned quality of the corners the crop model placed
            (corners it did not place do not count, nor corners completion predicts; a gate
            with none keeps its score: counting the corners it looked at and rejected at
            ``min_quality`` instead cost the test flights 0.9 points), so
            a gate whose corners the model doubts ranks below one it is sure of, as
            top-down keypoint estimators rescore their boxes. Only for models with a
            learned quality. None (default): the crop model's own setting, its sidecar's
            ``inference.rescore`` (``gatepose finetune`` writes true), else off. Measured
            in docs/results.md ("Gates ranked by their corners, and a second look"): +0.6
            / +4.2 points on the real folds with their fine-tuned crop models, +4.1 on the
            test flights with the shipped one, but -8.5 zero-shot on the real venue, whose
            corners the shipped model's quality does not know, so it stays off there (its
            sidecar has no setting).
        looks: 2 = a second look at each placed corner with the crop centred on the first
            answer, the corner then the mean of the two answers where both pass (twice the
            crop model's time); 1 = one look. None (default): the crop model's sidecar's
            ``inference.looks`` (``gatepose finetune`` writes 2), else 1. Measured in
            docs/results.md ("Gates ranked by their corners, and a second look"): +1.7 /
            +1.0 points on the real folds with their fine-tuned crop models, +0.1 on the
            test flights with the shipped one.
    """

    max_shift_px: float = 32.0
    max_spread_px: float = 6.0
    min_quality: float = 0.05
    min_corner_conf: float = 0.3
    complete: bool = False
    complete_max_shift_px: float = 8.0
    complete_fallback: str = "prediction"
    tta: int = 1
    zoom_below_px: float | None = None
    zoom: float = 2.0
    rescore: bool | None = None
    looks: int | None = None

    def __post_init__(self) -> None:
        if self.looks is not None and (isinstance(self.looks, bool) or self.looks not in (1, 2)):
            raise ConfigError(f"looks must be 1 or 2 (crop-model looks per corner), got {self.looks!r}")
        if self.rescore is not None and not isinstance(self.rescore, bool):
            raise ConfigError(f"rescore must be true or false, got {self.rescore!r}")
        if not ((self.zoom_below_px is None or self.zoom_below_px >= 0) and self.zoom > 1):
            raise ConfigError(f"zoom_below_px must be >= 0 and zoom > 1, got {self.zoom_below_px!r}, {self.zoom!r}")
        if self.tta not in TTA_OFFSETS_PX:
            raise ConfigError(f"tta must be one of {sorted(TTA_OFFSETS_PX)} (crops per corner), got {self.tta!r}")
        if self.complete_fallback not in ("prediction", "coarse"):
            raise ConfigError(f"complete_fallback must be 'prediction' or 'coarse', got {self.complete_fallback!r}")


#: ``corner_quality`` of a corner predicted from the gate's other three (not seen itself).
PREDICTED_QUALITY = 1e-3


class CropRefiner:
    """The crop model behind an inference backend: ``refine(image, detections) -> detections``.

    Args:
        model: the ``.onnx`` file (default: the shipped one, ``shipped_model(CROP_MODEL)``).
        threads: intra-op threads (2: the target machine's cores).
        config: :class:`CropRefineConfig`.
        backend: ``"ort"`` (default) or ``"openvino"`` (:mod:`gatepose.runtime.backends`).
        precision: OpenVINO precision hint (None: its default, bf16 on AMX CPUs; ``"f32"``).
    """

    def __init__(self, model: str | Path | None = None, threads: int = 2, config: CropRefineConfig | None = None,
                 backend: str | None = None, precision: str | None = None, camera=None, gate_model=None):
        from gatepose.runtime.backends import open_backend

        path = Path(model) if model is not None else shipped_model(CROP_MODEL)
        if not path.is_file():
            raise InputError(f"{path}: crop model not found (train one: gatepose train-crop)")
        meta_path = path.with_suffix(path.suffix + ".json")
        self.metadata = json.loads(meta_path.read_text()) if meta_path.is_file() else {}
        self.backend = open_backend(path, backend or "ort", threads=threads, precision=precision)
        hw = self.backend.input_hw
        self.crop_px = int(self.metadata.get("crop_px") or (hw[0] if hw else 64))
        self.has_quality = len(self.metadata.get("outputs", ())) > 3
        self.path = path
        self.config = config or CropRefineConfig()
        # unset in the config: the crop model's own inference settings (its sidecar), checked
        inference = self.metadata.get("inference") or {}
        chosen = {}
        for name, (default, valid, what) in SIDECAR_SETTINGS.items():
            value = getattr(self.config, name)
            if value is None:
                value = inference.get(name, default)
                if not valid(value):
                    raise InputError(f"{meta_path}: inference.{name} must be {what}, got {value!r}")
            chosen[name] = value
        self.zoom_below_px = float(chosen["zoom_below_px"])  # what refine() uses
        self.looks = int(chosen["looks"])
        self.rescore = bool(chosen["rescore"]) and self.has_quality
        # completion needs the geometry; without a camera the refiner places corners only
        self.camera = camera
        self.gate_model = gate_model or GateModel()

    def predict(self, image: np.ndarray, corners_px: np.ndarray, corner_index: np.ndarray
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
        """Crop-model corners for points ``corners_px`` (N, 2) of kinds ``corner_index`` (N,):
        ``(corners_px (N, 2), spread_px (N,), quality (N,) or None)`` in image pixels; the
        quality is None for a model without a quality output. With ``config.tta`` > 1 the
        mean over the views (one batch)."""
        offsets = np.asarray(TTA_OFFSETS_PX[self.config.tta], dtype=float)
        at = np.asarray(corners_px, dtype=float).reshape(-1, 2)
        n, m = len(at), len(offsets)
        kinds = np.tile(np.asarray(corner_index, dtype=int).reshape(-1), m)
        x, origin = crop_input(image, (at[None] + offsets[:, None]).reshape(-1, 2), kinds, self.crop_px)
        if len(x) == 0:
            return np.zeros((0, 2)), np.zeros(0), (np.zeros(0) if self.has_quality else None)
        out = np.asarray(self.backend.run(x))
        uv = uncrop(out[:, :2], origin, kinds, self.crop_px)
        spread = out[:, 2].astype(float)
        q = out[:, 3].astype(float) if out.shape[1] > 3 else None
        if m == 1:  # the mean of one view is that view
            return uv, spread, q
        return (uv.reshape(m, n, 2).mean(axis=0), spread.reshape(m, n).mean(axis=0),
                None if q is None else q.reshape(m, n).mean(axis=0))

    def _look(self, image: np.ndarray, at_px: np.ndarray, corner_index: np.ndarray, max_move_px: float):
        """The crop model at ``at_px`` (N, 2): ``(corners_px (N, 2), spread_px (N,), passes (N,)
        bool, quality (N,))``; a corner passes when it moved at most ``max_move_px`` and its
        learned quality is at least ``min_quality`` (a model without one: its spread is
        under ``max_spread_px``)."""
        pred, spread, learned = self.predict(image, at_px, corner_index)
        move = np.linalg.norm(pred - at_px, axis=1)
        passes = np.isfinite(move) & (move <= max_move_px)
        if learned is None:
            passes &= spread < self.config.max_spread_px
            quality = np.clip(1.0 - spread / self.config.max_spread_px, 1e-3, 1.0)
        else:
            passes &= learned >= self.config.min_quality
            quality = np.clip(learned, 1e-3, 1.0)
        return pred, spread, passes, quality

    def _look_zoomed(self, image: np.ndarray, at_px: np.ndarray, corner_index: np.ndarray, max_move_px: float):
        """:meth:`_look` on the part of ``image`` around ``at_px`` (N, 2) enlarged
        ``config.zoom`` x (one resize for all of them; the answers in image pixels)."""
        import cv2

        z = float(self.config.zoom)
        img = np.asarray(image)
        H, W = img.shape[:2]
        pad = self.crop_px / z + 2  # every crop window lies inside the enlarged part
        x0, y0 = (max(int(np.floor(v - pad)), 0) for v in at_px.min(axis=0))
        x1, y1 = min(int(np.ceil(at_px[:, 0].max() + pad)) + 1, W), min(int(np.ceil(at_px[:, 1].max() + pad)) + 1, H)
        big = cv2.resize(img[y0:y1, x0:x1], None, fx=z, fy=z, interpolation=cv2.INTER_LINEAR)
        off = np.array([x0, y0], dtype=float)
        # given fx, OpenCV samples at exactly that scale (the output size is rounded, not the scale)
        pred, spread, passes, quality = self._look(big, zoomed_px(at_px - off, z), corner_index, max_move_px)
        return (pred + 0.5) / z - 0.5 + off, spread / z, passes, quality

    def refine(self, image: np.ndarray, detections) -> list[Detection]:
        """Each detection with crop-model corners where they pass :class:`CropRefineConfig`
        (``corner_quality`` in (0, 1]) and its coarse ones elsewhere (quality 0), after one
        or two looks (``looks``); with ``rescore`` its ``score`` times its placed corners'
        :func:`corner_confidence`."""
        dets = list(detections)
        if not dets:
            return []
        cfg = self.config
        coarse = np.array([d.corners_px for d in dets], dtype=float).reshape(-1, 4, 2)  # (D, 4, 2)
        conf = np.array([d.corner_conf for d in dets], dtype=float).reshape(-1, 4)
        conf[np.isnan(conf)] = 1.0  # unknown confidence: refine the corner
        ok = np.all(np.isfinite(coarse), axis=2) & (conf >= cfg.min_corner_conf)
        H, W = np.asarray(image).shape[:2]
        ok &= _in_image(coarse, W, H)
        small = gate_span_x(coarse) < self.zoom_below_px
        new, quality = self._place(image, coarse, ok, small)
        if self.looks == 2:  # centred on the first answer; the mean where both looks pass
            again_ok = (quality > 0) & _in_image(new, W, H)
            again, q2 = self._place(image, new, again_ok, small)
            both = again_ok & (q2 > 0)
            new[both] = (new[both] + again[both]) / 2
        placed_quality = quality.copy()  # the rescore's corners: not the ones completion predicts
        if cfg.complete and self.camera is not None:
            new, quality = self._complete(image, coarse, new, quality)
        out = [d.with_corners(new[i], quality[i]) for i, d in enumerate(dets)]
        if self.rescore:
            out = [replace(d, score=d.score * corner_confidence(placed_quality[i])) for i, d in enumerate(out)]
        return out

    def _place(self, image, at_px: np.ndarray, ok: np.ndarray, small: np.ndarray):
        """One look at the corners ``at_px`` (D, 4, 2) where ``ok`` (D, 4), enlarged for the
        ``small`` (D,) gates: ``(corners (D, 4, 2), quality (D, 4))``, ``at_px`` and 0 where
        a corner was not looked at or did not pass."""
        new = at_px.copy()
        quality = np.zeros(at_px.shape[:2])
        for zoomed in (False, True):
            di, ki = np.nonzero(ok & (small[:, None] == zoomed))
            if not len(di):
                continue
            look = self._look_zoomed if zoomed else self._look
            pred, _, good, q = look(image, at_px[di, ki], ki, self.config.max_shift_px)
            new[di[good], ki[good]] = pred[good]
            quality[di[good], ki[good]] = q[good]
        return new, quality

    def _complete(self, image, coarse: np.ndarray, new: np.ndarray, quality: np.ndarray):
        """Second look at the one missing corner of each three-corner gate: the crop model at
        every P3P candidate (:func:`gatepose.runtime.refine.complete.corner_candidates`); the
        candidate whose crop passes with the smallest spread wins."""
        from gatepose.runtime.refine.complete import corner_candidates

        cfg = self.config
        gate, kind, at = [], [], []  # one row per candidate
        for i in range(len(new)):
            placed = quality[i] > 0
            if int(placed.sum()) != 3:
                continue
            k = int(np.flatnonzero(~placed)[0])
            cands = corner_candidates(new[i], k, self.camera, self.gate_model, hint_px=coarse[i, k])
            for c in cands[self.camera.in_image(cands)]:
                gate.append(i)
                kind.append(k)
                at.append(c)
        if not gate:
            return new, quality
        gate, kind, at = np.array(gate), np.array(kind), np.array(at)
        pred, spread, good, q = self._look(image, at, kind, cfg.complete_max_shift_px)
        new, quality = new.copy(), quality.copy()
        for i in np.unique(gate):
            rows = np.flatnonzero(gate == i)  # candidates nearest the network's corner first
            k = kind[rows[0]]
            ok = rows[good[rows]]
            if len(ok):
                j = ok[np.argmin(spread[ok])]
                new[i, k] = pred[j]
                quality[i, k] = q[j]
            elif cfg.complete_fallback == "prediction":
                new[i, k] = at[rows[0]]
                quality[i, k] = PREDICTED_QUALITY
        return new, quality

    def describe(self) -> dict:
        return {"model": str(self.path), "crop_px": self.crop_px, "backend": self.backend.describe(),
                "zoom_below_px": self.zoom_below_px, "rescore": self.rescore, "looks": self.looks,
                **{k: v for k, v in self.metadata.items() if k in ("trained", "metrics")}}
