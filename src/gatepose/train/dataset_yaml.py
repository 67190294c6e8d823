"""Ultralytics pose dataset over TII flights and random scenes, without copying images.

Layout written under ``out_dir``::

    data.yaml                       Ultralytics dataset YAML (absolute ``path``)
    images/train/<source>__<stem>.jpg -> symlink to the original image
    images/val/...
    labels/train/<source>__<stem>.txt   copy of the YOLO-pose label (Ultralytics finds
    labels/val/...                      it by replacing /images/ with /labels/)
    gatepose-dataset.json           what was built from where (provenance, counts)

``<source>`` is the flight name (``flight-06a-ellipse``) or the scene set's folder name,
so the per-flight breakdown of ``gatepose val`` can read it back from the file name
(``source_of``). Split by flight as in the thesis (flights 06 and 09 are the test set):
the flights named in ``val`` go to ``val``, every other flight and all scenes to
``train``. An image without a label file is kept as a background image.
"""

from __future__ import annotations

import json
import os
import shutil
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterable, Sequence

from gatepose.atomic import atomic_write_text
from gatepose.dataset.tii_layout import FlightLayout
from gatepose.dataset.yolo_yaml import load_yaml_mapping
from gatepose.errors import ConfigError, InputError
from gatepose.gate import CORNER_NAMES, FLIP_LR

__all__ = ["KPT_NAMES", "FLIP_IDX", "SEP", "DatasetBuildResult", "build_dataset",
           "dataset_dict", "write_dataset_yaml", "with_sigmas", "read_dataset_yaml",
           "source_of", "find_flights", "find_scene_sets", "THESIS_VAL_FLIGHTS"]

KPT_NAMES = CORNER_NAMES  # inner corners as seen in the image
FLIP_IDX = FLIP_LR  # a left-right flip swaps tl<->tr and br<->bl
SEP = "__"  # <source>__<stem>
THESIS_VAL_FLIGHTS = ("flight-06a-ellipse", "flight-09a-lemniscate")
IMG_EXT = (".jpg", ".jpeg", ".png", ".bmp")
MARKER = "gatepose-dataset.json"


def source_of(image_path: str | Path) -> str:
    """Flight / scene-set name of a dataset image ``<source>__<stem>.jpg`` ('' if none)."""
    stem = Path(image_path).stem
    return stem.split(SEP, 1)[0] if SEP in stem else ""


def dataset_dict(root: str | Path, sigmas: Sequence[float] | float | None = 0.025,
                 train: str = "images/train", val: str = "images/val") -> dict:
    """The Ultralytics pose dataset mapping (kpt_shape [4, 3], flip_idx, names, sigmas).

    ``sigmas``: one value for all 4 corners, 4 values, or None (Ultralytics then uses
    1/nkpt = 0.25 for loss and validator).
    """
    d = {"path": str(Path(root).resolve()), "train": train, "val": val,
         "kpt_shape": [4, 3], "flip_idx": list(FLIP_IDX), "names": {0: "gate"},
         "kpt_names": {0: list(KPT_NAMES)}}
    if sigmas is not None:
        d["kpt_oks_sigmas"] = _sigmas(sigmas)
    return d


def _sigmas(sigmas: Sequence[float] | float) -> list[float]:
    vals = [float(sigmas)] * 4 if isinstance(sigmas, (int, float)) else [float(s) for s in sigmas]
    if len(vals) != 4 or not all(v > 0 for v in vals):
        raise ConfigError(f"kpt_oks_sigmas must be 4 positive values (or one), got {sigmas}")
    return vals


def write_dataset_yaml(path: str | Path, data: dict) -> Path:
    """Write a dataset mapping as YAML (atomic). Returns the path."""
    import yaml

    path = Path(path)
    atomic_write_text(path, yaml.safe_dump(data, sort_keys=False))
    return path


def read_dataset_yaml(path: str | Path) -> dict:
    """Read a dataset YAML and make its ``path`` absolute (relative to the file)."""
    path = Path(path)
    d = load_yaml_mapping(path)
    if "val" not in d:
        raise InputError(f"{path}: not an Ultralytics dataset YAML (no 'val' field)")
    root = Path(d.get("path") or path.parent)
    if not root.is_absolute():
        root = (path.parent / root) if (path.parent / root).exists() else root.resolve()
    d["path"] = str(root.resolve())
    return d


