"""The sigma curriculum (thesis 4.3): chained Ultralytics pose trainings, resumable.

Each stage trains ``<out>/<stage>/`` (Ultralytics ``project=<out>, name=<stage>``) on its
own copy of the dataset YAML, ``<out>/<stage>/dataset.yaml``, that carries the stage's
``kpt_oks_sigmas`` (the supported way to set the sigmas of Ultralytics' keypoint loss and
validator). All state lives in files and Ultralytics arguments, not in live objects, so
Ultralytics' DDP re-launch (``device="0,1"``) sees the same configuration.

Stage chaining: stage 1 starts from the model YAML (from scratch) or ``weights``; stage
k > 1 loads stage k-1's ``best.pt`` and fine-tunes it with a lower ``lr0``. ``pretrained``
is never passed: ``YOLO('best.pt').train(pretrained=False)`` silently re-initialises.

Resume: a stage with ``stage.json`` is done and skipped; a stage whose ``last.pt`` still
carries its optimizer was interrupted and continues with Ultralytics ``resume``; a
``last.pt`` without optimizer finished training (only the marker was not written).
"""

from __future__ import annotations

import csv
import json
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

from gatepose.atomic import atomic_write_text
from gatepose.errors import ConfigError, InputError
from gatepose.train.config import CurriculumConfig, StageConfig, TrainRun, load_curriculum

__all__ = ["StageResult", "TrainResult", "train_curriculum", "stage_args", "METRIC_KEYS"]

# Ultralytics metric keys -> our names (B = box, P = pose/keypoints OKS).
METRIC_KEYS = {
    "metrics/precision(B)": "box_precision", "metrics/recall(B)": "box_recall",
    "metrics/mAP50(B)": "box_map50", "metrics/mAP50-95(B)": "box_map50_95",
    "metrics/precision(P)": "pose_precision", "metrics/recall(P)": "pose_recall",
    "metrics/mAP50(P)": "pose_map50", "metrics/mAP50-95(P)": "pose_map50_95",
}
MARKER = "stage.json"


@dataclass
class StageResult:
    """One finished stage: its best weights, sigma, epochs run, final metrics, time."""

    name: str
    sigma: float
    best: Path
    last: Path
    data_yaml: Path
    epochs: int
    imgsz: int
    lr0: float
    init: str  # what the stage started from (model YAML, weights, previous best.pt)
    metrics: dict = field(default_factory=dict)  # METRIC_KEYS values, fractions in [0, 1]
    train_time_s: float = 0.0  # wall time spent in this stage (summed over resumes)
    resumed: bool = False  # continued an interrupted run in this call
    skipped: bool = False  # already done before this call

    def to_dict(self) -> dict:
        return {k: (str(v) if isinstance(v, Path) else v) for k, v in self.__dict__.items()}


@dataclass
class TrainResult:
    """A curriculum (or straight) run: stages in order and the final best weights."""

    out_dir: Path
    stages: list[StageResult]
    straight: bool = False

    @property
    def best(self) -> Path:
        return self.stages[-1].best

    @property
    def train_time_s(self) -> float:
        return float(sum(s.train_time_s for s in self.stages))

    def to_dict(self) -> dict:
        return {"out_dir": str(self.out_dir), "straight": self.straight, "best": str(self.best),
                "train_time_s": self.train_time_s, "stages": [s.to_dict() for s in self.stages]}

    def summary(self) -> str:
        lines = [f"{'stage':<22} {'sigma':>6} {'ep':>4} {'box mAP':>8} {'pose mAP':>9} "
                 f"{'time':>8}  status"]
        for s in self.stages:
            m = s.metrics
            status = "skipped (done)" if s.skipped else ("resumed" if s.resumed else "trained")
            lines.append(f"{s.name:<22} {s.sigma:>6.3f} {s.epochs:>4d} "
                         f"{100 * m.get('box_map50_95', float('nan')):>8.2f} "
                         f"{100 * m.get('pose_map50_95', float('nan')):>9.2f} "
                         f"{s.train_time_s / 60:>7.1f}m  {status}")
        lines.append(f"best weights: {self.best}  (total {self.train_time_s / 60:.1f} min)")
        return "\n".join(lines)


