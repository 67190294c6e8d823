"""Import hand-labelled real images into an Ultralytics pose dataset (``gatepose dataset import``).

- ``records``: ``RawImage`` / ``RawGate`` (what the readers return), image lookup
- ``corners_csv``, ``coco``, ``cvat``, ``yolo``: one reader per label format
- ``boxes``: outer-frame boxes from masks or from the corners (x 1.40)
- ``split``: train/val by contiguous frame sequences, ``--train-max`` subsets
- ``build``: ``ImportConfig``, ``ImportResult``, ``import_dataset`` (atomic write)

Nothing is imported at package import time beyond the public names below.
"""

from __future__ import annotations

from gatepose.dataset.imports.build import FORMATS, ImportConfig, ImportResult, import_dataset

__all__ = ["FORMATS", "ImportConfig", "ImportResult", "import_dataset"]
