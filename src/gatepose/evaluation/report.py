"""Thesis Tables 4.2 / 4.3 side by side: Label baseline vs Prediction per image size, both mappers.

For each benchmark test flight (06 and 09 by default) it runs :func:`map_flight_all` once
on the flight's labels and once per exported model found in ``models_dir``, with both
mappers on the same poses, and lays the "mean +- std over the flight's updates"
translation error (cm, definition in :mod:`gatepose.evaluation.map_error`) next to the
thesis' own numbers. Given ``gatepose localize`` results (their ``localize.json``), it adds
their trajectory errors beside ADR-VINS' figure (:func:`localization_rows`; the report reads
the files, it does not run the localiser, which lives in the application layer).
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from gatepose.errors import InputError
from gatepose.jsonio import read_json

__all__ = ["THESIS_TABLES", "ADR_VINS_APE_RMS_M", "ReportOptions", "ReportResult", "build_report", "find_flight", "find_models",
           "localization_rows"]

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
        from gatepose.runtime.metadata import model_input_size

        sz = model_input_size(path)
        if sz:
            return sz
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

#: ADR-VINS (KAIST 2026), gate corners in an ESKF, APE RMS on the real TII flights (m).
ADR_VINS_APE_RMS_M = 0.134


def localization_rows(paths: Sequence[str | Path]) -> list[dict]:
    """One row per method of each ``localize.json`` (``gatepose localize --out``): flight, map,
    corner source, method and its APE RMS / max, RPE RMS (m) and coverage.

    Raises:
        InputError: a file is missing, not JSON, or lacks a field (named in the message).
    """
    rows = []
    for path in paths:
        p = Path(path)
        if p.is_dir():
            p = p / "localize.json"
        data = read_json(p, missing="localize result not found", invalid="not a localize result JSON")
        if not isinstance(data, dict) or not isinstance(data.get("rows"), list):
            raise InputError(f"{p}: field 'rows' missing (not a gatepose localize result)")
        src = "labels" if data.get("source") == "labels" else f"detector ({data.get('refine', '?')})"
        for i, r in enumerate(data["rows"]):
            try:
                rows.append({"flight": str(data.get("flight", "?")), "map": str(data.get("map", "?")), "corners": src,
                             "method": str(r["name"]), **{k: float(r[k]) for k in
                                                          ("ape_rms_m", "ape_max_m", "rpe_rms_m", "coverage")}})
            except (KeyError, TypeError, ValueError) as e:
                raise InputError(f"{p}: rows[{i}]: field {e} missing or not a number") from None
    return rows


def _localization_markdown(rows: list[dict]) -> list[str]:
    lines = ["### Localisation on a known map (`gatepose localize`): evo APE / RPE (m)", "",
             "| flight | map | corners | method | APE RMS | APE max | RPE RMS / 1 m | coverage |",
             "| --- | --- | --- | --- | --- | --- | --- | --- |"]
    for r in rows:
        lines.append(f"| {r['flight']} | {r['map']} | {r['corners']} | {r['method']} | {r['ape_rms_m']:.3f} | "
                     f"{r['ape_max_m']:.3f} | {r['rpe_rms_m']:.3f} | {100 * r['coverage']:.0f}% |")
    lines += [f"| TII (real) | - | ADR-VINS' detector | ADR-VINS (KAIST 2026) | {ADR_VINS_APE_RMS_M:.3f} | | | |", ""]
    return lines


def _ms(r) -> list:
    return [None if not np.isfinite(r.mean_t_cm) else round(r.mean_t_cm, 2),
            None if not np.isfinite(r.std_t_cm) else round(r.std_t_cm, 2)]


def _cell(v) -> str:
    if v is None or v[0] is None:
        return "-"
    return f"{v[0]:.2f} +- {v[1]:.2f}"


@dataclass(frozen=True)
class ReportOptions:
    """What :func:`build_report` runs besides the pipeline settings.

    Attributes:
        max_frames, stride: subsample the flights (quick looks; the tables use all images).
        localize_results: ``localize.json`` files (or their folders) of ``gatepose localize``:
            their table is added (:func:`localization_rows`), read before any flight is mapped.
    """

    max_frames: int | None = None
    stride: int = 1
    localize_results: tuple = ()


@dataclass
class ReportResult:
    """Per flight: label and per-size prediction errors for each mapper, with the thesis' numbers."""

    benchmark_dir: str
    flights: dict = field(default_factory=dict)
    models: dict = field(default_factory=dict)
    notes: list = field(default_factory=list)
    files: dict = field(default_factory=dict)
    localization: list = field(default_factory=list)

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
        if self.localization:
            lines += _localization_markdown(self.localization)
        if self.notes:
            lines += ["Notes:"] + [f"- {n}" for n in self.notes]
        return "\n".join(lines)

    def summary(self) -> str:
        from gatepose.evaluation.map_error import with_files

        return with_files(self.to_markdown(), self.files)