def with_sigmas(data_yaml: str | Path, sigmas: Sequence[float] | float, out_path: str | Path) -> Path:
    """Copy a dataset YAML to ``out_path`` with ``kpt_oks_sigmas`` replaced (absolute path).

    The curriculum keeps each stage's sigmas in its own dataset YAML, the one place
    Ultralytics reads them for the loss (``model.kpt_oks_sigmas``) and the validator
    (``PoseValidator.sigma``), and which a DDP re-launch reads again.
    """
    d = read_dataset_yaml(data_yaml)
    d["kpt_oks_sigmas"] = _sigmas(sigmas)
    return write_dataset_yaml(out_path, d)


def _images(folder: Path) -> list[Path]:
    return sorted(p for p in folder.iterdir() if p.suffix.lower() in IMG_EXT and p.is_file())


def find_flights(dirs: Iterable[str | Path]) -> list[Path]:
    """Flight folders (TII layout, ``<flight>/camera_<flight>/``) in ``dirs``: each dir is
    a flight folder or a folder of flight folders (e.g. ``data/autonomous``)."""
    out: list[Path] = []
    for d in dirs:
        d = Path(d)
        if not d.is_dir():
            raise InputError(f"{d}: flights folder not found")
        if (d / f"camera_{d.name}").is_dir():
            out.append(d)
            continue
        found = [c for c in sorted(d.iterdir()) if (c / f"camera_{c.name}").is_dir()]
        if not found:
            raise InputError(f"{d}: neither a flight folder (camera_{d.name}/) nor a folder "
                             "of flight folders")
        out.extend(found)
    return out


def find_scene_sets(dirs: Iterable[str | Path]) -> list[Path]:
    """Scene-set folders (``images/`` + ``labels/``) in ``dirs`` (the folder or its children)."""
    out: list[Path] = []
    for d in dirs:
        d = Path(d)
        if not d.is_dir():
            raise InputError(f"{d}: scenes folder not found")
        if (d / "images").is_dir():
            out.append(d)
            continue
        found = [c for c in sorted(d.iterdir()) if (c / "images").is_dir()]
        if not found:
            raise InputError(f"{d}: no images/ folder in it or its sub-folders")
        out.extend(found)
    return out


@dataclass
class DatasetBuildResult:
    """What ``build_dataset`` wrote: the YAML and image/label counts per split and source."""

    yaml_path: Path
    root: Path
    n_images: dict = field(default_factory=dict)  # split -> images
    n_labels: dict = field(default_factory=dict)  # split -> gate labels (lines)
    per_source: dict = field(default_factory=dict)  # source -> {split, images, gates}
    sigmas: list = field(default_factory=list)

    def to_dict(self) -> dict:
        return {"yaml_path": str(self.yaml_path), "root": str(self.root), "n_images": self.n_images,
                "n_labels": self.n_labels, "per_source": self.per_source, "sigmas": self.sigmas}

    def summary(self) -> str:
        lines = [f"dataset {self.yaml_path}"]
        for split in ("train", "val"):
            srcs = [s for s, v in self.per_source.items() if v["split"] == split]
            lines.append(f"  {split}: {self.n_images.get(split, 0)} images, "
                         f"{self.n_labels.get(split, 0)} gates from {len(srcs)} source(s)")
        return "\n".join(lines)


def _link(src: Path, dst: Path) -> None:
    try:
        os.symlink(src.resolve(), dst)
    except OSError:  # file systems without symlinks: hard link, then copy
        try:
            os.link(src, dst)
        except OSError:
            shutil.copyfile(src, dst)


