"""Speed benchmark data: settings, frames, model discovery, per-stage statistics, tables, plot.

The timing itself runs through the pipeline a user runs
(:class:`gatepose.runtime.pipeline.FramePipeline` with a
:class:`gatepose.runtime.timing.StageTimer`) in :mod:`gatepose.app.speed`; this module holds
what it reports. Stages per frame: ``decode`` (JPEG bytes in memory -> BGR), ``preprocess``
(letterbox + tensor), ``inference`` (the network), ``postprocess`` (decode + NMS +
rescale), ``refine`` (corner refinement, when on), ``pnp`` (all gates of the frame in one
pass) and ``map`` (mapper update). A row reports median and p99 latency per stage and per
frame, frames/s sequential (1000 / median frame ms) and **overlapped** (decode +
preprocess of frame i+1 in a background thread while frame i runs: wall-clock throughput),
and the ratios of the speed goals: whole frame / network inference, and with
``--versus-ultralytics`` gatepose frames/s / Ultralytics predict frames/s.

Frames: by default synthetic 640x480 JPEGs of a gate in front of the TII camera (a
quad drawn from the projected gate corners on a textured background, camera moving
towards the gate), so detections, PnP and the map update do real work. A flight's own
JPEGs can be used instead (``images=``).

Models per size (``find_models``): every ``.onnx`` / OpenVINO model under ``model_dir``
whose metadata (sidecar or embedded) says its input size; fp32 preferred, names
``<stem>_<imgsz>...`` (``gatepose export``'s convention) or ``...-<imgsz>...`` win ties.
The ``openvino`` backend uses an OpenVINO IR folder for the size when there is one, else
runs the ``.onnx`` through OpenVINO (same network, OpenVINO's own compilation).
"""

from __future__ import annotations

import os
import platform
from dataclasses import dataclass, field
from pathlib import Path
from typing import Sequence

import numpy as np

from gatepose.atomic import atomic_path
from gatepose.errors import ConfigError, InputError
from gatepose.runtime.config import CropRefineConfig, DetectorConfig, MapperConfig
from gatepose.evaluation.precision import PrecisionResult, PrecisionRow, precision_check  # noqa: F401 (moved)

__all__ = ["SpeedConfig", "StageStats", "SpeedRow", "SpeedResult", "synthetic_frames",
           "find_models", "plot_speed", "truth_corners", "machine_info", "machine_label", "STAGES",
           "PrecisionRow", "PrecisionResult", "precision_check"]

STAGES = ("decode", "preprocess", "inference", "postprocess", "refine", "pnp", "map")
DEFAULT_SIZES = (192, 224, 448, 640)
DEFAULT_BACKENDS = ("ort", "openvino")


@dataclass(frozen=True)
class SpeedConfig:
    """Benchmark settings. ``threads`` 2 = the 2-core target; ``precision`` is OpenVINO's
    inference precision hint (None = device default, bf16 on AMX CPUs; ``"f32"`` exact)."""

    frames: int = 300
    warmup: int = 30
    threads: int = DetectorConfig.threads
    precision: str | None = None
    mapper: str = MapperConfig.kind
    refine: bool | str = False  # False / "none", True / "edge", "crop", "crop+edge"
    crop_backend: str | None = None  # the crop model's backend; None: the row's own backend
    crop_model: str | None = None  # None: the shipped one (an int8 detector: the int8 crop model beside it)
    crop: CropRefineConfig = field(default_factory=CropRefineConfig)  # the crop refiner's settings
    overlap: bool = True
    jpeg_quality: int = 90
    conf: float = DetectorConfig.conf
    seed: int = 0
    decode_reduce: int = 1  # 2/4/8: JPEG decoded at that fraction (DCT scaling); 0 = auto
    versus_ultralytics: bool = False  # also time Ultralytics' predict on the same model and images

    def __post_init__(self) -> None:
        if self.frames < 1 or self.warmup < 0:
            raise ConfigError(f"frames must be >= 1 and warmup >= 0, got {self.frames}, {self.warmup}")
        if self.threads < 1:
            raise ConfigError(f"threads must be >= 1, got {self.threads}")
        if self.decode_reduce not in (0, 1, 2, 4, 8):
            raise ConfigError(f"decode_reduce must be 0, 1, 2, 4 or 8, got {self.decode_reduce}")
        from gatepose.runtime.refine.modes import REFINE_MODES

        if self.refine_mode not in REFINE_MODES:
            raise ConfigError(f"refine must be one of {list(REFINE_MODES)}, got {self.refine!r}")
        if self.refine_mode != "none" and self.decode_reduce != 1:
            raise ConfigError("refinement needs the full-resolution image: use decode_reduce 1")

    @property
    def refine_mode(self) -> str:
        """The refinement mode (``refine`` True means ``"edge"``, False ``"none"``)."""
        if self.refine is True:
            return "edge"
        return self.refine or "none"


