"""Why `gatepose localize` drops true detections: each one dropped, by category.

    python bench/bench_localize_drops.py --cache DIR --flights FLIGHT... [--single-corner] [--out JSON]

One pass of :func:`gatepose.app.localize.localize_flight` per flight (the MoCap map, the
built-in camera, the shipped detector + crop refinement, replayed from ``--cache`` as
``bench_localize.py --cache`` keeps it) with ``match_detections`` wrapped to record each
frame's detections, predicted gates, slack and matches. A detection is true when a label
box overlaps it with IoU >= 0.5 (as ``localize``'s own kept/dropped counts). Each true one
dropped falls in the first category that fits:

- ``under the score gate``: score < ``MatchConfig.min_score``;
- ``few corners: duplicate``: < ``min_corners`` usable corners, and its box overlaps a kept
  detection's (IoU >= 0.3: the detector's second box of one gate);
- ``few corners: border rule``: >= ``min_corners`` confident corners, but corners within
  ``border_px`` of the border are not used (``cut corner right``: of those, detections with
  a cut corner within 6 px of a visible label corner);
- ``few corners: low confidence``;
- ``duplicate``: its box overlaps a kept detection's (IoU >= 0.3);
- ``one corner in the lens model``: its gate (the predicted gate with a projected corner
  nearest one of its usable corners) has fewer than ``min_corners`` corners projected
  (the rest beyond the lens polynomial's monotonic radius);
- ``gate taken``: that gate is matched to another detection;
- ``beyond the limit``: its cost to that gate is over ``max(max_px + slack, max_rel * side)``;
- ``assignment``: the one-to-one pairing gave the gate to no one or it another gate.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections import Counter
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))
sys.path.insert(0, str(ROOT / "bench"))


def _record(flight: Path, cache: Path | None, lcfg) -> tuple[list, dict]:
    """``(frames, tracking)``: per updated frame ``(t, detections, match inputs, matches)``."""
    import gatepose.localization.localizer as L
    from bench_localize import MODEL, ReplayDetector
    from gatepose.app.localize import LocalizeOptions, localize_flight
    from gatepose.runtime.config import DetectorConfig, PipelineConfig, RefinementConfig

    frames, cur = [], {}
    match, update = L.match_detections, L.GateLocalizer.update

    def rec_match(det_px, det_vis, pred_px, pred_ok, mc, slack):
        out = match(det_px, det_vis, pred_px, pred_ok, mc, slack)
        cur.update(det_px=det_px, det_vis=det_vis, pred_px=pred_px, pred_ok=pred_ok, slack=float(slack),
                   matches=[(m.det, m.gate) for m in out])
        return out

    def rec_update(self, t_s, detections, refine=None, image=None):
        cur.clear()
        rep = update(self, t_s, detections, refine, image)
        if "det_px" in cur:
            frames.append(dict(cur, t=float(t_s), dets=list(detections)))
        return rep

    config = PipelineConfig(detector=DetectorConfig(threads=1), refine=RefinementConfig(mode="crop"))
    det = ReplayDetector(config.detector.make_detector(MODEL),
                         None if cache is None else cache / f"detections-{flight.name}.pkl")
    L.match_detections, L.GateLocalizer.update = rec_match, rec_update
    try:
        res = localize_flight(flight, config, model=det, options=LocalizeOptions(map="mocap", localizer=lcfg))
    finally:
        L.match_detections, L.GateLocalizer.update = match, update
    det.save()
    return frames, dict(res.tracking, ape_rms_m=res.rows[0]["ape_rms_m"])


def _limits(pred_px: np.ndarray, pred_ok: np.ndarray, slack: float, mc) -> np.ndarray:
    """Each gate's match limit (px), as :func:`match_detections` sets it."""
    from gatepose.localization.matching import _PREV

    edge = pred_px - pred_px[:, _PREV]
    side = np.where(pred_ok.all(axis=1), np.sqrt(np.einsum("gki,gki->gk", edge, edge)).mean(axis=-1), 0.0)
    return np.maximum(mc.max_px + slack, mc.max_rel * side)


