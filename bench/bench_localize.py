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
  too: nothing of the localised flight's MoCap goes into its map), with the built-in
  camera and mount, the flight's own ``gatepose calibrate`` file (``localize
  --calibration``: the camera the calibrated map was built with) or the other flight's
  (``--cases`` picks some). Each detector pass is run once per flight and replayed (the
  detector is deterministic; the crop refinement and the filter run every time). Prints
  the tables of docs/results.md (``--table-from`` prints them again from ``--out``).

    .venv/bin/python bench/bench_localize.py [--parts timing flights] [--flights DIR DIR]
    .venv/bin/python bench/bench_localize.py --table-from runs/bench/localize.json   # its tables again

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


def bench_timing(seconds: float = 6.0, repeats: int = 3, localizer=None) -> dict:
    """Update and IMU-step times on a simulated flight (``repeats`` passes, all pooled;
    ``localizer``: a ``LocalizerConfig``)."""
    import numpy as np

    from gatepose.localization.flight import make_localizer
    from gatepose.localization.localizer import LocalizerConfig
    from gatepose.synth.imu import ImuNoise
    from tests.localization.helpers import sim_flight

    f = sim_flight(start_s=1.0, duration_s=seconds, noise=ImuNoise(), seed=1)
    localizer = localizer or LocalizerConfig()
    ms, cpu, t_prop, n_prop = [], [], 0.0, 0
    load0 = os.getloadavg()[0]
    for _ in range(repeats):
        loc = make_localizer(f.gate_map, f.camera, f.T_b_c, f.gate_model, localizer)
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
    """The detector, run once per distinct image and replayed (keyed by the image's pixels);
    ``cache_file``: kept between runs (a pickle this script wrote: the same model's outputs)."""

    def __init__(self, detector, cache_file: Path | None = None):
        self.detector = detector
        self.cache: dict = {}
        self.calls = 0
        self.cache_file = cache_file
        if cache_file is not None and Path(cache_file).is_file():
            import pickle

            self.cache = pickle.loads(Path(cache_file).read_bytes())

    def save(self) -> None:
        """Write the cache to ``cache_file`` (atomically) when it has new entries."""
        if self.cache_file is None or not self.calls:
            return
        import pickle

        tmp = Path(str(self.cache_file) + ".tmp")
        tmp.write_bytes(pickle.dumps(self.cache))
        tmp.replace(self.cache_file)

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


def _map(flight: Path, out: Path, config, detector, cal, reuse: bool = False) -> tuple[Path, dict]:
    """``gatepose map FLIGHT --model M --refine crop --mapper track [--calibration C] --out DIR``
    (``reuse``: the map already in ``DIR``)."""
    from gatepose.evaluation.map_error import MapOptions, map_flight

    if reuse and (out / "map_track.json").is_file():
        r = json.loads((out / "map_track.json").read_text())
        return out / "map_track.json", {"final_t_cm": r["final_mean_t_cm"], "final_r_deg": r["final_mean_r_deg"],
                                        "gates": len(r["map_T_w_g"]), "reused": True}
    opt = MapOptions(out_dir=out) if cal is None else MapOptions(
        out_dir=out, camera=cal.camera, T_b_c=cal.T_b_c, time_offset_s=cal.time_offset_s)
    r = map_flight(flight, config, mapper="track", model=detector, options=opt)
    return out / "map_track.json", {"final_t_cm": r.final_mean_t_cm, "final_r_deg": r.final_mean_r_deg,
                                    "gates": len(r.map_T_w_g)}


def _localize(flight: Path, out: Path, config, detector, map_spec, cal, localizer=None) -> dict:
    from gatepose.app.localize import LocalizeOptions, localize_flight

    kw = {"use_labels": True} if detector is None else {"model": detector}
    res = localize_flight(flight, config, options=LocalizeOptions(map=str(map_spec), out_dir=out, calibration=cal,
                                                                  localizer=localizer), **kw)
    return {"rows": res.rows, "tracking": res.tracking, "update_ms_median": res.update_ms_median,
            "reference_rows": res.reference_rows, "frames": res.frames}


CASES = ("labels", "mocap", "own map", "own map, calibrated", "other flight's map", "other flight's map, calibrated",
         "mocap + own calibration", "own map, calibrated + own calibration", "mocap + other's calibration",
         "other flight's map, calibrated + its calibration")


