"""Benchmark: PnP of a frame's gates (issue 17 item 1), this checkout against a baseline
revision, speed and accuracy.

Input: the detector's crop-refined corners on every ``--stride``-th frame of a flight
(``--flight``, the default detector and crop model, ``--threads``), each matched to its
label (box IoU >= 0.5); cached in ``--cache`` (an ``.npz``; ``--recollect`` redoes it).

The baseline is ``src/gatepose/pose.py`` and ``camera.py`` of ``--baseline`` (a git
revision, default ``main``), loaded from git beside this checkout's modules.

Accuracy: every gate's pose from its predicted corners, against the pose from its label
corners (the simulator's exact projections, same camera: noise-free, so exact):
translation (m) and rotation (deg) error median / p90, and the largest difference
between the two implementations' poses and the rejections they agree on; and whether the
checkout's output is the baseline's bit for bit (every field of every ``GatePose``, one
frame's gates a call, on the flight's corners and on random quadruples). Speed:
``estimate_gate_poses`` on frames of 1, 2 and 4 gates, both implementations interleaved
(``--rounds`` rounds, in each the best of ``--repeat`` passes over up to 160 gates),
median over the rounds of the ms per frame and per gate, and the same with the LM calls'
results replayed from a memo (everything but OpenCV's LM); and one ``cv2.solvePnPRefineLM``
call (two per gate: the floor of this PnP) from IPPE's start and from its own result.

Usage::

    .venv/bin/python bench/bench_pnp.py --flight /work/data/benchmark-new/autonomous/flight-06a-ellipse \
        --cache runs/bench/pnp-corners-06a.npz [--baseline main] [--out runs/bench/pnp.json]

Prints a Markdown table and writes the JSON (``--out``) with the machine and the load
average before and after.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))


def collect(flight: Path, stride: int, threads: int, out: Path) -> None:
    """Predicted (crop-refined) and label corners of the matched gates of every ``stride``-th frame."""
    from gatepose.boxes import match_boxes
    from gatepose.dataset.labels import read_labels
    from gatepose.runtime.config import DetectorConfig
    from gatepose.runtime.metadata import DETECTOR_MODEL, shipped_model
    from gatepose.runtime.refine.crop import CropRefiner
    from gatepose.runtime.stream import read_image

    det = DetectorConfig(threads=threads).make_detector(shipped_model(DETECTOR_MODEL))
    crop = CropRefiner(threads=threads)
    images = sorted((flight / f"camera_{flight.name}").glob("*.jpg"))[::stride]
    rows = {"frame": [], "pred": [], "conf": [], "label": [], "label_vis": []}
    for i, path in enumerate(images):
        labels = read_labels(flight / f"label_{flight.name}" / (path.stem + ".txt"))
        image = read_image(path)
        dets = crop.refine(image, det.detect(image))
        if not dets or not labels:
            continue
        m = match_boxes(np.array([d.box_xyxy for d in dets]), np.array([lab.box_xyxy for lab in labels]))
        for d, j in zip(dets, m):
            if j >= 0:
                rows["frame"].append(i)
                rows["pred"].append(d.corners_px)
                rows["conf"].append(d.corner_conf)
                rows["label"].append(labels[j].corners_px)
                rows["label_vis"].append(labels[j].visibility)
    out.parent.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(out, **{k: np.asarray(v) for k, v in rows.items()})


def load_baseline(rev: str):
    """The pose module and Camera class of revision ``rev``'s pose.py on its camera.py."""
    from _revision import modules_at

    mods = modules_at(rev, {"camera": "camera.py", "pose": "pose.py"},
                      rewrite={"from gatepose.camera import": "from _baseline_camera import"})
    return mods["pose"], mods["camera"].Camera


