"""Run every benchmark of ``bench/`` (what ``make bench`` calls); each writes its JSON to runs/bench/.

    .venv/bin/python bench/run_all.py            # quick settings: a few minutes on 2 cores
    .venv/bin/python bench/run_all.py --full     # each benchmark's own defaults (the docs' tables)
    .venv/bin/python bench/run_all.py --only speed label
    .venv/bin/python bench/run_all.py --list

Each benchmark runs as its own process, so one that fails (or lacks an optional
dependency) does not stop the others; the exit status is non-zero when any failed.
Benchmarks that need the TII benchmark flights (``data/benchmark``) are skipped, with
the reason, when that folder is absent.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
BENCHMARK_DATA = ROOT / "data" / "benchmark"
#: The shared real images (never in the repository: see their README).
REAL_CSV = ROOT.parent / "shared" / "data" / "real" / "washington-ob-race" / "corners.csv"


@dataclass(frozen=True)
class Bench:
    name: str
    script: str
    quick: tuple[str, ...] = ()      # arguments for the quick run
    full: tuple[str, ...] = ()       # arguments for --full (the script's defaults otherwise)
    needs_benchmark: bool = False    # needs the TII flights under data/benchmark
    needs_real: bool = False         # needs the shared real images (REAL_CSV)
    full_only: bool = False          # too long for the quick run (tens of CPU minutes)


BENCHES = (
    Bench("label", "bench_label.py", quick=("--frames", "1000", "--repeat", "1")),
    Bench("speed", "bench_speed.py",
          quick=("--imgsz", "224", "--backend", "ort", "--max-frames", "60", "--warmup", "10")),
    Bench("refine-synthetic", "bench_refine.py", quick=("--synthetic",), full=("--synthetic",)),
    Bench("refine", "bench_refine.py", quick=("--max-frames", "60", "--no-map"), needs_benchmark=True),
    Bench("mapper-replay", "bench_mapper_replay.py", quick=("flight-06",), full=("flight-06",),
          needs_benchmark=True),
    Bench("synth-scenes", "bench_synth_scenes.py",
          quick=("--n", "6", "--workers", "1", "--supersample", "1", "--pinhole-scale", "1.0",
                 "--msaa", "4")),
    Bench("synth-flight", "bench_synth_flight.py",
          quick=("--seconds", "0.1", "--workers", "1", "--trajectories", "ellipse")),
    Bench("finetune", "bench_finetune.py", full=("--src", str(REAL_CSV), "--plot",
                                                 str(ROOT / "runs" / "bench" / "finetune-curve.png")),
          needs_real=True, full_only=True),
)


def run(bench: Bench, full: bool) -> tuple[str, float]:
    """Run one benchmark; returns (status, seconds)."""
    if bench.needs_benchmark and not BENCHMARK_DATA.is_dir():
        return f"skipped: {BENCHMARK_DATA} not found", 0.0
    if bench.needs_real and not REAL_CSV.is_file():
        return f"skipped: {REAL_CSV} not found", 0.0
    if bench.full_only and not full:
        return "skipped: --full only (tens of CPU minutes)", 0.0
    cmd = [sys.executable, str(ROOT / "bench" / bench.script), *(bench.full if full else bench.quick)]
    print(f"== {bench.name}: {' '.join(cmd[1:])}", flush=True)
    t0 = time.perf_counter()
    rc = subprocess.call(cmd, cwd=ROOT)
    return ("ok" if rc == 0 else f"failed (exit {rc})"), time.perf_counter() - t0


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--full", action="store_true", help="each benchmark's own defaults")
    ap.add_argument("--only", nargs="+", default=None, metavar="NAME", help="run only these")
    ap.add_argument("--list", action="store_true", help="list the benchmarks and exit")
    args = ap.parse_args(argv)
    names = [b.name for b in BENCHES]
    if args.list:
        print("\n".join(f"{b.name}: bench/{b.script}" for b in BENCHES))
        return 0
    unknown = sorted(set(args.only or ()) - set(names))
    if unknown:
        ap.error(f"unknown benchmark(s) {unknown}; choose from {names}")
    rows = [(b.name, *run(b, args.full)) for b in BENCHES if args.only is None or b.name in args.only]
    print("\n| benchmark | status | s |\n| --- | --- | --- |")
    for name, status, secs in rows:
        print(f"| {name} | {status} | {secs:.1f} |")
    return int(any(status.startswith("failed") for _, status, _ in rows))


if __name__ == "__main__":
    sys.exit(main())
