"""``gatepose demo``: simulate a short test flight, detect, PnP, map with both mappers, report.

The application layer: the one place that combines the simulator (:mod:`gatepose.synth`)
with the runtime, the mappers and the evaluation.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

from gatepose.errors import InputError
from gatepose.evaluation.report import find_models

__all__ = ["DemoResult", "run_demo", "default_model", "simulate_demo_flight"]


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
    """The shipped default detector: ``models/*.onnx`` (224 preferred), in ``models_dir``, the
    working directory or the source checkout; None if there is none."""
    cands = [Path(models_dir)] if models_dir else [Path("models"), Path(__file__).resolve().parents[3] / "models"]
    for d in cands:
        found = find_models(d)
        if found:
            return found.get(224) or found[sorted(found)[0]]
    return None


def simulate_demo_flight(out_root: Path, duration_s: float, seed: int, progress: bool = False) -> Path:
    """A short simulated test flight (H3's ``simulate_flight``) under ``out_root``; its folder."""
    import dataclasses as dc

    try:
        from gatepose.synth.flight import FlightSimConfig, simulate_flight
    except ImportError as e:
        raise InputError(f"the flight simulator is not available ({e}); pass --flight DIR") from None
    names = {f.name for f in dc.fields(FlightSimConfig)}
    # Flight 06's conditions (ellipse, low light, normal blur); the fast depth-warp blur.
    wanted = {"duration_s": duration_s, "seed": seed, "name": "flight-demo-ellipse", "trajectory": "ellipse",
              "lighting": "low", "blur": "normal", "blur_method": "warp", "write_500hz": False,
              "progress": progress}
    cfg = FlightSimConfig(**{k: v for k, v in wanted.items() if k in names})
    res = simulate_flight(out_root, cfg)
    for attr in ("flight_dir", "dir", "path"):
        p = getattr(res, attr, None)
        if p is not None:
            return Path(p)
    layout = getattr(res, "layout", None)
    if layout is not None:
        return Path(layout.dir)
    raise InputError(f"simulate_flight returned no flight folder ({type(res).__name__})")


def run_demo(out_dir: str | Path = "runs/demo", flight_dir: str | Path | None = None,
             model: str | Path | None = None, use_labels: bool = False, duration_s: float = 5.0,
             seed: int = 0, max_frames: int | None = None, stride: int = 1, imgsz: int | None = None,
             strip_frames: int = 8, progress: bool = False) -> DemoResult:
    """The README's first command: flight -> detector -> PnP -> both mappers -> error table + files.

    With no arguments it simulates a short test flight (``duration_s``) into
    ``out_dir/flight``, runs the shipped default model (``models/*.onnx``; without one it
    falls back to the flight's labels, and says so), maps with the paper and the track
    mapper and writes ``out_dir``: ``map.png`` (top-down map vs MoCap), ``detections.jpg``
    (an image strip of overlaid detections), ``map_<mapper>.json/.md`` and ``demo.json``.
    """
    import time

    from gatepose.atomic import atomic_write_bytes
    from gatepose.evaluation.map_error import _jsonable, map_flight_all

    t0 = time.perf_counter()
    out = Path(out_dir)
    notes = []
    if flight_dir is None:
        flight_dir = simulate_demo_flight(out / "flight", duration_s, seed, progress)
    flight_dir = Path(flight_dir)
    if not use_labels and model is None:
        model = default_model()
        if model is None:
            use_labels = True
            notes.append("no shipped model (models/*.onnx) found: using the flight's labels (Label baseline)")
    source = "labels" if use_labels else f"model {model}"
    results = map_flight_all(flight_dir, model=None if use_labels else model, use_labels=use_labels,
                             mappers=("paper", "track"), imgsz=imgsz, out_dir=out, max_frames=max_frames,
                             stride=stride, strip_frames=strip_frames, progress=progress)
    res = DemoResult(str(flight_dir), source, results, str(out), 0.0, notes)
    res.files = dict(results[0].files)
    res.files.pop("json", None)
    res.files.pop("markdown", None)
    res.files["json"] = str(out / "demo.json")
    res.seconds = time.perf_counter() - t0
    atomic_write_bytes(out / "demo.json", json.dumps(_jsonable(res.to_dict()), indent=2).encode())
    return res
