"""``gatepose localize``: a flight localised on a known gate map, scored with evo against MoCap.

Four trajectories from one pass over the flight (docs/localization.md):

- **filter**: the ESKF (IMU propagation, per-corner gate updates, prediction matching,
  missed-gate recovery by the crop model centred on the prediction);
- **resection**: per frame one PnP of every matched corner (the filter's association, no
  motion model, no IMU);
- **imu**: dead reckoning from the start state (the floor);

each scored by :func:`gatepose.evaluation.trajectory.trajectory_error` (evo APE/RPE, SE(3)
alignment). Detections come from the flight's labels (``use_labels``) or from a model
with the pipeline's refinement (``config.refine``).
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from gatepose.errors import ConfigError, InputError

__all__ = ["LocalizeOptions", "LocalizeResult", "localize_flight", "measured_reference"]


@dataclass(frozen=True)
class LocalizeOptions:
    """What ``gatepose localize`` runs besides the pipeline settings.

    Attributes:
        map: ``"mocap"`` (the flight's MoCap gates) or a map JSON (``gatepose map`` result or track file).
        localizer: the filter and matching settings (:class:`LocalizerConfig`).
        max_frames: process at most this many camera rows.
        out_dir: write ``localize.json``, ``localize.md`` and the plots here.
        calibration: a :class:`gatepose.calibration.result.Calibration` (``gatepose calibrate``'s
            file, of this flight or of another flight of the same drone): its camera and mount
            replace the flight's built-in ones and its time offset sets the camera delay
            (``camera_delay_s = -time_offset_s``).
    """

    map: str = "mocap"
    localizer: object = None
    max_frames: int | None = None
    out_dir: str | Path | None = None
    calibration: object = None

    def __post_init__(self) -> None:
        if self.max_frames is not None and self.max_frames < 3:
            raise ConfigError("--max-frames must be >= 3")


@dataclass
class LocalizeResult:
    """The trajectories' errors (``rows``: one dict of :class:`TrajectoryError` per method)."""

    flight: str
    map: str
    source: str
    refine: str
    frames: int
    rows: list
    tracking: dict
    update_ms_mean: float
    update_ms_p99: float
    seconds: float
    update_ms_median: float = 0.0
    reference_rows: int = 0
    map_after: dict = field(default_factory=dict)
    files: dict = field(default_factory=dict)

    def to_dict(self) -> dict:
        return dict(self.__dict__)

    def to_markdown(self) -> str:
        lines = [f"**{self.flight}** - map {self.map} - {self.source} - refine {self.refine}", "",
                 "| method | APE RMS (m) | APE mean (m) | APE max (m) | RPE RMS / 1 m (m) | coverage |",
                 "| --- | --- | --- | --- | --- | --- |"]
        for r in self.rows:
            lines.append(f"| {r['name']} | {r['ape_rms_m']:.3f} | {r['ape_mean_m']:.3f} | {r['ape_max_m']:.3f} | "
                         f"{r['rpe_rms_m']:.3f} | {100 * r['coverage']:.0f}% |")
        t = self.tracking
        lines += ["", f"tracking: {t['detections']} detections, {t['matched']} matched, {t['spurious']} spurious "
                      f"dropped, {t['low_score']} under the score gate, {t['few_corners']} with < 2 corners, "
                      f"{t['missed']} gates missed by the detector, "
                      f"{t['recovered']} recovered, {t['gated']} corners gated out; filter update "
                      f"{self.update_ms_median:.3f} ms median, {self.update_ms_mean:.3f} ms mean, "
                      f"{self.update_ms_p99:.3f} ms p99; {self.seconds:.1f} s",
                 f"scored on {self.reference_rows} of {self.frames} camera rows (MoCap measured, not "
                 "interpolated across a dropout)"]
        if "kept_true" in t:
            lines.append(f"against the labels (IoU >= 0.5): kept {t['kept_true']} true / {t['kept_false']} false "
                         f"detections, dropped {t['dropped_true']} true / {t['dropped_false']} false")
        m = self.map_after
        if m.get("error_before_cm"):
            pairs = ", ".join(f"{a:.1f} -> {b:.1f}" for a, b in zip(m["error_before_cm"], m["error_after_cm"]))
            lines.append(f"map gates against the MoCap gates, the map given -> the filter's final estimate (cm): {pairs}")
        return "\n".join(lines)

    def summary(self) -> str:
        text = self.to_markdown()
        return text + ("\n" + "\n".join(f"wrote {k}: {v}" for k, v in self.files.items()) if self.files else "")


def _gate_map(spec: str, flight):
    from gatepose.localization.gatemap import load_gate_map, map_from_flight

    return map_from_flight(flight) if spec == "mocap" else load_gate_map(spec)


def _frame_source(flight, config, model, use_labels: bool, camera, gm, T_b_c):
    """``(frames(k) -> (detections, image), refine or None, cache {k: detections})``."""
    from gatepose.runtime.pipeline import FramePipeline, labels_to_detections
    from gatepose.runtime.stream import read_image

    cache: dict = {}
    if use_labels:
        def frames(k):
            cache[k] = labels_to_detections(flight.labels[k]) if flight.labels[k] is not None else []
            return cache[k], None
        return frames, None, cache
    detector = model if hasattr(model, "detect") else config.detector.make_detector(model)
    pipe = FramePipeline.from_config(config, camera, gm, T_b_c, detector=detector, mapper=False)

    def frames(k):
        path = flight.image_paths[k] if flight.image_paths else None
        try:
            image = read_image(path) if path is not None else None
        except InputError:
            image = None
        if image is None:
            cache[k] = []
            return [], None
        dets = pipe._refine_fn(image, detector.detect(image)) if pipe._refine_fn else detector.detect(image)
        cache[k] = list(dets)
        return cache[k], image
    return frames, pipe._refine_fn, cache


def localize_flight(flight_dir: str | Path, config=None, *, model=None, use_labels: bool = False,
                    options: LocalizeOptions = LocalizeOptions(), progress: bool = False) -> LocalizeResult:
    """Localise one TII flight (filter, resection, IMU-only) and score it with evo.

    Args:
        flight_dir: a flight folder (camera CSV, 500 Hz CSV for the IMU, images or labels).
        config: a :class:`gatepose.runtime.config.PipelineConfig` (detector, refinement).
        model: an exported detector or an object with ``detect``; or ``use_labels``.
        options: :class:`LocalizeOptions`.
    """
    from gatepose.dataset.tii import camera_for_flight, load_T_b_c, read_flight
    from gatepose.evaluation.trajectory import trajectory_error
    from gatepose.gate import GateModel
    from gatepose.localization.flight import (initial_state, make_localizer, read_imu, run_dead_reckoning,
                                              run_filter, run_resection)
    from gatepose.localization.localizer import LocalizerConfig
    from gatepose.runtime.config import PipelineConfig

    if (model is None) == (not use_labels):
        raise ConfigError("give exactly one of --model M or --labels")
    config = config or PipelineConfig()
    t0 = time.perf_counter()
    flight = read_flight(flight_dir, read_labels=use_labels)
    if len(flight) < 3:
        raise InputError(f"{flight_dir}: flight has fewer than 3 rows")
    n = min(len(flight), options.max_frames or len(flight))
    camera, T_b_c, gm = camera_for_flight(flight.name), load_T_b_c(flight_name=flight.name), GateModel()
    gmap = _gate_map(options.map, flight)
    lcfg = options.localizer or LocalizerConfig()
    if options.calibration is not None:
        cal = options.calibration
        camera, T_b_c = cal.camera, np.asarray(cal.T_b_c, float)
        lcfg = dataclasses.replace(lcfg, camera_delay_s=-float(cal.time_offset_s))
    t_s = flight.times_s[:n]
    imu = read_imu(flight.root or flight_dir, int(flight.timestamps_us[0]))
    start = initial_state(t_s, flight.T_w_b[:n], flight.valid[:n])
    frames, refine, cache = _frame_source(flight, config, model, use_labels, camera, gm, T_b_c)
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=n, desc=f"localize {flight.name}", unit="img")
        inner = frames

        def frames(k):  # noqa: F811 - the same source, with a progress bar
            bar.update(1)
            return inner(k)
    loc = make_localizer(gmap, camera, T_b_c, gm, lcfg)
    T_f, counts, reports = run_filter(loc, t_s, frames, imu, start, refine=refine)
    map_after = _map_after(loc, gmap, flight) if lcfg.map_in_state else {}
    if progress:
        bar.close()
    dets = [cache.get(k, []) for k in range(n)]
    assoc = [r.matches if r is not None else [] for r in reports]
    T_r = run_resection(make_localizer(gmap, camera, T_b_c, gm, lcfg), t_s, dets, start, associations=assoc)
    T_i = run_dead_reckoning(make_localizer(gmap, camera, T_b_c, gm, lcfg), t_s, imu, start)
    ref_ok = flight.valid[:n] & measured_reference(flight.root or flight_dir, flight.timestamps_us[:n])
    T_ref = np.where(ref_ok[:, None, None], flight.T_w_b[:n], np.nan)
    rows = [trajectory_error(name, t_s, T, T_ref) for name, T in
            (("filter", T_f), ("resection", T_r), ("imu only", T_i))]
    ms = np.array([r.update_ms for r in reports if r is not None]) if any(reports) else np.zeros(1)
    if not use_labels:
        counts.totals.update(_against_labels(flight_dir, dets, reports, lcfg.match.min_score))
    source = "labels" if use_labels else (str(model) if isinstance(model, (str, Path)) else "detector")
    res = LocalizeResult(flight=flight.name, map=gmap.source, source=source,
                         refine="none" if use_labels else config.refine.mode, frames=n,
                         rows=[r.to_dict() for r in rows], tracking=counts.to_dict(),
                         update_ms_mean=float(ms.mean()), update_ms_p99=float(np.percentile(ms, 99)),
                         seconds=time.perf_counter() - t0, update_ms_median=float(np.median(ms)),
                         reference_rows=int(ref_ok.sum()), map_after=map_after)
    if options.out_dir is not None:
        _write_outputs(Path(options.out_dir), res, rows, T_ref, gmap)
    return res


