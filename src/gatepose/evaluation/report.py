"""Thesis Tables 4.2 / 4.3 side by side: Label baseline vs Prediction per image size, both mappers.

For each benchmark test flight (06 and 09 by default) it runs :func:`map_flight_all` once
on the flight's labels and once per exported model found in ``models_dir``, with both
mappers on the same poses, and lays the "mean +- std over the flight's updates"
translation error (cm, definition in :mod:`gatepose.evaluation.map_error`) next to the
thesis' own numbers.
"""

from __future__ import annotations

import json
import re
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from gatepose.errors import InputError

__all__ = ["THESIS_TABLES", "ReportResult", "build_report", "find_flight", "find_models", "DemoResult",
           "run_demo", "default_model"]

#: Thesis Tables 4.2 (flight 06) and 4.3 (flight 09), mean +- std translation error (cm).
THESIS_TABLES = {
    "06": {"label": (13.02, 5.48),
           "prediction": {640: (14.95, 9.45), 448: (18.77, 6.53), 224: (15.35, 6.35), 192: (18.27, 8.11)}},
    "09": {"label": (28.05, 20.73),
           "prediction": {640: (27.77, 20.36), 448: (30.00, 22.05), 224: (32.44, 22.94), 192: (35.10, 24.05)}},
}


def find_flight(benchmark_dir: Path, number: str) -> Path | None:
    """The flight folder ``flight-<number>*`` (with a camera CSV) under ``benchmark_dir`` (any depth <= 3)."""
    for depth in ("", "*/", "*/*/"):
        for d in sorted(benchmark_dir.glob(f"{depth}flight-{number}*")):
            if d.is_dir() and any(d.glob("*_cam_ts_sync.csv")):
                return d
    return None


def _model_imgsz(path: Path) -> int | None:
    try:
        from gatepose.runtime.export import read_metadata

        meta = read_metadata(path) or {}
        sz = meta.get("imgsz")
        if isinstance(sz, (list, tuple)):
            sz = sz[0]
        if sz:
            return int(sz)
    except Exception:  # no sidecar, unreadable model, module missing: fall back to the name
        pass
    m = re.search(r"(?<!\d)(\d{3,4})(?!\d)", path.stem)
    return int(m.group(1)) if m else None


def find_models(models_dir: Path) -> dict[int, Path]:
    """``{imgsz: model path}`` of the ONNX models in ``models_dir`` (first one per size)."""
    out: dict[int, Path] = {}
    if not models_dir.is_dir():
        return out
    for p in sorted(models_dir.rglob("*.onnx")):
        sz = _model_imgsz(p)
        if sz and sz not in out:
            out[sz] = p
    return out


def _ms(r) -> list:
    return [None if not np.isfinite(r.mean_t_cm) else round(r.mean_t_cm, 2),
            None if not np.isfinite(r.std_t_cm) else round(r.std_t_cm, 2)]


def _cell(v) -> str:
    if v is None or v[0] is None:
        return "-"
    return f"{v[0]:.2f} +- {v[1]:.2f}"


@dataclass
class ReportResult:
    """Per flight: label and per-size prediction errors for each mapper, with the thesis' numbers."""

    benchmark_dir: str
    flights: dict = field(default_factory=dict)
    models: dict = field(default_factory=dict)
    notes: list = field(default_factory=list)
    files: dict = field(default_factory=dict)

    def to_dict(self) -> dict:
        return dict(self.__dict__)

    def to_markdown(self) -> str:
        lines = []
        for num, f in self.flights.items():
            th = THESIS_TABLES.get(num, {"label": None, "prediction": {}})
            lines += [f"### Flight {num} ({f['name']}): mapping mean translation error (cm)", "",
                      "| Image size | Label, paper | Label, track | Prediction, paper | Prediction, track "
                      "| Thesis label | Thesis prediction |",
                      "| --- | --- | --- | --- | --- | --- | --- |"]
            sizes = sorted(set(th["prediction"]) | {int(s) for s in f["prediction"]}, reverse=True)
            for sz in sizes:
                pred = f["prediction"].get(str(sz), {})
                lines.append(f"| {sz}^2 | {_cell(f['label'].get('paper'))} | {_cell(f['label'].get('track'))} | "
                             f"{_cell(pred.get('paper'))} | {_cell(pred.get('track'))} | "
                             f"{_cell(th['label'])} | {_cell(th['prediction'].get(sz))} |")
            fin = f.get("label_final_cm", {})
            if fin:
                lines += ["", "Final map (label poses), mean over gates: " + ", ".join(
                    f"{k} {v:.2f} cm" for k, v in fin.items() if v is not None)]
            lines.append("")
        if self.notes:
            lines += ["Notes:"] + [f"- {n}" for n in self.notes]
        return "\n".join(lines)

    def summary(self) -> str:
        text = self.to_markdown()
        if self.files:
            text += "\n" + "\n".join(f"wrote {k}: {v}" for k, v in self.files.items())
        return text


