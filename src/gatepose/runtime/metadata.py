"""Exported-model metadata, torch-free: the sidecar, its naming convention and the input size.

``gatepose export`` (:mod:`gatepose.train.export`, the half that needs torch and
Ultralytics) writes a model and, next to it, a sidecar ``<model file>.json``; everything
downstream (``GateDetector``, the speed bench, the report) reads it here and never needs
torch.

Naming convention (what ``gatepose bench speed`` and ``GateDetector`` look for)::

    <dir>/<stem>_<imgsz>[_fp16|_int8].onnx
    <dir>/<stem>_<imgsz>[_fp16|_int8]_openvino_model/<stem>_<imgsz>[_fp16|_int8].xml (+ .bin)
    <dir>/<stem>_<imgsz>[_fp16].engine

and next to every model file its sidecar ``<model file>.json`` (e.g. ``gate_224.onnx.json``,
``gate_224_openvino_model/gate_224.xml.json``) holding input size, keypoint shape, class
names, the training OKS sigmas when the ``.pt`` knows them, the source ``.pt``'s SHA-256
and the export time. The sidecar schema is ``gatepose.model-metadata/1``.
"""

from __future__ import annotations

import ast
import json
import os
from pathlib import Path
from typing import Any

from gatepose.atomic import atomic_write_text
from gatepose.errors import ConfigError, InputError

__all__ = ["FORMATS", "METADATA_SCHEMA", "metadata_path_for", "read_metadata", "write_metadata",
           "default_export_path", "model_input_size", "MODEL_DIR_ENV", "PACKAGE_MODEL_DIR",
           "model_search_path", "shipped_model", "DETECTOR_MODEL", "CROP_MODEL"]

FORMATS = ("onnx", "openvino", "engine")
METADATA_SCHEMA = "gatepose.model-metadata/1"

#: Folders (``os.pathsep``-separated) searched for the shipped models before the package's own.
MODEL_DIR_ENV = "GATEPOSE_MODEL_DIR"
#: The shipped models as package data (``gatepose/data/models`` is the repository's
#: ``models/`` folder, so an editable checkout and a wheel find the same files).
PACKAGE_MODEL_DIR = Path(__file__).resolve().parents[1] / "data" / "models"
#: File names of the shipped default detector and crop model (models/README.md).
DETECTOR_MODEL = "gatepose-yolov8n-pose_224.onnx"
CROP_MODEL = "gatepose-corner-crop.onnx"


def model_search_path() -> list[Path]:
    """Where shipped models are looked for, in order: ``$GATEPOSE_MODEL_DIR``, then the
    package data."""
    env = os.environ.get(MODEL_DIR_ENV, "")
    return [Path(p).expanduser() for p in env.split(os.pathsep) if p] + [PACKAGE_MODEL_DIR]


def shipped_model(name: str) -> Path:
    """The first ``name`` on :func:`model_search_path`; InputError naming every folder tried."""
    dirs = model_search_path()
    for d in dirs:
        if (d / name).exists():
            return d / name
    raise InputError(f"{name}: shipped model not found in {', '.join(str(d) for d in dirs)}; "
                     f"set {MODEL_DIR_ENV} to the folder that holds it or pass its path")


def _model_file(model_path: str | Path) -> Path:
    """The file that carries a model: itself, or an OpenVINO folder's ``.xml``."""
    p = Path(model_path)
    if p.is_dir():
        xmls = sorted(p.glob("*.xml"))
        if not xmls:
            raise InputError(f"{p}: no .xml model in this OpenVINO folder")
        p = xmls[0]
    return p


def metadata_path_for(model_path: str | Path) -> Path:
    """The sidecar of a model: ``<file>.json``; for an OpenVINO folder, that of its ``.xml``."""
    p = _model_file(model_path)
    return p.with_name(p.name + ".json")


def write_metadata(model_path: str | Path, metadata: dict) -> Path:
    """Write ``metadata`` as the sidecar of ``model_path`` atomically; returns the sidecar path."""
    return atomic_write_text(metadata_path_for(model_path),
                             json.dumps(metadata, indent=2, sort_keys=True) + "\n")


def _parse_literal(value: str) -> Any:
    try:
        return ast.literal_eval(value)
    except (ValueError, SyntaxError):
        return value


def _embedded_metadata(model_path: Path) -> dict:
    """Ultralytics' own metadata: ONNX ``metadata_props`` or OpenVINO ``metadata.yaml``."""
    if model_path.suffix == ".onnx":
        try:
            import onnxruntime as ort

            sess_opts = ort.SessionOptions()
            sess_opts.log_severity_level = 3
            meta = ort.InferenceSession(str(model_path), sess_opts,
                                        providers=["CPUExecutionProvider"]).get_modelmeta()
            return {k: _parse_literal(v) for k, v in meta.custom_metadata_map.items()}
        except Exception:  # a broken file is reported by the backend when it loads it
            return {}
    yaml_path = model_path.parent / "metadata.yaml"
    if yaml_path.exists():
        import yaml

        return yaml.safe_load(yaml_path.read_text()) or {}
    return {}


def read_metadata(model_path: str | Path) -> dict:
    """Model metadata: the gatepose sidecar if present, else Ultralytics' embedded metadata.

    Always has ``imgsz`` [h, w], ``kpt_shape`` [K, D], ``names`` {int: str}, ``stride``;
    ``kpt_oks_sigmas`` when known (else absent or None).
    """
    p = Path(model_path)
    if not p.exists():
        raise InputError(f"{p}: model file not found")
    model_file = _model_file(p)
    side = model_file.with_name(model_file.name + ".json")
    meta: dict = {}
    if side.exists():
        try:
            meta = json.loads(side.read_text())
        except json.JSONDecodeError as e:
            raise InputError(f"{side}: line {e.lineno}: invalid JSON ({e.msg})") from None
    else:
        meta = dict(_embedded_metadata(model_file))
    # normalise the fields everyone relies on
    if "imgsz" in meta and meta["imgsz"] is not None:
        sz = meta["imgsz"]
        meta["imgsz"] = [int(sz), int(sz)] if isinstance(sz, (int, float)) else [int(v) for v in sz]
    if isinstance(meta.get("names"), dict):
        meta["names"] = {int(k): v for k, v in meta["names"].items()}
    if meta.get("kpt_shape") is not None:
        meta["kpt_shape"] = [int(v) for v in meta["kpt_shape"]]
    return meta


def model_input_size(model: str | Path | dict) -> int | None:
    """The square input size of a model (path) or of its metadata (dict); None when the
    metadata names no size or a non-square one."""
    meta = model if isinstance(model, dict) else read_metadata(model)
    sz = meta.get("imgsz")
    if not sz:
        return None
    h, w = (sz, sz) if isinstance(sz, (int, float)) else sz
    return int(h) if int(h) == int(w) else None


def default_export_path(model_pt: str | Path, imgsz: int | tuple[int, int], format: str = "onnx",
                        precision: str = "fp32") -> Path:
    """Where ``gatepose export`` writes by default (the naming convention of this module)."""
    pt = Path(model_pt)
    h, w = (imgsz, imgsz) if isinstance(imgsz, int) else imgsz
    size = f"{h}" if h == w else f"{h}x{w}"
    name = f"{pt.stem}_{size}" + ("" if precision == "fp32" else f"_{precision}")
    if format == "onnx":
        return pt.with_name(name + ".onnx")
    if format == "openvino":
        return pt.with_name(name + "_openvino_model")
    if format == "engine":
        return pt.with_name(name + ".engine")
    raise ConfigError(f"format must be one of {FORMATS}, got {format!r}")
