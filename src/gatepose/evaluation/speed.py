"""Speed benchmark of the per-frame pipeline: JPEG decode -> detector -> PnP -> map update.

For every (input size, backend) it times each stage per frame, sequentially, after a
warm-up: ``decode`` (cv2.imdecode of in-memory JPEG bytes), ``preprocess`` (letterbox +
tensor), ``inference`` (the network), ``postprocess`` (decode + NMS + rescale),
``refine`` (H7's corner refinement, only with ``refine=True``), ``pnp``
(:func:`gatepose.pose.estimate_gate_pose` per detection) and ``map`` (mapper update).
It reports median and p99 latency per stage and for the whole frame, frames/s
(1000 / median frame ms), the share of the frame outside the network, and a second,
**overlapped** run where decode + preprocess of frame i+1 run in a background thread
(:class:`gatepose.runtime.stream.ImageStream`) while frame i is inferred: its frames/s is
wall-clock throughput over all frames.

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
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Sequence

import numpy as np

from gatepose.atomic import atomic_path
from gatepose.errors import ConfigError, InputError
from gatepose.runtime.config import DetectorConfig, MapperConfig
from gatepose.jsonio import write_json

__all__ = ["SpeedConfig", "StageStats", "SpeedRow", "SpeedResult", "synthetic_frames",
           "find_models", "time_detector_pipeline", "run_speed_benchmark", "plot_speed",
           "truth_corners", "STAGES"]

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
    crop_backend: str | None = None  # the crop model's backend: "ort" (default) or "openvino"
    overlap: bool = True
    jpeg_quality: int = 90
    conf: float = DetectorConfig.conf
    seed: int = 0
    decode_reduce: int = 1  # 2/4/8: JPEG decoded at that fraction (DCT scaling); 0 = auto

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
                "untrained": self.untrained}


@dataclass
class SpeedResult:
    rows: list[SpeedRow]
    config: SpeedConfig
    machine: dict
    skipped: list[str] = field(default_factory=list)
    json_path: Path | None = None
    plot_path: Path | None = None
    seconds: float = 0.0

    def to_dict(self) -> dict:
        from dataclasses import asdict

        return {"rows": [r.to_dict() for r in self.rows], "config": asdict(self.config),
                "machine": self.machine, "skipped": self.skipped,
                "json_path": str(self.json_path) if self.json_path else None,
                "plot_path": str(self.plot_path) if self.plot_path else None,
                "seconds": round(self.seconds, 1)}

    def table(self) -> str:
        """Markdown table: median ms per stage, frame median/p99, frames/s, share outside the net."""
        stages = [s for s in STAGES if any(s in r.stages for r in self.rows)]
        head = (["imgsz", "backend", "precision"] + [f"{s} ms" for s in stages]
                + ["frame ms (med / p99)", "fps seq", "fps overlap", "outside net"])
        lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
        for r in self.rows:
            cells = [str(r.imgsz), r.backend, r.precision]
            cells += [f"{r.stages[s].median_ms:.2f}" if s in r.stages else "-" for s in stages]
            cells += [f"{r.frame.median_ms:.2f} / {r.frame.p99_ms:.2f}", f"{r.fps_sequential:.0f}",
                      "-" if r.fps_overlapped is None else f"{r.fps_overlapped:.0f}",
                      f"{100 * r.outside_network_share_median:.0f}%"]
            lines.append("| " + " | ".join(cells) + " |")
        return "\n".join(lines)

    def summary(self) -> str:
        out = [self.table()]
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


# ---------------------------------------------------------------- timing

def time_detector_pipeline(detector, jpegs: Sequence[bytes], T_w_b: np.ndarray, T_b_c: np.ndarray,
                           camera, gate_model, config: SpeedConfig = SpeedConfig(),
                           truth_corners_px: np.ndarray | None = None) -> SpeedRow:
    """Time every stage for ``config.frames`` frames (cycling ``jpegs``) after a warm-up.

    ``truth_corners_px`` (n, 4, 2): when given, a frame where the detector finds no gate
    runs PnP and the map update on the true corners instead, so those stages are timed
    with one gate per frame even for an untrained (speed-only) model; the share of such
    frames is reported as ``pose_from_truth_share``.
    """
    from gatepose.containers import Detection
    from gatepose.mapping import make_mapper
    from gatepose.pose import estimate_gate_pose
    from gatepose.runtime.stream import ImageStream, decode_jpeg

    refine_fn = None
    if config.refine_mode != "none":
        from gatepose.runtime.refine.modes import make_refiner

        refine_fn = make_refiner(config.refine_mode, camera, gate_model, threads=config.threads,
                                 crop_backend=config.crop_backend)
    kpt_conf = DetectorConfig.kpt_conf  # a corner is visible for PnP at this confidence
    n_src = len(jpegs)
    if n_src == 0:
        raise InputError("no frames to time")
    pc = time.perf_counter

    def one_frame(i: int, mapper, record: dict | None):
        b = jpegs[i % n_src]
        t0 = pc()
        img = decode_jpeg(b, red)
        t1 = pc()
        x, params = detector.preprocess(img)
        t2 = pc()
        raw = detector.infer(x)
        t3 = pc()
        dets = detector.postprocess(raw[0], params, red)
        t4 = pc()
        if refine_fn is not None:
            dets = refine_fn(img, dets)
        t5 = pc()
        if not dets and truth_corners_px is not None:
            c = truth_corners_px[i % n_src]
            dets = [Detection(np.r_[c.min(0), c.max(0)], 1.0, c, np.ones(4))]
            if record is not None:
                record["truth"].append(1)
        poses = [estimate_gate_pose(d.corners_px, camera, gate_model,
                                    visibility=(d.corner_conf >= kpt_conf).astype(float))
                 for d in dets]
        t6 = pc()
        mapper.update(T_w_b[i % n_src] @ T_b_c, poses)
        t7 = pc()
        if record is not None:
            for k, a, z in (("decode", t0, t1), ("preprocess", t1, t2), ("inference", t2, t3),
                            ("postprocess", t3, t4), ("refine", t4, t5), ("pnp", t5, t6),
                            ("map", t6, t7)):
                record[k].append((z - a) * 1e3)
            record["frame"].append((t7 - t0) * 1e3)
            record["dets"].append(len(dets))
            record["ok"].append(sum(p.ok for p in poses))

    from gatepose.runtime.stream import auto_reduce

    red = config.decode_reduce
    if red == 0:
        h0, w0 = decode_jpeg(jpegs[0]).shape[:2]
        red = auto_reduce((w0, h0), detector.input_hw)
    mapper = make_mapper(config.mapper)
    for i in range(config.warmup):
        one_frame(i, mapper, None)
    mapper = make_mapper(config.mapper)  # the timed run maps from scratch
    rec: dict[str, list] = {k: [] for k in (*STAGES, "frame", "dets", "ok", "truth")}
    for i in range(config.frames):
        one_frame(i, mapper, rec)

    fps_overlap = None
    if config.overlap:
        mapper = make_mapper(config.mapper)
        frames = [jpegs[i % n_src] for i in range(config.frames)]
        t0 = pc()
        def prep(im):
            return (im, *detector.preprocess(im))

        with ImageStream(frames, transform=prep, depth=3, reduce=red) as stream:
            for i, (_, (img, x, params)) in enumerate(stream):
                raw = detector.infer(x)
                dets = detector.postprocess(raw[0], params, red)
                if refine_fn is not None:
                    dets = refine_fn(img, dets)
                if not dets and truth_corners_px is not None:
                    c = truth_corners_px[i % n_src]
                    dets = [Detection(np.r_[c.min(0), c.max(0)], 1.0, c, np.ones(4))]
                poses = [estimate_gate_pose(d.corners_px, camera, gate_model,
                                            visibility=(d.corner_conf >= kpt_conf).astype(float))
                         for d in dets]
                mapper.update(T_w_b[i % n_src] @ T_b_c, poses)
        fps_overlap = config.frames / (pc() - t0)

    stages = {k: StageStats.of(rec[k]) for k in STAGES if k != "refine" or config.refine_mode != "none"}
    frame = StageStats.of(rec["frame"])
    # share of the frame outside the network, from means (they add up; medians do not)
    net = float(np.mean(rec["inference"]))
    outside = max(0.0, 1.0 - net / frame.mean_ms) if frame.mean_ms > 0 else 0.0
    # the same from stage medians: robust to preemption spikes on a shared machine
    med_sum = sum(v.median_ms for v in stages.values())
    outside_med = 1.0 - stages["inference"].median_ms / med_sum if med_sum > 0 else 0.0
    desc = detector.describe()
    return SpeedRow(imgsz=int(detector.input_hw[0]), backend=detector.backend_name,
                    model=str(detector.model_path), precision=str(desc.get("precision")),
                    stages=stages, frame=frame, fps_sequential=1e3 / frame.median_ms,
                    fps_overlapped=fps_overlap, outside_network_share=outside,
                    detections_per_frame=float(np.mean(rec["dets"])),
                    poses_ok_per_frame=float(np.mean(rec["ok"])), frames=config.frames,
                    pose_from_truth_share=len(rec["truth"]) / config.frames,
                    untrained=bool(detector.metadata.get("untrained", False)),
                    outside_network_share_median=outside_med, decode_reduce=red)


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


def run_speed_benchmark(model_dir: str | Path | None = None, imgsz: Sequence[int] = DEFAULT_SIZES,
                        backends: Sequence[str] = DEFAULT_BACKENDS, config: SpeedConfig = SpeedConfig(),
                        models: Sequence[str | Path] | None = None, images: Sequence[str | Path] | None = None,
                        out_dir: str | Path | None = None, progress: bool = True,
                        extra_model_dir: str | Path | None = None) -> SpeedResult:
    """Run the speed benchmark over sizes x backends and write JSON + plot to ``out_dir``.

    Args:
        model_dir: folder searched by :func:`find_models` (ignored when ``models`` given).
        imgsz: input sizes to time.
        backends: ``ort`` and/or ``openvino``.
        config: frames, warm-up, threads, OpenVINO precision, mapper, refinement, overlap.
        models: explicit model files instead of a folder (each timed with every backend).
        images: JPEG files to use instead of the synthetic frames (T_w_b = identity).
        out_dir: where ``speed.json`` and ``speed.png`` go (None: nothing written).
        extra_model_dir: a second folder searched for the sizes ``model_dir`` lacks (where
            ``gatepose.train.export.export_sizes`` put models exported for speed only).
    """
    from gatepose.camera import Camera
    from gatepose.gate import GateModel
    from gatepose.runtime.backends import resolve_backend
    from gatepose.runtime.detector import GateDetector

    t_start = time.perf_counter()
    backends = [resolve_backend(".", b) for b in backends]
    skipped: list[str] = []
    if models:
        jobs = [(None, b, Path(m)) for m in models for b in backends]
    else:
        if model_dir is None:
            raise ConfigError("give --model-dir or --model")
        found, missing = find_models(model_dir, list(imgsz), backends)
        if missing and extra_model_dir is not None and Path(extra_model_dir).is_dir():
            extra, missing = find_models(extra_model_dir, list(imgsz), backends)
            found = {**extra, **found}
            missing = [m for m in missing if tuple((int(m.split("/")[0]), m.split("/")[1])) not in found]
        skipped += [f"{m}: no model of that size in {model_dir}" for m in missing]
        jobs = [(s, b, found[(s, b)]) for s in imgsz for b in backends if (s, b) in found]
    if not jobs:  # an empty table with exit 0 would look like a result
        raise InputError(f"nothing to time: {'; '.join(skipped)}")
    camera = Camera.preset("tii-ellipse-lemniscate")
    gate_model = GateModel()
    truth = None
    if images:
        jpegs = [Path(p).read_bytes() for p in images]
        T_w_b = np.repeat(np.eye(4)[None], len(jpegs), axis=0)
        T_b_c = np.eye(4)
    else:
        jpegs, T_w_b, T_b_c = synthetic_frames(min(config.frames, 120), camera, gate_model,
                                               seed=config.seed, jpeg_quality=config.jpeg_quality)
        truth = truth_corners(T_w_b, T_b_c, camera, gate_model)
    rows: list[SpeedRow] = []
    try:
        from tqdm import tqdm

        it = tqdm(jobs, desc="speed", disable=not progress)
    except ImportError:  # pragma: no cover
        it = jobs
    for _, backend, path in it:
        try:
            det = GateDetector(path, backend=backend, threads=config.threads, conf=config.conf,
                               precision=config.precision if backend == "openvino" else None)
        except Exception as e:  # report and go on with the other models
            skipped.append(f"{path}/{backend}: {e}")
            continue
        det.warmup(3)
        rows.append(time_detector_pipeline(det, jpegs, T_w_b, T_b_c, camera, gate_model, config,
                                           truth_corners_px=truth))
    if not rows:
        raise InputError(f"no model could be timed: {'; '.join(skipped)}")
    result = SpeedResult(rows=rows, config=config, machine=machine_info(), skipped=skipped)
    if out_dir is not None and rows:
        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        result.plot_path = plot_speed(result, out / "speed.png")
        result.json_path = out / "speed.json"
    result.seconds = time.perf_counter() - t_start
    if result.json_path is not None:
        write_json(result.json_path, result.to_dict())
    return result


# ---------------------------------------------------------------- precision vs fp32

@dataclass
class PrecisionRow:
    """Accuracy of one backend/precision on a validation split, against ORT fp32."""

    backend: str
    precision: str
    decode_reduce: int
    pose_map50_95: float
    pose_map50: float
    delta_map_points: float  # (this - fp32) * 100
    corner_shift_median_px: float  # vs fp32, on detections matched by best score
    corner_shift_max_px: float
    n_images: int

    def to_dict(self) -> dict:
        return {k: (round(v, 5) if isinstance(v, float) else v) for k, v in self.__dict__.items()}


@dataclass
class PrecisionResult:
    model: str
    data: str
    sigmas: list
    rows: list[PrecisionRow]
    json_path: Path | None = None

    def to_dict(self) -> dict:
        return {"model": self.model, "data": self.data, "sigmas": self.sigmas,
                "rows": [r.to_dict() for r in self.rows],
                "json_path": str(self.json_path) if self.json_path else None}

    def summary(self) -> str:
        lines = [f"{self.model} on {self.data} (sigmas {self.sigmas})",
                 "| backend | precision | decode | pose mAP50-95 | mAP50 | delta vs fp32 (points) | corner shift median / max (px) |",
                 "|---|---|---|---|---|---|---|"]
        for r in self.rows:
            lines.append(f"| {r.backend} | {r.precision} | 1/{r.decode_reduce} | {100 * r.pose_map50_95:.2f} | "
                         f"{100 * r.pose_map50:.2f} | {r.delta_map_points:+.2f} | "
                         f"{r.corner_shift_median_px:.3f} / {r.corner_shift_max_px:.3f} |")
        if self.json_path:
            lines.append(f"json -> {self.json_path}")
        return "\n".join(lines)


def precision_check(model: str | Path, data: str | Path,
                    variants: Sequence[tuple] = (("ort", None), ("openvino", "f32"), ("openvino", None)),
                    sigmas=None, max_images: int | None = 300, threads: int = 2,
                    conf: float = 0.001, out_dir: str | Path | None = None,
                    decode_reduce: int = 1) -> PrecisionResult:
    """Pose mAP of each (backend, OpenVINO precision hint[, decode reduce]) vs ORT fp32.

    The first variant is the reference (ORT fp32, full decode). ``None`` as hint is
    OpenVINO's device default (bf16 on AMX CPUs). ``decode_reduce`` > 1 adds a variant:
    OpenVINO default precision on images decoded at 1/decode_reduce size. Corner shifts
    compare each variant's best detection per image with the reference's (original px).
    """
    from gatepose.dataset.labels import read_labels
    from gatepose.evaluation.keypoint_val import dataset_images
    from gatepose.evaluation.oks import evaluate_keypoints
    from gatepose.runtime.detector import GateDetector
    from gatepose.runtime.stream import read_image

    images, d = dataset_images(data, "val")
    if max_images is not None:
        images = images[:max_images]
    s = sigmas if sigmas is not None else (d.get("kpt_oks_sigmas") or 0.025)
    variants = [tuple(v) + (1,) * (3 - len(v)) for v in variants]
    if decode_reduce > 1:
        variants.append(("openvino", None, int(decode_reduce)))
    imgs = [read_image(p) for p in images]
    gts = []
    for p, im in zip(images, imgs):
        lab = Path(str(p).replace("/images/", "/labels/")).with_suffix(".txt")
        gts.append(read_labels(lab, im.shape[1], im.shape[0]) if lab.is_file() else [])
    preds_by = []
    for backend, hint, red in variants:
        det = GateDetector(model, backend=backend, threads=threads, conf=conf,
                           precision=hint if backend == "openvino" else None)
        ims = imgs if red == 1 else [read_image(p, red) for p in images]
        preds_by.append((backend, det.describe()["precision"], red,
                         [det.detect(im, scale=red) for im in ims]))
    rows = []
    ref_map = None
    ref_preds = preds_by[0][3]
    for backend, prec, red, preds in preds_by:
        k = evaluate_keypoints(preds, gts, s)
        if ref_map is None:
            ref_map = k.map50_95
        shifts = [np.abs(a[0].corners_px - b[0].corners_px).max()
                  for a, b in zip(preds, ref_preds) if a and b]
        rows.append(PrecisionRow(backend, prec, red, float(k.map50_95), float(k.map50),
                                 100 * (float(k.map50_95) - ref_map),
                                 float(np.median(shifts)) if shifts else float("nan"),
                                 float(np.max(shifts)) if shifts else float("nan"), len(imgs)))
    res = PrecisionResult(str(model), str(data), np.atleast_1d(np.asarray(s, float)).tolist(), rows)
    if out_dir is not None:
        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        res.json_path = out / "precision.json"
        write_json(res.json_path, res.to_dict())
    return res
