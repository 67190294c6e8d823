"""Why a gate is mapped off: every PnP pose of a `gatepose map` run scored against the MoCap gate (issue 19).

Runs the map pipeline (detector + refinement + PnP; ``--calibration``: its camera, mount and
time offset, as ``gatepose map --calibration``) over every frame once, caches the frames'
detections, poses and camera poses, then prints per MoCap gate: the poses' errors binned by
how near their corners come to the image border (``GatePose.border_px``), the share of
TrackMapper's fusion weight each bin carries, the heaviest poses, and the final map error of
TrackMapper replayed on the same poses with each ``border_margin_px``.

Usage::

    .venv/bin/python bench/bench_map_border.py FLIGHT_DIR --calibration CALIB.json [--cache runs/bench/border]
"""

from __future__ import annotations

import argparse
import pickle
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))

MARGINS = (0.0, 2.0, 10.0, 20.0, 30.0)
BINS = ((-np.inf, 2.0), (2.0, 10.0), (10.0, 30.0), (30.0, np.inf))


def record(flight_dir: Path, calibration: str | None, model: str, threads: int) -> dict:
    """``{"frames": [(T_w_c, detections, poses)], "T_true": (G, 4, 4), "camera"}`` of one flight."""
    from gatepose.calibration.result import read_calibration
    from gatepose.evaluation.map_error import MapOptions, _open_flight
    from gatepose.runtime.config import DetectorConfig, PipelineConfig, RefinementConfig
    from gatepose.runtime.pipeline import FramePipeline
    from gatepose.runtime.stream import read_image

    opt = MapOptions()
    if calibration:
        cal = read_calibration(calibration)
        opt = MapOptions(camera=cal.camera, T_b_c=cal.T_b_c, time_offset_s=cal.time_offset_s)
    flight, camera, T_b_c, gm, T_true = _open_flight(flight_dir, False, opt)
    config = PipelineConfig(detector=DetectorConfig(threads=threads), refine=RefinementConfig(mode="crop"))
    pipe = FramePipeline.from_config(config, camera, gm, T_b_c, model=model, mapper=False)
    frames = []
    for r in range(len(flight)):
        if not flight.valid[r]:
            continue
        image = read_image(flight.image_paths[r])
        dets, poses = pipe.estimate_poses(pipe.detector.detect(image), image)
        frames.append((pipe.camera_pose(flight.T_w_b[r]), dets, poses))
    return {"frames": frames, "T_true": np.asarray(T_true), "camera": camera}


def pose_rows(rec: dict) -> np.ndarray:
    """(N, 7) per accepted pose: gate index, error (m), rotation error (deg), distance (m),
    reprojection (px), border (px), TrackMapper weight."""
    from gatepose.geometry import gate_pose_distance, upright_gate
    from gatepose.mapping.track import TrackMapperConfig

    cfg, T_true, rows = TrackMapperConfig(), rec["T_true"], []
    for T_w_c, _, poses in rec["frames"]:
        if not np.all(np.isfinite(T_w_c)):
            continue
        for p in poses:
            if not p.ok:
                continue
            T = upright_gate(T_w_c @ p.T_c_g)
            g = int(np.argmin(np.linalg.norm(T_true[:, :3, 3] - T[:3, 3], axis=1)))
            dt, dr = gate_pose_distance(T, T_true[g])  # modulo the flip
            if dt > 2.0:
                continue  # a spurious detection: no gate to score against
            w = cfg.weight(cfg.sigma_m(p.distance_m, p.reprojection_error_px))
            rows.append((g, dt, np.rad2deg(dr), p.distance_m, p.reprojection_error_px, p.border_px, w))
    return np.array(rows).reshape(-1, 7)


def replay(rec: dict, margin: float) -> list[tuple[float, float]]:
    """Final map error (cm, deg) per MoCap gate of TrackMapper(border_margin_px=margin) on the recorded poses."""
    from gatepose.geometry import gate_pose_distance
    from gatepose.mapping.track import TrackMapper

    m = TrackMapper(border_margin_px=margin)
    for T_w_c, _, poses in rec["frames"]:
        m.update(T_w_c, poses)
    out = []
    for T in rec["T_true"]:
        errs = [gate_pose_distance(g.T_w_g, T) for g in m.gates]
        dt, dr = min(errs, key=lambda e: e[0]) if errs else (np.nan, np.nan)
        out.append((100 * dt, np.rad2deg(dr)))
    return out


def report(rec: dict) -> str:
    A = pose_rows(rec)
    lines = []
    for g in range(len(rec["T_true"])):
        S = A[A[:, 0] == g]
        if not len(S):
            continue
        W = S[:, 6].sum()
        lines.append(f"gate {g + 1}: {len(S)} poses")
        for lo, hi in BINS:
            B = S[(S[:, 5] >= lo) & (S[:, 5] < hi)]
            if len(B):
                lines.append(f"  border {lo:>5} .. {hi:<5} px: {len(B):4d} poses, error median {100 * np.median(B[:, 1]):5.1f} cm "
                             f"/ {np.median(B[:, 2]):4.1f} deg, distance median {np.median(B[:, 3]):4.1f} m, "
                             f"weight share {B[:, 6].sum() / W:.2f}")
        top = S[np.argsort(-S[:, 6])[:10]]
        lines.append("  10 heaviest: error " + ", ".join(f"{100 * r[1]:.0f} cm/{r[2]:.0f} deg at {r[3]:.1f} m, "
                                                        f"{r[4]:.1f} px, border {r[5]:.0f} px" for r in top[:3])
                     + f"; their weight share {top[:, 6].sum() / W:.2f}")
    for margin in MARGINS:
        lines.append(f"TrackMapper border_margin_px {margin:4.0f}: final error per gate "
                     + " | ".join(f"{t:5.1f} cm / {r:4.1f} deg" for t, r in replay(rec, margin)))
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("flight", help="flight folder")
    ap.add_argument("--calibration", help="a gatepose calibrate result (its camera, mount, time offset)")
    ap.add_argument("--model", default=str(ROOT / "models" / "gatepose-yolov8n-pose_224.onnx"))
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--cache", default=str(ROOT / "runs" / "bench" / "border"))
    args = ap.parse_args(argv)
    flight = Path(args.flight)
    cache = Path(args.cache) / f"{flight.name}-{'cal' if args.calibration else 'builtin'}.pkl"
    if cache.is_file():
        rec = pickle.loads(cache.read_bytes())
    else:
        rec = record(flight, args.calibration, args.model, args.threads)
        cache.parent.mkdir(parents=True, exist_ok=True)
        cache.write_bytes(pickle.dumps(rec))
    print(f"{flight.name} ({'calibrated' if args.calibration else 'built-in camera'})")
    print(report(rec))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
