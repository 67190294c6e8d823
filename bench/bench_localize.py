"""Time the localiser: one frame's matching + ESKF update, and one IMU propagation step.

A simulated ellipse flight without images (labels projected through the true camera,
the simulator's IMU; ``tests/localization/helpers.py``), so it needs no data. Prints the
per-frame update time (wall: mean, median, p99, ms; and the process' CPU time, which the
other jobs on a shared machine do not inflate) over frames with gates and the IMU step
(µs), and writes ``runs/bench/localize.json``.

    .venv/bin/python bench/bench_localize.py [--seconds 6]
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))
sys.path.insert(0, str(ROOT))
os.environ.setdefault("OMP_NUM_THREADS", "1")


def main(argv: list[str] | None = None) -> int:
    import numpy as np

    from gatepose.evaluation.speed import machine_label
    from gatepose.localization.flight import make_localizer
    from gatepose.synth.imu import ImuNoise
    from tests.localization.helpers import sim_flight

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=6.0, help="flight length (s)")
    ap.add_argument("--out", default=str(ROOT / "runs" / "bench" / "localize.json"))
    args = ap.parse_args(argv)
    f = sim_flight(start_s=1.0, duration_s=args.seconds, noise=ImuNoise(), seed=1)
    loc = make_localizer(f.gate_map, f.camera, f.T_b_c, f.gate_model)
    loc.initialize(0.0, f.T_w_b[0], f.velocity[0])
    loc.update(0.0, f.detections[0])  # warm-up: first calls import SciPy
    ms, cpu, i = [], [], 0
    t_prop = 0.0
    n_prop = 0
    for k in range(1, len(f.t_s)):
        while i < len(f.imu.t_s) and f.imu.t_s[i] <= f.t_s[k]:
            tic = time.perf_counter()
            loc.add_imu(float(f.imu.t_s[i]), f.imu.accel_b[i], f.imu.gyro_b[i])
            t_prop += time.perf_counter() - tic
            n_prop += 1
            i += 1
        c0 = time.process_time()
        rep = loc.update(float(f.t_s[k]), f.detections[k])
        if rep.matched:
            ms.append(rep.update_ms)
            cpu.append(time.process_time() - c0)
    ms = np.array(ms)
    out = {"frames_with_gates": int(len(ms)), "update_ms_mean": float(ms.mean()),
           "update_ms_median": float(np.median(ms)), "update_ms_p99": float(np.percentile(ms, 99)),
           "update_cpu_ms_mean": 1e3 * float(np.mean(cpu)),  # CPU time: what other jobs' load does not inflate
           "imu_step_us": 1e6 * t_prop / max(n_prop, 1), "load_average_1min": os.getloadavg()[0],
           "machine": machine_label()}
    print(json.dumps(out, indent=2))
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(out, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