@dataclass(frozen=True)
class StageStats:
    """Latency of one stage over the timed frames (ms)."""

    median_ms: float
    p99_ms: float
    mean_ms: float

    @classmethod
    def of(cls, ms: np.ndarray) -> "StageStats":
        ms = np.asarray(ms, float)
        return cls(float(np.median(ms)), float(np.percentile(ms, 99)), float(np.mean(ms)))

    def to_dict(self) -> dict:
        return {"median_ms": round(self.median_ms, 4), "p99_ms": round(self.p99_ms, 4),
                "mean_ms": round(self.mean_ms, 4)}


@dataclass
class SpeedRow:
    """One (input size, backend) measurement."""

    imgsz: int
    backend: str
    model: str
    precision: str
    stages: dict[str, StageStats]
    frame: StageStats
    fps_sequential: float
    fps_overlapped: float | None
    outside_network_share: float
    detections_per_frame: float
    poses_ok_per_frame: float
    frames: int
    pose_from_truth_share: float = 0.0
    untrained: bool = False
    outside_network_share_median: float = 0.0
    decode_reduce: int = 1
    crop_backend: str | None = None
    max_gates_per_frame: int = 0
    fps_auto: float | None = None  # FramePipeline.stream(overlap="auto"), what a user runs
    overlap_chosen: bool | None = None

    @property
    def frame_over_inference(self) -> float:
        """Whole frame (median, sequential) / network inference (median): the 1.25 x goal."""
        return self.frame.median_ms / self.stages["inference"].median_ms

    @property
    def overlapped_over_inference(self) -> float | None:
        """Wall-clock ms per frame of the overlapped run / network inference (median)."""
        if not self.fps_overlapped:
            return None
        return 1e3 / self.fps_overlapped / self.stages["inference"].median_ms

    @property
    def fps_best(self) -> float:
        """Frames/s of the stream a user runs (``overlap="auto"``), else the faster of the
        sequential and the overlapped runs."""
        if self.fps_auto:
            return self.fps_auto
        return max(self.fps_sequential, self.fps_overlapped or 0.0)

    def to_dict(self) -> dict:
        return {"imgsz": self.imgsz, "backend": self.backend, "model": self.model,
                "precision": self.precision,
                "stages": {k: v.to_dict() for k, v in self.stages.items()},
                "frame": self.frame.to_dict(), "fps_sequential": round(self.fps_sequential, 2),
                "fps_overlapped": None if self.fps_overlapped is None else round(self.fps_overlapped, 2),
                "outside_network_share": round(self.outside_network_share, 4),
                "outside_network_share_median": round(self.outside_network_share_median, 4),
                "decode_reduce": self.decode_reduce,
                "detections_per_frame": round(self.detections_per_frame, 3),
                "poses_ok_per_frame": round(self.poses_ok_per_frame, 3), "frames": self.frames,
                "pose_from_truth_share": round(self.pose_from_truth_share, 3),
                "untrained": self.untrained, "crop_backend": self.crop_backend,
                "max_gates_per_frame": self.max_gates_per_frame,
                "frame_over_inference": round(self.frame_over_inference, 3),
                "overlapped_over_inference": (None if self.overlapped_over_inference is None
                                              else round(self.overlapped_over_inference, 3)),
                "fps_auto": None if self.fps_auto is None else round(self.fps_auto, 2),
                "overlap_chosen": self.overlap_chosen, "fps_best": round(self.fps_best, 2)}