def _is_cpu(device) -> bool:
    if device is not None and str(device).strip().lower() not in ("", "cpu"):
        return False
    if device is not None and str(device).strip().lower() == "cpu":
        return True
    import torch

    return not torch.cuda.is_available()


def stage_args(cfg: CurriculumConfig, stage: StageConfig, *, data_yaml: Path, out_dir: Path,
               imgsz: int, device=None, epochs_scale: float = 1.0,
               batch: int | None = None) -> dict:
    """The Ultralytics train arguments of one stage (pure; no Ultralytics import)."""
    args = dict(cfg.common)
    args.update(stage.args)
    cpu = _is_cpu(device)
    args.update(
        data=str(data_yaml), epochs=max(1, int(round(stage.epochs * epochs_scale))),
        lr0=float(stage.lr0), imgsz=int(stage.imgsz or imgsz), batch=int(batch or cfg.batch),
        seed=int(cfg.seed), deterministic=True, project=str(out_dir), name=stage.name,
        exist_ok=True, workers=int(cfg.workers), plots=args.get("plots", True),
        verbose=args.get("verbose", False),
    )
    if cpu:
        args["amp"] = False  # AMP is a GPU feature; its check would build a model for nothing
    else:
        # amp=True runs Ultralytics' AMP check, which downloads yolo26n.pt; bf16 autocast
        # (Ampere and later) skips that check and needs no GradScaler. Config may override.
        args.setdefault("amp", "bf16")
    if device is not None:
        args["device"] = device
    if stage.time_h:
        args["time"] = float(stage.time_h)
    return args


def _read_results_csv(path: Path) -> tuple[int, dict]:
    """(epochs logged, last row's METRIC_KEYS metrics) from an Ultralytics results.csv."""
    if not path.is_file():
        return 0, {}
    with open(path, newline="") as f:
        rows = [{k.strip(): v for k, v in r.items()} for r in csv.DictReader(f)]
    if not rows:
        return 0, {}
    last = rows[-1]
    return len(rows), {ours: float(last[k]) for k, ours in METRIC_KEYS.items() if k in last}


def _metrics_from(trainer) -> dict:
    m = getattr(trainer, "metrics", None) or {}
    if hasattr(m, "results_dict"):
        m = m.results_dict
    return {ours: float(m[k]) for k, ours in METRIC_KEYS.items() if k in m}


def _atomic_json(path: Path, obj) -> None:
    atomic_write_text(path, json.dumps(obj, indent=2))


def _load_marker(path: Path) -> StageResult:
    d = json.loads(path.read_text())
    for k in ("best", "last", "data_yaml"):
        d[k] = Path(d[k])
    d["skipped"], d["resumed"] = True, False
    return StageResult(**d)


def _ckpt_state(last: Path) -> str:
    """'missing', 'interrupted' (has optimizer state) or 'finished' (stripped)."""
    if not last.is_file():
        return "missing"
    import torch

    try:
        ck = torch.load(last, map_location="cpu", weights_only=False)
    except Exception:  # a truncated file from a kill mid-save: start the stage again
        return "missing"
    return "interrupted" if ck.get("optimizer") is not None and ck.get("epoch", -1) >= 0 \
        else "finished"