def build_dataset(flights: Sequence[str | Path] = (), scenes: Sequence[str | Path] = (),
                  val: Sequence[str] = THESIS_VAL_FLIGHTS, out_dir: str | Path = "runs/dataset",
                  sigmas: Sequence[float] | float = 0.025, stride: int = 1,
                  val_stride: int = 1) -> DatasetBuildResult:
    """Build the symlinked Ultralytics pose dataset (see module docstring).

    Args:
        flights: flight folders or folders of flight folders (TII layout).
        scenes: scene-set folders (``images/``, ``labels/``) or folders of them; all train.
        val: flight names for the val split (the thesis' test flights by default).
        out_dir: output folder; rebuilt if it holds an earlier build, refused if it holds
            anything else.
        sigmas: ``kpt_oks_sigmas`` written to ``data.yaml`` (4 values or one).
        stride: keep every ``stride``-th frame of each training flight (120 Hz neighbours
            are near-duplicates; a stride spends a CPU budget on more distinct views).
        val_stride: the same for the val flights (e.g. a quick val set for training).
    """
    if int(stride) < 1 or int(val_stride) < 1:
        raise ConfigError(f"dataset build: strides must be >= 1, got {stride}, {val_stride}")
    out = Path(out_dir)
    flight_dirs = find_flights(flights)
    scene_dirs = find_scene_sets(scenes)
    if not flight_dirs and not scene_dirs:
        raise ConfigError("dataset build: give --flights and/or --scenes")
    val = [v for v in val if v]
    names = [f.name for f in flight_dirs]
    missing = [v for v in val if v not in names]
    if missing:
        raise ConfigError(f"dataset build: --val flight(s) {missing} not among the flights found "
                          f"({names})")
    if len(set(names + [s.name for s in scene_dirs])) != len(names) + len(scene_dirs):
        raise ConfigError("dataset build: two sources share a folder name: "
                          f"{names + [s.name for s in scene_dirs]}")
    if out.exists() and (not out.is_dir() or any(out.iterdir()) and not (out / MARKER).exists()):
        raise ConfigError(f"{out}: not empty and not an earlier gatepose dataset; pick another --out")

    sources: list[tuple[str, str, Path, Path, int]] = []  # name, split, images, labels, stride
    for f in flight_dirs:
        split = "val" if f.name in val else "train"
        sources.append((f.name, split, f / f"camera_{f.name}", FlightLayout.from_dir(f).labels_dir,
                        int(val_stride if split == "val" else stride)))
    for s in scene_dirs:
        sources.append((s.name, "train", s / "images", s / "labels", 1))

    result = DatasetBuildResult(yaml_path=out / "data.yaml", root=out.resolve(),
                                sigmas=_sigmas(sigmas))
    # built beside --out and moved into place: a failed build leaves nothing behind and an
    # earlier build at --out stays as it was
    tmp = out.parent / f".{out.name}.building-{os.getpid()}"
    if tmp.exists():
        shutil.rmtree(tmp)
    try:
        _fill(tmp, sources, result)
        write_dataset_yaml(tmp / "data.yaml", dataset_dict(out, result.sigmas))
        atomic_write_text(tmp / MARKER, json.dumps(result.to_dict(), indent=2))
        old = out.parent / f".{out.name}.old-{os.getpid()}"
        if out.exists():
            os.replace(out, old)
        os.replace(tmp, out)
        shutil.rmtree(old, ignore_errors=True)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return result


def _fill(root: Path, sources: list, result: DatasetBuildResult) -> None:
    """Link the images and write the checked labels of ``sources`` under ``root``; counts
    into ``result``. InputError naming file and line for a malformed label, or an empty split."""
    from gatepose.dataset.labels import parse_label_line

    for split in ("train", "val"):
        (root / "images" / split).mkdir(parents=True, exist_ok=True)
        (root / "labels" / split).mkdir(parents=True, exist_ok=True)
        result.n_images[split] = 0
        result.n_labels[split] = 0
    for name, split, img_dir, lab_dir, step in sources:
        imgs = (_images(img_dir) if img_dir.is_dir() else [])[::step]
        gates = 0
        for img in imgs:
            stem = f"{name}{SEP}{img.stem}"
            _link(img, root / "images" / split / f"{stem}{img.suffix}")
            lab = lab_dir / f"{img.stem}.txt"
            if lab.is_file():
                text = lab.read_text()
                for k, line in enumerate(text.splitlines()):
                    if line.strip():  # what val would find much later
                        parse_label_line(line, where=f"{lab}:{k + 1}")
                        gates += 1
                (root / "labels" / split / f"{stem}.txt").write_text(text)
        result.per_source[name] = {"split": split, "images": len(imgs), "gates": gates,
                                   "dir": str(img_dir.parent.resolve())}
        result.n_images[split] += len(imgs)
        result.n_labels[split] += gates
    if result.n_images["train"] == 0 or result.n_images["val"] == 0:
        raise InputError(f"dataset build: empty split (images: {result.n_images}); "
                         "check --flights/--scenes/--val")