@dataclass
class SpeedResult:
    rows: list[SpeedRow]
    config: SpeedConfig
    machine: dict
    skipped: list[str] = field(default_factory=list)
    json_path: Path | None = None
    plot_path: Path | None = None
    seconds: float = 0.0
    #: Ultralytics predict timings (``--versus-ultralytics``): one dict per (imgsz, format)
    #: with ``imgsz``, ``format``, ``model``, ``fps``, ``median_ms``, ``frames``.
    ultralytics: list[dict] = field(default_factory=list)

    def versus(self) -> list[dict]:
        """Per gatepose row: its best frames/s over Ultralytics' fastest at the same size."""
        out = []
        for r in self.rows:
            same = [u for u in self.ultralytics if u["imgsz"] == r.imgsz and u.get("fps")]
            if not same:
                continue
            best = max(same, key=lambda u: u["fps"])
            out.append({"imgsz": r.imgsz, "backend": r.backend, "precision": r.precision,
                        "gatepose_fps": round(r.fps_best, 2), "ultralytics_fps": round(best["fps"], 2),
                        "ultralytics_format": best["format"], "ratio": round(r.fps_best / best["fps"], 3)})
        return out

    def ratios(self) -> str:
        """The goals' ratios, one line each (frame / inference; gatepose / Ultralytics)."""
        lines = []
        for r in self.rows:
            ov = r.overlapped_over_inference
            lines.append(f"{r.imgsz} {r.backend} {r.precision}: whole frame / inference = "
                         f"{r.frame_over_inference:.2f} x sequential"
                         + ("" if ov is None else f", {ov:.2f} x overlapped")
                         + f" (goal <= 1.25; {r.detections_per_frame:.1f} gates/frame, "
                           f"max {r.max_gates_per_frame}, refine {self.config.refine_mode})")
        for v in self.versus():
            lines.append(f"{v['imgsz']} {v['backend']} {v['precision']}: gatepose {v['gatepose_fps']:.0f} fps / "
                         f"Ultralytics predict ({v['ultralytics_format']}) {v['ultralytics_fps']:.0f} fps = "
                         f"{v['ratio']:.2f} x (goal >= 1.5)")
        return "\n".join(lines)

    def to_dict(self) -> dict:
        from dataclasses import asdict

        return {"rows": [r.to_dict() for r in self.rows], "config": asdict(self.config),
                "machine": self.machine, "skipped": self.skipped, "ultralytics": self.ultralytics,
                "versus_ultralytics": self.versus(),
                "json_path": str(self.json_path) if self.json_path else None,
                "plot_path": str(self.plot_path) if self.plot_path else None,
                "seconds": round(self.seconds, 1)}

    def table(self) -> str:
        """Markdown table: median ms per stage, frame median/p99, frames/s, share outside the net."""
        stages = [s for s in STAGES if any(s in r.stages for r in self.rows)]
        head = (["imgsz", "backend", "precision"] + [f"{s} ms" for s in stages]
                + ["frame ms (med / p99)", "fps seq", "fps overlap", "fps auto", "outside net"])
        lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
        for r in self.rows:
            cells = [str(r.imgsz), r.backend, r.precision]
            cells += [f"{r.stages[s].median_ms:.2f}" if s in r.stages else "-" for s in stages]
            cells += [f"{r.frame.median_ms:.2f} / {r.frame.p99_ms:.2f}", f"{r.fps_sequential:.0f}",
                      "-" if r.fps_overlapped is None else f"{r.fps_overlapped:.0f}",
                      "-" if r.fps_auto is None else f"{r.fps_auto:.0f} ({'overlap' if r.overlap_chosen else 'seq'})",
                      f"{100 * r.outside_network_share_median:.0f}%"]
            lines.append("| " + " | ".join(cells) + " |")
        return "\n".join(lines)

    def summary(self) -> str:
        out = [self.table(), self.ratios()]
        if self.skipped:
            out.append("skipped: " + "; ".join(self.skipped))
        out.append(f"machine: {self.machine.get('cpu', '?')}, {self.machine.get('cores')} cores, "
                   f"load {self.machine.get('loadavg_1m')}; threads {self.config.threads}")
        if self.json_path:
            out.append(f"json -> {self.json_path}")
        if self.plot_path:
            out.append(f"plot -> {self.plot_path}")
        return "\n".join(out)


