"""``gatepose synth flight`` and ``gatepose synth benchmark``: simulated TII flights.

``gatepose synth flight --out DIR --trajectory ellipse|lemniscate --lighting high|medium|low
--blur high|normal --seed S [--duration S|full] [--speed-scale X] [--workers W]
[--scheduler ADDR] [--name NAME] [--no-errors | --errors YAML] [--labels-only]``

``gatepose synth benchmark --out DIR [--seed S] [--workers W] [--scheduler ADDR]
[--duration S|full] [--speed-scale X] [--config YAML] [--flights 6,9]``

Added to ``gatepose synth`` by :mod:`gatepose.cli.synth` through :func:`register_into`.
"""

from __future__ import annotations

from gatepose.cli._common import add_output_flags, emit, int_at_least
from gatepose.errors import ConfigError


def _duration(value: str | None):
    if value is None:
        return None
    if value == "full":
        return "full"
    try:
        d = float(value)
    except ValueError:
        raise ConfigError(f"--duration must be seconds or 'full', got {value!r}") from None
    if not d > 0:
        raise ConfigError(f"--duration must be positive, got {value!r}")
    return d


def _errors(args):
    """The flight's error sources: --errors YAML, --no-errors, or the defaults."""
    from gatepose.synth.errors import FlightErrors, load_flight_errors

    if args.errors is not None and args.no_errors:
        raise ConfigError("--errors and --no-errors exclude each other")
    if args.errors is not None:
        return load_flight_errors(args.errors)
    return FlightErrors.none() if args.no_errors else FlightErrors()


def _flight(args) -> int:
    from gatepose.synth.flight import FlightSimConfig, full_duration_s, simulate_flight

    d = _duration(args.duration)
    if d == "full":
        d = full_duration_s(args.trajectory)
    cfg = FlightSimConfig(trajectory=args.trajectory, lighting=args.lighting, blur=args.blur, seed=args.seed,
                          duration_s=d, speed_scale=args.speed_scale, start_s=args.start, name=args.name,
                          workers=args.workers, scheduler=args.scheduler,
                          errors=_errors(args),
                          render=not args.labels_only)
    from gatepose.atomic import ensure_writable_dir

    ensure_writable_dir(args.out)
    emit(simulate_flight(args.out, cfg), args)
    return 0


def _benchmark(args) -> int:
    from gatepose.synth.benchmark import generate_benchmark, load_benchmark_config

    flights = None
    if args.flights:
        try:
            flights = tuple(int(x) for x in args.flights.split(","))
        except ValueError:
            raise ConfigError(f"--flights must be comma-separated numbers 1..12, got {args.flights!r}") from None
    if args.workers < 1:
        raise ConfigError(f"--workers must be >= 1, got {args.workers}")
    if args.speed_scale is not None and not args.speed_scale > 0:
        raise ConfigError(f"--speed-scale must be positive, got {args.speed_scale}")
    config = load_benchmark_config(args.config, seed=args.seed, duration_s=_duration(args.duration),
                                   speed_scale=args.speed_scale, flights=flights)
    res = generate_benchmark(args.out, config, workers=args.workers, scheduler=args.scheduler)
    emit(res, args)
    return 0


def register_into(sub) -> None:
    """Add ``flight`` and ``benchmark`` to the ``synth`` sub-parsers ``sub``."""
    from gatepose.synth.flight import BLUR, LIGHTING
    from gatepose.synth.trajectories import TRAJECTORIES

    f = sub.add_parser(
        "flight", help="simulate one autonomous flight in the TII format",
        description="Fly the dataset's ellipse or lemniscate through the 4-gate track, render 120 Hz "
                    "frames through the real camera with physical motion blur, and write a TII flight "
                    "folder: JPEGs, labels (image truth) and CSVs (what the MoCap measured: noise, "
                    "dropouts, clock offset). Deterministic for --seed, resumable.")
    f.add_argument("--out", required=True, metavar="DIR", help="root folder (the flight goes in DIR/NAME)")
    f.add_argument("--trajectory", choices=TRAJECTORIES, default="ellipse")
    f.add_argument("--lighting", choices=LIGHTING, default="high")
    f.add_argument("--blur", choices=BLUR, default="normal")
    f.add_argument("--seed", type=int, default=0)
    f.add_argument("--duration", default=None, metavar="S",
                   help="flight length in s, or 'full' (thesis Table 3.1 per flight); default: two laps + hovers")
    f.add_argument("--speed-scale", type=float, default=1.0, metavar="X", help="multiply every speed")
    f.add_argument("--start", type=float, default=0.0, metavar="S", help="skip the first S seconds")
    f.add_argument("--workers", type=int_at_least(1), default=1)
    f.add_argument("--scheduler", default=None, metavar="ADDR", help="Dask scheduler address")
    f.add_argument("--name", default=None, help="flight name (default flight-sim-<trajectory>)")
    f.add_argument("--no-errors", action="store_true",
                   help="turn every error source off (labels == projection of the CSV)")
    f.add_argument("--errors", default=None, metavar="YAML",
                   help="error sources (FlightErrors fields, mocap: section; default: the built-in ones)")
    f.add_argument("--labels-only", action="store_true", help="write CSVs and labels, no images")
    add_output_flags(f)
    f.set_defaults(func=_flight)

    b = sub.add_parser(
        "benchmark", help="the 12 simulated autonomous flights of thesis Table 3.2",
        description="Write flights 01-06 (ellipse) and 07-12 (lemniscate) with Table 3.2's lighting "
                    "and blur under DIR/autonomous/ (test flights 06 and 09 first). Default length: "
                    "configs/benchmark.yaml (two laps per flight); --duration full for the real lengths.")
    b.add_argument("--out", required=True, metavar="DIR")
    b.add_argument("--seed", type=int, default=None)
    b.add_argument("--workers", type=int_at_least(1), default=1)
    b.add_argument("--scheduler", default=None, metavar="ADDR")
    b.add_argument("--duration", default=None, metavar="S", help="per-flight seconds or 'full'")
    b.add_argument("--speed-scale", type=float, default=None, metavar="X")
    b.add_argument("--config", default=None, metavar="YAML", help="benchmark config (default: built-in = configs/benchmark.yaml)")
    b.add_argument("--flights", default=None, metavar="LIST", help="only these flights, e.g. 6,9")
    add_output_flags(b)
    b.set_defaults(func=_benchmark)
