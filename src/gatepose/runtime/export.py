"""Export a trained Ultralytics pose ``.pt`` to ONNX / OpenVINO / TensorRT with a metadata sidecar.

This is the only place in ``gatepose.runtime`` that touches torch and Ultralytics, and it
imports them inside :func:`export_model`. Everything downstream (``GateDetector``) reads
the exported file plus its sidecar and never needs torch.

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

import hashlib
import json
import os
import shutil
import sys
import tempfile
from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

from gatepose.errors import ConfigError, InputError, MissingDependencyError

__all__ = ["ExportResult", "export_model", "metadata_path_for", "read_metadata",
           "write_metadata", "default_export_path", "build_untrained_pose_pt", "FORMATS",
           "METADATA_SCHEMA", "prepare_ultralytics_offline"]

FORMATS = ("onnx", "openvino", "engine")
METADATA_SCHEMA = "gatepose.model-metadata/1"


@dataclass(frozen=True)
class ExportResult:
    """What :func:`export_model` wrote: the model (file or OpenVINO folder) and its sidecar."""

    model_path: Path
    metadata_path: Path
    format: str
    imgsz: tuple[int, int]
    precision: str
    seconds: float
    metadata: dict = field(default_factory=dict)

    def to_dict(self) -> dict:
        return {"model_path": str(self.model_path), "metadata_path": str(self.metadata_path),
                "format": self.format, "imgsz": list(self.imgsz), "precision": self.precision,
                "seconds": round(self.seconds, 3), "metadata": self.metadata}

    def summary(self) -> str:
        return (f"exported {self.format} ({self.precision}, imgsz {self.imgsz[0]}x{self.imgsz[1]}) "
                f"in {self.seconds:.1f} s -> {self.model_path}\nmetadata -> {self.metadata_path}")


# ---------------------------------------------------------------- metadata sidecar

def metadata_path_for(model_path: str | Path) -> Path:
    """The sidecar of a model: ``<file>.json``; for an OpenVINO folder, that of its ``.xml``."""
    p = Path(model_path)
    if p.is_dir():
        xmls = sorted(p.glob("*.xml"))
        if not xmls:
            raise InputError(f"{p}: no .xml model in this OpenVINO folder")
        p = xmls[0]
    return p.with_name(p.name + ".json")


def write_metadata(model_path: str | Path, metadata: dict) -> Path:
    """Write ``metadata`` as the sidecar of ``model_path`` atomically; returns the sidecar path."""
    out = metadata_path_for(model_path)
    tmp = out.with_name(out.name + ".tmp")
    tmp.write_text(json.dumps(metadata, indent=2, sort_keys=True) + "\n")
    os.replace(tmp, out)
    return out


def _parse_literal(value: str) -> Any:
    import ast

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
    model_file = p
    if p.is_dir():
        xmls = sorted(p.glob("*.xml"))
        if not xmls:
            raise InputError(f"{p}: no .xml model in this OpenVINO folder")
        model_file = xmls[0]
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


def _sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def _training_sigmas(yolo_model) -> tuple[list[float] | None, str]:
    """OKS sigmas the ``.pt`` was trained with: model attribute, else its dataset YAML."""
    inner = getattr(yolo_model, "model", None)
    s = getattr(inner, "kpt_oks_sigmas", None)
    if s is not None:
        try:
            return [float(v) for v in list(s)], "model.kpt_oks_sigmas"
        except TypeError:
            pass
    ckpt = getattr(yolo_model, "ckpt", None) or {}
    train_args = ckpt.get("train_args") or getattr(inner, "args", None) or {}
    data = train_args.get("data") if isinstance(train_args, dict) else None
    if data and Path(str(data)).is_file():
        import yaml

        try:
            d = yaml.safe_load(Path(str(data)).read_text()) or {}
        except yaml.YAMLError:
            d = {}
        if d.get("kpt_oks_sigmas") is not None:
            return [float(v) for v in d["kpt_oks_sigmas"]], f"dataset YAML {data}"
    return None, "unknown"


# ---------------------------------------------------------------- Ultralytics offline

def prepare_ultralytics_offline(config_dir: str | Path | None = None) -> Path:
    """Make Ultralytics work offline: private ``YOLO_CONFIG_DIR`` with a font, no sync.

    Must run before ``import ultralytics`` for the config dir to apply; once imported, the
    font is still copied into Ultralytics' own config dir so ``check_font`` never
    downloads. Returns the config dir in use.
    """
    import matplotlib

    os.environ.setdefault("YOLO_OFFLINE", "1")
    if "ultralytics" not in sys.modules and not os.environ.get("YOLO_CONFIG_DIR"):
        base = Path(config_dir) if config_dir else Path(tempfile.gettempdir()) / f"gatepose-yolo-{os.getuid()}"
        os.environ["YOLO_CONFIG_DIR"] = str(base)
    from ultralytics.utils import SETTINGS, USER_CONFIG_DIR

    font = USER_CONFIG_DIR / "Arial.ttf"
    if not font.exists():
        USER_CONFIG_DIR.mkdir(parents=True, exist_ok=True)
        shutil.copy(Path(matplotlib.get_data_path()) / "fonts" / "ttf" / "DejaVuSans.ttf", font)
    off = {"sync": False, "clearml": False, "comet": False, "dvc": False, "mlflow": False, "raytune": False, "vscode_msg": False, "openvino_msg": False}
    if any(SETTINGS.get(k) != v for k, v in off.items()):
        SETTINGS.update(off)
    return Path(USER_CONFIG_DIR)


# ---------------------------------------------------------------- export

def _precision(half: bool, int8: bool) -> str:
    if half and int8:
        raise ConfigError("--half and --int8 exclude each other")
    return "int8" if int8 else "fp16" if half else "fp32"


def default_export_path(model_pt: str | Path, imgsz: int | tuple[int, int], format: str = "onnx",
                        precision: str = "fp32") -> Path:
    """Where :func:`export_model` writes by default (the naming convention of this module)."""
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


def _check_engine_possible() -> None:
    try:
        import tensorrt  # noqa: F401
    except ImportError:
        raise MissingDependencyError(
            "--format engine needs NVIDIA TensorRT (pip install tensorrt) and a CUDA GPU; "
            "tensorrt is not installed") from None
    import torch

    if not torch.cuda.is_available():
        raise ConfigError("--format engine needs a CUDA GPU; torch sees none")


def export_model(model_pt: str | Path, imgsz: int | tuple[int, int] = 224, format: str = "onnx",
                 half: bool = False, int8: bool = False, data: str | Path | None = None,
                 out: str | Path | None = None, opset: int | None = None) -> ExportResult:
    """Export ``model_pt`` (an Ultralytics pose ``.pt``) and write its metadata sidecar.

    Args:
        model_pt: trained weights (``.pt``).
        imgsz: square input size (int) or (h, w); fixed (static) shape, batch 1.
        format: ``onnx``, ``openvino`` or ``engine`` (TensorRT; needs tensorrt and a GPU).
        half: FP16 weights (ONNX: converted graph with fp32 I/O; OpenVINO: fp16 IR; TRT fp16).
        int8: INT8 post-training quantisation; needs ``data`` (calibration dataset YAML).
        data: dataset YAML for INT8 calibration.
        out: output path (a ``.onnx``/``.engine`` file or an OpenVINO folder); default
            :func:`default_export_path`.
        opset: ONNX opset (default: Ultralytics' choice).

    Returns:
        ExportResult with the model path, sidecar path and metadata written.

    Raises:
        InputError: ``model_pt`` missing or not a ``.pt``; ConfigError for bad options;
        MissingDependencyError when the format's toolchain is absent.
    """
    import time

    t0 = time.perf_counter()
    pt = Path(model_pt)
    if not pt.is_file():
        raise InputError(f"{pt}: model weights not found")
    if pt.suffix != ".pt":
        raise InputError(f"{pt}: expected an Ultralytics .pt file to export")
    if format not in FORMATS:
        raise ConfigError(f"--format must be one of {', '.join(FORMATS)}, got {format!r}")
    precision = _precision(half, int8)
    if int8 and data is None:
        raise ConfigError("--int8 needs --data (a dataset YAML for calibration)")
    if int8 and format == "engine":
        raise ConfigError("INT8 TensorRT engines are not supported here; use --half")
    if data is not None and not Path(data).is_file():
        raise InputError(f"{data}: dataset YAML not found")
    size = (int(imgsz), int(imgsz)) if isinstance(imgsz, (int, float)) else tuple(int(v) for v in imgsz)
    if len(size) != 2 or min(size) < 32 or size[0] % 32 or size[1] % 32:
        raise ConfigError(f"--imgsz must be a multiple of 32 (stride), got {imgsz}")
    if format == "engine":
        _check_engine_possible()
    if int8 and format == "openvino":
        try:
            import nncf  # noqa: F401
        except ImportError:
            raise MissingDependencyError("OpenVINO INT8 export needs nncf (pip install nncf)") from None
    dest = Path(out) if out is not None else default_export_path(pt, size, format, precision)
    if format == "openvino" and dest.suffix:
        raise ConfigError(f"--out for openvino is a folder name, got {dest}")
    dest.parent.mkdir(parents=True, exist_ok=True)

    prepare_ultralytics_offline()
    from ultralytics import YOLO

    # Export inside a private folder so Ultralytics' own names never clash with or
    # overwrite neighbouring files; move the result into place at the end (atomic per file).
    stem = dest.stem if format != "openvino" else dest.name.removesuffix("_openvino_model")
    work = Path(tempfile.mkdtemp(prefix=".export-", dir=dest.parent))
    try:
        work_pt = work / f"{stem}.pt"
        shutil.copy(pt, work_pt)
        yolo = YOLO(str(work_pt), task="pose")
        if getattr(yolo, "task", None) != "pose":
            raise InputError(f"{pt}: not a pose model (task {yolo.task!r})")
        kwargs: dict[str, Any] = dict(format=format, imgsz=list(size), batch=1, dynamic=False,
                                      simplify=True, device=0 if format == "engine" else "cpu",
                                      verbose=False)
        if precision == "fp16":
            kwargs["quantize"] = 16
        elif precision == "int8":
            kwargs["quantize"] = 8
            kwargs["data"] = str(data)
        if opset is not None:
            kwargs["opset"] = int(opset)
        produced = yolo.export(**kwargs)
        if produced is None:
            raise ConfigError(f"Ultralytics {format} export failed (see the log above)")
        produced = Path(produced)
        sigmas, sigmas_source = _training_sigmas(yolo)
        inner = yolo.model
        kpt_shape = [int(v) for v in inner.model[-1].kpt_shape]
        nl = len(inner.stride)
        anchors = int(sum((size[0] // int(s)) * (size[1] // int(s)) for s in inner.stride[:nl]))
        train_args = (getattr(yolo, "ckpt", None) or {}).get("train_args") or {}
        import ultralytics

        meta = {
            "schema": METADATA_SCHEMA,
            "task": "pose",
            "format": format,
            "precision": precision,
            "imgsz": list(size),
            "batch": 1,
            "stride": int(max(inner.stride)),
            "kpt_shape": kpt_shape,
            "names": {int(k): v for k, v in inner.names.items()},
            "output_shape": [1, 4 + len(inner.names) + kpt_shape[0] * kpt_shape[1], anchors],
            "kpt_oks_sigmas": sigmas,
            "kpt_oks_sigmas_source": sigmas_source,
            "letterbox": {"auto": False, "center": True, "pad_value": 114, "interpolation": "linear"},
            "input": {"layout": "NCHW", "channels": "RGB", "scale": 1 / 255},
            "source_pt": pt.name,
            "source_sha256": _sha256(pt),
            "train_imgsz": train_args.get("imgsz"),
            "train_data": str(train_args["data"]) if train_args.get("data") else None,
            "untrained": bool((getattr(yolo, "ckpt", None) or {}).get("untrained", False)),
            "exported_at": datetime.now(timezone.utc).isoformat(timespec="seconds"),
            "exporter": f"ultralytics {ultralytics.__version__}",
        }
        if format == "openvino":
            xml = next(produced.glob("*.xml"))
            write_metadata(xml, meta)
            if dest.exists():
                shutil.rmtree(dest)
            os.replace(produced, dest)
            model_path = dest
        else:
            write_metadata(produced, meta)
            os.replace(produced, dest)
            os.replace(produced.with_name(produced.name + ".json"), dest.with_name(dest.name + ".json"))
            model_path = dest
    finally:
        shutil.rmtree(work, ignore_errors=True)
    return ExportResult(model_path=model_path, metadata_path=metadata_path_for(model_path),
                        format=format, imgsz=size, precision=precision,
                        seconds=time.perf_counter() - t0, metadata=meta)


def build_untrained_pose_pt(out: str | Path, model_yaml: str = "yolov8n-pose.yaml",
                            kpt_shape: tuple[int, int] = (4, 3), seed: int = 0) -> Path:
    """Write a randomly initialised 4-corner pose ``.pt`` (same network, no training).

    For speed measurements only: latency does not depend on the weights, so every input
    size can be timed before a trained model exists. Its detections are meaningless.
    """
    prepare_ultralytics_offline()
    import torch
    from ultralytics.nn.tasks import PoseModel

    torch.manual_seed(seed)
    model = PoseModel(cfg=model_yaml, nc=1, data_kpt_shape=tuple(kpt_shape), verbose=False)
    model.names = {0: "gate"}
    args = {"task": "pose", "imgsz": 640, "model": model_yaml, "data": None}
    model.args = args
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(out.name + ".tmp")
    torch.save({"model": model.half(), "train_args": args, "untrained": True}, tmp)
    os.replace(tmp, out)
    return out
