"""Time crop models (``--refine crop``'s network) against each other: ONNX Runtime, one
batch of crops per run, interleaved rounds, best and median per model.

    .venv/bin/python bench/bench_crop_speed.py models/gatepose-corner-crop.onnx RUN/crop.onnx \
        [--batch 8] [--threads 1] [--rounds 5] [--runs 30] [--out runs/bench/crop_speed.json]

Prints a table (ms per batch) and writes the JSON.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))


def _session(path: str, threads: int):
    import onnxruntime as ort

    o = ort.SessionOptions()
    o.intra_op_num_threads, o.inter_op_num_threads = threads, 1
    o.add_session_config_entry("session.intra_op.allow_spinning", "0")  # as OrtBackend
    return ort.InferenceSession(path, o, providers=["CPUExecutionProvider"])


def bench(models: list[str], batch: int = 8, threads: int = 1, rounds: int = 5, runs: int = 30) -> dict:
    """``{model: {"best_ms", "median_ms", "rounds_ms"}}`` per batch of ``batch`` random crops."""
    import numpy as np

    from gatepose.evaluation.speed import machine_label

    sessions = {m: _session(m, threads) for m in models}
    feeds = {}
    for m, s in sessions.items():
        i = s.get_inputs()[0]
        shape = [batch] + [d if isinstance(d, int) else 64 for d in i.shape[1:]]
        feeds[m] = {i.name: np.random.default_rng(0).random(shape, dtype=np.float32)}
        s.run(None, feeds[m])  # warm-up
    times = {m: [] for m in models}
    for _ in range(rounds):  # interleaved: each round times every model once
        for m, s in sessions.items():
            t = time.perf_counter()
            for _ in range(runs):
                s.run(None, feeds[m])
            times[m].append((time.perf_counter() - t) / runs * 1e3)
    return {"machine": machine_label(), "batch": batch, "threads": threads,
            "models": {m: {"best_ms": min(v), "median_ms": float(np.median(v)), "rounds_ms": v}
                       for m, v in times.items()}}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("models", nargs="+", help="crop model ONNX files")
    ap.add_argument("--batch", type=int, default=8)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--runs", type=int, default=30)
    ap.add_argument("--out", default=str(ROOT / "runs" / "bench" / "crop_speed.json"))
    a = ap.parse_args(argv)
    res = bench(a.models, a.batch, a.threads, a.rounds, a.runs)
    print(f"{res['machine']}, batch {a.batch}, {a.threads} thread(s)\n\n| model | best ms | median ms |\n| --- | --- | --- |")
    for m, r in res["models"].items():
        print(f"| {m} | {r['best_ms']:.2f} | {r['median_ms']:.2f} |")
    Path(a.out).parent.mkdir(parents=True, exist_ok=True)
    Path(a.out).write_text(json.dumps(res, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