def bench_flights(flights: list[Path], work: Path, reuse: bool, names: tuple = CASES, localizer=None,
                  cache: Path | None = None) -> dict:
    """The calibrate -> map -> localize pipeline on each flight, maps from the same and the other flight
    (``names``: the cases of :data:`CASES` to localise; ``localizer``: a ``LocalizerConfig``;
    ``cache``: a folder keeping each flight's detector outputs between runs)."""
    from gatepose.runtime.config import DetectorConfig, PipelineConfig, RefinementConfig

    config = PipelineConfig(detector=DetectorConfig(threads=1), refine=RefinementConfig(mode="crop"))
    work.mkdir(parents=True, exist_ok=True)
    if cache is not None:
        cache.mkdir(parents=True, exist_ok=True)
    det = {f.name: ReplayDetector(config.detector.make_detector(MODEL),
                                  None if cache is None else cache / f"detections-{f.name}.pkl") for f in flights}
    cals, maps, runs = {}, {}, {}
    for f in flights:
        cals[f.name] = _calibration(f, work, config, reuse)
        for tag, cal in (("map", None), ("mapcal", cals[f.name][1])):
            maps[(f.name, tag)] = _map(f, work / f"{tag}-{f.name}", config, det[f.name], cal, reuse)
            print(f"{tag} {f.name}: {maps[(f.name, tag)][1]}", flush=True)
    for f in flights:
        other = next((g for g in flights if g != f), f)
        cal_o, cal_f = cals[other.name][1], cals[f.name][1]
        cases = [("labels", "mocap", None, None), ("mocap", "mocap", None, det[f.name]),
                 ("own map", maps[(f.name, "map")][0], None, det[f.name]),
                 ("own map, calibrated", maps[(f.name, "mapcal")][0], None, det[f.name]),
                 ("other flight's map", maps[(other.name, "map")][0], None, det[f.name]),
                 ("other flight's map, calibrated", maps[(other.name, "mapcal")][0], None, det[f.name]),
                 ("mocap + own calibration", "mocap", cal_f, det[f.name]),
                 ("own map, calibrated + own calibration", maps[(f.name, "mapcal")][0], cal_f, det[f.name]),
                 ("mocap + other's calibration", "mocap", cal_o, det[f.name]),
                 ("other flight's map, calibrated + its calibration", maps[(other.name, "mapcal")][0], cal_o,
                  det[f.name])]
        for name, spec, cal, d in (c for c in cases if c[0] in names):
            tag = name.replace(" ", "_").replace(",", "").replace("'", "").replace("+", "and")
            runs[(f.name, name)] = _localize(f, work / f"loc-{f.name}-{tag}", config, d, spec, cal, localizer)
            r = runs[(f.name, name)]["rows"][0]
            print(f"{f.name} | {name} | filter APE {r['ape_rms_m']:.3f} (max {r['ape_max_m']:.3f})", flush=True)
        det[f.name].save()
    return {"maps": {f"{k[0]} {k[1]}": v[1] for k, v in maps.items()},
            "calibrations": {k: str(v[0]) for k, v in cals.items()},
            "runs": {f"{k[0]} | {k[1]}": v for k, v in runs.items()},
            "detector_passes": {k: v.calls for k, v in det.items()}}


_LABEL = {  # bench case -> (map, corners, localiser camera) as docs/results.md names them
    "labels": ("MoCap", "labels", "built-in"),
    "mocap": ("MoCap", "detector + crop", "built-in"),
    "own map": ("`gatepose map`, uncalibrated", "detector + crop", "built-in"),
    "own map, calibrated": ("`gatepose map --calibration`", "detector + crop", "built-in"),
    "other flight's map": ("other flight's `gatepose map`, uncalibrated", "detector + crop", "built-in"),
    "other flight's map, calibrated": ("other flight's `gatepose map --calibration`", "detector + crop", "built-in"),
    "mocap + own calibration": ("MoCap", "detector + crop", "own calibration"),
    "own map, calibrated + own calibration": ("`gatepose map --calibration`", "detector + crop", "own calibration"),
    "mocap + other's calibration": ("MoCap", "detector + crop", "other flight's calibration"),
    "other flight's map, calibrated + its calibration": ("other flight's `gatepose map --calibration`",
                                                         "detector + crop", "other flight's calibration"),
}


def _reference(runs: dict, flight: str, name: str) -> float:
    """The MoCap-map filter APE RMS a run is compared with (same corners, same camera)."""
    ref = {"built-in": "mocap", "own calibration": "mocap + own calibration"}.get(
        _LABEL[name][2], "mocap + other's calibration")
    return runs.get(f"{flight} | {ref}", runs[f"{flight} | {name}"])["rows"][0]["ape_rms_m"]


