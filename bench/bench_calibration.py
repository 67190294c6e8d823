"""Benchmark: self-calibration (issue 18) on simulated flights whose injected errors are known.

Parts (``--parts``, default all but ``rendered``):

- ``flights``: the test flights' configs (06a ellipse, 09a lemniscate; labels only) and
  both again with a flight seed and calibration seed never used in development: the
  recovered mount, time offset and intrinsics against ``sim_truth.json``, whether 3 sigma
  covers the truth, and the projection labels' distance to the image truth before and
  after the calibration; with the gates from their markers (calibrate's default) and from
  the rigid bodies;
- ``sweep``: each error source alone swept (the others at their defaults): time offset
  0-20 ms, mount rotation 0-3 deg, mount translation 0-2 cm, focal error 0-2 %;
- ``piloted``: a 30 deg camera read with the published 60 deg ``piloted`` quaternion;
- ``speed``: a 2,000-frame flight (16.7 s, every frame with gates) end to end;
- ``map``: TrackMapper's Label baseline (``gatepose map --labels --mapper track``) with and
  without the calibration, on the 06a/09a configs (labels only);
- ``rendered``: the same on the rendered flight(s) of ``--benchmark`` (image-truth labels).

Usage: ``.venv/bin/python bench/bench_calibration.py [--parts flights sweep ...] [--benchmark DIR]``.
Prints Markdown tables and writes ``runs/bench/calibration.json``.
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))

#: The MoCap smoothing of the projection labels "after" (ProjectionConfig's default).
SMOOTHING_MS = 90.0
#: The calibration's own MoCap smoothing (``--smooth-ms``; None: CalibrationConfig's default).
CALIBRATION_SMOOTH_MS: float | None = None
PARTS = ("flights", "sweep", "piloted", "speed", "map", "rendered")


def _flight_configs(seed: int | None = None, calibration_seed: int | None = None):
    """The 06a / 09a FlightSimConfigs, labels only (optionally other seeds)."""
    from gatepose.synth.benchmark import BenchmarkConfig, benchmark_flights

    out = []
    for fc in benchmark_flights(BenchmarkConfig(flights=(6, 9)), progress=False):
        err = fc.errors if calibration_seed is None else replace(fc.errors, calibration_seed=calibration_seed)
        out.append(replace(fc, render=False, write_500hz=False, errors=err,
                           seed=fc.seed if seed is None else seed + fc.seed % 100))
    return out


def label_gap(flight_dir: Path, camera, T_b_c, time_offset_s: float = 0.0, smoothing_ms: float = 0.0,
              gate_source: str = "rigid-body") -> dict:
    """Distance (px) of the flight's labels (image truth, visible corners) to the projection
    of its CSV with this camera, mount and offset, the MoCap smoothed over ``smoothing_ms``
    (gates matched by their box)."""
    from gatepose.calibration.solve import residual_stats
    from gatepose.dataset.tii import read_flight
    from gatepose.labelling.projection import ProjectionConfig, project_flight

    fl = read_flight(flight_dir)
    proj = project_flight(fl, camera, T_b_c, ProjectionConfig(time_offset_s=time_offset_s, gate_source=gate_source,
                                                              mocap_smoothing_ms=smoothing_ms))
    d = []
    for truth, mine in zip(fl.labels, proj.labels):
        for la in truth or []:
            if not mine:
                continue
            lb = min(mine, key=lambda x: np.abs(x.box_xywh - la.box_xywh).sum())
            k = (la.visibility == 2) & (lb.visibility > 0)
            d += list(np.linalg.norm(la.corners_px[k] - lb.corners_px[k], axis=1))
    return residual_stats(np.array(d))


def calibrate_case(flight_dir: Path, gate_source: str | None = None) -> dict:
    """Calibrate one simulated flight and score it against its ``sim_truth.json`` (gates from
    ``gate_source``; None: calibrate's default)."""
    from gatepose import geometry as geo
    from gatepose.calibration import CalibrationConfig, CalibrationInputs, calibrate_flight

    gate_source = gate_source or CalibrationInputs.gate_source
    truth = json.loads((flight_dir / "sim_truth.json").read_text())
    T, K = np.array(truth["T_b_c"]), np.array(truth["K"])
    cfg = CalibrationConfig() if CALIBRATION_SMOOTH_MS is None else CalibrationConfig(smooth_ms=CALIBRATION_SMOOTH_MS)
    res = calibrate_flight(flight_dir, cfg, inputs=CalibrationInputs(gate_source=gate_source))
    rot = np.degrees(geo.matrix_to_axis_angle(T[:3, :3].T @ res.T_b_c[:3, :3]))
    dt = (res.T_b_c[:3, 3] - T[:3, 3]) * 1000
    doff = (res.time_offset_s - truth["time_offset_s"]) * 1000
    s = res.std
    Kc = res.calibration.camera.K
    cam_true = res.calibration.camera.with_intrinsics(K=K, dist=np.array(truth["dist"]))
    z = [abs(rot[k]) / s[f"rot_{a}"] for k, a in enumerate("xyz")] + \
        [abs(dt[k]) / 1000 / s[f"t_{a}"] for k, a in enumerate("xyz")] + [abs(doff) / 1000 / s["time_offset_s"]]
    return {
        "flight": flight_dir.name, "gate_source": gate_source, "frames_used": res.n_frames, "seconds": res.seconds,
        "rot_err_deg": float(np.linalg.norm(rot)), "rot_err_xyz_deg": rot.tolist(),
        "rot_std_xyz_deg": [s[f"rot_{a}"] for a in "xyz"], "std_source": res.std_source,
        "std_parts": res.std_parts,  # where the uncertainty comes from (frames, gate prior, jackknife)
        "trans_err_mm": float(np.linalg.norm(dt)), "trans_err_xyz_mm": dt.tolist(),
        "trans_std_xyz_mm": [1000 * s[f"t_{a}"] for a in "xyz"],
        "offset_err_ms": float(doff), "offset_std_ms": 1000 * s["time_offset_s"],
        "offset_true_ms": 1000 * truth["time_offset_s"],
        "fx_err_px": float(Kc[0, 0] - K[0, 0]), "fy_err_px": float(Kc[1, 1] - K[1, 1]),
        "cx_err_px": float(Kc[0, 2] - K[0, 2]), "cy_err_px": float(Kc[1, 2] - K[1, 2]),
        "max_z": float(max(z)), "covered_3sigma": bool(max(z) <= 3.0),
        "rotation_change_deg": res.rotation_change_deg, "flagged": res.flagged, "init": res.init,
        "gap_before_px": label_gap(flight_dir, res.camera_nominal, res.T_b_c_nominal, gate_source=gate_source),
        # projection labels after the calibration, the MoCap as it is and smoothed (label project's default)
        "gap_after_raw_px": label_gap(flight_dir, res.calibration.camera, res.T_b_c, res.time_offset_s, 0.0, gate_source),
        "gap_after_px": label_gap(flight_dir, res.calibration.camera, res.T_b_c, res.time_offset_s, SMOOTHING_MS,
                                  gate_source),
        # the floor: the true mount, offset and camera (what per-frame MoCap noise and gate shapes leave)
        "gap_truth_raw_px": label_gap(flight_dir, cam_true, T, truth["time_offset_s"], 0.0, gate_source),
        "gap_truth_px": label_gap(flight_dir, cam_true, T, truth["time_offset_s"], SMOOTHING_MS, gate_source),
        "_result": res,
    }


def _row(c: dict, label: str) -> str:
    b, r, a, tr = c["gap_before_px"], c["gap_after_raw_px"], c["gap_after_px"], c["gap_truth_px"]
    return (f"| {label} | {c['gate_source']} | {c['rot_err_deg']:.3f} | {max(c['rot_std_xyz_deg']):.3f} | "
            f"{c['trans_err_mm']:.1f} | {max(c['trans_std_xyz_mm']):.1f} | {c['offset_err_ms']:+.3f} | "
            f"{c['offset_std_ms']:.3f} | {c['max_z']:.1f} | {b['median']:.2f} / {b['p95']:.2f} | "
            f"{r['median']:.2f} / {r['p95']:.2f} | {a['median']:.2f} / {a['p95']:.2f} | "
            f"{tr['median']:.2f} / {tr['p95']:.2f} | {c['seconds']:.1f} |")


HEADER = ("| flight | gates | rot err (deg) | rot std max | trans err (mm) | trans std max | offset err (ms) | "
          "offset std | max abs(err)/sigma | labels before: median / p95 px | after | after, smoothed | "
          "true parameters, smoothed | s |\n"
          "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |")


def part_flights(tmp: Path) -> list:
    from gatepose.synth.flight import simulate_flight

    rows = []
    print(HEADER)
    for tag, cfgs in (("", _flight_configs()), (" (unseen seeds)", _flight_configs(seed=4200, calibration_seed=77))):
        for fc in cfgs:
            d = simulate_flight(tmp / f"flights{len(rows)}", fc).flight_dir
            for gs in ("markers", "rigid-body"):
                c = calibrate_case(d, gs)
                c["case"] = fc.flight_name + tag
                print(_row(c, c["case"]), flush=True)
                rows.append(c)
    return rows


def part_sweep(tmp: Path) -> list:
    from gatepose.synth.errors import FlightErrors
    from gatepose.synth.flight import simulate_flight

    base = _flight_configs()[0]  # the 06a ellipse
    sweeps = [("time_offset_s", [0.0, 0.005, 0.010, 0.020], 1000, "ms"),
              ("extrinsic_rot_deg_ellipse", [0.0, 1.0, 2.0, 3.0], 1, "deg"),
              ("extrinsic_trans_m", [0.0, 0.005, 0.01, 0.02], 100, "cm"),
              ("focal_error", [0.0, 0.01, 0.02], 100, "%")]
    rows = []
    print("\n| source | true | rot err (deg) | trans err (mm) | offset err (ms) | offset abs(err)/sigma | "
          "fx / fy err (px) | labels after: median / p95 px | max abs(err)/sigma | 3 sigma covers |\n"
          "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |")
    for name, values, scale, unit in sweeps:
        for v in values:
            fc = replace(base, errors=replace(FlightErrors(), **{name: v}), name=f"flight-{len(rows):02d}a-ellipse")
            d = simulate_flight(tmp / "sweep", fc).flight_dir
            c = calibrate_case(d)
            c.update(source=name, true=v)
            a = c["gap_after_px"]
            print(f"| {name} | {v * scale:g} {unit} | {c['rot_err_deg']:.3f} | {c['trans_err_mm']:.1f} | "
                  f"{c['offset_err_ms']:+.3f} | {abs(c['offset_err_ms']) / c['offset_std_ms']:.1f} | "
                  f"{c['fx_err_px']:+.2f} / {c['fy_err_px']:+.2f} | {a['median']:.2f} / {a['p95']:.2f} | "
                  f"{c['max_z']:.1f} | {'yes' if c['covered_3sigma'] else 'no'} |", flush=True)
            rows.append(c)
    return rows


def part_piloted(tmp: Path) -> dict:
    """A 30 deg camera (the ellipse's 50 deg mount turned down by 20) on a flight named
    piloted, so its nominal mount is the published 60 deg quaternion."""
    from gatepose.synth.errors import FlightErrors
    from gatepose.synth.flight import simulate_flight

    fc = replace(_flight_configs()[0], name="flight-03p-ellipse",
                 errors=replace(FlightErrors(), mount_tilt_deg=-20.0))
    d = simulate_flight(tmp / "piloted", fc).flight_dir
    c = calibrate_case(d)
    T = np.array(json.loads((d / "sim_truth.json").read_text())["T_b_c"])
    res = c["_result"]

    def tilt(M):
        return float(np.degrees(np.arctan2(M[2, 2], M[0, 2])))

    c.update(tilt_file_deg=tilt(res.T_b_c_nominal), tilt_true_deg=tilt(T), tilt_est_deg=tilt(res.T_b_c))
    print(f"\npiloted: file {c['tilt_file_deg']:.2f} deg, true {c['tilt_true_deg']:.2f} deg, estimated "
          f"{c['tilt_est_deg']:.2f} deg (start: {c['init']}, flagged: {c['flagged']}); rot err {c['rot_err_deg']:.3f} "
          f"deg, labels {c['gap_before_px']['median']:.1f} -> {c['gap_after_px']['median']:.2f} px median")
    return c


def part_speed(tmp: Path) -> dict:
    from gatepose.calibration import calibrate_flight
    from gatepose.synth.flight import FlightSimConfig, simulate_flight

    fc = FlightSimConfig(trajectory="ellipse", duration_s=2000 / 120, start_s=0.0, hover_s=0.0, seed=5,
                         render=False, write_500hz=False, progress=False, name="flight-01a-ellipse")
    d = simulate_flight(tmp / "speed", fc).flight_dir
    t0 = time.perf_counter()
    res = calibrate_flight(d)
    wall = time.perf_counter() - t0
    print(f"\nspeed: {res.n_frames} labelled frames of 2000 rows, {res.n_labels} labels: {wall:.1f} s "
          f"(read + solve; solve alone {res.seconds:.1f} s)")
    return {"rows": 2000, "frames": res.n_frames, "labels": res.n_labels, "seconds": wall}


def map_case(flight_dir: Path) -> dict:
    """TrackMapper's Label baseline without and with the flight's own calibration."""
    from gatepose.calibration import calibrate_flight
    from gatepose.evaluation.map_error import MapOptions, map_flight_all

    res = calibrate_flight(flight_dir)
    cal = res.calibration
    plain = map_flight_all(flight_dir, use_labels=True, mappers=("track",))[0]
    opt = MapOptions(camera=cal.camera, T_b_c=cal.T_b_c, time_offset_s=cal.time_offset_s)
    calib = map_flight_all(flight_dir, use_labels=True, mappers=("track",), options=opt)[0]
    row = {"flight": flight_dir.name, "plain_mean_t_cm": plain.mean_t_cm, "calibrated_mean_t_cm": calib.mean_t_cm,
           "plain_final_t_cm": plain.final_mean_t_cm, "calibrated_final_t_cm": calib.final_mean_t_cm}
    print(f"| {flight_dir.name} | {plain.mean_t_cm:.2f} | {calib.mean_t_cm:.2f} | "
          f"{calib.mean_t_cm / plain.mean_t_cm:.2f} | {plain.final_mean_t_cm:.2f} | {calib.final_mean_t_cm:.2f} |",
          flush=True)
    return row


MAP_HEADER = ("\n| flight | Label, track: mean (cm) | with calibration | ratio | final map (cm) | with calibration |\n"
              "| --- | --- | --- | --- | --- | --- |")


def part_map(tmp: Path) -> list:
    from gatepose.synth.flight import simulate_flight

    print(MAP_HEADER)
    return [map_case(simulate_flight(tmp / "map", fc).flight_dir) for fc in _flight_configs()]


def part_rendered(benchmark: Path) -> list:
    print(MAP_HEADER)
    rows = []
    for name in ("flight-06a-ellipse", "flight-09a-lemniscate"):
        d = benchmark / "autonomous" / name
        if d.is_dir():
            rows.append(map_case(d))
    return rows


def main(argv: list[str] | None = None) -> int:
    from gatepose.evaluation.speed import machine_label

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--parts", nargs="+", choices=PARTS, default=[p for p in PARTS if p != "rendered"])
    ap.add_argument("--benchmark", type=Path, default=ROOT / "data" / "benchmark",
                    help="rendered benchmark root (part 'rendered')")
    ap.add_argument("--out", type=Path, default=ROOT / "runs" / "bench" / "calibration.json")
    ap.add_argument("--smooth-ms", type=float, default=None,
                    help="the calibration's MoCap smoothing half-width (ms; 0: the rows as they are; "
                         "default: CalibrationConfig's) in parts flights, sweep and piloted")
    args = ap.parse_args(argv)
    global CALIBRATION_SMOOTH_MS
    CALIBRATION_SMOOTH_MS = args.smooth_ms
    out: dict = {"machine": machine_label()}
    tmp = Path(tempfile.mkdtemp(prefix="bench_calibration_"))
    try:
        for part in args.parts:
            fn = {"flights": part_flights, "sweep": part_sweep, "piloted": part_piloted, "speed": part_speed,
                  "map": part_map}.get(part)
            out[part] = fn(tmp) if fn else part_rendered(args.benchmark)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    from gatepose.jsonio import write_json

    def clean(v):
        if isinstance(v, dict):
            return {k: clean(x) for k, x in v.items() if k != "_result"}
        return [clean(x) for x in v] if isinstance(v, list) else v

    args.out.parent.mkdir(parents=True, exist_ok=True)
    write_json(args.out, clean(out))
    print(f"\n-> {args.out} ({out['machine']})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
