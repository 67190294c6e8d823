"""Benchmark: what moves corner precision on real images (issue 13), inference only.

For each case (a dataset import of ``../shared/data/real/washington-ob-race`` with its
fine-tuned detector and crop model), the detector runs once on the val split, then each
refinement variant places the corners of the detections scoring >= 0.01 (as ``gatepose
val``) and is scored at OKS sigma 0.025 (and the corner errors of matched gates):

- ``none``, ``crop`` (the runtime's :class:`~gatepose.runtime.refine.crop.CropRefiner`),
  ``crop+edge`` (``gatepose.runtime.refine.modes``);
- ``crop tta=2``, ``crop tta=4``: the runtime's ``CropRefineConfig.tta`` (crops at 0/1-px
  offsets, averaged); ``crop tta-flipLR``: the left-right mirrored image as a second view,
  done by hand (every crop is already mirrored to look like a tl, so it equals the crop
  one pixel over: ``crop dither 0,0;1,0``); ``crop dither ...``: crops at other offsets;
- ``crop tta-T``: the crop and its transpose (a top-left corner seen along the diagonal is
  still a top-left corner, the one symmetry the canonical crop has); ``crop T-only``,
  ``crop tta-T qw`` (quality-weighted), ``crop tta-T agree d`` (only where the views
  agree within d px);
- ``crop tta-shift``: four crops at +-``--shift`` px diagonal offsets, averaged;
  ``crop tta-T+shift``: both;
- ``crop x2``: a second look centred on the first answer;
- ``crop fallback k``: the network's corner where the crop model moved it more than k px;
- ``crop - mean / median offset (oracle)``: the crop corners minus the fold's own mean
  (median) signed error per corner kind, or one global median: an upper bound on what a
  label-convention fix could give (it uses the val labels).

Signed errors (dx, dy = prediction - label, px) of the crop corners are reported per
corner kind, per gate size and per image width.

Usage::

    .venv/bin/python bench/bench_real_corners.py \\
        --case seq-006-074 DATA.yaml DETECTOR.onnx CROP.onnx [--case ...] [--shift 2] [--threads 1] [--quick]

``CROP`` may be ``a.onnx,b.onnx,...``: an ensemble, every variant on the mean output of
those crop models (e.g. two seeds of one recipe; ``crop+edge`` is then left out).

Prints Markdown tables and writes ``runs/bench/real_corners.json``. A case whose dataset
is missing (the shared images are not on every machine) is skipped with a line.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))

from gatepose.evaluation.keypoint_val import REFINE_MIN_SCORE as MIN_SCORE  # noqa: E402 (as gatepose val)
SIGMA = 0.025


def load_case(data: Path, detector: Path, threads: int):
    """(image paths, images, detections per image, labels per image) of ``data``'s val split."""
    import cv2

    from gatepose.dataset.labels import read_labels
    from gatepose.dataset.yolo_yaml import dataset_images, label_path
    from gatepose.evaluation.keypoint_val import VAL_CONF
    from gatepose.runtime.detector import GateDetector

    paths, _ = dataset_images(data, "val")
    det = GateDetector(str(detector), conf=VAL_CONF, threads=threads)
    imgs, preds, gts = [], [], []
    for p in paths:
        img = cv2.imread(str(p))
        imgs.append(img)
        preds.append(list(det.detect(img)))
        lp = label_path(p)
        gts.append(read_labels(lp, img.shape[1], img.shape[0]) if lp.is_file() else [])
    return paths, imgs, preds, gts


def _eligible(refiner, img, dets):
    """(D, 4, 2) coarse corners and the (D, 4) mask of corners the crop model looks at."""
    cfg = refiner.config
    coarse = np.stack([np.asarray(d.corners_px, float) for d in dets])
    conf = np.stack([np.nan_to_num(np.asarray(d.corner_conf, float), nan=1.0) for d in dets])
    H, W = img.shape[:2]
    ok = np.all(np.isfinite(coarse), axis=2) & (conf >= cfg.min_corner_conf)
    ok &= (coarse[..., 0] >= 0) & (coarse[..., 0] <= W - 1) & (coarse[..., 1] >= 0) & (coarse[..., 1] <= H - 1)
    return coarse, ok


def predict_transposed(refiner, img, at, kinds):
    """The crop model on the transposed canonical crops, mapped back to image pixels."""
    from gatepose.runtime.refine.crop import corner_crops, uncrop

    crops, origin = corner_crops(img, at, kinds, refiner.crop_px)
    x = np.ascontiguousarray(crops.transpose(0, 3, 2, 1), dtype=np.float32) / np.float32(255.0)
    out = np.asarray(refiner.backend.run(x))
    return uncrop(out[:, [1, 0]], origin, kinds, refiner.crop_px), out[:, 3].astype(float)


