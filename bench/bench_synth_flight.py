"""Benchmark the flight simulator: rendered, labelled 640x480 flight frames per second.

For each setting (trajectory, blur: off / normal / high, workers) it simulates a short
flight segment at full speed (``--seconds`` of flight starting ``--start`` s into the
trajectory) into a temporary folder, prints a table and writes
``runs/bench/synth_flight.json``. ``--grid PATH`` also draws a grid of sample frames,
one per lighting x blur condition, with their labels, for the docs.

    .venv/bin/python bench/bench_synth_flight.py --seconds 1 --workers 1 2 --grid docs/images/flight_grid.jpg
    .venv/bin/python bench/bench_synth_flight.py --baseline   # label baseline of the error sources
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import shutil
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))

from gatepose.dataset.labels import read_labels  # noqa: E402
from gatepose.synth.flight import FlightSimConfig, simulate_flight  # noqa: E402

COLOURS = {1: (0, 165, 255), 2: (0, 255, 0)}  # BGR per visibility


def draw_labels(image_bgr: np.ndarray, labels) -> np.ndarray:
    """Copy of the image with each label's box (cyan) and corners (green visible, orange occluded)."""
    import cv2

    img = image_bgr.copy()
    for lab in labels:
        x1, y1, x2, y2 = (int(round(v)) for v in lab.box_xyxy)
        cv2.rectangle(img, (x1, y1), (x2, y2), (255, 255, 0), 1, cv2.LINE_AA)
        for k, ((x, y), v) in enumerate(zip(lab.corners_px, lab.visibility)):
            if v > 0:
                cv2.circle(img, (int(round(x)), int(round(y))), 4, COLOURS[int(v)], -1, cv2.LINE_AA)
                if k == 0:
                    cv2.circle(img, (int(round(x)), int(round(y))), 7, COLOURS[int(v)], 1, cv2.LINE_AA)
    return img


def run(cfg: FlightSimConfig) -> dict:
    tmp = Path(tempfile.mkdtemp(prefix="bench_flight_"))
    try:
        t0 = time.perf_counter()
        res = simulate_flight(tmp, cfg)
        wall = time.perf_counter() - t0
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return {"trajectory": cfg.trajectory, "blur": cfg.blur if cfg.physical_blur else "off",
            "workers": cfg.workers, "frames": res.frames, "mean_subframes": res.mean_subframes,
            "render_fps": res.fps, "end_to_end_fps": res.frames / wall, "seconds": wall}


def grid(path: Path, seconds: float) -> None:
    """One frame per lighting x blur condition (ellipse at speed), labels drawn, < 300 KB."""
    import cv2

    tiles = []
    tmp = Path(tempfile.mkdtemp(prefix="bench_grid_"))
    try:
        for lighting in ("high", "medium", "low"):
            row = []
            for blur in ("normal", "high"):
                cfg = FlightSimConfig(trajectory="ellipse", lighting=lighting, blur=blur, seed=1, duration_s=seconds,
                                      start_s=4.2, name=f"flight-grid-{lighting}-{blur}-ellipse", progress=False)
                res = simulate_flight(tmp, cfg)
                cams = sorted((res.flight_dir / f"camera_{cfg.flight_name}").glob("*.jpg"))
                best = max(cams, key=lambda p: len(read_labels(res.flight_dir / f"label_{cfg.flight_name}"
                                                               / (p.stem + ".txt"))))
                img = cv2.imread(str(best))
                labs = read_labels(res.flight_dir / f"label_{cfg.flight_name}" / (best.stem + ".txt"))
                tile = draw_labels(img, labs)
                cv2.putText(tile, f"lighting {lighting}, blur {blur}", (8, 24), cv2.FONT_HERSHEY_SIMPLEX, 0.7,
                            (255, 255, 255), 2, cv2.LINE_AA)
                row.append(tile)
            tiles.append(np.hstack(row))
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    g = cv2.resize(np.vstack(tiles), None, fx=0.5, fy=0.5, interpolation=cv2.INTER_AREA)
    path.parent.mkdir(parents=True, exist_ok=True)
    for q in (85, 75, 65, 55):
        ok, buf = cv2.imencode(".jpg", g, [cv2.IMWRITE_JPEG_QUALITY, q])
        if len(buf) < 300_000:
            break
    path.write_bytes(buf.tobytes())
    print(f"grid -> {path} ({len(buf) // 1024} KB)")


def projection_gap_px(flight_dir: Path, trajectory: str) -> float:
    """Median distance (px) between a flight's labels (image truth) and ``project_labels`` of
    its CSV with the published calibration, over corners labelled in both."""
    from gatepose.camera import Camera
    from gatepose.dataset.tii import load_T_b_c, read_flight
    from gatepose.labelling.projection import ProjectionConfig, project_labels
    from gatepose.synth.track import FLIGHT_GATE_MODEL

    fl = read_flight(flight_dir)
    proj = project_labels(fl, Camera.preset("tii-ellipse-lemniscate"), load_T_b_c(key=trajectory),
                          ProjectionConfig(gate_model=FLIGHT_GATE_MODEL))
    d = []
    for a, b in zip(fl.labels, proj):
        for la in a or []:
            if not b:
                continue
            lb = min(b, key=lambda x: np.abs(x.box_xywh - la.box_xywh).sum())
            m = (la.visibility > 0) & (lb.visibility > 0)
            d += list(np.linalg.norm(la.corners_px[m] - lb.corners_px[m], axis=1))
    return float(np.median(d)) if d else float("nan")