def measured_reference(flight_dir, timestamps_us: np.ndarray, max_gap_ms: float = 20.0) -> np.ndarray:
    """(N,) mask of camera rows whose MoCap pose is a measurement: False where the flight's
    raw MoCap stream (``csv_raw/mocap_<flight>.csv``) has a gap (missing or frozen samples)
    longer than ``max_gap_ms`` around the row's time. The sync CSVs interpolate across
    such a gap as TII's ``data_interpolation.py`` does, which at a 10 m/s turn is a chord
    tens of centimetres off the flown path: no reference to score against. All True when
    the flight has no ``csv_raw/``.
    """
    import pandas as pd

    from gatepose.dataset.tii import FlightLayout

    t = np.asarray(timestamps_us, dtype=np.int64)
    path = FlightLayout.from_dir(flight_dir).raw_csv("mocap")
    try:
        raw = pd.read_csv(path, usecols=["timestamp", "drone_x", "drone_y", "drone_z"]).to_numpy(float)
    except (FileNotFoundError, ValueError):
        return np.ones(len(t), bool)
    raw = raw[np.all(np.isfinite(raw), axis=1)]
    raw = raw[np.argsort(raw[:, 0], kind="stable")]
    fresh = np.r_[True, np.any(np.diff(raw[:, 1:], axis=0) != 0, axis=1)]  # frozen samples repeat the last
    ts = raw[fresh, 0]
    if len(ts) < 2:
        return np.ones(len(t), bool)
    j = np.clip(np.searchsorted(ts, t, side="right"), 1, len(ts) - 1)
    inside = (t >= ts[0]) & (t <= ts[-1])
    return ~inside | (ts[j] - ts[j - 1] <= max_gap_ms * 1e3)


