"""Measured effect of corner refinement: OKS mAP, corner error, cost, map error.

For each flight (the benchmark's test flights 06 and 09), each detector image size, and
refinement off / on (``"edge"``):

- OKS mAP50-95 at sigma 0.025 (the thesis' metric) and 0.25, as Ultralytics computes it
  (:func:`gatepose.evaluation.oks.evaluate_keypoints`);
- corner error median / p90 / share under 1 px of the labelled corners of matched gates
  (:func:`gatepose.evaluation.oks.corner_errors`);
- the cost of refinement per gate (ms, wall time of :func:`refine_detection`);
- with ``map_errors``: the map error of both mappers for the Label baseline, the
  prediction and the prediction + refinement
  (:func:`gatepose.evaluation.map_error.map_flight_all`).

Predictions come from a model (:class:`gatepose.runtime.detector.GateDetector`) or,
when none exists yet, from the labels perturbed by Gaussian noise whose median radial
error is ``noise_px`` (the network's typical 3 px); the report states which.
"""

from __future__ import annotations

import hashlib
import platform
import time
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Sequence

import numpy as np

from gatepose.containers import Detection
from gatepose.errors import InputError
from gatepose.evaluation.map_error import MapOptions

__all__ = ["RefineRow", "MapRow", "RefineReport", "RefineReportOptions", "NoisyLabelDetector", "evaluate_refinement",
           "find_test_flights", "mocap_corners"]


@dataclass
class RefineRow:
    """One (flight, image size, refine) cell of the table."""

    flight: str
    source: str            # "model <path>" or "labels + noise <x> px"
    imgsz: int | None
    refine: str            # "none" | "edge" | "crop" | "crop+edge"
    n_images: int
    n_gt: int
    n_pred: int
    map50_95_s0025: float  # percent
    map50_s0025: float
    map50_95_s025: float
    corner_median_px: float
    corner_p90_px: float
    corner_under_1px: float  # fraction of matched labelled corners
    n_corners: int
    refined_frac: float    # fraction of predicted corners the refinement moved (quality > 0)
    ms_per_gate: float     # refinement cost per gate (wall), NaN without refinement
    full_gate_frac: float = float("nan")  # share of GT gates with all 4 corners labelled (in the image)


@dataclass
class MapRow:
    """Map error of one flight, one mapper and one corner source."""

    flight: str
    mapper: str
    source: str            # "Label", "Prediction", "Prediction + refinement"
    imgsz: int | None
    mean_t_cm: float
    std_t_cm: float
    final_mean_t_cm: float
    final_mean_r_deg: float
    n_poses: int
    missed: int
    spurious: int


