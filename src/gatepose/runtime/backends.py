"""Inference backends behind one tiny interface: ONNX Runtime and OpenVINO (CPU).

A backend takes a (B, 3, H, W) float array and returns the raw pose-head output
(B, 4 + nc + K * 3, N) float32 (see ``gatepose.runtime.detector`` for its layout).

| backend    | reads                                   | notes                                      |
| ---------- | --------------------------------------- | ------------------------------------------ |
| `ort`      | `.onnx`                                 | fp32 (or the fp16 graph as exported)       |
| `openvino` | `.xml` (+ `.bin`), an OpenVINO folder, or `.onnx` | precision hint: OpenVINO's default on CPUs with AMX is **bf16**; `precision="f32"` for exact fp32 |

``threads`` sets the intra-op thread count (default 2: the target machine's 2 cores).
"""

from __future__ import annotations

from pathlib import Path
from typing import Protocol

import numpy as np

from gatepose.errors import ConfigError, InputError, MissingDependencyError

__all__ = ["Backend", "OrtBackend", "OpenVinoBackend", "BACKENDS", "resolve_backend",
           "resolve_model_file", "open_backend"]

BACKENDS = ("ort", "openvino")
_ALIASES = {"ort": "ort", "onnxruntime": "ort", "onnx": "ort",
            "openvino": "openvino", "ov": "openvino"}
OV_PRECISIONS = {"f32": "f32", "fp32": "f32", "bf16": "bf16", "f16": "f16", "fp16": "f16"}


class Backend(Protocol):
    """What the detector needs from a backend."""

    name: str
    input_hw: tuple[int, int]
    input_dtype: type
    batch: int | None  # fixed batch size, None when dynamic
    input_shape: tuple  # the first input's shape, None where dynamic
    output_shape: tuple  # the first output's shape, None where dynamic

    def run(self, x: np.ndarray) -> np.ndarray:  # (B, 3, H, W) -> (B, C, N) float32
        ...

    def describe(self) -> dict:
        ...


def resolve_model_file(model_path: str | Path) -> Path:
    """The file to load: the path itself, or the ``.xml`` inside an OpenVINO folder."""
    p = Path(model_path)
    if not p.exists():
        raise InputError(f"{p}: model not found")
    if p.is_dir():
        xmls = sorted(p.glob("*.xml"))
        if not xmls:
            raise InputError(f"{p}: folder holds no OpenVINO .xml model")
        return xmls[0]
    return p


def resolve_backend(model_path: str | Path, backend: str | None = None) -> str:
    """Pick the backend: ``backend`` if given, else from the file (.onnx -> ort, .xml/folder -> openvino)."""
    if backend is not None:
        key = _ALIASES.get(str(backend).lower())
        if key is None:
            raise ConfigError(f"backend must be one of {', '.join(BACKENDS)}, got {backend!r}")
        return key
    f = resolve_model_file(model_path)
    if f.suffix == ".onnx":
        return "ort"
    if f.suffix == ".xml":
        return "openvino"
    raise InputError(f"{model_path}: cannot tell the backend from the suffix {f.suffix!r} "
                     "(expected .onnx, .xml or an OpenVINO model folder)")


def _shape_hw(shape, path: Path) -> tuple[tuple[int, int] | None, int | None]:
    """(H, W) and batch of a NCHW input shape; None entries where dynamic."""
    if len(shape) != 4:
        raise InputError(f"{path}: expected a 4-D NCHW input, got shape {shape}")

    def fixed(v):
        return int(v) if isinstance(v, (int, np.integer)) and int(v) > 0 else None

    b, h, w = fixed(shape[0]), fixed(shape[2]), fixed(shape[3])
    return ((h, w) if h and w else None), b


def _static_dims(shape) -> tuple:
    """A model's tensor shape with every dynamic dimension (name, -1, 0, None) as None."""
    return tuple(int(v) if isinstance(v, (int, np.integer)) and int(v) > 0 else None
                 for v in shape)


class OrtBackend:
    """ONNX Runtime CPU session (sequential execution, ``threads`` intra-op threads)."""

    name = "ort"

    def __init__(self, model_path: str | Path, threads: int = 2):
        try:
            import onnxruntime as ort
        except ImportError:  # pragma: no cover - a core dependency
            raise MissingDependencyError("onnxruntime is required (pip install onnxruntime)") from None
        path = resolve_model_file(model_path)
        if path.suffix != ".onnx":
            raise InputError(f"{path}: ONNX Runtime needs a .onnx file")
        opts = ort.SessionOptions()
        opts.intra_op_num_threads = int(threads)
        opts.inter_op_num_threads = 1
        opts.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
        opts.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
        opts.log_severity_level = 3
        # A frame runs two sessions (detector, crop model) back to back on the same cores:
        # threads left spinning after one run starve the other (about 2x per call measured).
        opts.add_session_config_entry("session.intra_op.allow_spinning", "0")
        try:
            self.session = ort.InferenceSession(str(path), opts, providers=["CPUExecutionProvider"])
        except Exception as e:  # onnxruntime raises its own exception types
            raise InputError(f"{path}: ONNX Runtime cannot load the model ({e})") from None
        inp = self.session.get_inputs()[0]
        self.input_name = inp.name
        out = self.session.get_outputs()[0]
        self.output_name = out.name
        self.input_shape, self.output_shape = _static_dims(inp.shape), _static_dims(out.shape)
        self.input_hw, self.batch = _shape_hw(inp.shape, path)
        self.input_dtype = np.float16 if inp.type == "tensor(float16)" else np.float32
        self.threads = int(threads)
        self.path = path

    def run(self, x: np.ndarray) -> np.ndarray:
        y = self.session.run([self.output_name], {self.input_name: x})[0]
        return y if y.dtype == np.float32 else y.astype(np.float32)

    def describe(self) -> dict:
        import onnxruntime as ort

        return {"backend": "ort", "version": ort.__version__, "threads": self.threads,
                "precision": "fp16" if self.input_dtype == np.float16 else "fp32",
                "model": str(self.path)}