# ---------------------------------------------------------------- inputs

def synthetic_frames(n: int, camera=None, gate_model=None, seed: int = 0, jpeg_quality: int = 90
                     ) -> tuple[list[bytes], np.ndarray, np.ndarray]:
    """``n`` JPEG frames of one gate seen by ``camera`` while approaching it.

    Returns ``(jpegs, T_w_b (n, 4, 4), T_b_c (4, 4))`` with the body frame equal to the
    camera frame (``T_b_c`` = I) and the gate at the world origin (gate frame =
    world frame), camera 9 m -> 3 m in front of it (-x side) with small lateral motion.
    """
    import cv2

    from gatepose.camera import Camera
    from gatepose.gate import GateModel

    camera = camera or Camera.preset("tii-ellipse-lemniscate")
    gate_model = gate_model or GateModel()
    rng = np.random.default_rng(seed)
    W, H = camera.width, camera.height
    # camera looking along the gate normal: cam z = gate x, cam x = -gate y, cam y = -gate z
    R_c_g = np.array([[0.0, -1, 0], [0, 0, -1], [1, 0, 0]])
    base = cv2.GaussianBlur(rng.integers(40, 150, (H, W, 3), dtype=np.uint8), (0, 0), 3)
    jpegs, T_w_b = [], []
    for i in range(n):
        d = 9.0 - 6.0 * (i % 120) / 119  # approach, repeated every 120 frames
        t_c_g = np.array([0.4 * np.sin(i / 17), 0.3 * np.cos(i / 23), d])
        yaw = 0.15 * np.sin(i / 31)
        Rz = np.array([[np.cos(yaw), -np.sin(yaw), 0], [np.sin(yaw), np.cos(yaw), 0], [0, 0, 1]])
        T_c_g = np.eye(4)
        T_c_g[:3, :3] = R_c_g @ Rz
        T_c_g[:3, 3] = t_c_g
        img = np.roll(base, (i * 3) % W, axis=1).copy()
        for corners, colour in ((gate_model.outer_corners(), (40, 90, 230)),
                                (gate_model.inner_corners(), None)):
            pc = (T_c_g[:3, :3] @ corners.T).T + T_c_g[:3, 3]
            px, _ = camera.project(pc, require_in_image=False)
            if not np.all(np.isfinite(px)):
                break
            poly = np.round(px).astype(np.int32)
            if colour is not None:
                cv2.fillPoly(img, [poly], colour, lineType=cv2.LINE_AA)
            else:  # the opening shows the background again
                mask = np.zeros((H, W), np.uint8)
                cv2.fillPoly(mask, [poly], 255, lineType=cv2.LINE_AA)
                img = np.where(mask[..., None] > 127, np.roll(base, (i * 3) % W, axis=1), img)
        ok, buf = cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, int(jpeg_quality)])
        if not ok:  # pragma: no cover
            raise RuntimeError("JPEG encoding failed")
        jpegs.append(buf.tobytes())
        T_w_b.append(np.linalg.inv(T_c_g))  # world = gate frame
    return jpegs, np.array(T_w_b), np.eye(4)


def truth_corners(T_w_b: np.ndarray, T_b_c: np.ndarray, camera, gate_model) -> np.ndarray:
    """(n, 4, 2) pixels of the gate's inner corners in :func:`synthetic_frames` (gate = world)."""
    out = []
    for T in T_w_b:
        T_c_g = np.linalg.inv(T @ T_b_c)
        pc = (T_c_g[:3, :3] @ gate_model.inner_corners().T).T + T_c_g[:3, 3]
        out.append(camera.project(pc, require_in_image=False)[0])
    return np.array(out)