def variant_predict(name: str, refiner, img, at, kinds, shift: float):
    """(N, 2) corners and (N,) quality of variant ``name`` for crops at ``at`` (N, 2)."""
    def base(a):
        p, _, q = refiner.predict(img, a, kinds)
        return p, q

    views = []
    offsets = [np.zeros(2)]
    if "shift" in name:
        offsets = [np.array(o, float) * shift for o in ((1, 1), (-1, -1), (1, -1), (-1, 1))]
    if "dither" in name:  # "crop dither 0,0;1,0": crops at these whole-pixel offsets
        offsets = [np.array(o.split(","), float) for o in name.rsplit(" ", 1)[1].split(";")]
    for o in offsets:
        views.append(base(at + o))
        if "tta-T" in name:
            views.append(predict_transposed(refiner, img, at + o, kinds))
    p = np.mean([v[0] for v in views], axis=0)
    q = np.mean([v[1] for v in views], axis=0)
    if name == "crop tta-flipLR":  # the mirrored image, each corner as its mirror kind
        from gatepose.gate import FLIP_LR

        W = img.shape[1]
        def mirror(xy):  # its own inverse
            return xy * np.array([-1.0, 1.0]) + np.array([W - 1, 0.0])
        pf, _, qf = refiner.predict(np.ascontiguousarray(img[:, ::-1]), mirror(at), np.asarray(FLIP_LR)[kinds])
        p, q = (views[0][0] + mirror(pf)) / 2, (views[0][1] + qf) / 2
    if name == "crop T-only":
        p, q = predict_transposed(refiner, img, at, kinds)
    if name == "crop tta-T qw":  # weighted by each view's learned quality
        w = np.stack([v[1] for v in views]) + 1e-6
        p = (np.stack([v[0] for v in views]) * w[..., None]).sum(0) / w.sum(0)[:, None]
    if "agree" in name:  # average only where the views agree, else the plain crop
        agree_px = float(name.rsplit(" ", 1)[1])
        far = np.linalg.norm(views[0][0] - views[1][0], axis=1) > agree_px
        p[far], q[far] = views[0][0][far], views[0][1][far]
    if name == "crop x2":
        p, q = base(p)
    return p, q


def refine_variant(name: str, refiner, imgs, preds, shift: float = 2.0, fallback_px: float | None = None):
    """Every image's detections (score >= MIN_SCORE) with variant ``name``'s corners."""
    cfg = refiner.config
    out = []
    for img, dets in zip(imgs, preds):
        idx = [i for i, d in enumerate(dets) if d.score >= MIN_SCORE]
        new = list(dets)
        if idx:
            sub = [dets[i] for i in idx]
            coarse, ok = _eligible(refiner, img, sub)
            di, ki = np.nonzero(ok)
            corners, quality = coarse.copy(), np.zeros(coarse.shape[:2])
            if len(di):
                p, q = variant_predict(name, refiner, img, coarse[di, ki], ki, shift)
                move = np.linalg.norm(p - coarse[di, ki], axis=1)
                good = np.isfinite(move) & (move <= (fallback_px or cfg.max_shift_px)) & (q >= cfg.min_quality)
                corners[di[good], ki[good]] = p[good]
                quality[di[good], ki[good]] = np.clip(q[good], 1e-3, 1)
            for j, i in enumerate(idx):
                new[i] = sub[j].with_corners(corners[j], quality[j])
        out.append(new)
    return out


def signed_errors(preds, gts, conf: float = 0.25, min_iou: float = 0.5):
    """Matched corners as in :func:`gatepose.evaluation.oks.corner_errors`: rows of
    (dx, dy, kind, gate width px, image index), prediction - label."""
    from gatepose.boxes import box_iou_matrix

    rows = []
    for ii, (ps, gs) in enumerate(zip(preds, gts)):
        keep = sorted([p for p in ps if p.score >= conf], key=lambda p: -p.score)
        if not keep or not gs:
            continue
        iou = box_iou_matrix(np.array([g.box_xyxy for g in gs]), np.array([p.box_xyxy for p in keep]))
        claimed = np.zeros(len(gs), bool)
        for j, p in enumerate(keep):
            cand = np.where(claimed, -1.0, iou[:, j])
            i = int(cand.argmax())
            if cand[i] < min_iou:
                continue
            claimed[i] = True
            for k in range(4):
                if gs[i].visibility[k] > 0:
                    d = np.asarray(p.corners_px[k], float) - np.asarray(gs[i].corners_px[k], float)
                    rows.append((d[0], d[1], k, float(gs[i].box_xywh[2]), ii))
    return np.array(rows, float).reshape(-1, 5)


