"""Benchmark the localiser: its update time, and its accuracy on the test flights with each map.

Parts (``--parts``, default ``timing``):

- ``timing``: one frame's matching + ESKF update and one IMU propagation step on a
  simulated ellipse flight without images (labels projected through the true camera, the
  simulator's IMU; ``tests/localization/helpers.py``), so it needs no data. Per-frame
  update time over frames with gates (wall: median, mean, p99, ms; the median over frames
  of each frame's fastest of ``--repeats`` passes; and the process' CPU time, which other
  jobs on a shared machine inflate less) and the IMU step (µs).
- ``flights``: the pipeline a user runs, on the rendered test flights (``--flights``):
  ``gatepose calibrate`` (detector + crop), ``gatepose map --calibration`` (and without),
  then ``gatepose localize`` on each map: the flight's MoCap gates (the reference), a map
  of the same flight, and a map built from the *other* flight (calibrated on that flight
  too: nothing of the localised flight's MoCap goes into its map). Each detector pass is
  run once per flight and replayed (the detector is deterministic; the crop refinement
  and the filter run every time). Prints the table rows of docs/localization.md.

    .venv/bin/python bench/bench_localize.py [--parts timing flights] [--flights DIR DIR]

Writes ``runs/bench/localize.json`` (and, with ``flights``, the per-run outputs under
``--work``).
"""

from __future__ import annotations

import argparse
import copy
import hashlib
import json
import os
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))
sys.path.insert(0, str(ROOT))
os.environ.setdefault("OMP_NUM_THREADS", "1")

MODEL = ROOT / "models" / "gatepose-yolov8n-pose_224.onnx"
FLIGHTS = ("data/benchmark/autonomous/flight-06a-ellipse", "data/benchmark/autonomous/flight-09a-lemniscate")