def pose_errors(T_a: np.ndarray, T_b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(translation m, rotation deg) between pose stacks (N, 4, 4)."""
    from gatepose.geometry import rotation_angle

    dt = np.linalg.norm(T_a[:, :3, 3] - T_b[:, :3, 3], axis=1)
    dr = np.rad2deg(rotation_angle(T_a[:, :3, :3].transpose(0, 2, 1) @ T_b[:, :3, :3]))
    return dt, dr


def accuracy(data, gate, impls: dict) -> dict:
    """Pose errors against the label corners' poses, per implementation ``{name: (estimate_gate_poses, camera)}``."""
    first = next(iter(impls))
    est, cam = impls[first]
    truth = est(data["label"], cam, gate, (data["label_vis"] > 0).astype(float))
    vis = (data["conf"] >= 0.5).astype(float)
    got = {name: fn(data["pred"], camera, gate, vis) for name, (fn, camera) in impls.items()}
    ok = np.array([t.ok for t in truth]) & np.all([[p.ok for p in g] for g in got.values()], axis=0)
    T_true = np.array([t.T_c_g for t in truth])[ok]
    ref = np.array([p.T_c_g for p in got[first]])[ok]
    out = {}
    for name, poses in got.items():
        T = np.array([p.T_c_g for p in poses])[ok]
        dt, dr = pose_errors(T, T_true)
        diff = np.abs(T - ref).max(axis=(1, 2)) if len(T) else np.zeros(1)
        out[name] = {"gates": int(ok.sum()), "t_median_m": float(np.median(dt)), "t_p90_m": float(np.percentile(dt, 90)),
                     "r_median_deg": float(np.median(dr)), "r_p90_deg": float(np.percentile(dr, 90)),
                     "max_diff_vs_" + first: float(diff.max()),
                     "same_rejections": [p.reason for p in poses] == [p.reason for p in got[first]]}
    return out


def _same(a, b) -> bool:
    """Two GatePose lists equal bit for bit (reasons, transforms, errors, border distances; NaN = NaN)."""
    return len(a) == len(b) and all(
        p.reason == q.reason and p.ok == q.ok and np.array_equal(p.T_c_g, q.T_c_g, equal_nan=True)
        and np.array_equal(p.reprojection_error_px, q.reprojection_error_px, equal_nan=True)
        and p.border_px == q.border_px for p, q in zip(a, b))


def identical(data, gate, impls: dict, seed: int = 0) -> dict:
    """Whether every implementation gives the first one's output bit for bit, called as the
    pipeline calls it (one frame's gates at a time): on the flight's predicted corners (with and
    without their visibility), its label corners, and 2,000 random pixel quadruples in frames of
    1-6 (inside and around the image, some near-square, some with a NaN)."""
    rng = np.random.default_rng(seed)
    rand = rng.uniform([-80, -80], [720, 560], size=(2000, 4, 2))
    rand[::2] = rng.uniform([0, 0], [640, 480], size=(1000, 1, 2)) + rng.uniform(3, 120, size=(1000, 1, 1)) * \
        np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]]) + rng.normal(0, 2, size=(1000, 4, 2))
    rand[::37, 1] = np.nan
    cuts = np.cumsum(rng.integers(1, 7, size=len(rand)))
    sets = {"predicted": [(data["pred"][data["frame"] == f], None) for f in np.unique(data["frame"])],
            "predicted, visibility": [(data["pred"][data["frame"] == f], (data["conf"][data["frame"] == f] >= 0.5)
                                       .astype(float)) for f in np.unique(data["frame"])],
            "labels": [(data["label"][data["frame"] == f], (data["label_vis"][data["frame"] == f] > 0).astype(float))
                       for f in np.unique(data["frame"])],
            "random": [(c, None) for c in np.split(rand, cuts[cuts < len(rand)])]}
    first = next(iter(impls))
    out = {}
    for name, (fn, camera) in list(impls.items())[1:]:
        ref_fn, ref_cam = impls[first]
        out[name] = {key: all(_same(fn(c, camera, gate, v), ref_fn(c, ref_cam, gate, v)) for c, v in frames)
                     for key, frames in sets.items()}
    out["gates"] = {key: int(sum(len(c) for c, _ in frames)) for key, frames in sets.items()}
    return out


def speed(pred: np.ndarray, gate, impls: dict, rounds: int, repeat: int) -> dict:
    out = {}
    for n in (1, 2, 4):
        frames = [pred[i:i + n] for i in range(0, min(len(pred), 160) - n + 1, n)]
        best = {name: [] for name in impls}
        for _ in range(rounds):  # interleaved: each round times every implementation once
            for name, (fn, camera) in impls.items():
                times = []
                for _ in range(repeat):
                    t0 = time.perf_counter()
                    for f in frames:
                        fn(f, camera, gate)
                    times.append((time.perf_counter() - t0) / len(frames))
                best[name].append(min(times) * 1e3)
        out[str(n)] = {name: {"ms_per_frame": float(np.median(v)), "ms_per_gate": float(np.median(v)) / n,
                              "rounds_ms": [round(x, 4) for x in v]} for name, v in best.items()}
    return out


def speed_without_lm(pred: np.ndarray, gate, impls: dict, modules: dict, rounds: int, repeat: int) -> dict:
    """:func:`speed` with each module's ``_refine_lm`` answered from a memo of its own results
    (filled by one untimed pass): the same outputs, the time of everything but OpenCV's LM."""
    real = {name: mod._refine_lm for name, mod in modules.items()}

    def memo(fn):
        seen = {}

        def refine(c, camera, side, r, t, it):
            key = (np.asarray(c).tobytes(), np.asarray(r).tobytes(), np.asarray(t).tobytes())
            if key not in seen:
                seen[key] = fn(c, camera, side, r, t, it)
            return seen[key]
        return refine

    try:
        for name, mod in modules.items():
            mod._refine_lm = memo(real[name])
        return speed(pred, gate, impls, rounds, repeat)  # the first pass fills the memo: repeat >= 2
    finally:
        for name, mod in modules.items():
            mod._refine_lm = real[name]


