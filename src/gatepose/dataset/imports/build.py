"""``import_dataset``: labelled real images -> an Ultralytics pose dataset (symlinks).

Layout written at ``out_dir`` (built in a temp folder beside it, renamed at the end)::

    data.yaml                     path, train, val, kpt_shape [4, 3], flip_idx, kpt_oks_sigmas
    images/{train,val}/<seq>__<image name>  -> symlink to the source image
    labels/{train,val}/<seq>__<stem>.txt    YOLO-pose labels (gatepose.dataset.labels)
    import_report.json            ImportResult.to_dict(): counts, sequences, dropped labels

Per gate: corners outside the image (outside ``[0, W) x [0, H)``, the last pixel
row/column being ``H - 1`` / ``W - 1``) become visibility 0 (x = y = 0) and are counted;
identical duplicate gates of one image are dropped and counted; a gate with fewer than
two labelled corners or with no box inside the image is dropped and counted. Boxes:
:mod:`gatepose.dataset.imports.boxes` (masks, else the corners x ``box_scale``); a YOLO
source keeps its boxes. Split: :mod:`gatepose.dataset.imports.split`.
"""

from __future__ import annotations

import json
import os
import re
import shutil
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Sequence

import numpy as np

from gatepose.containers import GateLabel
from gatepose.dataset.imports.boxes import DEFAULT_BOX_SCALE, mask_boxes, xyxy_to_xywh
from gatepose.dataset.imports.records import RawGate, RawImage
from gatepose.dataset.imports.split import choose_val, evenly_spaced, find_sequences
from gatepose.dataset.labels import KEYPOINT_NAMES, write_labels
from gatepose.errors import ConfigError, InputError

__all__ = ["FORMATS", "ImportConfig", "ImportResult", "import_dataset", "read_source"]

FORMATS = ("corners-csv", "coco", "cvat", "yolo")
REPORT = "import_report.json"


@dataclass(frozen=True)
class ImportConfig:
    """Settings of ``gatepose dataset import`` (defaults reproduce the shared real set's import).

    ``masks``: "auto" (``mask_<stem>.png`` / ``<stem>_mask.png`` next to each image),
    "none", or a folder. ``val``: "auto", "none" or sequence indices / names
    ("1", "0,2", "seq-232-331"). ``train_max``: keep only that many training images,
    evenly spaced over the training sequences (None: all). ``prefix``: name images
    ``<sequence>__<name>``.
    """

    format: str = "corners-csv"
    images_dir: str | None = None
    masks: str = "auto"
    box_scale: float = DEFAULT_BOX_SCALE  # washington-ob-race README: outer = 1.40 x inner
    sigmas: tuple[float, ...] = (0.025,)  # thesis: kpt_oks_sigmas 0.025 for every corner
    val: str = "auto"
    seq_gap: int = 10
    train_max: int | None = None
    prefix: bool = True
    label: str = "gate"
    overwrite: bool = False

    def __post_init__(self) -> None:
        if self.format not in FORMATS:
            raise ConfigError(f"--format: {self.format!r} is not one of {', '.join(FORMATS)}")
        if not 1.0 <= float(self.box_scale) <= 4.0:
            raise ConfigError(f"--box-scale: must be in [1, 4], got {self.box_scale}")
        if self.train_max is not None and int(self.train_max) < 1:
            raise ConfigError(f"--train-max: must be >= 1, got {self.train_max}")
        if len(self.sigmas) not in (1, 4) or not all(float(s) > 0 for s in self.sigmas):
            raise ConfigError(f"--sigmas: one or 4 positive values, got {list(self.sigmas)}")

    @classmethod
    def from_dict(cls, d: dict) -> "ImportConfig":
        """From a mapping (e.g. a YAML file's); unknown keys are a ConfigError."""
        known = set(cls.__dataclass_fields__)
        bad = sorted(set(d) - known)
        if bad:
            raise ConfigError(f"import config: unknown field(s) {bad} (known: {sorted(known)})")
        d = dict(d)
        if "sigmas" in d:
            s = d["sigmas"]
            d["sigmas"] = tuple(float(v) for v in (s if isinstance(s, (list, tuple)) else [s]))
        return cls(**d)