def shifted(preds, offset_by_kind: np.ndarray):
    """Detections minus a per-kind offset (4, 2) on every corner."""
    return [[d.with_corners(np.asarray(d.corners_px, float) - offset_by_kind, d.corner_quality) for d in ds]
            for ds in preds]


def score(preds, gts) -> dict:
    from gatepose.evaluation.oks import corner_errors, evaluate_keypoints

    k = evaluate_keypoints(preds, gts, SIGMA)
    ce = corner_errors(preds, gts)
    return {"pose_map50_95": k.map50_95, "pose_map50": k.map50, "corner_median_px": ce["median_px"],
            "corner_p90_px": ce["p90_px"], "corner_mean_px": ce["mean_px"], "n_matched": ce["n_matched"]}


def diagnose(err: np.ndarray, widths: np.ndarray) -> dict:
    """Mean / median signed error per corner kind, per gate-width tercile and image width."""
    from gatepose.gate import CORNER_NAMES

    def stats(e):
        return {"n": int(len(e)), "mean_dxdy": e[:, :2].mean(0).round(3).tolist() if len(e) else None,
                "median_dxdy": np.median(e[:, :2], 0).round(3).tolist() if len(e) else None,
                "median_px": float(np.median(np.hypot(e[:, 0], e[:, 1]))) if len(e) else None}

    out = {"all": stats(err), "kind": {n: stats(err[err[:, 2] == k]) for k, n in enumerate(CORNER_NAMES)}}
    edges = np.percentile(err[:, 3], [33.3, 66.7]) if len(err) else [0, 0]
    bins = np.digitize(err[:, 3], edges)
    out["gate_width"] = {f"{lo:.0f}-{hi:.0f}px": stats(err[bins == b])
                         for b, (lo, hi) in enumerate(zip([0, *edges], [*edges, np.inf]))}
    iw = widths[err[:, 4].astype(int)] if len(err) else np.zeros(0)
    out["image_width"] = {str(int(w)): stats(err[iw == w]) for w in np.unique(iw)}
    return out


class MeanBackend:
    """Several crop models' backends as one: the mean of their outputs (u, v, spread,
    quality in crop pixels, so the mean of the corners they place: an ensemble)."""

    def __init__(self, backends):
        self.backends = list(backends)

    def run(self, x):
        return np.mean([np.asarray(b.run(x)) for b in self.backends], axis=0)


def crop_refiner(crop: Path, threads: int, config=None):
    """A CropRefiner for ``crop``, or for ``a.onnx,b.onnx,...`` an ensemble of them (mean output)."""
    from gatepose.runtime.refine.crop import CropRefiner

    paths = str(crop).split(",")
    refiner = CropRefiner(paths[0], threads=threads, config=config)
    if len(paths) > 1:
        refiner.backend = MeanBackend([refiner.backend] + [CropRefiner(p, threads=threads).backend
                                                           for p in paths[1:]])
    return refiner