def _against_labels(flight_dir, dets: list, reports: list, min_score: float) -> dict:
    """How the matching's choices compare with the flight's labels, when it has them: a
    detection is a true gate when a label box overlaps it with IoU >= 0.5.

    ``{kept_true, kept_false, dropped_true, dropped_false}`` over the frames the filter
    updated (empty when the flight has no labels)."""
    from gatepose.boxes import box_iou_matrix
    from gatepose.dataset.tii import read_flight

    try:
        labels = read_flight(flight_dir, read_labels=True).labels
    except InputError:
        return {}
    if labels is None or not any(labels):
        return {}
    out = dict.fromkeys(("kept_true", "kept_false", "dropped_true", "dropped_false"), 0)
    for k, r in enumerate(reports):
        if r is None or not dets[k]:
            continue
        boxes = np.array([lab.box_xyxy for lab in (labels[k] or [])]).reshape(-1, 4)
        kept = {m[0] for m in r.matches}  # indices into the frame's detections over the score gate
        j = 0
        for d in dets[k]:
            true = bool(len(boxes)) and float(box_iou_matrix(d.box_xyxy[None], boxes).max()) >= 0.5
            used = False
            if d.score >= min_score:
                used, j = j in kept, j + 1
            out[f"{'kept' if used else 'dropped'}_{'true' if true else 'false'}"] += 1
    return out


