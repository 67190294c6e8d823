"""Benchmark: where the crop model's error on real images comes from (issue 13), inference only.

Two measurements on ``../shared/data/real/washington-ob-race`` (or any import of it):

- ``--masks SRC``: each labelled corner's x against its gate mask's inner side edge a few
  rows along the side (the mask is 255 on the frame; the edge is the frame -> opening
  transition nearest the label, at the half pixel between them), median per sequence
  (frames < / >= ``--split-frame``) and corner kind, gates >= 60 px wide. An independent
  reference for the labels: a labelling offset of one sequence against the other shows
  as a difference between the sequences' rows. Also the gates' median inner width /
  height per sequence (all labelled gates).
- ``--case NAME DATA CROP``: the crop model with every crop centred on the label itself
  (no detector: the error the model makes where its start is perfect) and at 2 / 8 px
  from it, on ``DATA``'s val split, by gate width (inner corners' x extent).

Usage::

    .venv/bin/python bench/bench_real_labels.py --masks ../shared/data/real/washington-ob-race \\
        [--case val0 DATA.yaml CROP.onnx ...] [--threads 1]

Prints tables and writes ``runs/bench/real_labels.json``.
"""

from __future__ import annotations

import argparse
import csv
import json
import re
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))

KINDS = ("tl", "tr", "br", "bl")
WIDTH_BINS = (0, 40, 60, 80, 120, 10000)


def _frame(name: str) -> int:
    return int(re.findall(r"\d+", Path(name).stem)[-1])


def inner_edge_x(mask_row: np.ndarray, x: float, left: bool, reach: int = 8) -> float | None:
    """The frame -> opening transition of a mask row nearest ``x`` (within ``reach`` px):
    for a left side the last frame pixel before the opening + 0.5, for a right side the
    first frame pixel after it - 0.5 (pixel centres at integers). None if there is none."""
    on = mask_row > 127
    W = len(on)
    x0 = int(round(x))
    cands = []
    for xx in range(max(x0 - reach, 1), min(x0 + reach, W - 2) + 1):
        if left and on[xx] and not on[xx + 1]:
            cands.append(xx + 0.5)
        if not left and on[xx] and not on[xx - 1]:
            cands.append(xx - 0.5)
    return min(cands, key=lambda e: abs(e - x)) if cands else None


def label_vs_mask(src: Path, split_frame: int, min_width: float = 60.0) -> dict:
    """Median (label x - mask inner edge x) per sequence part and corner kind."""
    import cv2

    out: dict = {}
    aspect: dict = {}  # inner width / height of every labelled gate (mean of opposite sides)
    for row in csv.reader(open(src / "corners.csv")):
        n = _frame(row[0])
        c = np.array(row[1:9], float).reshape(4, 2)
        part = f"frames < {split_frame}" if n < split_frame else f"frames >= {split_frame}"
        side = np.linalg.norm(c - np.roll(c, -1, axis=0), axis=1)  # tl-tr, tr-br, br-bl, bl-tl
        aspect.setdefault(part, []).append((side[0] + side[2]) / (side[1] + side[3]))
        mask = cv2.imread(str(src / f"mask_{n}.png"), cv2.IMREAD_GRAYSCALE)
        if mask is None or np.ptp(c[:, 0]) < min_width:
            continue
        for k in range(4):
            x, y = c[k]
            top, left = k in (0, 1), k in (0, 3)
            edges = [inner_edge_x(mask[yy], x, left) for dy in range(4, 10)
                     if 0 <= (yy := int(y + dy if top else y - dy)) < mask.shape[0]]
            edges = [e for e in edges if e is not None]
            if len(edges) >= 3:
                out.setdefault(part, {}).setdefault(KINDS[k], []).append(x - float(np.median(edges)))
    res = {p: {k: {"n": len(v), "median_px": float(np.median(v)), "mean_px": float(np.mean(v))}
               for k, v in kinds.items()} for p, kinds in sorted(out.items())}
    for p, v in aspect.items():
        res.setdefault(p, {})["aspect"] = {"n": len(v), "median": float(np.median(v))}
    return res


