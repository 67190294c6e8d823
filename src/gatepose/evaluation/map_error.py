"""Map error of a flight: detections (or labels) -> PnP -> mapper -> error against the MoCap gates.

Thesis 4.4/4.6, Tables 4.2-4.3 ("Mapping mean translation error (cm)") and Figure 4.5.

Definitions used throughout:

- **Camera pose**: ``T_w_c = T_w_b @ T_b_c`` from the flight's MoCap body pose of the
  image's row (``*_cam_ts_sync.csv``) and ``drone_to_camera.json``. Rows whose MoCap is
  invalid (dropout, frozen) are skipped entirely (no detection, no map update).
- **Matching**: the map's gates and the MoCap gates (``gate_poses(flight)``, static,
  robust over the valid rows) are matched one-to-one by the Hungarian algorithm
  (``scipy.optimize.linear_sum_assignment``) on the distance between gate centres;
  a pair farther apart than ``max_match_m`` (2.0 m, the thesis' threshold) is not a match.
  MoCap gates left unmatched are **missed**, map gates left unmatched are **spurious**.
- **mean +- std over the flight's updates**: after every image in which at least one
  accepted gate pose was fed to the mapper (with a valid camera pose), the current map
  (``mapper.gates``) is matched as above and every matched gate contributes one sample,
  its translation error (centre distance). The flight's mean and (population) std are
  over all samples of all gates pooled; per gate, over that gate's samples. This is our
  reading of the thesis' "mean translation error" with its +-: the thesis does not say
  over what the std runs.
- **Final error**: the same matching on the map after the last image; per gate its
  translation error (cm) and rotation error (deg) modulo the gate's 180 deg symmetry
  (:func:`gatepose.geometry.gate_pose_distance`).
"""

from __future__ import annotations

import logging
import time
from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from gatepose.containers import MapGate
from gatepose.errors import ConfigError, InputError
from gatepose.gate import GateModel
from gatepose.geometry import gate_pose_distance

log = logging.getLogger(__name__)

__all__ = ["match_map", "MapErrorTracker", "GateError", "MapResult", "MapOptions", "map_flight", "map_flight_all"]


def match_map(map_T_w_g: np.ndarray, true_T_w_g: np.ndarray, max_match_m: float = 2.0
              ) -> list[tuple[int, int, float, float]]:
    """Hungarian matching of map gates (M, 4, 4) to true gates (G, 4, 4) on centre distance.

    Returns ``[(map_index, true_index, dt_m, dr_rad), ...]`` for pairs closer than
    ``max_match_m``; ``dr`` is modulo the gate flip. True gates with NaN poses never match.
    """
    from scipy.optimize import linear_sum_assignment

    A = np.asarray(map_T_w_g, float).reshape(-1, 4, 4)
    B = np.asarray(true_T_w_g, float).reshape(-1, 4, 4)
    if len(A) == 0 or len(B) == 0:
        return []
    D = np.linalg.norm(A[:, None, :3, 3] - B[None, :, :3, 3], axis=-1)
    D = np.where(np.isfinite(D), D, 1e9)
    rows, cols = linear_sum_assignment(D)
    out = []
    for i, j in zip(rows, cols):
        if D[i, j] < max_match_m:
            dt, dr = gate_pose_distance(A[i], B[j])
            out.append((int(i), int(j), float(dt), float(dr)))
    return out


@dataclass
class GateError:
    """Error of one MoCap gate: samples over the updates and the final map's error."""

    gate_id: int
    matched: bool
    hits: int
    final_t_cm: float
    final_r_deg: float
    mean_t_cm: float
    std_t_cm: float
    n_samples: int

    def to_dict(self) -> dict:
        return dict(self.__dict__)


