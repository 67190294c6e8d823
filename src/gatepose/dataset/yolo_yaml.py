"""Reading an Ultralytics dataset YAML as a plain mapping (no Ultralytics import).

Shared by training (``gatepose.train.dataset_yaml``) and evaluation
(``gatepose.evaluation.keypoint_val``), which must not import ``gatepose.train``.
"""

from __future__ import annotations

from pathlib import Path

from gatepose.errors import InputError

__all__ = ["load_yaml_mapping"]


def load_yaml_mapping(path: str | Path) -> dict:
    """The YAML file at ``path`` as a dict; InputError naming the file if missing or not a mapping."""
    import yaml

    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: dataset YAML not found")
    try:
        d = yaml.safe_load(path.read_text())
    except yaml.YAMLError as e:
        raise InputError(f"{path}: invalid YAML: {e}") from None
    if not isinstance(d, dict):
        raise InputError(f"{path}: not a dataset YAML mapping")
    return d