@dataclass
class ImportResult:
    """What ``import_dataset`` wrote (also ``import_report.json``)."""

    yaml_path: Path
    root: Path
    source: str
    format: str
    n_images: dict = field(default_factory=dict)  # split -> images
    n_gates: dict = field(default_factory=dict)  # split -> gate labels
    boxes: dict = field(default_factory=dict)  # box source -> gates
    n_corners_out_of_image: int = 0
    corners_out_of_image: list = field(default_factory=list)  # {image, where, corner, x, y}
    n_duplicates_dropped: int = 0
    n_gates_dropped: int = 0  # fewer than 2 labelled corners, or no box in the image
    dropped: list = field(default_factory=list)  # {where, reason}
    n_images_with_mask: int = 0
    sequences: list = field(default_factory=list)  # {name, first, last, n_images, split, ...}
    train_max: int | None = None
    n_train_available: int = 0
    config: dict = field(default_factory=dict)

    def to_dict(self) -> dict:
        d = asdict(self)
        d["yaml_path"], d["root"] = str(self.yaml_path), str(self.root)
        return d

    def summary(self) -> str:
        b = ", ".join(f"{v} {k}" for k, v in self.boxes.items()) or "none"
        lines = [f"dataset {self.yaml_path} ({self.format} import of {self.source})"]
        for split in ("train", "val"):
            seqs = [s["name"] for s in self.sequences if s["split"] == split]
            lines.append(f"  {split}: {self.n_images.get(split, 0)} images, {self.n_gates.get(split, 0)} "
                         f"gates from {len(seqs)} sequence(s) {', '.join(seqs)}")
        if self.train_max is not None:
            lines.append(f"  --train-max {self.train_max}: kept {self.n_images.get('train', 0)} of "
                         f"{self.n_train_available} training images, evenly spaced")
        lines.append(f"  boxes: {b} ({self.n_images_with_mask} images with a mask)")
        lines.append(f"  corners out of image: {self.n_corners_out_of_image} (visibility 0); "
                     f"duplicate gates dropped: {self.n_duplicates_dropped}; "
                     f"gates dropped: {self.n_gates_dropped}")
        return "\n".join(lines)


def read_source(src: str | Path, config: ImportConfig) -> list[RawImage]:
    """The labelled images of ``src`` in ``config.format`` (see the format modules)."""
    src = Path(src)
    if not src.exists():
        raise InputError(f"{src}: not found")
    if config.format == "yolo":
        from gatepose.dataset.imports.yolo import read_yolo

        return read_yolo(src, config.images_dir)
    suffix = {"corners-csv": ".csv", "coco": ".json", "cvat": ".xml"}[config.format]
    if src.is_dir():
        files = sorted(p for p in src.iterdir() if p.suffix.lower() == suffix)
        if len(files) != 1:
            raise InputError(f"{src}: expected one *{suffix} label file in the folder, found "
                             f"{len(files)}; give the file")
        src = files[0]
    if config.format == "corners-csv":
        from gatepose.dataset.imports.corners_csv import read_corners_csv

        return read_corners_csv(src, config.images_dir)
    if config.format == "coco":
        from gatepose.dataset.imports.coco import read_coco

        return read_coco(src, config.images_dir, config.label)
    from gatepose.dataset.imports.cvat import read_cvat

    return read_cvat(src, config.images_dir, config.label)


def find_mask(image: Path, masks: str) -> Path | None:
    """The mask of ``image``: ``mask_<stem>``, ``<stem>_mask`` or, for an ``img_N`` /
    ``image_N`` stem, ``mask_N`` (.png or the image's extension), beside the image for
    "auto", in folder ``masks`` otherwise (there also under the image's own name)."""
    if masks == "none":
        return None
    folder = image.parent if masks == "auto" else Path(masks)
    stem = image.stem
    names = [f"mask_{stem}", f"{stem}_mask"] + ([stem] if masks != "auto" else [])
    m = re.match(r"^(img|image)(?=[_\-\d])", stem, flags=re.IGNORECASE)
    if m:
        names.append("mask" + stem[m.end():])
    for n in names:
        for ext in dict.fromkeys((image.suffix, ".png")):
            p = folder / f"{n}{ext}"
            if p.is_file():
                return p
    return None


def _load_mask(path: Path, width: int, height: int) -> np.ndarray:
    import cv2

    m = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
    if m is None:
        raise InputError(f"{path}: cannot read mask image")
    if m.shape != (height, width):
        raise InputError(f"{path}: mask is {m.shape[1]}x{m.shape[0]} px, its image {width}x{height}")
    return m


