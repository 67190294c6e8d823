"""Model-assisted labels: run the detector (+ refinement) over images, for review.

The entry point is :func:`label_with_model` (``gatepose label model SRC --model M --out REVIEW``): SRC is a
  TII flight folder (images in ``camera_<flight>/``, the flight's built-in calibration)
  or **any folder of images** (``.jpg``/``.jpeg``/``.png``, searched recursively unless
  ``recursive=False``; hidden entries, the output folder and names matching ``exclude``
  (default ``mask*`` and ``*_mask.*``: segmentation masks) are skipped). No calibration is
  needed: the detector and the crop refinement work in pixels; without a camera model
  the edge refinement uses an ideal pinhole of each image's size (:func:`pinhole_camera`)
  and no PnP is done (said once in the result's ``notes`` and the log). It writes into
  REVIEW (never into SRC unless ``allow_in_src``; SRC's own truth-label folder is
  refused): ``labels/<stem>.txt`` (YOLO-pose, :func:`gatepose.dataset.labels.write_labels`;
  for a plain folder the sub-folders of SRC are kept: ``labels/<sub>/<stem>.txt``),
  ``detections/<stem>.json`` (every gate's detection, what a resumed run reads back),
  ``annotations.coco.json``, ``annotations.cvat.xml``, ``review.csv``,
  ``contact_sheet.png`` and ``summary.json`` (:mod:`gatepose.labelling.review` defines the
  doubt value and the export conventions). Resumable: images with a detections file are
  not run again unless ``overwrite``; the exports are rebuilt from all of them. Every file
  is written atomically. An unreadable image is reported by name and skipped.

Visibility of a corner: 0 outside the image, 2 when the network's corner confidence is
at least ``kpt_conf``, else 1 (the pose head's visibility score says "occluded").
"""

from __future__ import annotations

import fnmatch
import hashlib
import json
import logging
import os
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Sequence

import numpy as np

from gatepose.containers import Detection, GateLabel
from gatepose.errors import ConfigError, InputError
from gatepose.labelling.review import ReviewConfig

__all__ = ["detections_to_labels", "IMAGE_SUFFIXES", "ModelLabelConfig", "ModelReviewResult", "label_with_model", "list_images",
           "pinhole_camera", "DEFAULT_EXCLUDE", "REVIEW_FILES"]

log = logging.getLogger(__name__)

IMAGE_SUFFIXES = (".jpg", ".jpeg", ".png")
#: File-name patterns a plain image folder skips by default (segmentation masks next to images).
DEFAULT_EXCLUDE = ("mask*", "*_mask.*")
#: What :func:`label_with_model` writes into the review folder (besides labels/ and detections/).
REVIEW_FILES = {"coco": "annotations.coco.json", "cvat": "annotations.cvat.xml", "review": "review.csv",
                "sheet": "contact_sheet.png", "summary": "summary.json"}
_TOOL = "gatepose label model"


def detections_to_labels(detections: Sequence[Detection], width: int = 640, height: int = 480,
                         kpt_conf: float = 0.5) -> list[GateLabel]:
    """Detections (pixels) -> :class:`GateLabel` s for the label TXT.

    Box: the detection's ``box_xyxy`` clipped to the image, as (cx, cy, w, h) px.
    Corners: as detected (refined); visibility 0 outside ``[0, width) x [0, height)`` (or
    non-finite), 2 with ``corner_conf >= kpt_conf``, else 1.
    """
    out = []
    for d in detections:
        x1, y1, x2, y2 = np.asarray(d.box_xyxy, float)
        x1, x2 = np.clip([x1, x2], 0, width)
        y1, y2 = np.clip([y1, y2], 0, height)
        if not (x2 > x1 and y2 > y1):
            continue
        c = np.asarray(d.corners_px, float)
        inside = np.all(np.isfinite(c), axis=1) & (c[:, 0] >= 0) & (c[:, 0] < width) \
            & (c[:, 1] >= 0) & (c[:, 1] < height)
        vis = np.where(inside, np.where(np.asarray(d.corner_conf) >= kpt_conf, 2, 1), 0)
        corners = np.where(inside[:, None], c, 0.0)
        out.append(GateLabel(np.array([(x1 + x2) / 2, (y1 + y2) / 2, x2 - x1, y2 - y1]), corners, vis,
                             class_id=int(d.class_id)))
    return out