def lm_floor(data, camera, gate, repeat: int) -> dict:
    """Microseconds of one ``cv2.solvePnPRefineLM`` call (the pipeline's criteria) on the
    flight's first accepted gates, from IPPE's first solution and from the call's own result
    (one iteration: the call's fixed cost); best of ``repeat`` passes, median over gates."""
    from gatepose import pose

    cfg = pose.PnPConfig()
    reasons, xy = pose._input_reasons(np.asarray(data["pred"], float)[:40], None, camera, cfg)
    out = {"from_ippe_us": [], "from_converged_us": []}
    for k in np.flatnonzero(reasons == "")[:20]:
        sols = pose._solve_ippe(xy[k], gate.inner_side)
        if not sols:
            continue
        c = np.asarray(data["pred"][k], float)
        r, t = sols[0][0], sols[0][1]
        rc, tc = pose._refine_lm(c, camera, gate.inner_side, r, t, cfg.lm_iterations)
        for key, (r0, t0) in (("from_ippe_us", (r, t)), ("from_converged_us", (rc, tc))):
            best = np.inf
            for _ in range(repeat):
                t1 = time.perf_counter()
                for _ in range(20):
                    pose._refine_lm(c, camera, gate.inner_side, r0, t0, cfg.lm_iterations)
                best = min(best, (time.perf_counter() - t1) / 20)
            out[key].append(1e6 * best)
    return {k: float(np.median(v)) for k, v in out.items()}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--flight", type=Path, required=True, help="a benchmark flight folder (camera_*/, label_*/)")
    ap.add_argument("--stride", type=int, default=4)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--cache", type=Path, default=ROOT / "runs" / "bench" / "pnp-corners.npz")
    ap.add_argument("--recollect", action="store_true")
    ap.add_argument("--camera", default="tii-ellipse-lemniscate")
    ap.add_argument("--baseline", default="main", help="git revision of the baseline pose.py / camera.py")
    ap.add_argument("--rounds", type=int, default=4)
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--out", type=Path, default=ROOT / "runs" / "bench" / "pnp.json")
    args = ap.parse_args(argv)
    from gatepose.camera import Camera
    from gatepose.evaluation.speed import machine_label
    from gatepose.gate import GateModel
    from gatepose.pose import estimate_gate_poses

    load_before = os.getloadavg()
    if args.recollect or not args.cache.is_file():
        collect(args.flight, args.stride, args.threads, args.cache)
    data = dict(np.load(args.cache))
    base, BaseCamera = load_baseline(args.baseline)
    camera = Camera.preset(args.camera)
    impls = {"baseline": (base.estimate_gate_poses, BaseCamera(camera.K, camera.dist, camera.width, camera.height)),
             "this checkout": (estimate_gate_poses, camera)}
    gate = GateModel()
    acc = accuracy(data, gate, impls)
    same = identical(data, gate, impls)
    spd = speed(data["pred"], gate, impls, args.rounds, args.repeat)
    from gatepose import pose as this_pose

    no_lm = speed_without_lm(data["pred"], gate, impls, {"baseline": base, "this checkout": this_pose}, args.rounds,
                             args.repeat)
    floor = lm_floor(data, camera, gate, args.repeat)
    result = {"machine": machine_label(), "load_before": load_before, "load_after": os.getloadavg(),
              "flight": str(args.flight), "stride": args.stride, "gates": len(data["pred"]), "baseline": args.baseline,
              "accuracy": acc, "identical": same, "speed": spd, "speed_without_lm": no_lm,
              "solvePnPRefineLM": floor}
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=2))
    print(f"{result['machine']}, load {load_before[0]:.2f} -> {result['load_after'][0]:.2f}; "
          f"{acc['baseline']['gates']} gates of {args.flight.name}; baseline {args.baseline}")
    print("| pose.py | t err median / p90 (cm) | rot err median / p90 (deg) | max pose diff vs baseline "
          "| same rejections | ms/frame 1 / 2 / 4 gates | ms/gate at 4 |")
    print("| --- | --- | --- | --- | --- | --- | --- |")
    for name, a in acc.items():
        s = [spd[n][name]["ms_per_frame"] for n in ("1", "2", "4")]
        print(f"| {name} | {100 * a['t_median_m']:.2f} / {100 * a['t_p90_m']:.2f} | {a['r_median_deg']:.3f} / "
              f"{a['r_p90_deg']:.3f} | {a['max_diff_vs_baseline']:.1e} | {a['same_rejections']} | "
              f"{s[0]:.3f} / {s[1]:.3f} / {s[2]:.3f} | {spd['4'][name]['ms_per_gate']:.3f} |")
    for name in impls:
        s = [no_lm[n][name]["ms_per_frame"] for n in ("1", "2", "4")]
        print(f"{name}, everything but the LM calls (their results replayed): ms/frame {s[0]:.3f} / {s[1]:.3f} / "
              f"{s[2]:.3f}, ms/gate at 4 {no_lm['4'][name]['ms_per_gate']:.3f}")
    print("bit for bit as the baseline, one frame's gates a call: " + "; ".join(
        f"{key} ({same['gates'][key]} gates) {same['this checkout'][key]}" for key in same["gates"]))
    print(f"one cv2.solvePnPRefineLM call: {floor['from_ippe_us']:.0f} us from IPPE's solution, "
          f"{floor['from_converged_us']:.0f} us from its own result (two per gate)")
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