def baseline(out: Path) -> None:
    """The label baseline (thesis Tables 4.2/4.3 "Label" row) of the default error sources,
    and of each source alone: labels-only flights (two laps, default length) mapped with
    the flight's own labels by :func:`gatepose.evaluation.map_error.map_flight` (paper mapper)."""
    from gatepose.evaluation.map_error import map_flight
    from gatepose.synth.flight import FlightErrors

    base = FlightErrors()
    none = FlightErrors.none()
    variants = {
        "default (all sources)": base, "none": none,
        "time offset only": replace(none, time_offset_s=base.time_offset_s),
        "extrinsic only": replace(none, extrinsic_rot_deg_ellipse=base.extrinsic_rot_deg_ellipse,
                                  extrinsic_rot_deg_lemniscate=base.extrinsic_rot_deg_lemniscate),
        "intrinsics only": replace(none, focal_error=base.focal_error, principal_point_px=base.principal_point_px),
        "non-square gates only": replace(none, gate_nonsquare_m=base.gate_nonsquare_m),
        "MoCap noise/dropouts only": replace(none, mocap=base.mocap),
    }
    rows = []
    tmp = Path(tempfile.mkdtemp(prefix="bench_baseline_"))
    try:
        for name, err in variants.items():
            row = {"errors": name}
            for traj in ("ellipse", "lemniscate"):
                cfg = FlightSimConfig(trajectory=traj, errors=err, render=False, write_500hz=False,
                                      name=f"flight-{len(rows):02d}a-{traj}", progress=False)
                res = simulate_flight(tmp, cfg)
                m = map_flight(res.flight_dir, use_labels=True, mapper="paper")
                row[f"{traj}_gap_px"] = projection_gap_px(res.flight_dir, traj)
                row[f"{traj}_mean_t_cm"] = m.mean_t_cm
                row[f"{traj}_final_t_cm"] = m.final_mean_t_cm
            rows.append(row)
            print(f"{name:<28} ellipse {row['ellipse_mean_t_cm']:6.1f} cm ({row['ellipse_gap_px']:.1f} px)  "
                  f"lemniscate {row['lemniscate_mean_t_cm']:6.1f} cm ({row['lemniscate_gap_px']:.1f} px)", flush=True)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    print()
    print("| error sources | ellipse mean (cm) | ellipse final (cm) | ellipse label gap (px) | "
          "lemniscate mean (cm) | lemniscate final (cm) | lemniscate label gap (px) |")
    print("| --- | --- | --- | --- | --- | --- | --- |")
    for r in rows:
        print(f"| {r['errors']} | {r['ellipse_mean_t_cm']:.1f} | {r['ellipse_final_t_cm']:.1f} | "
              f"{r['ellipse_gap_px']:.1f} | {r['lemniscate_mean_t_cm']:.1f} | {r['lemniscate_final_t_cm']:.1f} | "
              f"{r['lemniscate_gap_px']:.1f} |")
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps({"thesis_label_baseline_cm": {"ellipse": 13, "lemniscate": 28}, "rows": rows},
                              indent=2) + "\n")
    print(f"\n-> {out}")


def main() -> int:
    from gatepose.evaluation.speed import machine_label

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=1.0, help="flight seconds per setting (120 frames/s)")
    ap.add_argument("--start", type=float, default=3.0, help="seconds into the trajectory (at speed)")
    ap.add_argument("--workers", type=int, nargs="+", default=[1])
    ap.add_argument("--trajectories", nargs="+", default=["ellipse", "lemniscate"])
    ap.add_argument("--grid", type=Path, default=None, help="also write the sample grid (JPEG)")
    ap.add_argument("--out", type=Path, default=ROOT / "runs" / "bench" / "synth_flight.json")
    ap.add_argument("--baseline", action="store_true",
                    help="only the label-baseline table (labels-only flights; runs/bench/synth_flight_baseline.json)")
    args = ap.parse_args()
    if args.baseline:
        baseline(args.out.with_name("synth_flight_baseline.json"))
        return 0
    rows = []
    for traj in args.trajectories:
        for blur in ("off", "normal", "high"):
            for w in args.workers:
                cfg = FlightSimConfig(trajectory=traj, blur="normal" if blur == "off" else blur,
                                      physical_blur=blur != "off", duration_s=args.seconds, start_s=args.start,
                                      workers=w, seed=0, progress=False)
                r = run(cfg)
                rows.append(r)
                print(f"{r['trajectory']:<11} blur {r['blur']:<6} workers {w}: {r['frames']} frames, "
                      f"{r['mean_subframes']:.2f} sub-frames/frame, {r['render_fps']:.1f} frames/s rendering, "
                      f"{r['end_to_end_fps']:.1f} frames/s end to end", flush=True)
    print()
    print("| trajectory | physical blur | workers | frames | sub-frames/frame | frames/s (render) | frames/s (end to end) |")
    print("| --- | --- | --- | --- | --- | --- | --- |")
    for r in rows:
        print(f"| {r['trajectory']} | {r['blur']} | {r['workers']} | {r['frames']} | {r['mean_subframes']:.2f} | "
              f"{r['render_fps']:.1f} | {r['end_to_end_fps']:.1f} |")
    meta = {"machine": machine_label(), "cpus": os.cpu_count(),
            "python": platform.python_version(), "load_avg": os.getloadavg(),
            "command": "bench/bench_synth_flight.py " + " ".join(sys.argv[1:])}
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps({"meta": meta, "rows": rows}, indent=2) + "\n")
    print(f"\n-> {args.out}")
    if args.grid is not None:
        grid(args.grid, 0.1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
