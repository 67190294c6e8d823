"""Export a trained Ultralytics pose ``.pt`` to ONNX / OpenVINO / TensorRT with a metadata sidecar.

The torch half of ``gatepose export``: it needs torch and Ultralytics (the ``train``
extra) and imports them inside the functions. What it writes (file names, the sidecar
schema) is defined torch-free in :mod:`gatepose.runtime.metadata`, which the runtime
reads.
"""

from __future__ import annotations

import hashlib
import os
import shutil
import tempfile
from collections.abc import Sequence
from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

from gatepose.atomic import atomic_path
from gatepose.errors import ConfigError, InputError, MissingDependencyError
from gatepose.runtime.metadata import (FORMATS, METADATA_SCHEMA, default_export_path,
                                       metadata_path_for, write_metadata)

__all__ = ["ExportResult", "export_model", "export_sizes", "build_untrained_pose_pt"]


def _offline() -> None:
    """Ultralytics without the network, its settings in a private temp folder."""
    from gatepose.train.offline import prepare_offline

    prepare_offline(Path(tempfile.gettempdir()) / f"gatepose-yolo-{os.getuid()}")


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


# ---------------------------------------------------------------- export

def _precision(half: bool, int8: bool) -> str:
    if half and int8:
        raise ConfigError("--half and --int8 exclude each other")
    return "int8" if int8 else "fp16" if half else "fp32"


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

    _offline()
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
    _offline()
    import torch
    from ultralytics.nn.tasks import PoseModel

    torch.manual_seed(seed)
    model = PoseModel(cfg=model_yaml, nc=1, data_kpt_shape=tuple(kpt_shape), verbose=False)
    model.names = {0: "gate"}
    args = {"task": "pose", "imgsz": 640, "model": model_yaml, "data": None}
    model.args = args
    out = Path(out)
    with atomic_path(out) as tmp:
        torch.save({"model": model.half(), "train_args": args, "untrained": True}, tmp)
    return out


def export_sizes(model_pt: str | Path, sizes: Sequence[int], formats: Sequence[str],
                 out_dir: str | Path) -> Path:
    """Export ``model_pt`` (fp32) at every size in every format into ``out_dir``, named by
    :func:`~gatepose.runtime.metadata.default_export_path`; files already there are kept
    (a cache for the speed bench). Returns ``out_dir``."""
    cache = Path(out_dir)
    cache.mkdir(parents=True, exist_ok=True)
    for s in sorted(set(int(v) for v in sizes)):
        for fmt in formats:
            dest = default_export_path(cache / Path(model_pt).name, s, fmt)
            if not dest.exists():
                export_model(model_pt, imgsz=s, format=fmt, out=dest)
    return cache