class MapErrorTracker:
    """Accumulates the per-update translation samples (module docstring) of one mapper.

    Args:
        T_w_g_true: (G, 4, 4) MoCap gates; ``gate_ids`` (G,) their ids.
    """

    def __init__(self, T_w_g_true: np.ndarray, gate_ids: Sequence[int] | None = None, max_match_m: float = 2.0):
        self.T_true = np.asarray(T_w_g_true, float).reshape(-1, 4, 4)
        self.gate_ids = list(range(len(self.T_true))) if gate_ids is None else [int(g) for g in gate_ids]
        self.max_match_m = float(max_match_m)
        self.samples: list[list[float]] = [[] for _ in self.T_true]

    def record(self, map_gates: Sequence[MapGate]) -> None:
        """Add one update's samples (call after an image that fed accepted poses)."""
        if not map_gates:
            return
        A = np.stack([g.T_w_g for g in map_gates])
        for _, j, dt, _ in match_map(A, self.T_true, self.max_match_m):
            self.samples[j].append(dt)

    def finalize(self, map_gates: Sequence[MapGate]) -> tuple[list[GateError], int, list[int]]:
        """Per-gate errors of the final map: ``(gates, n_spurious, missed_gate_ids)``."""
        A = np.stack([g.T_w_g for g in map_gates]) if map_gates else np.zeros((0, 4, 4))
        pairs = {j: (i, dt, dr) for i, j, dt, dr in match_map(A, self.T_true, self.max_match_m)}
        out = []
        for j, gid in enumerate(self.gate_ids):
            s = np.asarray(self.samples[j]) * 100
            mean = float(s.mean()) if len(s) else float("nan")
            std = float(s.std()) if len(s) else float("nan")
            if j in pairs:
                i, dt, dr = pairs[j]
                out.append(GateError(gid, True, map_gates[i].hits, dt * 100, float(np.rad2deg(dr)), mean, std, len(s)))
            else:
                out.append(GateError(gid, False, 0, float("nan"), float("nan"), mean, std, len(s)))
        missed = [g.gate_id for g in out if not g.matched]
        return out, len(A) - len(pairs), missed

    def pooled(self) -> tuple[float, float, int]:
        """``(mean_cm, std_cm, n)`` over all samples of all gates."""
        s = np.concatenate([np.asarray(x) for x in self.samples]) * 100 if self.samples else np.zeros(0)
        if len(s) == 0:
            return float("nan"), float("nan"), 0
        return float(s.mean()), float(s.std()), int(len(s))


def _fmt(v: float, nd: int = 2) -> str:
    return "-" if v is None or not np.isfinite(v) else f"{v:.{nd}f}"


