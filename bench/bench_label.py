"""Benchmark: projection labels for a 3,000-frame, 4-gate flight (issue 2: must take < 2 s).

Measures, on the synthetic flight of ``tests/factories.make_flight`` (one lap of an
ellipse through 4 gates, the real ellipse calibration and extrinsics):

- ``project_labels``: the vectorised projection + 3D occlusion + boxes + GateLabel objects
  (the figure the issue's 2 s limit applies to);
- ``label_flight``: the whole job from disk: read the CSV, project, write 3,000 TXT files
  and the COCO JSON.

Usage: ``.venv/bin/python bench/bench_label.py [--frames 3000] [--gates 4] [--repeat 5]``.
Prints a table and writes ``runs/bench/label.json``.
"""

from __future__ import annotations

import argparse
import json
import platform
import statistics
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def main(argv: list[str] | None = None) -> int:
    from gatepose.evaluation.speed import machine_label

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=3000)
    ap.add_argument("--gates", type=int, default=4)
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--out", default=str(ROOT / "runs" / "bench" / "label.json"))
    args = ap.parse_args(argv)

    import numpy as np

    from gatepose.dataset.tii import camera_for_flight, load_T_b_c
    from gatepose.labelling.flight_labels import label_flight
    from gatepose.labelling.projection import ProjectionConfig, project_labels
    from tests.factories import make_flight, make_flight_dir

    flight = make_flight(args.frames, n_gates=args.gates)
    cam = camera_for_flight(flight.name)
    T_b_c = load_T_b_c(flight_name=flight.name)
    gm = ProjectionConfig()
    project_labels(flight, cam, T_b_c, gm)  # warm-up (imports, caches)
    proj_s, proj_cpu = [], []
    for _ in range(args.repeat):
        t, c = time.perf_counter(), time.process_time()
        labels = project_labels(flight, cam, T_b_c, gm)
        proj_s.append(time.perf_counter() - t)
        proj_cpu.append(time.process_time() - c)
    n_labels = sum(len(x) for x in labels)
    vis = np.concatenate([lb.visibility for x in labels for lb in x]) if n_labels else np.zeros(0, int)

    job_s, job_cpu = [], []
    with tempfile.TemporaryDirectory() as tmp:
        d = make_flight_dir(tmp, n_frames=args.frames, n_gates=args.gates)
        for _ in range(max(1, args.repeat // 2)):
            t, c = time.perf_counter(), time.process_time()
            res = label_flight(d, overwrite=True)  # the repeats replace their own labels
            job_s.append(time.perf_counter() - t)
            job_cpu.append(time.process_time() - c)
    try:
        import os
        load = os.getloadavg()[0]
    except (AttributeError, OSError):
        load = float("nan")

    rows = [
        ("project_labels (in memory)", statistics.median(proj_s), min(proj_s), statistics.median(proj_cpu)),
        ("label_flight (CSV -> TXT + COCO)", statistics.median(job_s), min(job_s), statistics.median(job_cpu)),
    ]
    print(f"labelling {args.frames} frames x {args.gates} gates: {n_labels} gate labels, corners "
          f"v2={int(np.sum(vis == 2))} v1={int(np.sum(vis == 1))} v0={int(np.sum(vis == 0))}; "
          f"load average {load:.1f}")
    print(f"{'step':36s} {'median s':>9s} {'min s':>9s} {'cpu s':>9s} {'frames/s':>10s}")
    for name, med, mn, cpu in rows:
        print(f"{name:36s} {med:9.3f} {mn:9.3f} {cpu:9.3f} {args.frames / med:10.0f}")
    limit_ok = statistics.median(proj_s) < 2.0
    print(f"issue 2 limit (< 2 s for project_labels): {'PASS' if limit_ok else 'FAIL'}")
    out = {
        "frames": args.frames, "gates": args.gates, "repeat": args.repeat, "gate_labels": n_labels,
        "corners": {"v2": int(np.sum(vis == 2)), "v1": int(np.sum(vis == 1)), "v0": int(np.sum(vis == 0))},
        "project_labels_s": {"median": statistics.median(proj_s), "min": min(proj_s), "all": proj_s,
                             "cpu_median": statistics.median(proj_cpu)},
        "label_flight_s": {"median": statistics.median(job_s), "min": min(job_s), "all": job_s,
                           "cpu_median": statistics.median(job_cpu), "projection_s": res.projection_seconds},
        "load_average_1min": load,
        "limit_s": 2.0, "pass": limit_ok,
        "machine": machine_label(), "python": platform.python_version(),
        "command": "python bench/bench_label.py " + " ".join(argv if argv is not None else sys.argv[1:]),
    }
    p = Path(args.out)
    p.parent.mkdir(parents=True, exist_ok=True)
    p.write_text(json.dumps(out, indent=2))
    print(f"wrote {p}")
    return 0 if limit_ok else 1


if __name__ == "__main__":
    sys.exit(main())
