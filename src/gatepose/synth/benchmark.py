"""The benchmark set: 12 simulated autonomous flights mirroring thesis Table 3.2.

Flights 01-06 fly the ellipse, 07-12 the lemniscate, each with the lighting and motion
blur of its real counterpart; they are written as ``<out>/autonomous/flight-NNa-<kind>/``
in the dataset's layout. Flights 06 (ellipse, low light, normal blur) and 09
(lemniscate, medium light, high blur) are the thesis' test flights: they are generated
first, so evaluation can start before the training flights are done.

Length (``configs/benchmark.yaml``): by default each flight is its trajectory's two laps
plus a short hover (ellipse ~9 s, lemniscate ~11 s: 14,760 frames in all), because the
full set (``duration_s: full``: Table 3.2's frame count per flight, 36,985 frames) takes
hours on a 2-core CPU. Every flight has its own seed (``seed * 100 + number``).
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path

from gatepose.errors import ConfigError

__all__ = ["TABLE_3_2", "TEST_FLIGHTS", "BenchmarkConfig", "BenchmarkResult", "benchmark_flights",
           "generate_benchmark", "load_benchmark_config"]

#: Thesis Table 3.2: flight number -> (trajectory, lighting, motion blur, autonomous images).
TABLE_3_2 = {
    1: ("ellipse", "high", "high", 2699), 2: ("ellipse", "high", "normal", 2944),
    3: ("ellipse", "medium", "high", 2903), 4: ("ellipse", "medium", "normal", 3494),
    5: ("ellipse", "low", "high", 2773), 6: ("ellipse", "low", "normal", 3040),
    7: ("lemniscate", "high", "high", 3692), 8: ("lemniscate", "high", "normal", 3651),
    9: ("lemniscate", "medium", "high", 3001), 10: ("lemniscate", "medium", "normal", 3314),
    11: ("lemniscate", "low", "high", 2668), 12: ("lemniscate", "low", "normal", 2806),
}
#: The thesis' test flights (06: ellipse low light; 09: lemniscate high blur).
TEST_FLIGHTS = (6, 9)


def flight_name(number: int) -> str:
    """Dataset name of benchmark flight ``number`` (1..12), e.g. ``flight-06a-ellipse``."""
    return f"flight-{number:02d}a-{TABLE_3_2[number][0]}"


@dataclass(frozen=True)
class BenchmarkConfig:
    """How the benchmark flights are made (``configs/benchmark.yaml`` holds the defaults).

    Attributes:
        seed: base seed (flight n uses ``seed * 100 + n``).
        duration_s: per-flight length (s); None = two laps plus ``hover_s``; "full" =
            Table 3.2's frame count of the real flight / 120 Hz.
        hover_s: hover before and after the laps when ``duration_s`` is None.
        speed_scale: multiplies every speed.
        flights: which flight numbers (default all 12, test flights first).
        vary_path: each flight's tracking wobble drawn from its seed (default False:
            the flights of one trajectory share one path, as the generated default set).
        supersample, max_subframes, px_per_subframe, jpeg_quality, chunk: rendering
            (see :class:`gatepose.synth.flight.FlightSimConfig`).
    """

    seed: int = 0
    duration_s: float | str | None = None
    hover_s: float = 0.5
    speed_scale: float = 1.0
    flights: tuple = (6, 9, 1, 2, 3, 4, 5, 7, 8, 10, 11, 12)
    vary_path: bool = False
    supersample: int = 1
    max_subframes: int = 4
    px_per_subframe: float = 4.0
    jpeg_quality: int = 90
    chunk: int = 16

    def __post_init__(self) -> None:
        d = self.duration_s
        if not (d is None or d == "full" or (isinstance(d, (int, float)) and d > 0)):
            raise ConfigError(f"benchmark duration_s must be a positive number, 'full' or null, got {d!r}")
        bad = [f for f in self.flights if f not in TABLE_3_2]
        if bad:
            raise ConfigError(f"benchmark flights must be in 1..12, got {bad}")
        object.__setattr__(self, "flights", tuple(int(f) for f in self.flights))


def load_benchmark_config(path: str | Path | None = None, **overrides) -> BenchmarkConfig:
    """A :class:`BenchmarkConfig` from a YAML file (keys = field names), then ``overrides``
    (None values ignored). ConfigError names the file and the unknown or bad field."""
    values: dict = {}
    if path is not None:
        import yaml

        p = Path(path)
        if not p.exists():
            raise ConfigError(f"{p}: benchmark config not found")
        try:
            data = yaml.safe_load(p.read_text(encoding="utf-8")) or {}
        except yaml.YAMLError as e:
            raise ConfigError(f"{p}: invalid YAML ({e})") from None
        if not isinstance(data, dict):
            raise ConfigError(f"{p}: expected a mapping of benchmark settings")
        known = {f.name for f in fields(BenchmarkConfig)}
        for k, v in data.items():
            if k not in known:
                raise ConfigError(f"{p}: unknown field '{k}' (known: {', '.join(sorted(known))})")
            values[k] = tuple(v) if k == "flights" else v
    values.update({k: v for k, v in overrides.items() if v is not None})
    try:
        return BenchmarkConfig(**values)
    except TypeError as e:
        raise ConfigError(f"{path or 'benchmark config'}: {e}") from None


def benchmark_flights(config: BenchmarkConfig, workers: int = 1, scheduler=None, progress: bool = True) -> list:
    """The :class:`FlightSimConfig` of every benchmark flight, in generation order."""
    from gatepose.synth.flight import FRAME_RATE_HZ, FlightSimConfig

    out = []
    for n in config.flights:
        kind, lighting, blur, images = TABLE_3_2[n]
        d = config.duration_s
        duration = images / FRAME_RATE_HZ if d == "full" else (None if d is None else float(d))
        out.append(FlightSimConfig(
            trajectory=kind, lighting=lighting, blur=blur, seed=int(config.seed) * 100 + n,
            duration_s=duration, hover_s=config.hover_s, speed_scale=config.speed_scale,
            vary_path=config.vary_path,
            name=flight_name(n), workers=workers, scheduler=scheduler, supersample=config.supersample,
            max_subframes=config.max_subframes, px_per_subframe=config.px_per_subframe,
            jpeg_quality=config.jpeg_quality, chunk=config.chunk, progress=progress))
    return out


@dataclass
class BenchmarkResult:
    """What :func:`generate_benchmark` wrote: one :class:`FlightSimResult` per flight."""

    out_dir: Path
    flights: list = field(default_factory=list)
    test_flights: tuple = tuple(flight_name(n) for n in TEST_FLIGHTS)
    seconds: float = 0.0

    @property
    def frames(self) -> int:
        return sum(f.frames for f in self.flights)

    def to_dict(self) -> dict:
        return {"out_dir": str(self.out_dir), "frames": self.frames, "test_flights": list(self.test_flights),
                "seconds": self.seconds, "flights": [f.to_dict() for f in self.flights]}

    def summary(self) -> str:
        lines = [f"benchmark: {len(self.flights)} flights, {self.frames} frames in {self.out_dir} "
                 f"(test flights: {', '.join(self.test_flights)}) [{self.seconds:.0f} s]"]
        lines += ["  " + f.summary() for f in self.flights]
        return "\n".join(lines)


def generate_benchmark(out_root: str | Path, config: BenchmarkConfig | str | Path | None = None,
                       workers: int = 1, scheduler=None, progress: bool = True) -> BenchmarkResult:
    """Write the benchmark flights under ``out_root/autonomous/``.

    Args:
        out_root: the data root (``<out_root>/autonomous/flight-NNa-<kind>/``).
        config: a :class:`BenchmarkConfig` or the path of its YAML (default
            ``BenchmarkConfig()``, equal to ``configs/benchmark.yaml``); overrides of a
            YAML's seed, duration, speed or flights: :func:`load_benchmark_config`.
        workers/scheduler: parallel rendering.

    Resumable: re-running skips the frames already written.
    """
    from gatepose.synth.flight import simulate_flight

    t0 = time.perf_counter()
    cfg = config if isinstance(config, BenchmarkConfig) else load_benchmark_config(config)
    root = Path(out_root) / "autonomous"
    root.mkdir(parents=True, exist_ok=True)
    res = BenchmarkResult(out_dir=root)
    for fc in benchmark_flights(cfg, workers=workers, scheduler=scheduler, progress=progress):
        res.flights.append(simulate_flight(root, fc))
    res.seconds = time.perf_counter() - t0
    _write_manifest(root, cfg, res)
    return res


def _write_manifest(root: Path, cfg: BenchmarkConfig, res: BenchmarkResult) -> None:
    import json

    from gatepose.dataset.labels import atomic_write_text

    data = {"config": asdict(cfg), "test_flights": list(res.test_flights),
            "flights": {f.name: {"frames": f.frames, "duration_s": f.duration_s,
                                 "top_speed_m_s": f.top_speed_m_s, "config": f.config} for f in res.flights}}
    atomic_write_text(root / "benchmark.json", json.dumps(data, indent=2, default=str) + "\n")