@dataclass
class MapResult:
    """Map error of one flight with one mapper (see the module docstring for the definitions)."""

    flight: str
    mapper: str
    source: str                 # "labels" or the model path
    imgsz: int | None
    refine: str
    n_images: int               # rows processed (after stride / max_frames)
    n_valid_images: int         # rows with a valid MoCap pose and an image (or labels)
    n_detections: int
    n_poses: int                # accepted PnP poses
    rejections: dict
    mean_t_cm: float            # over the flight's updates, all gates pooled
    std_t_cm: float
    n_samples: int
    final_mean_t_cm: float      # final map, mean over matched gates
    final_mean_r_deg: float
    missed: list
    spurious: int
    gates: list                 # GateError per MoCap gate
    map_T_w_g: list = field(default_factory=list, repr=False)    # final map (M, 4, 4) as lists
    map_hits: list = field(default_factory=list)
    mocap_T_w_g: list = field(default_factory=list, repr=False)
    seconds: float = 0.0
    files: dict = field(default_factory=dict)
    unreadable_images: list = field(default_factory=list)  # "path: why" of frames skipped

    def to_dict(self) -> dict:
        d = dict(self.__dict__)
        d["gates"] = [g.to_dict() for g in self.gates]
        return d

    def to_markdown(self) -> str:
        src = "labels" if self.source == "labels" else f"{Path(self.source).name}" + (
            f" @ {self.imgsz}" if self.imgsz else "")
        lines = [f"**{self.flight}** - mapper `{self.mapper}` - {src} - refine {self.refine}", "",
                 "| gate | matched | hits | mean +- std over updates (cm) | final (cm) | rotation (deg) |",
                 "| --- | --- | --- | --- | --- | --- |"]
        for g in self.gates:
            lines.append(f"| {g.gate_id} | {'yes' if g.matched else 'MISSED'} | {g.hits} | "
                         f"{_fmt(g.mean_t_cm)} +- {_fmt(g.std_t_cm)} (n={g.n_samples}) | "
                         f"{_fmt(g.final_t_cm)} | {_fmt(g.final_r_deg)} |")
        lines.append(f"| **all** | {len(self.gates) - len(self.missed)}/{len(self.gates)} | "
                     f"{sum(self.map_hits)} | **{_fmt(self.mean_t_cm)} +- {_fmt(self.std_t_cm)}** | "
                     f"{_fmt(self.final_mean_t_cm)} | {_fmt(self.final_mean_r_deg)} |")
        rej = ", ".join(f"{k}: {v}" for k, v in sorted(self.rejections.items())) or "none"
        lines += ["", f"missed gates: {self.missed or 'none'}; spurious map gates: {self.spurious}; "
                      f"images {self.n_images} ({self.n_valid_images} used), detections {self.n_detections}, "
                      f"accepted poses {self.n_poses}; rejected: {rej}; {self.seconds:.1f} s"]
        if self.unreadable_images:
            lines.append(f"unreadable images skipped: {len(self.unreadable_images)} "
                         f"(first: {self.unreadable_images[0]})")
        return "\n".join(lines)

    def summary(self) -> str:
        return with_files(self.to_markdown(), self.files)


def with_files(text: str, files: dict) -> str:
    """A result's text with one ``wrote <what>: <path>`` line per file it wrote."""
    return text + "".join(f"\nwrote {k}: {v}" for k, v in files.items())


# ------------------------------------------------------------------------ flights
def _load_image(path, tally: "_Tally") -> np.ndarray | None:
    """The frame's image; None (counted in ``tally.unreadable``, one warning naming the
    file) when it is missing, empty, truncated or not an image."""
    from gatepose.runtime.stream import read_image

    if path is None:
        return None
    try:
        return read_image(path)
    except InputError as e:
        tally.unreadable.append(str(e))
        log.warning("%s; frame skipped", e)
        return None


def _check_image_folder(flight) -> None:
    """InputError (one line, not a warning per frame) when the flight's image folder is missing."""
    folders = {Path(p).parent for p in (flight.image_paths or []) if p is not None}
    if folders and not any(d.is_dir() for d in folders):
        raise InputError(f"{sorted(folders)[0]}: image folder of flight {flight.name} not found")


@dataclass(frozen=True)
class MapOptions:
    """How a flight is mapped and scored, besides the pipeline settings.

    Attributes:
        max_frames, stride: process rows ``0, stride, 2 stride, ...`` up to ``max_frames`` rows.
        gate_source: MoCap gate poses from the ``"rigid-body"`` columns or the ``"markers"``.
        max_match_m: map and MoCap gates farther apart are no match (the thesis' 2 m).
        strip_frames: with ``out_dir``, an image strip of this many overlays (``detections.jpg``).
        out_dir: if given, ``map_<mapper>.json`` / ``.md`` and ``map.png`` (all mappers) go here.
        camera, T_b_c, gate_model: override the flight's camera preset, extrinsics and gate.
        time_offset_s: image t takes the MoCap pose at ``t + time_offset_s`` (interpolated;
            a calibration's offset, :func:`gatepose.labelling.projection.frame_poses`).
    """

    max_frames: int | None = None
    stride: int = 1
    gate_source: str = "rigid-body"
    max_match_m: float = 2.0
    strip_frames: int = 0
    out_dir: str | Path | None = None
    camera: object = None
    T_b_c: object = None
    gate_model: GateModel | None = None
    time_offset_s: float = 0.0

    def __post_init__(self) -> None:
        if self.stride < 1 or (self.max_frames is not None and self.max_frames < 1):
            raise ConfigError("stride and max_frames must be >= 1")


