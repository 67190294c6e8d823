"""Benchmark the random-scene generator: rendered + labelled 640x480 frames per second.

Runs :func:`gatepose.synth.scenes.generate_scenes` into a temporary folder for each
setting (workers, supersample, physical blur off/on), prints a table and writes
``runs/bench/synth_scenes.json``. ``--grid PATH`` also draws a grid of sample scenes
with their labels (corners coloured by visibility, box) for the docs.

    .venv/bin/python bench/bench_synth_scenes.py --n 60 --workers 1 2 --grid docs/images/scenes_grid.jpg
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
from gatepose.synth.scenes import ScenesConfig, generate_scenes, item_paths  # noqa: E402

COLOURS = {0: (128, 128, 128), 1: (0, 165, 255), 2: (0, 255, 0)}  # BGR per visibility


def draw_labels(image_bgr: np.ndarray, labels) -> np.ndarray:
    """Copy of the image with each label's box (blue) and corners (green visible, orange
    occluded; tl marked by a ring) drawn."""
    import cv2

    img = image_bgr.copy()
    for lb in labels:
        x1, y1, x2, y2 = lb.box_xyxy
        cv2.rectangle(img, (int(round(x1)), int(round(y1))), (int(round(x2)), int(round(y2))), (255, 80, 0), 1)
        pts = [(int(round(x)), int(round(y))) for x, y in lb.corners_px]
        for k, ((x, y), v) in enumerate(zip(pts, lb.visibility)):
            if v == 0:
                continue
            cv2.circle(img, (x, y), 3, COLOURS[int(v)], -1, cv2.LINE_AA)
            if k == 0:
                cv2.circle(img, (x, y), 7, COLOURS[int(v)], 1, cv2.LINE_AA)
        for k in range(4):
            if lb.visibility[k] and lb.visibility[(k + 1) % 4]:
                cv2.line(img, pts[k], pts[(k + 1) % 4], (0, 255, 255), 1, cv2.LINE_AA)
    return img


def make_grid(out_dir: Path, n: int, path: Path, cols: int = 4, tile_w: int = 320, quality: int = 80) -> None:
    import cv2

    tiles = []
    for i in range(n):
        p = item_paths(out_dir, i)
        img = cv2.imread(str(p["image"]))
        tiles.append(cv2.resize(draw_labels(img, read_labels(p["label"])), (tile_w, tile_w * 3 // 4),
                                interpolation=cv2.INTER_AREA))
    while len(tiles) % cols:
        tiles.append(np.zeros_like(tiles[0]))
    rows = [np.concatenate(tiles[r:r + cols], axis=1) for r in range(0, len(tiles), cols)]
    path.parent.mkdir(parents=True, exist_ok=True)
    ok, buf = cv2.imencode(".jpg", np.concatenate(rows, axis=0), [cv2.IMWRITE_JPEG_QUALITY, quality])
    path.write_bytes(buf.tobytes())


def subpixel_report() -> list[dict]:
    """Edge and corner agreement of renders with Camera.project, by the method of
    tests/synth/test_render.py (50 % crossings along the projected inner edges of a thin,
    generic-pose gate; corners from lines fitted in the undistorted image)."""
    import importlib.util

    from gatepose.gate import GateModel
    from gatepose.geometry import invert, transform_points

    spec = importlib.util.spec_from_file_location("_tr", ROOT / "tests" / "synth" / "test_render.py")
    tr = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(tr)
    cam = tr.CAM
    out = []
    for ss, msaa in ((1, 4), (2, 0), (1, 0)):
        for scale in (1.0, 0.7):
            r = tr.Renderer(cam, supersample=ss, pinhole_scale=scale, msaa=msaa)
            model = GateModel(depth=0.0002)
            scene = tr._big_gate_scene(model)
            T_c_g = invert(scene.T_w_c) @ scene.gates[0].T_w_g
            edges = tr._edge_crossings(r.render_linear(scene).linear_rgb[..., 1].copy(), T_c_g, model)
            offs = np.concatenate([o for o, _ in edges])
            lines = []
            for _, pts in edges:
                q = cam.undistort(pts)
                c = q.mean(axis=0)
                lines.append((c, np.linalg.svd(q - c)[2][0]))
            want, _ = cam.project(transform_points(T_c_g, model.inner_corners()))
            Kinv = np.linalg.inv(cam.K)
            errs = []
            for i in range(4):
                (c0, d0), (c1, d1) = lines[i - 1], lines[i]
                st = np.linalg.solve(np.stack([d0, -d1], axis=1), c1 - c0)
                x = c0 + st[0] * d0
                got, _ = cam.project((Kinv @ np.array([x[0], x[1], 1.0]))[None], require_in_image=False)
                errs.append(float(np.linalg.norm(got[0] - want[i])))
            out.append({"supersample": ss, "msaa": msaa, "pinhole_scale": scale,
                        "edge_bias_px_per_edge": [round(float(o.mean()), 3) for o, _ in edges],
                        "edge_rms_px": round(float(np.sqrt(np.mean(offs ** 2))), 3),
                        "corner_err_px_max": round(max(errs), 3)})
            r.close()
    return out


def main(argv=None) -> int:
    from gatepose.evaluation.speed import machine_label

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=60, help="frames per setting")
    ap.add_argument("--workers", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--supersample", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--pinhole-scale", type=float, nargs="+", default=[1.0, 0.7])
    ap.add_argument("--msaa", type=int, nargs="+", default=[4, 0])
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--physical", action="store_true", help="also measure with physical blur on every frame")
    ap.add_argument("--grid", type=Path, default=None, help="write a sample grid (12 scenes) here")
    ap.add_argument("--grid-only", action="store_true", help="only write the grid (no timing)")
    ap.add_argument("--subpixel", action="store_true", help="also report edge/corner agreement")
    ap.add_argument("--json", type=Path, default=ROOT / "runs" / "bench" / "synth_scenes.json")
    args = ap.parse_args(argv)

    rows = []
    combos = [(s, p, m) for s in args.supersample for p in args.pinhole_scale for m in args.msaa]
    settings = [] if args.grid_only else [(w, s, p, m, 0.0) for s, p, m in combos for w in args.workers]
    if args.physical:
        settings += [(w, s, p, m, 1.0) for s, p, m in combos for w in args.workers]
    for workers, ss, scale, msaa, phys in settings:
        cfg = replace(ScenesConfig(), supersample=ss, pinhole_scale=scale, msaa=msaa, physical_blur_prob=phys)
        tmp = Path(tempfile.mkdtemp(prefix="bench_scenes_"))
        try:
            # warm-up (imports, GL context, pool start) is excluded: 2 frames first
            generate_scenes(tmp / "warm", 2 * workers, seed=args.seed + 1, workers=workers, config=cfg)
            t0 = time.perf_counter()
            cpu0 = os.times()
            res = generate_scenes(tmp / "run", args.n, seed=args.seed, workers=workers, config=cfg)
            dt = time.perf_counter() - t0
            cpu1 = os.times()
            cpu = (cpu1.user - cpu0.user) + (cpu1.system - cpu0.system) + \
                  (cpu1.children_user - cpu0.children_user) + (cpu1.children_system - cpu0.children_system)
            rows.append({"workers": workers, "supersample": ss, "msaa": msaa, "pinhole_scale": scale,
                         "physical_blur": bool(phys), "frames": args.n,
                         "seconds": round(dt, 3), "frames_per_s": round(args.n / dt, 2),
                         "labels": res.n_labels, "load_avg_1min": round(os.getloadavg()[0], 2),
                         "cpu_s_per_frame_main": round(cpu / args.n, 4)})
            print(rows[-1], flush=True)
        finally:
            shutil.rmtree(tmp, ignore_errors=True)
    print()
    print(f"{'workers':>7} {'ss':>3} {'msaa':>4} {'scale':>5} {'phys blur':>9} {'frames':>6} {'s':>7} {'frames/s':>9} "
          f"{'CPU ms/frame':>12} {'load':>5}")
    for r in rows:
        print(f"{r['workers']:>7} {r['supersample']:>3} {r['msaa']:>4} {r['pinhole_scale']:>5} {str(r['physical_blur']):>9} "
              f"{r['frames']:>6} {r['seconds']:>7.2f} {r['frames_per_s']:>9.2f} "
              f"{1000 * r['cpu_s_per_frame_main']:>12.1f} {r['load_avg_1min']:>5.1f}")
    if rows:
        args.json.parent.mkdir(parents=True, exist_ok=True)
    meta = {"machine": machine_label(), "cpu_count": os.cpu_count(),
            "python": platform.python_version(), "command": " ".join(sys.argv)}
    sub = None
    if args.subpixel:
        sub = subpixel_report()
        print()
        print(f"{'ss':>3} {'msaa':>4} {'scale':>5} {'edge bias per edge (px)':>32} {'edge rms':>8} {'corner max':>10}")
        for r in sub:
            print(f"{r['supersample']:>3} {r['msaa']:>4} {r['pinhole_scale']:>5} {str(r['edge_bias_px_per_edge']):>32} "
                  f"{r['edge_rms_px']:>8} {r['corner_err_px_max']:>10}")
    if rows or sub:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps({"meta": meta, "rows": rows, "subpixel": sub}, indent=2))
        print(f"wrote {args.json}")
    if args.grid is not None:
        tmp = Path(tempfile.mkdtemp(prefix="grid_scenes_"))
        try:
            generate_scenes(tmp, 12, seed=args.seed, config=ScenesConfig())
            make_grid(tmp, 12, args.grid)
            print(f"wrote {args.grid} ({args.grid.stat().st_size // 1024} KB)")
        finally:
            shutil.rmtree(tmp, ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