def find_models(model_dir: str | Path, sizes: Sequence[int], backends: Sequence[str]
                ) -> tuple[dict[tuple[int, str], Path], list[str]]:
    """Map (imgsz, backend) -> model path found under ``model_dir`` (see module docstring).

    Returns ``(found, missing)`` where ``missing`` lists "imgsz/backend" pairs without a model.
    """
    from gatepose.runtime.metadata import model_input_size, read_metadata

    root = Path(model_dir)
    if not root.is_dir():
        raise InputError(f"{root}: model folder not found")
    candidates: list[tuple[Path, str, dict]] = []
    for p in sorted(root.rglob("*.onnx")):
        if ".export-" in str(p):
            continue
        candidates.append((p, "onnx", read_metadata(p)))
    for p in sorted(root.rglob("*.xml")):
        if p.with_suffix(".bin").exists():
            candidates.append((p.parent if p.parent.name.endswith("_openvino_model") else p, "ir",
                               read_metadata(p)))

    def rank(c) -> tuple:
        p, _, meta = c
        size = model_input_size(meta)
        prec = meta.get("precision", "fp32")
        name = p.name
        tagged = f"_{size}" in name or f"-{size}" in name
        return (prec != "fp32", not tagged, len(name), name)

    found: dict[tuple[int, str], Path] = {}
    missing: list[str] = []
    for s in sizes:
        onnx = sorted((c for c in candidates if c[1] == "onnx" and model_input_size(c[2]) == s), key=rank)
        ir = sorted((c for c in candidates if c[1] == "ir" and model_input_size(c[2]) == s), key=rank)
        for b in backends:
            if b == "ort":
                pick = onnx[0][0] if onnx else None
            elif b == "openvino":
                pick = ir[0][0] if ir else (onnx[0][0] if onnx else None)
            else:
                raise ConfigError(f"backend must be ort or openvino, got {b!r}")
            if pick is None:
                missing.append(f"{s}/{b}")
            else:
                found[(s, b)] = pick
    return found, missing


def machine_info() -> dict:
    """CPU model, core count and load average (the numbers' context)."""
    cpu = platform.processor() or ""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    try:
        load = round(os.getloadavg()[0], 2)
    except OSError:
        load = None
    amx = False
    try:
        amx = "amx_bf16" in Path("/proc/cpuinfo").read_text()
    except OSError:
        pass
    return {"cpu": cpu, "cores": os.cpu_count(), "loadavg_1m": load, "amx_bf16": amx,
            "python": platform.python_version()}


def machine_label() -> str:
    """``"<cores>-core <CPU model>"`` of this machine, for benchmark tables (read, not assumed)."""
    m = machine_info()
    return f"{m['cores']}-core {m['cpu'] or platform.machine()}" + (" (AMX)" if m["amx_bf16"] else "")


def plot_speed(result: SpeedResult, path: str | Path) -> Path:
    """Stacked median stage latency per (size, backend) with frames/s (thesis Fig. 4.4 analog)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = result.rows
    fig, ax = plt.subplots(figsize=(max(6, 1.1 * len(rows) + 2), 4.5))
    labels = [f"{r.imgsz}\n{r.backend}" for r in rows]
    x = np.arange(len(rows))
    bottom = np.zeros(len(rows))
    colours = dict(zip(STAGES, plt.cm.tab10.colors))
    for s in STAGES:
        vals = np.array([r.stages[s].median_ms if s in r.stages else 0.0 for r in rows])
        if not np.any(vals):
            continue
        ax.bar(x, vals, bottom=bottom, label=s, color=colours[s], width=0.6)
        bottom += vals
    ax.set_xticks(x, labels)
    ax.set_ylabel("median latency per frame (ms)")
    ax.set_xlabel("input size / backend")
    for xi, r in zip(x, rows):
        fps = r.fps_overlapped or r.fps_sequential
        ax.text(xi, bottom[xi] * 1.02, f"{fps:.0f} fps", ha="center", va="bottom", fontsize=8)
    ax.legend(fontsize=8, ncol=2)
    m = result.machine
    ax.set_title(f"gatepose per-frame pipeline, {m.get('cores')} cores, "
                 f"{result.config.threads} threads (load {m.get('loadavg_1m')})", fontsize=9)
    fig.tight_layout()
    path = Path(path)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=120, format=path.suffix.lstrip(".") or "png")
    plt.close(fig)
    return path