@dataclass
class _Tally:
    """Counters of one run over a flight's rows."""

    n_rows: int = 0
    n_valid: int = 0
    n_det: int = 0
    n_pose: int = 0
    rejections: Counter = field(default_factory=Counter)
    strip: list = field(default_factory=list)
    frames: list = field(default_factory=list)  # StripFrame per processed image (with strip_frames)
    unreadable: list = field(default_factory=list)  # "path: why" per image skipped


def map_flight_all(flight_dir: str | Path, config=None, *, model=None, use_labels: bool = False,
                   mappers: Sequence[str] | None = None, options: MapOptions | None = None,
                   progress: bool = False) -> list[MapResult]:
    """Run detection (or the flight's labels), PnP and each mapper over one flight.

    Args:
        flight_dir: a TII flight folder (``read_flight``).
        config: a :class:`gatepose.runtime.config.PipelineConfig` (None: the defaults):
            detector settings, refinement (its image size is the model's when None), PnP, mapper.
        model: an exported detector (``.onnx`` / OpenVINO ``.xml``) or an object with
            ``detect(image) -> list[Detection]``; or ``use_labels=True`` for the flight's
            label TXTs (the thesis' "Label" baseline). Exactly one of the two.
        mappers: mapper names; all see the same poses (None: ``config.mapper.kind``).
        options: :class:`MapOptions` (rows, matching, outputs, camera / extrinsics overrides).

    Returns:
        One :class:`MapResult` per mapper, in the order of ``mappers``.
    """
    from gatepose.runtime.config import PipelineConfig
    from gatepose.runtime.pipeline import FramePipeline

    config = config or PipelineConfig()
    opt = options or MapOptions()
    if (model is None) == (not use_labels):
        raise ConfigError("give exactly one of --model M or --labels")
    t0 = time.perf_counter()
    flight, camera, T_b_c, gm, T_true = _open_flight(flight_dir, use_labels, opt)
    detector, imgsz = (None, None) if use_labels else _detector(model, config)
    pipe = FramePipeline.from_config(config, camera, gm, T_b_c, detector=detector, mapper=False)
    mappers = tuple(mappers) if mappers else (config.mapper.kind,)
    maps = {name: config.mapper.make(name) for name in mappers}
    trackers = {name: MapErrorTracker(T_true, flight.gate_ids, opt.max_match_m) for name in mappers}
    tally = _run_rows(flight, pipe, use_labels, maps, trackers, opt, progress)
    if tally.n_valid == 0:
        bad = f"; {len(tally.unreadable)} unreadable images, first {tally.unreadable[0]}" if tally.unreadable else ""
        raise InputError(f"{flight_dir}: no usable rows (valid MoCap with an image"
                         f"{' and labels' if use_labels else ''}){bad}")
    source = "labels" if use_labels else (str(model) if isinstance(model, (str, Path)) else "detector")
    run = _RunInfo(flight.name, source, imgsz, config.refine.mode, T_true, time.perf_counter() - t0)
    results = [_result(run, name, m, trackers[name], tally) for name, m in maps.items()]
    if opt.out_dir is not None:
        _write_outputs(Path(opt.out_dir), results, flight, gm, tally.strip, opt.max_match_m)
    return results