def label_centred(data: Path, crop: Path, threads: int, radii=(0, 2, 8), seed: int = 0) -> dict:
    """The crop model's error (px) with its crops centred on the labels (+ a radius in a
    random direction), per gate-width bin, on ``data``'s val split (visible corners)."""
    import cv2

    from gatepose.dataset.labels import read_labels
    from gatepose.dataset.yolo_yaml import dataset_images, label_path
    from gatepose.runtime.refine.crop import CropRefiner

    ref = CropRefiner(crop, threads=threads)
    rng = np.random.default_rng(seed)
    paths, _ = dataset_images(data, "val")
    rows = []  # (gate width, radius, error)
    for p in paths:
        img = cv2.imread(str(p))
        lp = label_path(p)
        if img is None or not lp.is_file():
            continue
        for lab in read_labels(lp, img.shape[1], img.shape[0]):
            c = np.asarray(lab.corners_px, float)
            w = float(np.ptp(c[:, 0]))
            for k in range(4):
                if int(lab.visibility[k]) < 2:
                    continue
                ang = rng.uniform(0, 2 * np.pi, len(radii))
                at = c[k] + np.asarray(radii, float)[:, None] * np.stack([np.cos(ang), np.sin(ang)], 1)
                pred, _, _ = ref.predict(img, at, np.full(len(radii), k))
                for r, e in zip(radii, np.linalg.norm(pred - c[k], axis=1)):
                    rows.append((w, r, float(e)))
    a = np.array(rows, float).reshape(-1, 3)
    out = {}
    for r in radii:
        for lo, hi in zip(WIDTH_BINS[:-1], WIDTH_BINS[1:]):
            m = (a[:, 1] == r) & (a[:, 0] >= lo) & (a[:, 0] < hi)
            if m.any():
                e = a[m, 2]
                out[f"r{r} w{lo}-{hi}"] = {"n": int(m.sum()), "median_px": float(np.median(e)),
                                          "p90_px": float(np.percentile(e, 90)), "frac_over_6px": float(np.mean(e > 6))}
        e = a[a[:, 1] == r, 2]
        out[f"r{r} all"] = {"n": int(len(e)), "median_px": float(np.median(e)), "p90_px": float(np.percentile(e, 90)),
                            "frac_over_6px": float(np.mean(e > 6))}
    return out


def main(argv: list[str] | None = None) -> int:
    from gatepose.evaluation.speed import machine_label

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--masks", help="the real-image folder (corners.csv, mask_N.png)")
    ap.add_argument("--split-frame", type=int, default=100, help="frames below / from it: the two sequences")
    ap.add_argument("--case", nargs=3, action="append", default=[], metavar=("NAME", "DATA", "CROP"))
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--out", default=str(ROOT / "runs" / "bench" / "real_labels.json"))
    args = ap.parse_args(argv)
    res: dict = {"machine": machine_label()}
    if args.masks and (Path(args.masks) / "corners.csv").is_file():
        res["label_minus_mask_edge_x"] = label_vs_mask(Path(args.masks), args.split_frame)
        print("| part | " + " | ".join(KINDS) + " |\n|---|---|---|---|---|")
        for part, kinds in res["label_minus_mask_edge_x"].items():
            print(f"| {part} | " + " | ".join(f"{kinds[k]['median_px']:+.2f} (n {kinds[k]['n']})" for k in KINDS
                                              if k in kinds) + " |")
        for part, kinds in res["label_minus_mask_edge_x"].items():
            a = kinds["aspect"]
            print(f"{part}: median inner width / height {a['median']:.2f} ({a['n']} gates)")
    elif args.masks:
        print(f"{args.masks}: no corners.csv (the shared real images are not here): skipped")
    for name, data, crop in args.case:
        if not Path(data).is_file():
            print(f"{name}: {data} not found: skipped")
            continue
        r = res.setdefault("label_centred", {})[name] = label_centred(Path(data), Path(crop), args.threads)
        print(f"\n{name} (crop centred on the label + r px):\n| bin | n | median | p90 | > 6 px |\n|---|---|---|---|---|")
        for k, m in r.items():
            print(f"| {k} | {m['n']} | {m['median_px']:.2f} | {m['p90_px']:.2f} | {100 * m['frac_over_6px']:.0f} % |")
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(res, indent=2))
    print(f"\nmachine: {res['machine']}; wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