def run_case(name: str, data: Path, detector: Path, crop: Path, args) -> dict:
    from gatepose.camera import Camera
    from gatepose.runtime.refine.crop import CropRefineConfig
    from gatepose.runtime.refine.modes import make_refiner

    paths, imgs, preds, gts = load_case(data, detector, args.threads)
    refiner = crop_refiner(crop, args.threads)
    rows = {"none": score(preds, gts)}
    variants = {}
    quick = ("crop", "crop tta-T", "crop tta-T agree 2")
    for v in quick if args.quick else ("crop", "crop tta-flipLR", "crop dither 0,0;1,0", "crop dither 0,0;1,1",
              "crop dither 0,0;1,0;0,1;1,1", "crop dither 0,0;2,0;0,2;2,2", "crop dither 0,0;-1,0;1,0;0,-1;0,1",
              "crop tta-T", "crop T-only", "crop tta-T qw", "crop tta-T agree 1", "crop tta-T agree 2", "crop tta-T agree 4", "crop tta-shift",
              "crop tta-T+shift", "crop x2"):
        variants[v] = refine_variant(v, refiner, imgs, preds, shift=args.shift)
        rows[v] = score(variants[v], gts)
    for tta in (4,) if args.quick else (2, 4):  # the runtime's CropRefineConfig.tta
        r = crop_refiner(crop, args.threads, CropRefineConfig(tta=tta))
        rows[f"crop tta={tta}"] = score(refine_variant("crop", r, imgs, preds), gts)
    for k in () if args.quick else args.fallback:
        rows[f"crop fallback {k:g}px"] = score(refine_variant("crop", refiner, imgs, preds, fallback_px=k), gts)
    edge_rows, by_size = [], {}
    for img, dets in zip(imgs, preds) if "," not in str(crop) and not args.quick else ():  # one model
        h, w = img.shape[:2]
        if (w, h) not in by_size:  # one refiner (one crop-model session) per image size
            by_size[w, h] = make_refiner("crop+edge", Camera.pixel(w, h), crop_model=crop, threads=args.threads)
        ref = by_size[w, h]
        idx = [i for i, d in enumerate(dets) if d.score >= MIN_SCORE]
        new = list(dets)
        for i, d in zip(idx, ref(img, [dets[i] for i in idx])):
            new[i] = d
        edge_rows.append(new)
    if edge_rows:
        rows["crop+edge"] = score(edge_rows, gts)
    widths = np.array([im.shape[1] for im in imgs])
    diag = {}
    for v in ("none", "crop") if args.quick else ("none", "crop", "crop tta-T+shift"):
        err = signed_errors(preds if v == "none" else variants[v], gts)
        diag[v] = diagnose(err, widths)
        if v == "crop":
            off = np.array([err[err[:, 2] == k, :2].mean(0) for k in range(4)])
            rows["crop - mean offset (oracle)"] = score(shifted(variants[v], off), gts)
            rows["crop - mean offset (oracle)"]["offset_by_kind"] = off.round(3).tolist()
            med = np.array([np.median(err[err[:, 2] == k, :2], 0) for k in range(4)])
            rows["crop - median offset (oracle)"] = score(shifted(variants[v], med), gts)
            rows["crop - median offset (oracle)"]["offset_by_kind"] = med.round(3).tolist()
            glob = np.tile(np.median(err[:, :2], 0), (4, 1))
            rows["crop - global median offset (oracle)"] = score(shifted(variants[v], glob), gts)
    return {"name": name, "data": str(data), "detector": str(detector), "crop_model": str(crop),
            "n_images": len(paths), "n_gt": sum(len(g) for g in gts), "rows": rows, "signed_errors": diag}


def print_case(c: dict) -> None:
    print(f"\n### {c['name']} ({c['n_images']} images, {c['n_gt']} gates)\n")
    print("| variant | mAP50-95 @0.025 | mAP50 | corner median / p90 / mean (px) | matched |\n|---|---|---|---|---|")
    for v, m in c["rows"].items():
        print(f"| {v} | {100 * m['pose_map50_95']:.1f} | {100 * m['pose_map50']:.1f} | {m['corner_median_px']:.2f} / "
              f"{m['corner_p90_px']:.2f} / {m['corner_mean_px']:.2f} | {m['n_matched']} |")
    for v, d in c["signed_errors"].items():
        print(f"\nsigned error (pred - label) of `{v}`: all {d['all']}")
        for group in ("kind", "gate_width", "image_width"):
            for k, s in d[group].items():
                print(f"  {group} {k}: n {s['n']} mean {s['mean_dxdy']} median {s['median_dxdy']} |e| {s['median_px']}")


def main(argv: list[str] | None = None) -> int:
    from gatepose.evaluation.speed import machine_label

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--case", nargs=4, action="append", required=True, metavar=("NAME", "DATA", "DETECTOR", "CROP"))
    ap.add_argument("--shift", type=float, default=2.0, help="tta-shift offset (px, each axis)")
    ap.add_argument("--fallback", type=float, nargs="*", default=[4.0, 8.0])
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--quick", action="store_true",
                    help="only none, crop, crop tta-T (+ agree 2), crop tta=4 and the oracle offsets")
    ap.add_argument("--out", default=str(ROOT / "runs" / "bench" / "real_corners.json"))
    args = ap.parse_args(argv)
    cases = []
    for name, data, det, crop in args.case:
        if not Path(data).is_file():
            print(f"{name}: {data} not found (the shared real images are not here): skipped")
            continue
        cases.append(run_case(name, Path(data), Path(det), Path(crop), args))
        print_case(cases[-1])
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps({"machine": machine_label(), "shift_px": args.shift, "cases": cases}, indent=2))
    print(f"\nmachine: {machine_label()}; wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