def _open_flight(flight_dir, use_labels: bool, opt: MapOptions):
    """``(flight, camera, T_b_c, gate_model, T_w_g_true)`` of a flight folder and the overrides."""
    from gatepose.dataset.tii import camera_for_flight, gate_poses, load_T_b_c, read_flight

    flight = read_flight(flight_dir, read_labels=use_labels)
    if len(flight) == 0:
        raise InputError(f"{flight_dir}: flight has no rows")
    if use_labels and flight.labels is None:
        raise InputError(f"{flight_dir}: no labels read")
    if opt.time_offset_s:
        import dataclasses

        from gatepose.labelling.projection import frame_poses

        T_w_b, ok = frame_poses(flight, opt.time_offset_s)
        flight = dataclasses.replace(flight, T_w_b=T_w_b, valid=ok)
    camera = opt.camera or camera_for_flight(flight.name)
    T_b_c = load_T_b_c(flight_name=flight.name) if opt.T_b_c is None else np.asarray(opt.T_b_c, float)
    return flight, camera, T_b_c, opt.gate_model or GateModel(), gate_poses(flight, source=opt.gate_source)


def _detector(model, config) -> tuple:
    """``(detector, imgsz)``: ``model`` itself when it has ``detect``, else a GateDetector on it."""
    if hasattr(model, "detect"):
        return model, config.detector.imgsz
    from gatepose.runtime.metadata import model_input_size

    detector = config.detector.make_detector(model)
    return detector, config.detector.imgsz or model_input_size(getattr(detector, "metadata", None) or {})


def _run_rows(flight, pipe, use_labels: bool, maps: dict, trackers: dict, opt: MapOptions,
              progress: bool) -> _Tally:
    """Feed the flight's rows through ``pipe`` and every mapper; record the samples."""
    from gatepose.runtime.pipeline import labels_to_detections

    rows = list(range(0, len(flight), opt.stride))[:opt.max_frames]
    need_image = not use_labels or pipe.refine != "none"  # labels alone need no pixels
    n_strip = opt.strip_frames if opt.out_dir is not None else 0  # the strip is a file of out_dir
    if need_image:
        _check_image_folder(flight)
    tally = _Tally(n_rows=len(rows))
    if progress:
        from tqdm import tqdm

        rows = tqdm(rows, desc=f"map {flight.name}", unit="img")
    for k, r in enumerate(rows):
        if not flight.valid[r]:
            continue
        img_path = flight.image_paths[r] if flight.image_paths else None
        image = _load_image(img_path, tally) if need_image else None
        if use_labels and flight.labels[r] is None or not use_labels and image is None:
            continue
        dets = labels_to_detections(flight.labels[r]) if use_labels else pipe.detector.detect(image)
        tally.n_valid += 1
        dets, poses = pipe.estimate_poses(dets, image)
        T_w_c = pipe.camera_pose(flight.T_w_b[r])
        accepted = [p for p in poses if p.ok]
        tally.n_det += len(dets)
        tally.n_pose += len(accepted)
        tally.rejections.update(p.reason for p in poses if not p.ok)
        for name, m in maps.items():
            m.update(T_w_c, poses)
            if accepted:
                trackers[name].record(m.gates)
        if n_strip > 0:
            from gatepose.evaluation.strip import StripFrame, frame_info

            T_true = next(iter(trackers.values())).T_true
            tally.frames.append(frame_info(StripFrame(r, dets, poses), pipe.camera, pipe.gate_model, T_w_c, T_true))
    tally.strip = _draw_strip(flight, tally, n_strip)
    return tally


def _draw_strip(flight, tally: _Tally, n: int) -> list:
    """Overlays of the frames :func:`gatepose.evaluation.strip.pick_strip_frames` picks."""
    if n <= 0:
        return []
    from gatepose.evaluation.plots import draw_detections
    from gatepose.evaluation.strip import pick_strip_frames

    out = []
    for f in pick_strip_frames(tally.frames, n):
        image = _load_image(flight.image_paths[f.row], tally) if flight.image_paths else None
        if image is not None:
            out.append(draw_detections(image, f.detections, f.poses, text=f.caption(), truth_px=f.truth_px))
    return out


@dataclass(frozen=True)
class _RunInfo:
    """What every mapper's :class:`MapResult` of one run shares."""

    flight: str
    source: str
    imgsz: int | None
    refine: str
    T_true: np.ndarray
    seconds: float


