"""``gatepose demo``: simulate a short test flight, detect, PnP, map with both mappers, report.

The application layer: the one place that combines the simulator (:mod:`gatepose.synth`)
with the runtime, the mappers and the evaluation.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from pathlib import Path

from gatepose.errors import ConfigError, InputError
from gatepose.evaluation.report import find_models

__all__ = ["DemoResult", "DemoOptions", "run_demo", "default_model", "simulate_demo_flight", "DEMO_FLIGHT"]


@dataclass
class DemoResult:
    """``gatepose demo``: the flight used, the detector (or labels), both mappers' results."""

    flight_dir: str
    source: str
    results: list = field(default_factory=list)
    out_dir: str = ""
    seconds: float = 0.0
    notes: list = field(default_factory=list)
    files: dict = field(default_factory=dict)

    def to_dict(self) -> dict:
        d = dict(self.__dict__)
        d["results"] = [r.to_dict() for r in self.results]
        return d

    def summary(self) -> str:
        parts = [f"gatepose demo: flight {self.flight_dir}, {self.source}"]
        parts += [f"note: {n}" for n in self.notes]
        parts += ["", *(r.to_markdown() + "\n" for r in self.results)]
        parts += [f"wrote {k}: {v}" for k, v in self.files.items()]
        parts.append(f"done in {self.seconds:.1f} s")
        return "\n".join(parts)


def default_model(models_dir: str | Path | None = None) -> Path | None:
    """The default detector: the 224 (else the smallest) ``.onnx`` in ``models_dir``, else
    the shipped one (:func:`gatepose.runtime.metadata.shipped_model`); None if there is none."""
    from gatepose.runtime.metadata import DETECTOR_MODEL, shipped_model

    if models_dir is not None:
        found = find_models(Path(models_dir))
        return (found.get(224) or found[sorted(found)[0]]) if found else None
    try:
        return shipped_model(DETECTOR_MODEL)
    except InputError:
        return None


#: The demo flight: flight 06's conditions (ellipse, low light, normal blur). The fast
#: blur: one render per frame (``max_subframes=1``) with the whole exposure's image motion
#: as a line kernel along it, instead of several sub-frame renders averaged.
DEMO_FLIGHT = {"name": "flight-demo-ellipse", "trajectory": "ellipse", "lighting": "low",
               "blur": "normal", "max_subframes": 1, "write_500hz": False}


def simulate_demo_flight(out_root: Path, duration_s: float, seed: int, progress: bool = False,
                         **options) -> Path:
    """A short simulated test flight under ``out_root`` (:data:`DEMO_FLIGHT`, ``options``
    override it); its folder. An option that ``FlightSimConfig`` lacks is a ConfigError."""
    import dataclasses as dc

    try:
        from gatepose.synth.flight import FlightSimConfig, simulate_flight
    except ImportError as e:
        raise InputError(f"the flight simulator is not available ({e}); pass --flight DIR") from None
    wanted = {**DEMO_FLIGHT, "duration_s": duration_s, "seed": seed, "progress": progress, **options}
    unknown = sorted(set(wanted) - {f.name for f in dc.fields(FlightSimConfig)})
    if unknown:
        raise ConfigError(f"demo flight: unknown simulator option(s) {', '.join(unknown)}")
    return Path(simulate_flight(out_root, FlightSimConfig(**wanted)).flight_dir)


@dataclass(frozen=True)
class DemoOptions:
    """What ``gatepose demo`` runs on besides the pipeline settings.

    Attributes:
        flight_dir: a TII flight to use (None: simulate :data:`DEMO_FLIGHT` for ``duration_s``
            with ``seed`` into ``out_dir/flight``).
        model: the detector (None: the shipped default model, else the flight's labels).
        use_labels: map the flight's labels instead of detections (the Label baseline).
        max_frames, stride: which images to process.
        strip_frames: overlay images in ``detections.jpg`` (0: none).
    """

    flight_dir: str | Path | None = None
    model: str | Path | None = None
    use_labels: bool = False
    duration_s: float = 5.0
    seed: int = 0
    max_frames: int | None = None
    stride: int = 1
    strip_frames: int = 8


def run_demo(out_dir: str | Path = "runs/demo", config=None, options: DemoOptions | None = None,
             progress: bool = False) -> DemoResult:
    """The README's first command: flight -> detector -> PnP -> both mappers -> error table + files.

    With no arguments it simulates a short test flight (``duration_s``) into
    ``out_dir/flight``, runs the shipped default model (``models/*.onnx``; without one it
    falls back to the flight's labels, and says so) with ``config`` (a
    :class:`~gatepose.runtime.config.PipelineConfig`; default: crop refinement), maps with
    the paper and the track mapper and writes ``out_dir``: ``map.png`` (top view and side
    view of the map vs MoCap), ``detections.jpg`` (overlaid detections on frames with
    gates, the hardest ones among them), ``map_<mapper>.json/.md`` and ``demo.json``.
    """
    import time

    from gatepose.evaluation.map_error import MapOptions, map_flight_all
    from gatepose.runtime.config import PipelineConfig
    from gatepose.jsonio import write_json

    t0 = time.perf_counter()
    out = Path(out_dir)
    opt = options or DemoOptions()
    config = config or PipelineConfig()
    notes = []
    flight_dir, model, use_labels = opt.flight_dir, opt.model, opt.use_labels
    if flight_dir is None:
        flight_dir = simulate_demo_flight(out / "flight", opt.duration_s, opt.seed, progress)
    flight_dir = Path(flight_dir)
    if not use_labels and model is None:
        model = default_model()
        if model is None:
            use_labels = True
            config = replace(config, refine=replace(config.refine, mode="none"))  # the labels as they are
            notes.append("no shipped model (models/*.onnx) found: using the flight's labels (Label baseline)")
    source = "labels" if use_labels else f"model {model}"
    options = MapOptions(max_frames=opt.max_frames, stride=opt.stride, strip_frames=opt.strip_frames, out_dir=out)
    results = map_flight_all(flight_dir, config, model=None if use_labels else model, use_labels=use_labels,
                             mappers=("paper", "track"), options=options, progress=progress)
    res = DemoResult(str(flight_dir), source, results, str(out), 0.0, notes)
    res.files = dict(results[0].files)
    res.files.pop("json", None)
    res.files.pop("markdown", None)
    res.files["json"] = str(out / "demo.json")
    res.seconds = time.perf_counter() - t0
    write_json(out / "demo.json", res.to_dict())
    return res