def _map_after(loc, gmap, flight) -> dict:
    """The filter's final estimate of the map gates (a track file, with the posterior sigmas)
    and each gate's centre error against the flight's MoCap gates before and after (cm;
    nearest MoCap gate; empty where the flight has none)."""
    from gatepose.localization.gatemap import GateMap, map_from_flight

    ekf = loc.ekf
    sd = np.sqrt(np.diag(ekf.P)[18:].reshape(-1, 2, 3).mean(axis=2))  # (G, 2): rms of the axes' variances
    after = GateMap(ekf.T_w_g, gmap.gate_ids, "gatepose localize: the filter's final gate estimates",
                    sd[:, 0], np.degrees(sd[:, 1]))
    out = {"track_file": after.to_dict()}
    truth = map_from_flight(flight).T_w_g[:, :3, 3] if len(flight.gate_ids) else np.zeros((0, 3))
    if len(truth):
        def err(T):
            return [float(100 * np.min(np.linalg.norm(truth - c, axis=1))) for c in T[:, :3, 3]]
        out.update(error_before_cm=err(gmap.T_w_g), error_after_cm=err(after.T_w_g))
    return out


def _write_outputs(out: Path, res: LocalizeResult, rows: list, T_ref: np.ndarray, gmap) -> None:
    from gatepose.atomic import atomic_write_bytes
    from gatepose.jsonio import write_json

    out.mkdir(parents=True, exist_ok=True)
    res.files = {"json": str(out / "localize.json"), "markdown": str(out / "localize.md"),
                 "plot": str(out / "localize.png")}
    if res.map_after.get("track_file"):
        res.files["map"] = str(out / "map_localized.json")
        write_json(res.files["map"], res.map_after["track_file"])
    _plot(out / "localize.png", res.flight, rows, T_ref, gmap)
    write_json(res.files["json"], res.to_dict())
    atomic_write_bytes(res.files["markdown"], (res.to_markdown() + "\n").encode())


def _plot(path: Path, title: str, rows: list, T_ref: np.ndarray, gmap) -> None:
    """Top-down trajectories (MoCap and each aligned estimate) and APE over time."""
    import io

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from gatepose.atomic import atomic_write_bytes

    fig, (a, b) = plt.subplots(1, 2, figsize=(13, 4.5))
    ok = np.isfinite(T_ref[:, 0, 3])
    a.plot(T_ref[ok, 0, 3], T_ref[ok, 1, 3], "k-", lw=2, label="MoCap")
    for r in rows:
        a.plot(r.aligned_xyz[:, 0], r.aligned_xyz[:, 1], lw=1, label=r.name)
        b.plot(r.t_s, r.ape_m, lw=1, label=f"{r.name} (RMS {r.ape_rms_m:.3f} m)")
    c = gmap.T_w_g[:, :3, 3]
    a.plot(c[:, 0], c[:, 1], "gs", label="map gates")
    a.set_aspect("equal")
    a.set_xlabel("x (m)")
    a.set_ylabel("y (m)")
    a.legend(fontsize=7)
    a.set_title(f"{title}: top view (estimates aligned by evo)")
    b.set_yscale("log")
    b.set_xlabel("t (s)")
    b.set_ylabel("APE (m)")
    b.legend(fontsize=7)
    b.set_title("absolute position error")
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110)
    plt.close(fig)
    atomic_write_bytes(path, buf.getvalue())