# =========================================================================== review folder
@dataclass(frozen=True)
class ModelLabelConfig:
    """Settings of :func:`label_with_model` (``gatepose label model``) besides the pipeline's
    (detector and refinement: a :class:`~gatepose.runtime.config.PipelineConfig`).

    Attributes:
        camera: calibration file (JSON/NPZ) of the images; None: a TII flight's built-in
            one, none for a plain folder (pixel space, :func:`pinhole_camera` for the
            edge fit).
        sheet: gates on the contact sheet (the most doubtful ones; 0: no sheet).
        overwrite: run images again that have outputs already (default: skip them).
        recursive: search a plain folder's sub-folders too.
        exclude: file-name patterns (case-insensitive ``fnmatch``) a plain folder skips.
        allow_in_src: allow an output folder inside SRC.
        review: doubt thresholds (:class:`gatepose.labelling.review.ReviewConfig`).
    """

    camera: str | None = None
    sheet: int = 24
    overwrite: bool = False
    recursive: bool = True
    exclude: tuple = DEFAULT_EXCLUDE
    allow_in_src: bool = False
    review: ReviewConfig = ReviewConfig()

    def __post_init__(self) -> None:
        if int(self.sheet) != self.sheet or self.sheet < 0:
            raise ConfigError(f"sheet must be an integer >= 0, got {self.sheet!r}")
        if isinstance(self.exclude, str):
            object.__setattr__(self, "exclude", (self.exclude,))
        object.__setattr__(self, "exclude", tuple(str(p) for p in self.exclude if str(p)))

    def to_dict(self) -> dict:
        d = asdict(self)
        d["exclude"] = list(self.exclude)
        return d


def _crop_setting(pipe, crop_model: Path | None) -> str | None:
    """The crop model as a review folder records it: as configured, or the file ``--crop-int8``
    chose (so a resumed run with another choice is told)."""
    return str(crop_model) if pipe.refine.crop_int8 != "off" and crop_model else pipe.refine.crop_model


def _settings(cfg: ModelLabelConfig, pipe, crop_model: Path | None = None) -> dict:
    """What a review folder records of its settings: the labelling ones and the pipeline's
    detector and refinement (flat keys, as ``summary.json`` has always had them)."""
    det, ref = pipe.detector, pipe.refine
    return {"conf": det.conf, "kpt_conf": det.kpt_conf, "imgsz": det.imgsz, "refine": ref.mode,
            "crop_model": _crop_setting(pipe, crop_model), "threads": det.threads, **cfg.to_dict()}


def _detection_key(model: str, cfg: ModelLabelConfig, pipe, crop_model: Path | None = None) -> str:
    """Short hash of what the detections depend on (a resumed run with other settings is told)."""
    d = {"model": str(model), "conf": pipe.detector.conf, "kpt_conf": pipe.detector.kpt_conf,
         "imgsz": pipe.detector.imgsz, "refine": pipe.refine.mode,
         "crop_model": _crop_setting(pipe, crop_model) if "crop" in pipe.refine.mode else None, "camera": cfg.camera}
    return hashlib.sha1(json.dumps(d, sort_keys=True).encode()).hexdigest()[:12]