def build_report(benchmark_dir: str | Path, models_dir: str | Path = "models", out_dir: str | Path | None = None,
                 flights: Sequence[str] = ("06", "09"), mappers: Sequence[str] = ("paper", "track"),
                 *, max_frames: int | None = None, stride: int = 1, refine: str = "none",
                 progress: bool = False) -> ReportResult:
    """Tables 4.2/4.3 for the benchmark's test flights (see the module docstring).

    Args:
        benchmark_dir: folder holding the flights (e.g. ``data/benchmark`` with
            ``autonomous/flight-06a-ellipse``); flights are found by number.
        models_dir: exported ``.onnx`` models; the image size comes from the metadata
            sidecar, else from a 3-4 digit number in the file name.
        out_dir: writes ``report.md`` and ``report.json`` (and each run's map files).
        max_frames, stride: subsample the flights (quick looks; the tables use all images).
    """
    from gatepose.evaluation.map_error import map_flight_all
    from gatepose.atomic import atomic_write_bytes

    bdir = Path(benchmark_dir)
    if not bdir.is_dir():
        raise InputError(f"{bdir}: benchmark folder not found")
    models = find_models(Path(models_dir))
    result = ReportResult(str(bdir), models={str(k): str(v) for k, v in sorted(models.items())})
    if not models:
        result.notes.append(f"no .onnx model in {models_dir}: Prediction columns empty")
    out = Path(out_dir) if out_dir is not None else None
    found = 0
    for num in flights:
        fdir = find_flight(bdir, num)
        if fdir is None:
            result.notes.append(f"flight {num} not found under {bdir}")
            continue
        found += 1
        kw = dict(mappers=mappers, max_frames=max_frames, stride=stride, refine=refine, progress=progress)
        lab = map_flight_all(fdir, use_labels=True, out_dir=out / f"{fdir.name}-labels" if out else None, **kw)
        entry = {"name": fdir.name, "dir": str(fdir), "label": {r.mapper: _ms(r) for r in lab},
                 "label_final_cm": {r.mapper: (round(r.final_mean_t_cm, 2) if np.isfinite(r.final_mean_t_cm)
                                               else None) for r in lab},
                 "prediction": {}}
        for sz, mpath in sorted(models.items(), reverse=True):
            pr = map_flight_all(fdir, model=mpath, imgsz=sz,
                                out_dir=out / f"{fdir.name}-{sz}" if out else None, **kw)
            entry["prediction"][str(sz)] = {r.mapper: _ms(r) for r in pr}
        result.flights[num] = entry
    if found == 0:
        raise InputError(f"{bdir}: none of the flights {list(flights)} found (flight-NN* folders with a "
                         f"*_cam_ts_sync.csv)")
    if out is not None:
        md = atomic_write_bytes(out / "report.md", (result.to_markdown() + "\n").encode())
        js = out / "report.json"
        result.files = {"markdown": str(md), "json": str(js)}
        atomic_write_bytes(js, json.dumps(_clean(result.to_dict()), indent=2).encode())
    return result


# ----------------------------------------------------------------------------- demo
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

    from gatepose.evaluation.map_error import map_flight_all
    from gatepose.atomic import atomic_write_bytes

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
    atomic_write_bytes(out / "demo.json", json.dumps(_clean(res.to_dict()), indent=2).encode())
    return res


def _clean(obj):
    from gatepose.evaluation.map_error import _jsonable

    return _jsonable(obj)