def _result(run: _RunInfo, name: str, mapper, tracker: MapErrorTracker, tally: _Tally) -> MapResult:
    source, imgsz = run.source, run.imgsz
    gates = mapper.gates
    per_gate, spurious, missed = tracker.finalize(gates)
    mean, std, n = tracker.pooled()
    matched = [g for g in per_gate if g.matched]
    return MapResult(
        flight=run.flight, mapper=name, source=source,
        imgsz=None if source == "labels" else (int(imgsz) if imgsz else None), refine=run.refine,
        n_images=tally.n_rows, n_valid_images=tally.n_valid, n_detections=tally.n_det, n_poses=tally.n_pose,
        rejections=dict(tally.rejections), mean_t_cm=mean, std_t_cm=std, n_samples=n,
        final_mean_t_cm=float(np.mean([g.final_t_cm for g in matched])) if matched else float("nan"),
        final_mean_r_deg=float(np.mean([g.final_r_deg for g in matched])) if matched else float("nan"),
        missed=missed, spurious=spurious, gates=per_gate,
        map_T_w_g=[g.T_w_g.tolist() for g in gates], map_hits=[g.hits for g in gates],
        mocap_T_w_g=run.T_true.tolist(), seconds=run.seconds, unreadable_images=list(tally.unreadable))


def _write_outputs(out: Path, results: list[MapResult], flight, gm: GateModel, strip: list,
                   max_match_m: float = 2.0) -> None:
    from gatepose.atomic import atomic_write_bytes
    from gatepose.jsonio import write_json
    from gatepose.evaluation.plots import MapPlot, image_strip, plot_map

    out.mkdir(parents=True, exist_ok=True)
    traj = flight.T_w_b[flight.valid, :3, 3] if np.any(flight.valid) else None
    png = out / "map.png"
    errors = {f"{r.mapper} mapper": {g.gate_id: (g.final_t_cm, g.final_r_deg) for g in r.gates if g.matched}
              for r in results}
    T_true = np.asarray(results[0].mocap_T_w_g, float).reshape(-1, 4, 4)
    spurious = {}
    for label, r in zip(errors, results):
        A = np.asarray(r.map_T_w_g, float).reshape(-1, 4, 4)
        matched = {i for i, _, _, _ in match_map(A, T_true, max_match_m)}
        spurious[label] = [i for i in range(len(A)) if i not in matched]
    plot_map(png, MapPlot(np.asarray(results[0].mocap_T_w_g), {k: np.asarray(r.map_T_w_g)
                                                               for k, r in zip(errors, results)},
                          gate_ids=[g.gate_id for g in results[0].gates], errors=errors, spurious=spurious,
                          trajectory_w=traj,
                          title=f"{flight.name}: final map vs MoCap ({Path(results[0].source).name})",
                          gate_side=gm.inner_side))
    files = {"plot": str(png)}
    if strip:
        import cv2

        ok, buf = cv2.imencode(".jpg", image_strip(strip, cols=4, scale=0.75, legend=True),
                               [cv2.IMWRITE_JPEG_QUALITY, 85])
        if ok:
            files["detections"] = str(atomic_write_bytes(out / "detections.jpg", buf.tobytes()))
    for r in results:
        r.files = dict(files)
        r.files["json"] = str(out / f"map_{r.mapper}.json")
        r.files["markdown"] = str(out / f"map_{r.mapper}.md")
    for r in results:
        write_json(r.files["json"], r.to_dict())
        atomic_write_bytes(r.files["markdown"], (r.to_markdown() + "\n").encode())


def map_flight(flight_dir: str | Path, config=None, mapper: str | None = None, **kwargs) -> MapResult:
    """:func:`map_flight_all` with one mapper (default ``config.mapper.kind``); same keyword options."""
    return map_flight_all(flight_dir, config, mappers=(mapper,) if mapper else None, **kwargs)[0]