@dataclass
class ModelReviewResult:
    """What :func:`label_with_model` did (``to_dict`` / ``summary``).

    Counts: ``n_images`` listed, ``n_written`` run now, ``n_skipped`` kept from an earlier
    run, ``n_unreadable`` (named in ``unreadable``), ``n_gates`` in all images,
    ``n_doubtful`` with doubt >= ``doubt_threshold``. ``review``: the rows of review.csv
    (most doubtful first). ``notes``: things said once (no camera model, stale outputs).
    """

    src: str
    out: str
    source_kind: str
    model: str
    refine: str
    crop_model: str | None
    camera: str
    n_images: int = 0
    n_written: int = 0
    n_skipped: int = 0
    n_unreadable: int = 0
    n_gates: int = 0
    n_doubtful: int = 0
    doubt_threshold: float = 0.5
    n_corners: int = 0
    n_corners_refined: int = 0
    n_stale: int = 0
    seconds: float = 0.0
    unreadable: list = field(default_factory=list)
    notes: list = field(default_factory=list)
    files: dict = field(default_factory=dict)
    settings: dict = field(default_factory=dict)
    review: list = field(default_factory=list)

    def counts(self) -> dict:
        keys = ("n_images", "n_written", "n_skipped", "n_unreadable", "n_gates", "n_doubtful", "n_corners",
                "n_corners_refined", "n_stale")
        return {k: getattr(self, k) for k in keys}

    def to_dict(self) -> dict:
        d = dict(self.__dict__)
        d["seconds"] = round(self.seconds, 3)
        return d

    def summary(self) -> str:
        ref = (f", {self.n_corners_refined}/{self.n_corners} corners refined" if self.refine != "none" else "")
        lines = [f"{self.out}: {self.n_images} images ({self.n_written} labelled now, {self.n_skipped} kept, "
                 f"{self.n_unreadable} unreadable), {self.n_gates} gates, {self.n_doubtful} doubtful "
                 f"(doubt >= {self.doubt_threshold:g}){ref}; refine {self.refine}, {self.seconds:.1f} s"]
        if self.unreadable:
            more = f" and {len(self.unreadable) - 5} more" if len(self.unreadable) > 5 else ""
            lines.append("unreadable: " + ", ".join(self.unreadable[:5]) + more)
        lines += [f"note: {n}" for n in self.notes]
        for row in self.review[:5]:
            lines.append(f"  {row['rank']:>3}. {row['image']} #{row['gate']}: doubt {row['doubt']:.2f} "
                         f"({'; '.join(row['reasons']) or 'no reason above the thresholds'})")
        if self.files:
            lines.append("wrote " + ", ".join(Path(p).name for k, p in self.files.items() if k not in ("labels", "detections")))
        return "\n".join(lines)


def pinhole_camera(width: int, height: int):
    """:meth:`gatepose.camera.Camera.pixel` (the same camera ``val`` uses, so both refine
    alike): an ideal pinhole of a ``width`` x ``height`` image for images without a
    calibration; a pose from it is not metric, so nothing runs PnP with it."""
    from gatepose.camera import Camera

    return Camera.pixel(width, height)


def _is_hidden(rel: Path) -> bool:
    return any(part.startswith(".") for part in rel.parts)


def list_images(folder: str | Path, recursive: bool = True, exclude: Sequence[str] = DEFAULT_EXCLUDE,
                skip: Sequence[str | Path] = ()) -> list[Path]:
    """Images (:data:`IMAGE_SUFFIXES`, any case) under ``folder``, sorted by relative path.

    Hidden files and folders, names matching an ``exclude`` pattern (case-insensitive
    ``fnmatch`` on the file name) and anything under a ``skip`` folder are left out.
    """
    folder = Path(folder)
    skip_r = [Path(p).resolve() for p in skip]
    pats = [p.lower() for p in exclude]
    it = folder.rglob("*") if recursive else folder.iterdir()
    out = []
    for p in it:
        if p.suffix.lower() not in IMAGE_SUFFIXES or not p.is_file():
            continue
        rel = p.relative_to(folder)
        if _is_hidden(rel) or any(fnmatch.fnmatch(p.name.lower(), pat) for pat in pats):
            continue
        if skip_r and any(s == p.resolve().parent or s in p.resolve().parents for s in skip_r):
            continue
        out.append(p)
    return sorted(out, key=lambda q: q.relative_to(folder).as_posix())