def table(runs: dict) -> str:
    """Markdown rows of every run: flight | map | corners | camera | method | APE RMS | max |
    RPE | coverage | filter APE / the MoCap-map filter's (same corners and camera); the IMU-only
    row once per flight (it sees no map)."""
    lines = ["| flight | map | corners | localiser camera | method | APE RMS (m) | APE max (m) | "
             "RPE RMS / 1 m (m) | coverage | x MoCap map |",
             "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    imu_done = set()
    for key, run in runs.items():
        flight, name = key.split(" | ")
        gmap, corners, cam = _LABEL[name]
        for row in run["rows"]:
            method = row["name"]
            if method == "imu only":
                if flight in imu_done:
                    continue
                imu_done.add(flight)
                gmap_, corners_, cam_ = "-", "-", "-"
            else:
                gmap_, corners_, cam_ = gmap, corners, cam
            ratio = ""
            if method == "filter" and corners != "labels":
                ratio = f"{row['ape_rms_m'] / _reference(runs, flight, name):.2f}"
            bold = "**" if method == "filter" else ""
            lines.append(f"| {flight[7:10]} | {gmap_} | {corners_} | {cam_} | {bold}{method}{bold} | "
                         f"{bold}{row['ape_rms_m']:.3f}{bold} | {row['ape_max_m']:.3f} | {row['rpe_rms_m']:.3f} | "
                         f"{100 * row['coverage']:.0f}% | {ratio} |")
    return "\n".join(lines)


def tracking_table(runs: dict) -> str:
    """Markdown rows of the temporal tracking counts (``localize.json``'s ``tracking``) of the detector runs."""
    lines = ["| flight | map | localiser camera | detections | matched | under score 0.5 | matching no gate | "
             "< 2 corners | kept true / false | dropped true / false | gates missed by the detector | "
             "recovered by the prediction |",
             "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    for key, run in runs.items():
        flight, name = key.split(" | ")
        gmap, corners, cam = _LABEL[name]
        if corners == "labels":
            continue
        t = run["tracking"]
        lines.append(f"| {flight[7:10]} | {gmap} | {cam} | {t['detections']} | {t['matched']} | {t['low_score']} | "
                     f"{t['spurious']} | {t['few_corners']} | {t.get('kept_true', '-')} / {t.get('kept_false', '-')} | "
                     f"{t.get('dropped_true', '-')} / {t.get('dropped_false', '-')} | {t['missed']} | "
                     f"{t['recovered']} |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    from gatepose.evaluation.speed import machine_label

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--parts", nargs="+", default=["timing"], choices=("timing", "flights"))
    ap.add_argument("--seconds", type=float, default=6.0, help="timing: simulated flight length (s)")
    ap.add_argument("--repeats", type=int, default=3, help="timing: passes over the flight")
    ap.add_argument("--flights", nargs="+", default=[str(ROOT / p) for p in FLIGHTS], help="flights: rendered folders")
    ap.add_argument("--work", default=str(ROOT / "runs" / "bench" / "localize"), help="flights: outputs")
    ap.add_argument("--reuse", action="store_true", help="flights: keep calibration files and maps already in --work")
    ap.add_argument("--cases", nargs="+", default=list(CASES), choices=CASES, metavar="CASE",
                    help=f"flights: the localisations to run (default all: {', '.join(CASES)})")
    ap.add_argument("--out", default=str(ROOT / "runs" / "bench" / "localize.json"))
    ap.add_argument("--map-as-noise", action="store_true",
                    help="the map taken as exact, its sigma added to the pixel noise (LocalizerConfig.map_in_state "
                         "False; the default puts the map gates in the filter's state)")
    ap.add_argument("--single-corner", action="store_true",
                    help="also match a gate with one corner inside the lens model by that corner "
                         "(MatchConfig.single_corner)")
    ap.add_argument("--match", nargs="+", default=[], metavar="FIELD=VALUE",
                    help="MatchConfig fields to override, e.g. border_px=15 (numbers)")
    ap.add_argument("--cache", metavar="DIR", help="flights: keep each flight's detector outputs here between runs")
    ap.add_argument("--table-from", metavar="JSON", help="print the tables of a finished flights run's --out, run nothing")
    args = ap.parse_args(argv)
    if args.table_from:
        runs = json.loads(Path(args.table_from).read_text())["flights"]["runs"]
        print(table(runs) + "\n\n" + tracking_table(runs))
        return 0
    from gatepose.localization.localizer import LocalizerConfig
    from gatepose.localization.matching import MatchConfig

    over = {k: float(v) for k, v in (m.split("=", 1) for m in args.match)}
    lcfg = LocalizerConfig(map_in_state=not args.map_as_noise,
                           match=MatchConfig(single_corner=args.single_corner, **over))
    out = {"machine": machine_label(), "map_in_state": lcfg.map_in_state, "single_corner": args.single_corner,
           "match": over}
    if "timing" in args.parts:
        out["timing"] = bench_timing(args.seconds, args.repeats, lcfg)
        print(json.dumps(out["timing"], indent=2), flush=True)
    if "flights" in args.parts:
        t0 = time.perf_counter()
        out["flights"] = bench_flights([Path(p) for p in args.flights], Path(args.work), args.reuse, tuple(args.cases),
                                       lcfg, Path(args.cache) if args.cache else None)
        out["flights"]["seconds"] = time.perf_counter() - t0
        print(table(out["flights"]["runs"]) + "\n\n" + tracking_table(out["flights"]["runs"]))
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(out, indent=2, default=str) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