@dataclass
class RefineReport:
    rows: list = field(default_factory=list)
    map_rows: list = field(default_factory=list)
    machine: str = ""
    command: str = ""
    seconds: float = 0.0

    def to_dict(self) -> dict:
        return {"rows": [asdict(r) for r in self.rows], "map_rows": [asdict(r) for r in self.map_rows],
                "machine": self.machine, "command": self.command, "seconds": self.seconds}

    def to_markdown(self) -> str:
        f = (lambda v, nd=1: "-" if v is None or not np.isfinite(v) else f"{v:.{nd}f}")
        out = ["| flight | source | imgsz | refine | mAP50-95 s=0.025 | mAP50-95 s=0.25 | corner err median / p90 (px) | < 1 px | refined | ms / gate | gates fully in image |",
               "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
        for r in self.rows:
            out.append(f"| {r.flight} | {r.source} | {r.imgsz or '-'} | {r.refine} | {f(r.map50_95_s0025)} | "
                       f"{f(r.map50_95_s025)} | {f(r.corner_median_px, 2)} / {f(r.corner_p90_px, 2)} | "
                       f"{f(100 * r.corner_under_1px, 0)}% | {f(100 * r.refined_frac, 0)}% | {f(r.ms_per_gate, 2)} | "
                       f"{f(100 * r.full_gate_frac, 0)}% |")
        if self.map_rows:
            out += ["", "| flight | mapper | corners | imgsz | map error mean +- std (cm) | final map (cm / deg) | poses | missed | spurious |",
                    "| --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
            for m in self.map_rows:
                out.append(f"| {m.flight} | {m.mapper} | {m.source} | {m.imgsz or '-'} | {f(m.mean_t_cm)} +- {f(m.std_t_cm)} | "
                           f"{f(m.final_mean_t_cm)} / {f(m.final_mean_r_deg)} | {m.n_poses} | {m.missed} | {m.spurious} |")
        return "\n".join(out)

    def summary(self) -> str:
        return self.to_markdown() + (f"\n\n{self.machine}; {self.seconds:.0f} s" if self.machine else "")


def find_test_flights(benchmark_dir: str | Path, patterns: Sequence[str] = ("flight-06", "flight-09")) -> list[Path]:
    """Flight folders under ``benchmark_dir`` whose names start with one of ``patterns``."""
    root = Path(benchmark_dir)
    if not root.is_dir():
        raise InputError(f"{root}: benchmark folder not found")
    found = sorted(p for p in root.rglob("flight-*") if p.is_dir() and any(p.name.startswith(s) for s in patterns)
                   and not p.name.startswith(("camera_", "label_", "labels_")))
    # Keep only real flight folders (with a CSV of their own name).
    return [p for p in found if any(p.glob(f"{p.name}*.csv"))]


def _hash(image: np.ndarray) -> str:
    return hashlib.blake2b(np.ascontiguousarray(image).tobytes(), digest_size=16).hexdigest()


def mocap_corners(flight, camera, gate_model=None) -> np.ndarray:
    """(N, G, 4, 2) inner corners of every gate projected from the CSV's MoCap poses, in
    image order, *including* corners outside the image (NaN behind the camera or beyond
    the lens model). Off from the labels by the flight's calibration / timing errors."""
    from gatepose.dataset.tii import gate_poses, load_T_b_c
    from gatepose.gate import GateModel
    from gatepose.geometry import invert
    from gatepose.labelling.projection import image_corner_order

    gm = gate_model or GateModel()
    Tg = gate_poses(flight)  # (G, 4, 4)
    T_w_c = flight.T_w_b @ load_T_b_c(flight_name=flight.name)
    T_c_w = invert(T_w_c)
    corners_w = np.einsum("gij,kj->gki", Tg[:, :3, :3], gm.inner_corners()) + Tg[:, None, :3, 3]
    pc = np.einsum("fij,gkj->fgki", T_c_w[:, :3, :3], corners_w) + T_c_w[:, None, None, :3, 3]
    pix, _ = camera.project(pc.reshape(-1, 3), require_in_image=False)
    pix = pix.reshape(len(flight), len(Tg), 4, 2)
    perm = image_corner_order(T_c_w[:, None] @ Tg[None])  # (N, G, 4)
    return np.take_along_axis(pix, perm[..., None], axis=2)


def _complete(lab, proj: np.ndarray | None, max_px: float = 25.0) -> np.ndarray:
    """The label's corners (4, 2) with the outside ones (visibility 0) taken from the MoCap
    projection ``proj`` (G, 4, 2) of the gate that matches its labelled corners best."""
    c = np.asarray(lab.corners_px, float).copy()
    v = np.asarray(lab.visibility) > 0
    if proj is None or v.all() or not v.any():
        return c
    d = np.linalg.norm(proj[:, v] - c[v][None], axis=2).mean(axis=1)  # (G,)
    d = np.where(np.isfinite(d), d, np.inf)
    g = int(np.argmin(d))
    if d[g] <= max_px and np.all(np.isfinite(proj[g][~v])):
        # The projection is off by the flight's calibration / timing errors, mostly a
        # shift: move it onto the labelled corners first.
        c[~v] = proj[g][~v] + np.mean(c[v] - proj[g][v], axis=0)
    return c


def _noisy(labels, rng: np.random.Generator, noise_px: float, proj: np.ndarray | None = None) -> list[Detection]:
    # Per-axis sigma for a median radial error of noise_px (Rayleigh median = 1.1774 sigma).
    sigma = noise_px / 1.1774
    out = []
    for lab in labels:
        c = _complete(lab, proj) + rng.normal(0, sigma, (4, 2))
        conf = (np.asarray(lab.visibility) > 0).astype(float)
        score = float(rng.uniform(0.6, 1.0))
        out.append(Detection(lab.box_xyxy, score, c, conf, class_id=lab.class_id))
    return out


class NoisyLabelDetector:
    """A stand-in detector: the labels of the image shown, corners perturbed (see module doc).

    ``detect(image)`` finds the image by content hash among ``images`` (paths) and returns
    its labels (``labels`` list per image) as detections with noisy corners; the noise is
    fixed per image (seeded by its index), so every run sees the same predictions. The
    labels hold no position for corners outside the image; with ``projections`` (from
    :func:`mocap_corners`) those come from the MoCap projection of the matching gate (a
    network predicts them too), else they stay at (0, 0) and the gate cannot be refined.
    """

    def __init__(self, images: Sequence, labels: Sequence, noise_px: float = 3.0, seed: int = 0,
                 projections: np.ndarray | None = None):
        import cv2

        self.noise_px, self.seed = float(noise_px), int(seed)
        self.projections = projections  # (N, G, 4, 2) or None: fills corners outside the image
        self._by_hash: dict[str, int] = {}
        self._labels = list(labels)
        for i, p in enumerate(images):
            img = cv2.imread(str(p), cv2.IMREAD_COLOR) if p is not None else None
            if img is not None:
                self._by_hash[_hash(img)] = i

    def detect(self, image: np.ndarray) -> list[Detection]:
        i = self._by_hash.get(_hash(image))
        if i is None or self._labels[i] is None:
            return []
        proj = self.projections[i] if self.projections is not None else None
        return _noisy(self._labels[i], np.random.default_rng([self.seed, i]), self.noise_px, proj)


def _rows_for(flight, rows_idx, detect_fn, camera, gate_model, refine, tag: tuple, modes=("edge",)):
    """The rows (refine none, then each of ``modes``) for one flight and one detector; ``refine``:
    the :class:`~gatepose.runtime.config.RefinementConfig` whose settings the modes use;
    ``tag``: the rows' ``(source, imgsz)``."""
    name, (source, imgsz) = flight.name, tag
    import cv2

    from gatepose.evaluation.oks import corner_errors, evaluate_keypoints
    from gatepose.runtime.refine.modes import make_refiner

    refiners = {m: make_refiner(m, camera, gate_model, edge_config=refine.edge, crop_config=refine.crop,
                                crop_backend=refine.crop_backend, crop_model=refine.crop_model) for m in modes}
    gts, raw = [], []
    ref = {m: [] for m in modes}
    t_ref = dict.fromkeys(modes, 0.0)
    n_moved = dict.fromkeys(modes, 0)
    n_ref_gates, n_corners = 0, 0
    for r in rows_idx:
        labels = flight.labels[r] if flight.labels is not None else None
        path = flight.image_paths[r] if flight.image_paths else None
        if labels is None or path is None:
            continue
        img = cv2.imread(str(path), cv2.IMREAD_COLOR)
        if img is None:
            continue
        dets = detect_fn(img, r)
        n_ref_gates += len(dets)
        n_corners += 4 * len(dets)
        for m, fn in refiners.items():
            t0 = time.perf_counter()
            rd = fn(img, dets)
            t_ref[m] += time.perf_counter() - t0
            n_moved[m] += sum(int(np.sum(np.nan_to_num(d.corner_quality) > 0)) for d in rd)
            ref[m].append(rd)
        gts.append(list(labels))
        raw.append(dets)
    n_all = sum(len(g) for g in gts)
    n_full = sum(int(np.all(np.asarray(lab.visibility) > 0)) for g in gts for lab in g)
    out = []
    for mode, preds in [("none", raw)] + [(m, ref[m]) for m in modes]:
        a = evaluate_keypoints(preds, gts, sigmas=0.025)
        b = evaluate_keypoints(preds, gts, sigmas=0.25)
        ce = corner_errors(preds, gts)
        e = ce["errors_px"]
        out.append(RefineRow(
            flight=name, source=source, imgsz=imgsz, refine=mode, n_images=len(gts), n_gt=a.n_gt, n_pred=a.n_pred,
            map50_95_s0025=100 * a.map50_95, map50_s0025=100 * a.map50, map50_95_s025=100 * b.map50_95,
            corner_median_px=ce["median_px"], corner_p90_px=ce["p90_px"],
            corner_under_1px=float(np.mean(e < 1.0)) if len(e) else float("nan"), n_corners=int(len(e)),
            refined_frac=(n_moved[mode] / n_corners if n_corners else float("nan")) if mode != "none" else 0.0,
            ms_per_gate=(1e3 * t_ref[mode] / n_ref_gates if n_ref_gates else float("nan"))
            if mode != "none" else float("nan"),
            full_gate_frac=n_full / n_all if n_all else float("nan")))
    return out


def _map_rows(flight_dir, name, det: tuple, label_done: set, config, options, modes=("edge",)):
    """Map rows of one flight: Label (once per flight), the detector ``det = (detector, imgsz,
    label_source)`` unrefined and with each of ``modes``."""
    from dataclasses import replace

    from gatepose.evaluation.map_error import map_flight_all

    detector, imgsz, label_source = det
    rows = []
    runs = []
    if name not in label_done:
        runs.append(("Label", "none", dict(use_labels=True)))
        label_done.add(name)
    runs.append((f"{label_source}", "none", dict(model=detector)))
    runs += [(f"{label_source} + {'refinement' if m == 'edge' else m}", m, dict(model=detector)) for m in modes]
    for src, mode, kw in runs:
        # the map rows run the crop model on the pipeline's default backend (ONNX Runtime)
        cfg = replace(config, refine=replace(config.refine, mode=mode, crop_backend=None))
        res = map_flight_all(flight_dir, cfg, mappers=("paper", "track"), options=options, **kw)
        for m in res:
            rows.append(MapRow(name, m.mapper, src, None if src == "Label" else imgsz, m.mean_t_cm, m.std_t_cm,
                               m.final_mean_t_cm, m.final_mean_r_deg, m.n_poses, len(m.missed), int(m.spurious)))
    return rows


@dataclass(frozen=True)
class RefineReportOptions:
    """What :func:`evaluate_refinement` compares and on which rows.

    Attributes:
        imgsizes: each model runs at every size (None: the model's own size).
        noise_px, seed: without models, the labels + noise of this median radial error (px)
            are the predictions (:class:`NoisyLabelDetector`, seeded).
        max_images, stride: evaluate rows ``0, stride, ...`` (at most ``max_images``).
        map_errors: also run both mappers (Label / Prediction / Prediction + refinement).
        modes: the refinement modes compared with none (``edge``, ``crop``, ``crop+edge``).
    """

    imgsizes: tuple = (None,)
    noise_px: float | None = None
    seed: int = 0
    max_images: int | None = None
    stride: int = 1
    map_errors: bool = True
    modes: tuple = ("edge",)


def evaluate_refinement(flight_dirs: Sequence[str | Path], models: Sequence[str | Path] = (), config=None,
                        options: RefineReportOptions | None = None, gate_model=None, progress: bool = False,
                        command: str = "") -> RefineReport:
    """The refinement table (see the module doc).

    Args:
        flight_dirs: TII flight folders with images and label TXTs.
        models: exported detectors (``.onnx`` / ``.xml``), run with ``config.detector``'s
            settings at every size of ``options.imgsizes``.
        config: a :class:`gatepose.runtime.config.PipelineConfig`: its refinement's edge and
            crop settings, crop model and crop backend (the table rows; the map rows run the
            crop model on ONNX Runtime) and its detector settings. The modes compared are
            ``options.modes``.
        options: :class:`RefineReportOptions` (sizes, the labels + noise stand-in, rows, modes).
    """
    from gatepose.dataset.tii import camera_for_flight, read_flight
    from gatepose.gate import GateModel
    from gatepose.runtime.config import PipelineConfig

    config = config or PipelineConfig()
    config = replace(config, refine=config.refine.with_crop_model_chosen(config.detector.threads))  # once per report
    opt = options or RefineReportOptions()
    if not models and opt.noise_px is None:
        raise InputError("give a model (--model) or --noise-px for the labels + noise stand-in")
    t_start = time.perf_counter()
    gm = gate_model or GateModel()
    rep = RefineReport(machine=f"{platform.processor() or platform.machine()}, {platform.system()}",
                       command=command)
    label_done: set = set()
    for fd in flight_dirs:
        flight = read_flight(fd, read_labels=True)
        camera = camera_for_flight(flight.name)
        idx = list(range(0, len(flight), opt.stride))[:opt.max_images]
        for det, size, source, label_source in _detectors(flight, camera, gm, models, config, opt):
            def fn(img, r, det=det):
                return det.detect(img)

            rep.rows += _rows_for(flight, idx, fn, camera, gm, config.refine, (source, size), opt.modes)
            if opt.map_errors:
                map_opt = MapOptions(max_frames=opt.max_images, stride=opt.stride)
                rep.map_rows += _map_rows(fd, flight.name, (det, size, label_source), label_done, config, map_opt,
                                          opt.modes)
    rep.seconds = time.perf_counter() - t_start
    return rep


def _detectors(flight, camera, gm, models, config, opt: RefineReportOptions):
    """``(detector, imgsz, table source, map-row source)`` per model and size, or the noisy labels."""
    from dataclasses import replace

    if not models:
        imgs = [flight.image_paths[r] if flight.image_paths else None for r in range(len(flight))]
        try:
            proj = mocap_corners(flight, camera, gm)
        except Exception:  # no usable MoCap gate poses: outside corners stay unknown
            proj = None
        det = NoisyLabelDetector(imgs, flight.labels or [None] * len(flight), opt.noise_px, opt.seed, proj)
        yield det, None, f"labels + noise {opt.noise_px:g} px", "Labels + noise"
        return
    for model in models:
        for s in opt.imgsizes:
            det = replace(config.detector, imgsz=s or config.detector.imgsz).make_detector(model)
            yield det, s or _model_size(det), f"model {Path(model).name}", "Prediction"


def _model_size(det) -> int | None:
    from gatepose.runtime.metadata import model_input_size

    return model_input_size(getattr(det, "metadata", None) or {}) or getattr(det, "imgsz", None)