def _category(j: int, f: dict, above: list, lab, mc, cost: np.ndarray, lim: np.ndarray) -> str:
    """The category (module docstring) of detection ``j`` (over the score gate, true, dropped)."""
    from gatepose.boxes import box_iou_matrix

    kept = {d: g for d, g in f["matches"]}
    vis, px, pred_px, pred_ok = f["det_vis"][j], f["det_px"][j], f["pred_px"], f["pred_ok"]
    dup = bool(kept) and box_iou_matrix(above[j].box_xyxy[None], np.array([above[i].box_xyxy for i in kept])).max() >= 0.3
    if vis.sum() < mc.min_corners:
        conf = np.asarray(above[j].corner_conf) >= mc.kpt_conf
        if dup:
            return "few corners: duplicate"
        if conf.sum() < mc.min_corners:
            return "few corners: low confidence"
        good = lab.corners_px[lab.visibility >= 2]
        right = any(len(good) and np.min(np.linalg.norm(good - px[q], axis=1)) < 6 for q in np.flatnonzero(conf & ~vis))
        return "few corners: border rule" + (" (cut corner right)" if right else "")
    if dup:
        return "duplicate"
    d = np.linalg.norm(px[vis][:, None, None] - pred_px[None], axis=-1)  # (n, G, 4), NaN: not projected
    d = np.where(np.isfinite(d), d, np.inf).min(axis=(0, 2))
    g = int(np.argmin(d))
    if pred_ok[g].sum() < mc.min_corners:
        return "one corner in the lens model"
    if g in kept.values():
        return "gate taken"
    if not cost[j, g] < lim[g]:
        return "beyond the limit"
    return "assignment"


def categorise(frames: list, labels: list, times_s: np.ndarray, mc) -> Counter:
    """Counts per category of the true detections dropped (and ``kept true`` / ``kept false`` /
    ``dropped false``) over the recorded frames."""
    from gatepose.boxes import box_iou_matrix
    from gatepose.localization.matching import _pair_costs

    out = Counter()
    for f in frames:
        labs = labels[int(np.argmin(np.abs(times_s - f["t"])))] or []
        boxes = np.array([lab.box_xyxy for lab in labs]).reshape(-1, 4)
        above = [d for d in f["dets"] if d.score >= mc.min_score]
        cost, _ = _pair_costs(f["det_px"], f["det_vis"], f["pred_px"], f["pred_ok"], mc.min_corners)
        lim = _limits(f["pred_px"], f["pred_ok"], f["slack"], mc)
        kept = {d for d, _ in f["matches"]}
        for d in f["dets"]:
            iou = box_iou_matrix(d.box_xyxy[None], boxes)[0] if len(boxes) else np.zeros(1)
            if d.score < mc.min_score:
                out["under the score gate" if iou.max() >= 0.5 else "dropped false"] += 1
                continue
            j = next(i for i, a in enumerate(above) if a is d)
            if iou.max() < 0.5:
                out["kept false" if j in kept else "dropped false"] += 1
            elif j in kept:
                out["kept true"] += 1
            else:
                out[_category(j, f, above, labs[int(np.argmax(iou))], mc, cost, lim)] += 1
    return out


def main(argv: list[str] | None = None) -> int:
    from gatepose.dataset.tii import read_flight
    from gatepose.localization.localizer import LocalizerConfig
    from gatepose.localization.matching import MatchConfig

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--flights", nargs="+", required=True, help="rendered flight folders (with labels)")
    ap.add_argument("--cache", metavar="DIR", help="the detector outputs bench_localize.py --cache keeps")
    ap.add_argument("--single-corner", action="store_true", help="MatchConfig.single_corner")
    ap.add_argument("--out", help="write the counts here (JSON)")
    args = ap.parse_args(argv)
    lcfg = LocalizerConfig(match=MatchConfig(single_corner=args.single_corner))
    result = {}
    for p in map(Path, args.flights):
        frames, tracking = _record(p, Path(args.cache) if args.cache else None, lcfg)
        fl = read_flight(p, read_labels=True)
        counts = categorise(frames, fl.labels, fl.times_s, lcfg.match)
        result[p.name] = {"tracking": tracking, "counts": dict(counts.most_common())}
        print(f"{p.name}: filter APE RMS {tracking['ape_rms_m']:.3f} m", flush=True)
        for k, v in counts.most_common():
            print(f"  {v:5d}  {k}")
    if args.out:
        Path(args.out).write_text(json.dumps(result, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
