"""Replay one flight's pipeline poses through TrackMapper settings (the docs/mapping.md table).

Runs detection + refinement + PnP over every frame once (cached in ``runs/bench/replay/``),
then feeds the same poses to each ``init_hits / min_hits`` setting and prints the mean map
error over updates (the thesis' metric, ``MapErrorTracker``), the final map and spurious gates.

Usage::

    .venv/bin/python bench/bench_mapper_replay.py flight-03 --model models/gatepose-yolov8n-pose_224.onnx --refine crop
    .venv/bin/python bench/bench_mapper_replay.py flight-03 --labels     # the Label baseline
"""

from __future__ import annotations

import argparse
import pickle
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))

SETTINGS = [(5, 3), (5, 5), (7, 7), (10, 10), (15, 15), (10, 5)]  # (init_hits, min_hits)


def main(argv: list[str] | None = None) -> int:
    import cv2
    import numpy as np

    from gatepose.dataset.tii import camera_for_flight, gate_poses, load_T_b_c, read_flight
    from gatepose.evaluation.map_error import MapErrorTracker
    from gatepose.evaluation.refine_report import find_test_flights
    from gatepose.evaluation.speed import machine_label
    from gatepose.gate import GateModel
    from gatepose.mapping.track import TrackMapper, TrackMapperConfig
    from gatepose.runtime.pipeline import FramePipeline, labels_to_detections

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("flight", help="flight name prefix, e.g. flight-03")
    ap.add_argument("--benchmark", default=str(ROOT / "data" / "benchmark"))
    ap.add_argument("--model", default=str(ROOT / "models" / "gatepose-yolov8n-pose_224.onnx"))
    ap.add_argument("--labels", action="store_true", help="the flight's labels instead of the model")
    ap.add_argument("--refine", default="crop")
    args = ap.parse_args(argv)
    found = find_test_flights(args.benchmark, [args.flight])
    if not found:
        print(f"no flight {args.flight} under {args.benchmark}", file=sys.stderr)
        return 2
    fd = found[0]
    fl = read_flight(fd, read_labels=args.labels)
    source = "labels" if args.labels else f"{Path(args.model).stem}-{args.refine}"
    cache = ROOT / "runs" / "bench" / "replay" / f"{fl.name}-{source}.pkl"
    if cache.exists():
        seq = pickle.loads(cache.read_bytes())
    else:
        from gatepose.runtime.detector import GateDetector

        det = None if args.labels else GateDetector(args.model)
        pipe = FramePipeline(det, camera_for_flight(fl.name), GateModel(), load_T_b_c(flight_name=fl.name), None,
                             refine="none" if args.labels else args.refine)
        seq = []
        for r in range(len(fl)):
            if not fl.valid[r] or (args.labels and fl.labels[r] is None):
                continue
            if args.labels:
                _, poses = pipe.estimate_poses(labels_to_detections(fl.labels[r]), None)
            else:
                img = cv2.imread(str(fl.image_paths[r]))
                _, poses = pipe.estimate_poses(det.detect(img), img)
            seq.append((pipe.camera_pose(fl.T_w_b[r]), poses))
        cache.parent.mkdir(parents=True, exist_ok=True)
        tmp = cache.with_suffix(".tmp")
        tmp.write_bytes(pickle.dumps(seq))
        tmp.replace(cache)
    T_true = gate_poses(fl)
    print(f"{fl.name}, {source}, {machine_label()}")
    print("| init_hits / min_hits | mean +- std over updates (cm) | final (cm) | spurious |\n| --- | --- | --- | --- |")
    for init, min_hits in SETTINGS:
        m = TrackMapper(TrackMapperConfig(init_hits=init, min_hits=min_hits))
        tr = MapErrorTracker(T_true, fl.gate_ids)
        for T_w_c, poses in seq:
            m.update(T_w_c, poses)
            if any(p.ok for p in poses):
                tr.record(m.gates)
        gates, spurious, _ = tr.finalize(m.gates)
        mean, std, _ = tr.pooled()
        final = np.nanmean([g.final_t_cm for g in gates if g.matched])
        print(f"| {init} / {min_hits} | {mean:.1f} +- {std:.1f} | {final:.1f} | {spurious} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