def bench_timing(seconds: float = 6.0, repeats: int = 3) -> dict:
    """Update and IMU-step times on a simulated flight (``repeats`` passes, all pooled)."""
    import numpy as np

    from gatepose.localization.flight import make_localizer
    from gatepose.synth.imu import ImuNoise
    from tests.localization.helpers import sim_flight

    f = sim_flight(start_s=1.0, duration_s=seconds, noise=ImuNoise(), seed=1)
    ms, cpu, t_prop, n_prop = [], [], 0.0, 0
    load0 = os.getloadavg()[0]
    for _ in range(repeats):
        loc = make_localizer(f.gate_map, f.camera, f.T_b_c, f.gate_model)
        loc.initialize(0.0, f.T_w_b[0], f.velocity[0])
        loc.update(0.0, f.detections[0])  # warm-up: first calls import SciPy
        i = 0
        for k in range(1, len(f.t_s)):
            while i < len(f.imu.t_s) and f.imu.t_s[i] <= f.t_s[k]:
                tic = time.perf_counter()
                loc.add_imu(float(f.imu.t_s[i]), f.imu.accel_b[i], f.imu.gyro_b[i])
                t_prop += time.perf_counter() - tic
                n_prop += 1
                i += 1
            c0 = time.process_time()
            rep = loc.update(float(f.t_s[k]), f.detections[k])
            if rep.matched:
                ms.append(rep.update_ms)
                cpu.append(time.process_time() - c0)
    ms = np.array(ms)
    # the same frames in every pass (deterministic): each frame's fastest pass is what the
    # code costs without the other jobs' interruptions
    per_frame_min = ms.reshape(repeats, -1).min(axis=0)
    return {"frames_with_gates": int(len(ms) // repeats), "update_ms_median": float(np.median(ms)),
            "update_ms_median_of_fastest_pass": float(np.median(per_frame_min)),
            "update_ms_mean": float(ms.mean()), "update_ms_p99": float(np.percentile(ms, 99)),
            "update_cpu_ms_mean": 1e3 * float(np.mean(cpu)), "imu_step_us": 1e6 * t_prop / max(n_prop, 1),
            "load_average_1min": [load0, os.getloadavg()[0]]}


class ReplayDetector:
    """The detector, run once per distinct image and replayed (keyed by the image's pixels)."""

    def __init__(self, detector):
        self.detector = detector
        self.cache: dict = {}
        self.calls = 0

    def detect(self, image):
        key = hashlib.blake2b(image.tobytes(), digest_size=16).digest()
        if key not in self.cache:
            self.calls += 1
            self.cache[key] = self.detector.detect(image)
        return copy.deepcopy(self.cache[key])


def _calibration(flight: Path, work: Path, config, reuse: bool):
    """``gatepose calibrate FLIGHT --model M --refine crop``: the file, read back as a user would."""
    from gatepose.calibration import calibrate_flight
    from gatepose.calibration.result import read_calibration, write_calibration

    path = work / f"calib-{flight.name}.json"
    if not (reuse and path.is_file()):
        write_calibration(path, calibrate_flight(flight, model=str(MODEL), pipeline=config))
    return path, read_calibration(path)


def _map(flight: Path, out: Path, config, detector, cal) -> tuple[Path, dict]:
    """``gatepose map FLIGHT --model M --refine crop --mapper track [--calibration C] --out DIR``."""
    from gatepose.evaluation.map_error import MapOptions, map_flight

    opt = MapOptions(out_dir=out) if cal is None else MapOptions(
        out_dir=out, camera=cal.camera, T_b_c=cal.T_b_c, time_offset_s=cal.time_offset_s)
    r = map_flight(flight, config, mapper="track", model=detector, options=opt)
    return out / "map_track.json", {"final_t_cm": r.final_mean_t_cm, "final_r_deg": r.final_mean_r_deg,
                                    "gates": len(r.map_T_w_g)}


def _localize(flight: Path, out: Path, config, detector, map_spec, cal) -> dict:
    from gatepose.app.localize import LocalizeOptions, localize_flight

    kw = {"use_labels": True} if detector is None else {"model": detector}
    res = localize_flight(flight, config, options=LocalizeOptions(map=str(map_spec), out_dir=out, calibration=cal),
                          **kw)
    return {"rows": res.rows, "tracking": res.tracking, "update_ms_median": res.update_ms_median,
            "reference_rows": res.reference_rows, "frames": res.frames}


def bench_flights(flights: list[Path], work: Path, reuse: bool) -> dict:
    """The calibrate -> map -> localize pipeline on each flight, maps from the same and the other flight."""
    from gatepose.runtime.config import DetectorConfig, PipelineConfig, RefinementConfig

    config = PipelineConfig(detector=DetectorConfig(threads=1), refine=RefinementConfig(mode="crop"))
    work.mkdir(parents=True, exist_ok=True)
    det = {f.name: ReplayDetector(config.detector.make_detector(MODEL)) for f in flights}
    cals, maps, runs = {}, {}, {}
    for f in flights:
        cals[f.name] = _calibration(f, work, config, reuse)
        for tag, cal in (("map", None), ("mapcal", cals[f.name][1])):
            maps[(f.name, tag)] = _map(f, work / f"{tag}-{f.name}", config, det[f.name], cal)
            print(f"{tag} {f.name}: {maps[(f.name, tag)][1]}", flush=True)
    for f in flights:
        other = next((g for g in flights if g != f), f)
        cal_o = cals[other.name][1]
        cases = [("labels", "mocap", None, None), ("mocap", "mocap", None, det[f.name]),
                 ("own map", maps[(f.name, "map")][0], None, det[f.name]),
                 ("own map, calibrated", maps[(f.name, "mapcal")][0], None, det[f.name]),
                 ("other flight's map", maps[(other.name, "map")][0], None, det[f.name]),
                 ("other flight's map, calibrated", maps[(other.name, "mapcal")][0], None, det[f.name]),
                 ("mocap + other's calibration", "mocap", cal_o, det[f.name]),
                 ("other flight's map, calibrated + its calibration", maps[(other.name, "mapcal")][0], cal_o,
                  det[f.name])]
        for name, spec, cal, d in cases:
            tag = name.replace(" ", "_").replace(",", "").replace("'", "").replace("+", "and")
            runs[(f.name, name)] = _localize(f, work / f"loc-{f.name}-{tag}", config, d, spec, cal)
            r = runs[(f.name, name)]["rows"][0]
            print(f"{f.name} | {name} | filter APE {r['ape_rms_m']:.3f} (max {r['ape_max_m']:.3f})", flush=True)
    return {"maps": {f"{k[0]} {k[1]}": v[1] for k, v in maps.items()},
            "calibrations": {k: str(v[0]) for k, v in cals.items()},
            "runs": {f"{k[0]} | {k[1]}": v for k, v in runs.items()},
            "detector_passes": {k: v.calls for k, v in det.items()}}


def table(runs: dict) -> str:
    """Markdown rows: flight | map | filter / resection APE RMS (max) | ratio to the MoCap-map filter."""
    lines = ["| flight | map | localiser camera | filter APE RMS (m) | max (m) | x MoCap map | resection APE RMS (m) |",
             "| --- | --- | --- | --- | --- | --- | --- |"]
    for key, run in runs.items():
        flight, name = key.split(" | ")
        filt, resec = run["rows"][0], run["rows"][1]
        ref_key = f"{flight} | {'mocap + other' + chr(39) + 's calibration' if 'its calibration' in name else 'mocap'}"
        ref = runs.get(ref_key, run)["rows"][0]["ape_rms_m"]
        cam = "other flight's calibration" if ("its calibration" in name or "other's calibration" in name) \
            else "built-in"
        ratio = "" if name == "labels" else f"{filt['ape_rms_m'] / ref:.2f}"
        lines.append(f"| {flight[7:10]} | {name} | {cam} | {filt['ape_rms_m']:.3f} | {filt['ape_max_m']:.3f} | "
                     f"{ratio} | {resec['ape_rms_m']:.3f} |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    from gatepose.evaluation.speed import machine_label

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--parts", nargs="+", default=["timing"], choices=("timing", "flights"))
    ap.add_argument("--seconds", type=float, default=6.0, help="timing: simulated flight length (s)")
    ap.add_argument("--repeats", type=int, default=3, help="timing: passes over the flight")
    ap.add_argument("--flights", nargs="+", default=[str(ROOT / p) for p in FLIGHTS], help="flights: rendered folders")
    ap.add_argument("--work", default=str(ROOT / "runs" / "bench" / "localize"), help="flights: outputs")
    ap.add_argument("--reuse", action="store_true", help="flights: keep calibration files already in --work")
    ap.add_argument("--out", default=str(ROOT / "runs" / "bench" / "localize.json"))
    args = ap.parse_args(argv)
    out = {"machine": machine_label()}
    if "timing" in args.parts:
        out["timing"] = bench_timing(args.seconds, args.repeats)
        print(json.dumps(out["timing"], indent=2), flush=True)
    if "flights" in args.parts:
        t0 = time.perf_counter()
        out["flights"] = bench_flights([Path(p) for p in args.flights], Path(args.work), args.reuse)
        out["flights"]["seconds"] = time.perf_counter() - t0
        print(table(out["flights"]["runs"]))
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(out, indent=2, default=str) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
