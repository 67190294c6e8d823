"""Reading an Ultralytics dataset YAML as a plain mapping (no Ultralytics import).

Shared by training (``gatepose.train.dataset_yaml``) and evaluation
(``gatepose.evaluation.keypoint_val``), which must not import ``gatepose.train``.
"""

from __future__ import annotations

from pathlib import Path

from gatepose.errors import InputError

__all__ = ["load_yaml_mapping", "dataset_images", "label_path"]

_IMG_EXT = (".jpg", ".jpeg", ".png", ".bmp")


def load_yaml_mapping(path: str | Path) -> dict:
    """The YAML file at ``path`` as a dict; InputError naming the file if missing or not a mapping."""
    from gatepose.config import read_yaml_mapping

    return read_yaml_mapping(path, "dataset YAML", InputError, allow_empty=False)


def dataset_images(data_yaml: str | Path, split: str = "val") -> tuple[list[Path], dict]:
    """(image paths of ``split``, the YAML mapping) of an Ultralytics dataset YAML.

    ``split`` entries may be folders, image-list TXT files or lists of them, relative to
    the YAML's ``path``. Sorted, like Ultralytics.
    """
    data_yaml = Path(data_yaml)
    d = load_yaml_mapping(data_yaml)
    if d.get(split) in (None, ""):
        raise InputError(f"{data_yaml}: field '{split}' missing")
    root = Path(d.get("path") or data_yaml.parent)
    if not root.is_absolute():
        root = data_yaml.parent / root
    entries = d[split] if isinstance(d[split], list) else [d[split]]
    imgs: list[Path] = []
    for e in entries:
        p = Path(e) if Path(e).is_absolute() else root / e
        if p.is_dir():
            imgs += [q for q in p.rglob("*") if q.suffix.lower() in _IMG_EXT]
        elif p.is_file() and p.suffix == ".txt":
            for line in p.read_text().splitlines():
                line = line.strip()
                if line:
                    q = Path(line.replace("./", str(p.parent) + "/", 1) if line.startswith("./") else line)
                    imgs.append(q if q.is_absolute() else root / q)
        elif p.is_file():
            imgs.append(p)
        else:
            raise InputError(f"{data_yaml}: {split} entry {e!r} not found ({p})")
    if not imgs:
        raise InputError(f"{data_yaml}: no images in split '{split}'")
    return sorted(imgs, key=str), d


def label_path(img: str | Path) -> Path:
    """The label TXT of a dataset image (``.../images/...`` -> ``.../labels/....txt``)."""
    s = str(img)
    a, b = "/images/", "/labels/"
    if a in s:
        head, tail = s.rsplit(a, 1)
        s = head + b + tail
    return Path(s).with_suffix(".txt")