def build_report(benchmark_dir: str | Path, models_dir: str | Path = "models", out_dir: str | Path | None = None,
                 flights: Sequence[str] = ("06", "09"), *, config=None, options: ReportOptions | None = None,
                 progress: bool = False) -> ReportResult:
    """Tables 4.2/4.3 for the benchmark's test flights (see the module docstring).

    Args:
        benchmark_dir: folder holding the flights (e.g. ``data/benchmark`` with
            ``autonomous/flight-06a-ellipse``); flights are found by number.
        models_dir: exported ``.onnx`` models; the image size comes from the metadata
            sidecar, else from a 3-4 digit number in the file name.
        out_dir: writes ``report.md`` and ``report.json`` (and each run's map files).
        config: the :class:`gatepose.runtime.config.PipelineConfig` of the prediction runs (its
            refinement also for the label runs); each model runs at its own size. Both mappers.
        options: :class:`ReportOptions` (subsampling, localisation results to add).
    """
    from gatepose.evaluation.map_error import MapOptions, map_flight_all
    from gatepose.runtime.config import PipelineConfig
    from gatepose.atomic import atomic_write_bytes
    from gatepose.jsonio import write_json

    opt = options or ReportOptions()
    max_frames, stride = opt.max_frames, opt.stride
    bdir = Path(benchmark_dir)
    if not bdir.is_dir():
        raise InputError(f"{bdir}: benchmark folder not found")
    models = find_models(Path(models_dir))
    result = ReportResult(str(bdir), models={str(k): str(v) for k, v in sorted(models.items())},
                          localization=localization_rows(opt.localize_results))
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
        config = config or PipelineConfig()
        mappers = ("paper", "track")

        def opts(name: str) -> MapOptions:
            return MapOptions(max_frames=max_frames, stride=stride, out_dir=out / name if out else None)

        lab = map_flight_all(fdir, config, use_labels=True, mappers=mappers, options=opts(f"{fdir.name}-labels"),
                             progress=progress)
        entry = {"name": fdir.name, "dir": str(fdir), "label": {r.mapper: _ms(r) for r in lab},
                 "label_final_cm": {r.mapper: (round(r.final_mean_t_cm, 2) if np.isfinite(r.final_mean_t_cm)
                                               else None) for r in lab},
                 "prediction": {}}
        for sz, mpath in sorted(models.items(), reverse=True):
            pr = map_flight_all(fdir, replace(config, detector=replace(config.detector, imgsz=sz)), model=mpath,
                                mappers=mappers, options=opts(f"{fdir.name}-{sz}"), progress=progress)
            entry["prediction"][str(sz)] = {r.mapper: _ms(r) for r in pr}
        result.flights[num] = entry
    if found == 0:
        raise InputError(f"{bdir}: none of the flights {list(flights)} found (flight-NN* folders with a "
                         f"*_cam_ts_sync.csv)")
    if out is not None:
        md = atomic_write_bytes(out / "report.md", (result.to_markdown() + "\n").encode())
        js = out / "report.json"
        result.files = {"markdown": str(md), "json": str(js)}
        write_json(js, result.to_dict())
    return result
