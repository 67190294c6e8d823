"""Benchmark: the per-frame work around the networks (issue 17 items 2 and 3): JPEG decoders
and reduced decodes, and what the crop refinement spends outside its ONNX call.

On every ``--stride``-th JPEG of a flight (``--flight``, at most ``--max-frames``):

- decode: ``cv2.imdecode`` full size, ``simplejpeg`` full size (what ``decode_jpeg`` uses),
  ``simplejpeg`` with ``fastdct`` + ``fastupsample`` (other pixels: the largest and mean
  difference to OpenCV's are reported), and the DCT-domain half-size decodes of OpenCV
  (``IMREAD_REDUCED_COLOR_2``) and ``simplejpeg`` (``min_width/min_height``);
- crop refinement of the default detector's detections (``--threads``): the whole
  ``CropRefiner.refine``, its crop cutting (``corner_crops``, one slice copy per corner),
  the same crops cut by one fancy-indexing gather (the vectorised alternative, checked
  identical), the crops' conversion to the model's float input, and the model run alone.

Every variant is timed ``--rounds`` times interleaved, each round the best of ``--repeat``
passes over the frames; the table gives the median over rounds in ms per frame.

Usage::

    .venv/bin/python bench/bench_frame_parts.py --flight /work/data/benchmark-new/autonomous/flight-06a-ellipse \\
        [--stride 18] [--max-frames 40] [--out runs/bench/frame-parts.json]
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


def gather_crops(image: np.ndarray, centres_px: np.ndarray, corner_index: np.ndarray, crop_px: int):
    """``corner_crops`` as one fancy-indexing gather (the flips folded into the indices)."""
    from gatepose.runtime.refine.crop import crop_flips

    S = int(crop_px)
    H, W = image.shape[:2]
    c = np.asarray(centres_px, dtype=float).reshape(-1, 2)
    origin = np.round(np.nan_to_num(c, nan=-1e6)).astype(np.int64) - S // 2
    origin = np.clip(origin, -10 * S, np.array([W, H]) + 10 * S)
    flips = crop_flips(corner_index)
    ar = np.arange(S)
    cols = origin[:, :1] + np.where(flips[:, :1], S - 1 - ar, ar)
    rows = origin[:, 1:] + np.where(flips[:, 1:], S - 1 - ar, ar)
    crops = image[np.clip(rows, 0, H - 1)[:, :, None], np.clip(cols, 0, W - 1)[:, None, :]]
    crops[~(((rows >= 0) & (rows < H))[:, :, None] & ((cols >= 0) & (cols < W))[:, None, :])] = 0
    return crops, origin


def eligible_corners(image: np.ndarray, dets: list, min_conf: float):
    """``(image, corners (N, 2), corner index (N,))`` of the corners ``CropRefiner.refine`` looks at."""
    c = np.stack([d.corners_px for d in dets]).astype(float)
    conf = np.stack([np.nan_to_num(np.asarray(d.corner_conf, float), nan=1.0) for d in dets])
    H, W = image.shape[:2]
    ok = np.all(np.isfinite(c), axis=2) & (conf >= min_conf)
    ok &= (c[..., 0] >= 0) & (c[..., 0] <= W - 1) & (c[..., 1] >= 0) & (c[..., 1] <= H - 1)
    di, ki = np.nonzero(ok)
    return image, c[di, ki], ki


def time_variants(variants: dict, items: list, rounds: int, repeat: int) -> dict:
    """Median over ``rounds`` interleaved rounds of the best of ``repeat`` passes, ms per item."""
    got = {name: [] for name in variants}
    for _ in range(rounds):
        for name, fn in variants.items():
            best = np.inf
            for _ in range(repeat):
                t0 = time.perf_counter()
                for it in items:
                    fn(it)
                best = min(best, time.perf_counter() - t0)
            got[name].append(1e3 * best / len(items))
    return {name: {"ms": float(np.median(v)), "rounds_ms": [round(x, 4) for x in v]} for name, v in got.items()}


def decoders(data: list[bytes], rounds: int, repeat: int) -> dict:
    import cv2
    import simplejpeg

    bufs = [np.frombuffer(d, np.uint8) for d in data]
    out = time_variants({
        "cv2.imdecode": lambda b: cv2.imdecode(b, cv2.IMREAD_COLOR),
        "simplejpeg": lambda b: simplejpeg.decode_jpeg(b, colorspace="BGR"),
        "simplejpeg fastdct+fastupsample": lambda b: simplejpeg.decode_jpeg(b, colorspace="BGR", fastdct=True,
                                                                            fastupsample=True),
        "cv2 IMREAD_REDUCED_COLOR_2": lambda b: cv2.imdecode(b, cv2.IMREAD_REDUCED_COLOR_2),
        "simplejpeg half size": lambda b: simplejpeg.decode_jpeg(b, colorspace="BGR", min_height=240, min_width=320),
    }, bufs, rounds, repeat)
    ref = [cv2.imdecode(b, cv2.IMREAD_COLOR).astype(int) for b in bufs]
    fast = [simplejpeg.decode_jpeg(b, colorspace="BGR", fastdct=True, fastupsample=True) for b in bufs]
    same = [simplejpeg.decode_jpeg(b, colorspace="BGR") for b in bufs]
    out["simplejpeg"]["identical_to_cv2"] = all(np.array_equal(a, b) for a, b in zip(ref, same))
    out["simplejpeg fastdct+fastupsample"]["max_diff"] = int(max(np.abs(a - b).max() for a, b in zip(ref, fast)))
    out["simplejpeg fastdct+fastupsample"]["mean_diff"] = float(np.mean([np.abs(a - b).mean() for a, b in zip(ref, fast)]))
    return out


def crop_parts(images: list[np.ndarray], threads: int, rounds: int, repeat: int) -> dict:
    from gatepose.runtime.config import DetectorConfig
    from gatepose.runtime.metadata import DETECTOR_MODEL, shipped_model
    from gatepose.runtime.refine.crop import CropRefiner, corner_crops

    det = DetectorConfig(threads=threads).make_detector(shipped_model(DETECTOR_MODEL))
    crop = CropRefiner(threads=threads)
    frames = [(im, d) for im in images if (d := det.detect(im))]
    pts = [eligible_corners(im, d, crop.config.min_corner_conf) for im, d in frames]
    frames, pts = [f for f, p in zip(frames, pts) if len(p[1])], [p for p in pts if len(p[1])]
    for im, c, k in pts:  # the gather is the same crops
        a, oa = corner_crops(im, c, k, crop.crop_px)
        b, ob = gather_crops(im, c, k, crop.crop_px)
        assert np.array_equal(a, b) and np.array_equal(oa, ob)

    def model_input(a):
        crops, _ = corner_crops(a[0], a[1], a[2], crop.crop_px)
        return np.ascontiguousarray(crops.transpose(0, 3, 1, 2), dtype=np.float32) / np.float32(255.0)

    xs = [model_input(a) for a in pts]
    times = time_variants({
        "CropRefiner.refine": lambda f: crop.refine(f[0], f[1]),
        "corner_crops (slices)": lambda f: corner_crops(f[2][0], f[2][1], f[2][2], crop.crop_px),
        "one gather": lambda f: gather_crops(f[2][0], f[2][1], f[2][2], crop.crop_px),
        "crops + float input": lambda f: model_input(f[2]),
        "crop model run": lambda f: crop.backend.run(f[3]),
    }, [(im, d, p, x) for (im, d), p, x in zip(frames, pts, xs)], rounds, repeat)
    return {"frames": len(frames), "corners_per_frame": float(np.mean([len(p[1]) for p in pts])), "ms": times}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--flight", type=Path, required=True, help="a benchmark flight folder (camera_*/, label_*/)")
    ap.add_argument("--stride", type=int, default=18)
    ap.add_argument("--max-frames", type=int, default=40)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--rounds", type=int, default=4)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--out", type=Path, default=ROOT / "runs" / "bench" / "frame-parts.json")
    args = ap.parse_args(argv)
    from gatepose.evaluation.speed import machine_label
    from gatepose.runtime.stream import decode_jpeg

    load_before = os.getloadavg()
    paths = sorted((args.flight / f"camera_{args.flight.name}").glob("*.jpg"))[::args.stride][:args.max_frames]
    data = [p.read_bytes() for p in paths]
    dec = decoders(data, args.rounds, args.repeat)
    crops = crop_parts([decode_jpeg(d) for d in data], args.threads, args.rounds, args.repeat)
    result = {"machine": machine_label(), "load_before": load_before, "load_after": os.getloadavg(),
              "flight": str(args.flight), "jpegs": len(data), "threads": args.threads, "decode": dec, "crop": crops}
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=2))
    print(f"{result['machine']}, load {load_before[0]:.2f} -> {result['load_after'][0]:.2f}; {len(data)} JPEGs of "
          f"{args.flight.name}; crop refinement on {crops['frames']} frames, {crops['corners_per_frame']:.1f} corners each")
    print("| decode | ms / frame |\n| --- | --- |")
    for name, v in dec.items():
        note = {"simplejpeg": f" (same pixels as OpenCV: {v.get('identical_to_cv2')})",
                "simplejpeg fastdct+fastupsample": f" (pixels differ by up to {v.get('max_diff')}, mean {v.get('mean_diff', 0):.2f})"}
        print(f"| {name}{note.get(name, '')} | {v['ms']:.3f} |")
    print("| crop refinement part | ms / frame |\n| --- | --- |")
    for name, v in crops["ms"].items():
        print(f"| {name} | {v['ms']:.3f} |")
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