def _inside(path: Path, folder: Path) -> bool:
    return path == folder or folder in path.parents


def _truth_label_dirs(src: Path, tii_layout) -> list[Path]:
    """Folders that hold SRC's own (truth) labels by the conventions gatepose reads."""
    dirs = []
    if tii_layout is not None:
        dirs += [d.resolve() for d in tii_layout.label_dir_candidates]  # both spellings
    parts = src.parts
    if "images" in parts:  # Ultralytics: .../images/<split> -> .../labels/<split>
        i = len(parts) - 1 - parts[::-1].index("images")
        dirs.append(Path(*parts[:i], "labels", *parts[i + 1:]))
    dirs.append(src / "labels")
    return dirs


def _read_summary(out: Path) -> dict | None:
    p = out / REVIEW_FILES["summary"]
    try:
        d = json.loads(p.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    return d if isinstance(d, dict) and d.get("tool") == _TOOL else None


def _check_out(src: Path, out: Path, tii_layout, allow_in_src: bool) -> None:
    src_r, out_r = src.resolve(), out.resolve()
    for truth in _truth_label_dirs(src_r, tii_layout):
        if out_r == truth or out_r / "labels" == truth:
            raise ConfigError(f"--out {out}: that is where {src}'s own labels live ({truth}); "
                              f"choose a separate review folder (e.g. runs/label/{src_r.name})")
    if _inside(out_r, src_r) and not allow_in_src:
        raise ConfigError(f"--out {out} is inside the source folder {src}; choose a folder outside it "
                          "(or pass --allow-in-src)")
    labels = out / "labels"
    if labels.is_dir() and _read_summary(out) is None and any(labels.rglob("*.txt")):
        raise ConfigError(f"--out {out}: {labels} holds label files that {_TOOL} did not write "
                          "(no summary.json of it); choose another folder")


def _load_record(path: Path):
    """A detections file -> ``(width, height, [Detection], key)``; None if unreadable."""
    try:
        d = json.loads(path.read_text(encoding="utf-8"))
        dets = []
        for g in d["gates"]:
            q = [np.nan if v is None else float(v) for v in g["corner_quality"]]
            dets.append(Detection(g["box_xyxy"], g["score"], g["corners_px"], g["corner_conf"], q,
                                  int(g.get("class_id", 0))))
        return int(d["width"]), int(d["height"]), dets, str(d.get("settings", ""))
    except (OSError, ValueError, KeyError, TypeError):
        return None


def _keep_in_image(dets: Sequence[Detection], width: int, height: int) -> list[Detection]:
    """Detections whose box overlaps the image (what :func:`detections_to_labels` keeps)."""
    out = []
    for d in dets:
        x1, y1, x2, y2 = np.asarray(d.box_xyxy, float)
        x1, x2 = np.clip([x1, x2], 0, width)
        y1, y2 = np.clip([y1, y2], 0, height)
        if x2 > x1 and y2 > y1:
            out.append(d)
    return out


def label_with_model(src: str | Path, out_dir: str | Path, model: str | Path | None = None,
                     config: ModelLabelConfig | None = None, pipeline=None, *, detector=None,
                     progress: bool = False) -> ModelReviewResult:
    """Auto-label every image of ``src`` into the review folder ``out_dir`` (module docstring).

    Args:
        src: a TII flight folder or any folder of images.
        out_dir: the review folder (created; must not be SRC's label folder).
        model: exported detector (``.onnx`` / OpenVINO ``.xml``) for
            :class:`gatepose.runtime.detector.GateDetector`, or pass ``detector`` (an
            object with ``detect(image_bgr) -> list[Detection]``).
        config: :class:`ModelLabelConfig` (camera, contact sheet, resuming, image search).
        pipeline: the :class:`~gatepose.runtime.config.PipelineConfig` (None: the defaults):
            its detector settings (``kpt_conf``: visibility 2, else 1) and refinement
            (default ``crop``, the learned crop model; needs no camera).

    Returns:
        :class:`ModelReviewResult`. Raises InputError for a missing folder, model or
        crop model, or a folder without images; ConfigError for bad settings or a
        refused output folder.
    """
    from gatepose.runtime.config import PipelineConfig

    t0 = time.perf_counter()
    run = _Run.open(Path(src), Path(out_dir), config or ModelLabelConfig(), pipeline or PipelineConfig())
    if (model is None) == (detector is None):
        raise ConfigError("give exactly one of a model path or a detector")
    if detector is None:
        if not Path(model).exists():
            raise InputError(f"{model}: model file not found")
        detector = run.pipe.detector.make_detector(model)
    run.detector = detector
    model_name = str(model) if model is not None else type(detector).__name__
    run.key = _detection_key(model_name, run.cfg, run.pipe, run.crop_model)
    cfg, mode = run.cfg, run.pipe.refine.mode
    res = run.res = ModelReviewResult(
        str(run.src), str(run.out), "tii-flight" if run.tii else "folder", model_name, mode,
        str(run.crop_model) if run.crop_model else None,
        run.camera.name if run.camera is not None else "none (pixel space)",
        doubt_threshold=cfg.review.doubt_threshold, settings=_settings(cfg, run.pipe, run.crop_model))
    if run.camera is None:
        note = "no camera model given: corners stay in image pixels and no PnP is done"
        if "edge" in mode:
            note += "; the edge refinement uses an ideal pinhole of each image's size (focal = width, no distortion)"
        res.notes.append(note)
        log.info(note)
    run.out.mkdir(parents=True, exist_ok=True)
    run.write_summary("running", model_name, t0)  # marks the folder as ours before the first label lands
    records, sizes = run.label_all(progress)
    if res.n_stale:
        res.notes.append(f"{res.n_stale} images kept from a run with other settings (model, thresholds or "
                         "refinement); pass --overwrite to label them again")
    if res.n_skipped > res.n_stale:  # say why nothing (or less) was written: a resumed run
        res.notes.append(f"{res.n_skipped - res.n_stale} images kept: already labelled in {run.out} by an "
                         "earlier run with the same settings (resumed); pass --overwrite to label them "
                         "again, or --out for a new review folder")
    run.write_exports(records, sizes)
    res.seconds = time.perf_counter() - t0
    run.write_summary("done", model_name, t0)
    return res


@dataclass
class _Run:
    """One :func:`label_with_model` run: its folders, images, camera and settings."""

    src: Path
    out: Path
    cfg: ModelLabelConfig
    pipe: object
    layout: object
    tii: bool
    img_root: Path
    images: list
    camera: object = None
    crop_model: Path | None = None
    detector: object = None
    key: str = ""
    res: ModelReviewResult | None = None
    refiners: dict = field(default_factory=dict)

    @classmethod
    def open(cls, src: Path, out: Path, cfg: ModelLabelConfig, pipe) -> "_Run":
        """Check SRC and OUT, list the images, find the camera and the crop model."""
        from gatepose.dataset.tii import FlightLayout

        if not src.is_dir():
            raise InputError(f"{src}: not a folder")
        layout = FlightLayout.from_dir(src)
        tii = layout.camera_dir.is_dir()
        img_root = layout.camera_dir if tii else src
        _check_out(src, out, layout if tii else None, cfg.allow_in_src)
        if tii:
            images = list_images(img_root, recursive=False, exclude=(), skip=[out])
        else:
            images = list_images(src, cfg.recursive, cfg.exclude, skip=[out])
        if not images:
            how = "" if tii else (" (recursive)" if cfg.recursive else " (not recursive)")
            raise InputError(f"{img_root}: no images ({', '.join(IMAGE_SUFFIXES)}){how}")
        stems: dict[str, Path] = {}
        for p in images:
            k = p.relative_to(img_root).with_suffix("").as_posix()
            if k in stems:
                raise InputError(f"{p}: same name as {stems[k]} but another suffix; their label files would clash")
            stems[k] = p
        run = cls(src, out, cfg, pipe, layout, tii, img_root, images)
        run.crop_model = run._find_crop_model()
        run.camera = run._find_camera()
        return run

    def _find_crop_model(self) -> Path | None:
        if "crop" not in self.pipe.refine.mode:
            return None
        from gatepose.runtime.refine.crop import DEFAULT_CROP_MODEL

        chosen = self.pipe.refine.crop_model_file(self.pipe.detector.threads)
        crop_model = Path(chosen) if chosen else DEFAULT_CROP_MODEL
        if not crop_model.is_file():
            raise InputError(f"{crop_model}: crop model not found")
        return crop_model

    def _find_camera(self):
        if self.cfg.camera:
            from gatepose.camera import Camera, CameraError

            try:
                return Camera.from_file(self.cfg.camera)
            except CameraError as e:
                raise InputError(str(e)) from None
        if self.tii:
            from gatepose.dataset.tii import camera_for_flight

            try:
                return camera_for_flight(self.layout.name)
            except ConfigError:
                return None
        return None

    def refiner_for(self, w: int, h: int):
        """The refiner for a ``w`` x ``h`` image (None: no refinement); one per size for the edge fit."""
        mode = self.pipe.refine.mode
        if mode == "none":
            return None
        cam = self.camera
        if cam is not None and (cam.width, cam.height) != (w, h):
            raise InputError(f"{self.cfg.camera or self.layout.name}: camera model is {cam.width}x{cam.height}, "
                             f"an image is {w}x{h}; give the images' own calibration (--camera)")
        k = (w, h) if "edge" in mode else None
        if k not in self.refiners:
            from gatepose.runtime.refine.modes import make_refiner

            ref = self.pipe.refine
            self.refiners[k] = make_refiner(mode, cam or pinhole_camera(w, h), crop_model=self.crop_model,
                                            edge_config=ref.edge, crop_config=ref.crop,
                                            threads=self.pipe.detector.threads, crop_backend=ref.crop_backend)
        return self.refiners[k]

    def _detect(self, path: Path, name: str):
        """``(w, h, detections)`` of a new image (refined, inside the image); None if unreadable."""
        import cv2

        img = cv2.imread(str(path), cv2.IMREAD_COLOR)
        if img is None:
            self.res.n_unreadable += 1
            self.res.unreadable.append(name)
            log.warning("%s: unreadable image, skipped", path)
            return None
        h, w = img.shape[:2]
        dets = self.detector.detect(img)
        ref = self.refiner_for(w, h)
        if ref is not None:
            dets = ref(img, dets)
        return w, h, _keep_in_image(dets, w, h)

    def label_all(self, progress: bool) -> tuple[list, dict]:
        """Label (or read back) every image: the review's gate records and the image sizes."""
        from gatepose.atomic import atomic_write_text
        from gatepose.dataset.labels import write_labels
        from gatepose.labelling.review import GateRecord

        res, kpt_conf, refined = self.res, self.pipe.detector.kpt_conf, self.pipe.refine.mode != "none"
        labels_dir, det_dir = self.out / "labels", self.out / "detections"
        records: list = []
        sizes: dict[str, tuple[int, int]] = {}
        it = self.images
        if progress:
            from tqdm import tqdm

            it = tqdm(self.images, desc="label model", unit="img")
        for path in it:
            res.n_images += 1
            stem = path.relative_to(self.img_root).with_suffix("").as_posix()
            name = path.relative_to(self.src).as_posix()
            txt, rec_path = labels_dir / f"{stem}.txt", det_dir / f"{stem}.json"
            loaded = None if self.cfg.overwrite or not rec_path.is_file() else _load_record(rec_path)
            if loaded is not None:
                w, h, dets, old_key = loaded
                res.n_skipped += 1
                res.n_stale += int(old_key != self.key)
                if not txt.is_file():
                    write_labels(txt, detections_to_labels(dets, w, h, kpt_conf), w, h)
            else:
                got = self._detect(path, name)
                if got is None:
                    continue
                w, h, dets = got
                rec = {"image": name, "width": w, "height": h, "settings": self.key,
                       "refine": self.pipe.refine.mode,
                       "gates": [{**d.to_dict(), "class_id": int(d.class_id)} for d in dets]}
                atomic_write_text(rec_path, json.dumps(rec) + "\n")
                write_labels(txt, detections_to_labels(dets, w, h, kpt_conf), w, h)
                res.n_written += 1
            sizes[name] = (w, h)
            for g, (d, lb) in enumerate(zip(dets, detections_to_labels(dets, w, h, kpt_conf))):
                records.append(GateRecord(name, g, w, h, d, lb, refined))
                if refined:
                    res.n_corners += 4
                    res.n_corners_refined += int(np.sum(np.nan_to_num(d.corner_quality) > 0))
        return records, sizes

    def write_exports(self, records: list, sizes: dict) -> None:
        """review.csv, the COCO and CVAT exports and the contact sheet, from every image's gates."""
        import cv2

        from gatepose.labelling.review import (contact_sheet, review_rows, write_coco_review, write_contact_sheet,
                                               write_cvat_xml, write_review_csv)

        res, out, cfg = self.res, self.out, self.cfg
        res.n_gates = len(records)
        rows = review_rows(records, cfg.review)
        res.n_doubtful = sum(r.doubt >= cfg.review.doubt_threshold for r in rows)
        res.review = [r.to_dict() for r in rows]
        im_list = [{"file_name": n, "width": sizes[n][0], "height": sizes[n][1]} for n in sorted(sizes)]
        res.files = {"labels": str(out / "labels"), "detections": str(out / "detections")}
        res.files["coco"] = str(write_coco_review(out / REVIEW_FILES["coco"], im_list, records, rows))
        res.files["cvat"] = str(write_cvat_xml(out / REVIEW_FILES["cvat"], im_list, records,
                                               task_name=f"{self.src.resolve().name} (gatepose auto labels)"))
        res.files["review"] = str(write_review_csv(out / REVIEW_FILES["review"], rows))
        sheet_path = out / REVIEW_FILES["sheet"]
        sheet = contact_sheet(rows, records, lambda n: cv2.imread(str(self.src / n), cv2.IMREAD_COLOR),
                              n=cfg.sheet) if cfg.sheet > 0 else None
        if sheet is not None:
            res.files["sheet"] = str(write_contact_sheet(sheet_path, sheet))
        elif sheet_path.exists():
            os.unlink(sheet_path)  # a sheet from an earlier run would show gates that are no longer listed
        res.files["summary"] = str(out / REVIEW_FILES["summary"])

    def write_summary(self, state: str, model_name: str, t0: float) -> None:
        from gatepose.atomic import atomic_write_text

        res = self.res
        d = {"tool": _TOOL, "state": state, "src": str(self.src), "out": str(self.out),
             "source_kind": res.source_kind, "model": model_name, "refine": res.refine,
             "crop_model": res.crop_model, "camera": res.camera, "settings": res.settings,
             "detection_key": self.key, **res.counts(), "unreadable": res.unreadable, "notes": res.notes,
             "seconds": round(time.perf_counter() - t0, 3), "files": res.files}
        atomic_write_text(self.out / REVIEW_FILES["summary"], json.dumps(d, indent=2) + "\n")