def _clean(im: RawImage, result: ImportResult) -> list[tuple[RawGate, np.ndarray]]:
    """Drop duplicate gates; (gate, visibility with out-of-image corners set to 0) per gate."""
    out, seen = [], set()
    for g in im.gates:
        key = (tuple(np.round(g.corners_px, 3).ravel().tolist()), tuple(g.visibility.tolist()))
        if key in seen:
            result.n_duplicates_dropped += 1
            result.dropped.append({"where": g.where, "reason": "duplicate of an earlier gate"})
            continue
        seen.add(key)
        x, y = g.corners_px[:, 0], g.corners_px[:, 1]
        inside = (x >= 0) & (x < im.width) & (y >= 0) & (y < im.height)
        vis = np.where(inside, g.visibility, 0)
        for k in np.flatnonzero((g.visibility > 0) & ~inside):
            result.n_corners_out_of_image += 1
            result.corners_out_of_image.append({"image": im.path.name, "where": g.where, "corner": KEYPOINT_NAMES[k],
                                                "x": float(x[k]), "y": float(y[k])})
        out.append((g, vis))
    return out


def _labels(im: RawImage, config: ImportConfig, result: ImportResult) -> list[GateLabel]:
    """The YOLO-pose labels of one image (boxes, visibility, counts in ``result``)."""
    gates = _clean(im, result)
    keep, need = [], []
    for g, vis in gates:
        known = g.corners_px[g.visibility > 0]
        if g.box_xyxy is None and (len(known) < 2 or np.ptp(known[:, 0]) <= 0 or np.ptp(known[:, 1]) <= 0):
            result.n_gates_dropped += 1
            result.dropped.append({"where": g.where, "reason": "fewer than 2 labelled corners spanning a box"})
            continue
        keep.append((g, vis))
        if g.box_xyxy is None:
            need.append(known)
    mask_path = find_mask(im.path, config.masks) if need else None
    mask = _load_mask(mask_path, im.width, im.height) if mask_path else None
    result.n_images_with_mask += int(mask is not None)
    boxes = iter(mask_boxes(mask, need, im.width, im.height, config.box_scale))
    labels = []
    for g, vis in keep:
        if g.box_xyxy is not None:
            box, src = g.box_xyxy, "label"
        else:
            b = next(boxes)
            box, src = b.box_xyxy, b.source
        box = np.clip(np.asarray(box, float), 0, [im.width, im.height, im.width, im.height])
        if box[2] - box[0] <= 0 or box[3] - box[1] <= 0:
            result.n_gates_dropped += 1
            result.dropped.append({"where": g.where, "reason": "box outside the image"})
            continue
        result.boxes[src] = result.boxes.get(src, 0) + 1
        corners = np.where(vis[:, None] > 0, g.corners_px, 0.0)
        labels.append(GateLabel(box_xywh=xyxy_to_xywh(box), corners_px=corners, visibility=vis))
    return labels


def _plan(images: list[RawImage], config: ImportConfig, result: ImportResult) -> list[tuple[int, str, str]]:
    """(image index, split, sequence name) of every image to write, sequences into ``result``."""
    paths = [im.path for im in images]
    seqs, val = choose_val(find_sequences(paths, config.seq_gap), config.val, paths)
    train_items = [i for k, s in enumerate(seqs) if k not in val for i in s.items]
    result.n_train_available = len(train_items)
    keep = set(train_items)
    if config.train_max is not None:
        result.train_max = int(config.train_max)
        keep = {train_items[j] for j in evenly_spaced(len(train_items), int(config.train_max))}
    plan = []
    for k, s in enumerate(seqs):
        split = "val" if k in val else "train"
        items = [i for i in s.items if split == "val" or i in keep]
        plan += [(i, split, s.name) for i in items]
        result.sequences.append({"index": k, "name": s.name, "first": s.first, "last": s.last,
                                 "n_images": len(s.items), "n_kept": len(items), "split": split,
                                 "cut": s.cut})
    return plan


def _dataset_name(im: RawImage, seq: str, prefix: bool) -> str:
    """``<seq>__<name>``; an earlier ``<source>__`` prefix (a re-imported dataset) is replaced."""
    from gatepose.train.dataset_yaml import SEP

    name = im.path.name
    return f"{seq}{SEP}{name.split(SEP, 1)[1] if SEP in name else name}" if prefix else name