def train_curriculum(config: CurriculumConfig | str | Path | None = None, run: TrainRun | None = None, *,
                     callbacks: dict[str, list[Callable]] | None = None) -> TrainResult:
    """Run the sigma curriculum (or, with ``run.straight``, the single sigma-0.025 stage).

    Args:
        config: a CurriculumConfig, a YAML path (``configs/curriculum.yaml``) or None
            (thesis defaults).
        run: this call's data, weights, device, run folder and overrides (:class:`TrainRun`;
            default ``TrainRun()``).
        callbacks: extra Ultralytics callbacks ``{event: [fn(trainer)]}`` (tests, logging).

    Returns a TrainResult (per-stage best weights, metrics, time).
    """
    cfg = config if isinstance(config, CurriculumConfig) else load_curriculum(config)
    run = run if run is not None else TrainRun()
    imgsz, device, weights, straight = run.imgsz, run.device, run.weights, run.straight
    data, model, out_dir, epochs_scale, batch = run.data, run.model, run.out_dir, run.epochs_scale, run.batch
    data = data or cfg.data
    if not data:
        raise ConfigError("train: no dataset YAML (give --data or set 'data' in the config)")
    data = Path(data)
    if not data.is_file():
        raise InputError(f"{data}: dataset YAML not found")
    if weights is not None and not Path(weights).is_file():
        raise InputError(f"{weights}: weights file not found")
    if epochs_scale <= 0:
        raise ConfigError(f"train: --epochs-scale must be > 0, got {epochs_scale}")
    out = Path(out_dir).resolve()
    out.mkdir(parents=True, exist_ok=True)

    from gatepose.train.offline import prepare_offline, set_torch_threads, thread_callbacks

    prepare_offline(out / ".yolo")
    from ultralytics import YOLO

    from gatepose.train.dataset_yaml import with_sigmas

    model_src = str(model or cfg.model)
    stages = (cfg.straight,) if straight else cfg.stages
    run_imgsz = int(imgsz or cfg.imgsz)
    cbs: dict[str, list[Callable]] = {}
    for table in (thread_callbacks(cfg.threads if _is_cpu(device) else None), callbacks or {}):
        for event, fns in table.items():
            cbs.setdefault(event, []).extend(fns)

    results: list[StageResult] = []
    prev_best: Path | None = None
    for stage in stages:
        sdir = out / stage.name
        marker = sdir / MARKER
        if marker.is_file():
            res = _load_marker(marker)
            if res.best.is_file():
                results.append(res)
                prev_best = res.best
                continue
        sdir.mkdir(parents=True, exist_ok=True)
        stage_yaml = with_sigmas(data, stage.sigma, sdir / "dataset.yaml")
        args = stage_args(cfg, stage, data_yaml=stage_yaml, out_dir=out, imgsz=run_imgsz,
                          device=device, epochs_scale=epochs_scale, batch=batch)
        last, best = sdir / "weights" / "last.pt", sdir / "weights" / "best.pt"
        state = _ckpt_state(last)
        init = str(prev_best) if prev_best is not None else str(weights or model_src)
        prior_time = 0.0
        timing = sdir / "time.json"
        if timing.is_file():
            prior_time = float(json.loads(timing.read_text()).get("train_time_s", 0.0))
        t0 = time.time()
        resumed = False
        trainer_metrics: dict = {}
        if state != "finished":
            set_torch_threads(cfg.threads if _is_cpu(device) else None)
            if state == "interrupted":
                yolo = YOLO(str(last))
                resumed = True
                train_kw = {"resume": True, "data": str(stage_yaml)}
                for k in ("device", "time", "workers", "plots"):
                    if k in args:
                        train_kw[k] = args[k]
            else:
                # Fresh start: a results.csv left by a run killed before its first
                # checkpoint would be appended to (Ultralytics appends to an existing file).
                (sdir / "results.csv").unlink(missing_ok=True)
                yolo = YOLO(init)
                train_kw = args
            for event, fns in cbs.items():
                for fn in fns:
                    yolo.add_callback(event, fn)
            try:
                yolo.train(**train_kw)
            finally:
                _atomic_json(timing, {"train_time_s": prior_time + time.time() - t0})
            trainer_metrics = _metrics_from(yolo.trainer)
        epochs_run, csv_metrics = _read_results_csv(sdir / "results.csv")
        if not best.is_file():
            best = last
        if not best.is_file():
            raise InputError(f"{sdir}: stage finished without weights (no best.pt/last.pt)")
        res = StageResult(name=stage.name, sigma=stage.sigma, best=best, last=last,
                          data_yaml=stage_yaml, epochs=epochs_run, imgsz=int(args["imgsz"]),
                          lr0=stage.lr0, init=init, metrics=trainer_metrics or csv_metrics,
                          train_time_s=prior_time + (time.time() - t0 if state != "finished" else 0.0),
                          resumed=resumed)
        _atomic_json(marker, {k: v for k, v in res.to_dict().items()
                              if k not in ("resumed", "skipped")})
        results.append(res)
        prev_best = best
    return TrainResult(out_dir=out, stages=results, straight=straight)