class OpenVinoBackend:
    """OpenVINO CPU compiled model, latency hint, one stream, ``threads`` threads.

    ``precision`` is OpenVINO's ``INFERENCE_PRECISION_HINT``: None keeps the device
    default (bf16 on CPUs with AMX such as Sapphire Rapids, f32 elsewhere), ``"f32"``
    forces exact fp32, ``"bf16"``/``"f16"`` ask for reduced precision.
    """

    name = "openvino"

    def __init__(self, model_path: str | Path, threads: int = 2, precision: str | None = None):
        try:
            import openvino as ov
        except ImportError:
            raise MissingDependencyError("the openvino backend needs the 'openvino' extra "
                                         "(pip install gatepose[openvino])") from None
        path = resolve_model_file(model_path)
        if path.suffix not in (".xml", ".onnx"):
            raise InputError(f"{path}: OpenVINO needs a .xml (or .onnx) model")
        if path.suffix == ".xml" and not path.with_suffix(".bin").exists():
            raise InputError(f"{path}: weights file {path.with_suffix('.bin').name} is missing")
        config = {"INFERENCE_NUM_THREADS": int(threads), "PERFORMANCE_HINT": "LATENCY",
                  "NUM_STREAMS": 1}
        if precision is not None:
            hint = OV_PRECISIONS.get(str(precision).lower())
            if hint is None:
                raise ConfigError(f"OpenVINO precision must be one of {sorted(set(OV_PRECISIONS))}, "
                                  f"got {precision!r}")
            config["INFERENCE_PRECISION_HINT"] = hint
        core = ov.Core()
        try:
            model = core.read_model(str(path))
        except Exception as e:  # OpenVINO raises RuntimeError with its own message
            raise InputError(f"{path}: OpenVINO cannot read the model ({e})") from None
        inp = model.inputs[0]
        pshape = inp.get_partial_shape()
        shape = [d.get_length() if d.is_static else -1 for d in pshape]
        out_shape = [d.get_length() if d.is_static else -1 for d in model.outputs[0].get_partial_shape()]
        self.input_shape, self.output_shape = _static_dims(shape), _static_dims(out_shape)
        self.input_hw, self.batch = _shape_hw(shape, path)
        in_type = inp.get_element_type().get_type_name()
        self.input_dtype = np.float16 if in_type == "f16" else np.float32
        self._share = in_type in ("f32", "f16")  # a numpy array of input_dtype is the tensor as it is
        self.compiled = core.compile_model(model, "CPU", config)
        self.request = self.compiled.create_infer_request()
        self.threads = int(threads)
        self.path = path
        hint = self.compiled.get_property("INFERENCE_PRECISION_HINT")
        self.precision = hint.get_type_name() if hasattr(hint, "get_type_name") else str(hint)
        self.version = ov.get_version()

    def run(self, x: np.ndarray) -> np.ndarray:
        if self._share:
            # handed over, not copied into the request's own tensor (~0.1 ms a frame's input);
            # every call shares: a request that was given a shared tensor keeps it, and a
            # later copy into it would fail on a larger batch
            self.request.infer({0: np.ascontiguousarray(x, dtype=self.input_dtype)}, share_inputs=True)
        else:
            self.request.infer({0: x})
        y = self.request.get_output_tensor(0).data
        return np.array(y, dtype=np.float32, copy=True)  # the tensor is reused by the next call

    def describe(self) -> dict:
        return {"backend": "openvino", "version": self.version, "threads": self.threads,
                "precision": self.precision, "model": str(self.path)}


def open_backend(model_path: str | Path, backend: str | None = None, threads: int = 2,
                 precision: str | None = None) -> Backend:
    """Open ``model_path`` with the chosen (or inferred) backend."""
    if int(threads) < 1:
        raise ConfigError(f"threads must be >= 1, got {threads}")
    name = resolve_backend(model_path, backend)
    if name == "ort":
        if precision not in (None, "f32", "fp32"):
            raise ConfigError("precision hints apply to the openvino backend only; "
                              "for ONNX Runtime export an fp16 model instead")
        return OrtBackend(model_path, threads=threads)
    return OpenVinoBackend(model_path, threads=threads, precision=precision)