def _check_out(out: Path, src: Path, images: Sequence[RawImage] = (), overwrite: bool = False) -> None:
    """Refuse an ``out`` that is a file, non-empty (unless ``overwrite`` of a dataset) or holds the source."""
    if out.exists() and not out.is_dir():
        raise ConfigError(f"{out}: --out exists and is not a folder")
    o = out.resolve()
    for p in [src, *(im.path for im in images)]:
        if p.resolve() == o or o in p.resolve().parents:
            raise ConfigError(f"{out}: --out holds the source ({p}); pick another folder")
    if out.is_dir() and any(out.iterdir()):
        if not overwrite:
            raise ConfigError(f"{out}: --out is not empty; pass --overwrite to replace it")
        if not ((out / "data.yaml").is_file() or (out / REPORT).is_file()):
            raise ConfigError(f"{out}: --overwrite replaces a dataset folder only (data.yaml or "
                              f"{REPORT} in it), and this is none")


def _swap(tmp: Path, out: Path) -> None:
    """Put the finished ``tmp`` at ``out``: rename, replacing an earlier ``out`` atomically."""
    old = out.parent / f".{out.name}.old-{os.getpid()}" if out.exists() else None
    if old is not None:
        os.rename(out, old)
    try:
        os.rename(tmp, out)
    except BaseException:
        if old is not None:
            os.rename(old, out)
        raise
    if old is not None:
        shutil.rmtree(old, ignore_errors=True)


def _write(tmp: Path, out: Path, images: list[RawImage], plan: list[tuple[int, str, str]],
           labels: dict[int, list[GateLabel]], config: ImportConfig, result: ImportResult) -> None:
    from gatepose.train.dataset_yaml import _link, dataset_dict, write_dataset_yaml

    splits = ["train"] + (["val"] if result.n_images.get("val") else [])
    for split in splits:
        (tmp / "images" / split).mkdir(parents=True)
        (tmp / "labels" / split).mkdir(parents=True)
    names: dict[str, Path] = {}
    for i, split, seq in plan:
        im = images[i]
        name = _dataset_name(im, seq, config.prefix)
        if name in names:
            raise ConfigError(f"two images would both be named {name}: {names[name]} and {im.path}; "
                              "keep the sequence prefix (drop --no-prefix)")
        names[name] = im.path
        _link(im.path, tmp / "images" / split / name)
        write_labels(tmp / "labels" / split / f"{Path(name).stem}.txt", labels[i], im.width, im.height)
    sigmas = config.sigmas[0] if len(config.sigmas) == 1 else list(config.sigmas)
    val = "images/val" if "val" in splits else "images/train"
    write_dataset_yaml(tmp / "data.yaml", dataset_dict(out, sigmas, train="images/train", val=val))
    (tmp / REPORT).write_text(json.dumps(result.to_dict(), indent=2) + "\n")


def import_dataset(src: str | Path, out_dir: str | Path, config: ImportConfig | None = None) -> ImportResult:
    """Import labelled images at ``src`` into an Ultralytics pose dataset at ``out_dir``.

    ``src``: the label file (CSV / COCO JSON / CVAT XML) or a folder holding exactly one,
    or for ``yolo`` a dataset folder or data.yaml. See the module docstring for what is
    written and how labels are judged. Nothing is left at ``out_dir`` on failure.

    Raises InputError (bad or missing source files, naming file, line / id and field)
    and ConfigError (bad options, an ``out_dir`` that is not empty without
    ``overwrite``).
    """
    from tqdm import tqdm

    config = config or ImportConfig()
    src, out = Path(src), Path(out_dir)
    if config.masks not in ("auto", "none") and not Path(config.masks).is_dir():
        raise ConfigError(f"--masks: folder {config.masks} not found (or say auto / none)")
    _check_out(out, src, overwrite=config.overwrite)
    images = read_source(src, config)
    _check_out(out, src, images, config.overwrite)
    result = ImportResult(yaml_path=out / "data.yaml", root=out.resolve(), source=str(src),
                          format=config.format, config=asdict(config))
    plan = _plan(images, config, result)
    labels = {i: _labels(images[i], config, result)
              for i, _, _ in tqdm(plan, desc="import", unit="img", disable=None, leave=False)}
    for split in ("train", "val"):
        idx = [i for i, s, _ in plan if s == split]
        result.n_images[split] = len(idx)
        result.n_gates[split] = sum(len(labels[i]) for i in idx)
    if not result.n_images["train"]:
        raise InputError(f"{src}: no training image to write")
    tmp = out.parent / f".{out.name}.import-{os.getpid()}"
    shutil.rmtree(tmp, ignore_errors=True)
    try:
        _write(tmp, out, images, plan, labels, config, result)
        _swap(tmp, out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return result
