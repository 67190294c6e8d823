"""Few-shot fine-tuning on a new venue's labelled images (thesis 3.4: synthetic
pre-training, then a few real images): the detector and the crop model, in one budget.

``finetune(data, out)`` runs four resumable steps into ``out``:

1. **detector**: the shipped weights fine-tuned through a short sigma schedule
   (:attr:`FinetuneConfig.sigmas`, each stage from the previous one's weights) with
   :func:`gatepose.train.curriculum.train_curriculum`. Each stage's epochs are planned in
   images seen (``stage_samples``), so 10 and 300 images cost about the same; a stage
   stops early when its share of ``budget_min`` runs out. The final weights are the
   last epoch's (no selection on the val split, which stays a clean measure);
2. **export**: ``detector.onnx`` at ``imgsz`` with its sidecar. With ``detector_seeds``
   > 1, steps 1-2 run once per seed (``detector-train-seed<k>/``,
   ``detector-members/detector-seed<k>.onnx``) and ``detector.onnx`` is their ensemble
   (:mod:`gatepose.train.detector_ensemble`: their raw outputs averaged before NMS);
3. **crop model**: trained on the real corners (:mod:`gatepose.train.crop_model`), with
   crops centred on the new detector's own corners too, written as ``crop.onnx``; from
   scratch by default (measured better on real crops than fine-tuning the shipped,
   synthetic one: docs/results.md), or from ``crop_init``; with ``crop_seeds`` > 1 an
   ensemble of that many seeds (:mod:`gatepose.train.crop_ensemble`);
4. **scoring** (with ``score``, e.g. :func:`gatepose.app.finetune.score_on_val`, which
   ``gatepose finetune`` passes: training never imports the evaluation itself): the val
   split scored with the new detector alone and with crop refinement.

Every step leaves a marker; re-running the same command skips finished steps and resumes
an interrupted detector stage (Ultralytics' own resume). Deterministic for a seed on CPU.
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import asdict, dataclass, field, fields, replace
from pathlib import Path
from typing import Callable

from gatepose.atomic import atomic_write_text
from gatepose.errors import ConfigError, InputError

__all__ = ["FinetuneConfig", "FinetuneResult", "finetune", "load_finetune_config"]

#: The shipped detector weights fine-tuning starts from (models/README.md).
DEFAULT_WEIGHTS = "gatepose-yolov8n-pose.pt"

#: Ultralytics augmentation of the detector stages. Stronger than the simulator's
#: recipe (scale 0.5, translate 0.2, a little rotation): a few hundred real images are
#: few, and mosaic in the first stage shows them in new contexts.
FINETUNE_AUGMENT = {
    "optimizer": "AdamW", "cos_lr": False, "lrf": 0.05, "scale": 0.5, "translate": 0.2,
    "hsv_h": 0.015, "hsv_s": 0.7, "hsv_v": 0.4, "fliplr": 0.5, "flipud": 0.0, "degrees": 5.0,
    "mosaic": 1.0, "close_mosaic": 0, "patience": 1000, "warmup_epochs": 1.0,
}

#: Crop-model settings (:class:`gatepose.train.crop_model.CropTrainConfig` fields) on real
#: crops. A colour cast per window (``color_jitter`` 0.3) gained on both folds of the real
#: venue (+1.3 and +2.0 mAP50-95 points at sigma 0.025, two seeds each); transposed
#: windows, blur, zoom and turn, and aspect stretches gained on one fold at most and lost
#: on the other (docs/results.md, "Crop-model recipe" and "Crop-model seeds, ensembles").
FINETUNE_CROP = {"batch": 64, "color_jitter": 0.3}


@dataclass(frozen=True)
class FinetuneConfig:
    """Fine-tuning settings (defaults: the measured recipe of docs/real-images.md).

    ``sigmas`` / ``stage_samples`` / ``lr0``: one detector stage each (OKS sigma of the
    loss, images seen, initial learning rate); later stages run without mosaic.
    ``budget_min``: wall-time cap of the whole run; ``detector_share`` of it goes to the
    detector stages (split by ``stage_samples``), the rest to the crop model and scoring.
    ``weights``: the detector to start from (None: the shipped one). ``crop_init``: a
    crop model to start from (None: from scratch; ``"shipped"``: the shipped one).
    ``freeze``: Ultralytics ``freeze`` (first N layers fixed; 0 trains all).
    ``mix_data``: a simulated dataset YAML whose train images join the detector stages,
    ``mix_ratio`` of them per real training image (a seeded subset), against forgetting
    the pre-training and over-fitting one venue's look; the images seen per stage stay
    ``stage_samples``. ``crop``: :class:`gatepose.train.crop_model.CropTrainConfig`
    fields for the crop model (default :data:`FINETUNE_CROP`; a YAML's ``crop`` updates
    it key by key, e.g. ``{transpose: true}``). ``crop_seeds``: crop models trained (seeds
    ``seed``, ``seed + 1``, ...) and written as one ensemble, the mean of their outputs
    (:mod:`gatepose.train.crop_ensemble`; ``crop_seeds`` x the crop step's time, and the
    crop model runs that many networks). Two by default: on both folds of the real venue the
    mean of two seeds beat its members' mean by 0.8 and 2.9 mAP points (docs/results.md);
    1 for the single, faster model. ``detector_seeds``: detectors fine-tuned (seeds
    ``seed``, ``seed + 1``, ...; the detector share of the budget split between them) and
    written as one network averaging their raw outputs before NMS
    (:mod:`gatepose.train.detector_ensemble`); the crop model then trains on that
    ensemble's corners. Two by default (docs/results.md, "Detector ensembles"); 1 for one
    detector at half the inference time. ``crop_zoom_below_px``: the crop model trains on
    the corners of gates narrower than this (px) cut from the image enlarged 2x, and it is
    written into its sidecar (``inference.zoom_below_px``), so the refiner looks at them the
    same way (:class:`gatepose.runtime.refine.crop.CropRefineConfig`; docs/results.md,
    "Small gates enlarged" and "Small gates enlarged in training too"); 0 for none. ``crop_rescore``: written there too (``inference.rescore``): a
    refined gate's score is multiplied by its corners' learned quality (docs/results.md,
    "Gates ranked by their corners, and a second look"). ``crop_looks``: written there too
    (``inference.looks``): 2 = a second crop-model look centred on the first answer, the
    two averaged (the same section).
    """

    weights: str | None = None
    crop_init: str | None = None
    imgsz: int = 224
    batch: int = 16
    sigmas: tuple = (0.05, 0.025)
    stage_samples: tuple = (3000, 2000)
    lr0: tuple = (0.002, 0.0005)
    min_epochs: int = 5
    max_epochs: int = 300
    freeze: int = 0
    augment: dict = field(default_factory=lambda: dict(FINETUNE_AUGMENT))
    budget_min: float = 30.0
    detector_share: float = 0.8
    crop_epochs: int = 30
    crop_lr: float = 2e-3
    crop_seeds: int = 2
    detector_seeds: int = 2
    crop_zoom_below_px: float = 60.0
    crop_rescore: bool = True
    crop_looks: int = 2
    mix_data: str | None = None
    mix_ratio: float = 1.0
    crop: dict = field(default_factory=lambda: dict(FINETUNE_CROP))
    seed: int = 0
    threads: int = 2

    def __post_init__(self) -> None:
        n = len(self.sigmas)
        if n < 1 or len(self.stage_samples) != n or len(self.lr0) != n:
            raise ConfigError("finetune: sigmas, stage_samples and lr0 need one value per stage")
        if not all(s > 0 for s in self.sigmas) or not all(int(k) > 0 for k in self.stage_samples):
            raise ConfigError("finetune: sigmas and stage_samples must be > 0")
        if self.imgsz % 32 or self.imgsz < 64:
            raise ConfigError(f"--imgsz must be a multiple of 32 and >= 64, got {self.imgsz}")
        if not self.budget_min > 0:
            raise ConfigError(f"--budget-min must be > 0, got {self.budget_min}")
        if not 0 < self.detector_share < 1:
            raise ConfigError(f"detector_share must be in (0, 1), got {self.detector_share}")
        if (self.batch < 1 or self.crop_epochs < 1 or self.crop_seeds < 1 or self.detector_seeds < 1
                or self.min_epochs < 1 or self.max_epochs < self.min_epochs):
            raise ConfigError("finetune: batch, crop_epochs, crop_seeds, detector_seeds, min_epochs >= 1 and "
                              "max_epochs >= min_epochs")
        if self.crop_looks not in (1, 2):
            raise ConfigError(f"finetune: crop_looks must be 1 or 2, got {self.crop_looks}")
        if not self.crop_zoom_below_px >= 0:
            raise ConfigError(f"finetune: crop_zoom_below_px must be >= 0, got {self.crop_zoom_below_px}")
        if not self.mix_ratio > 0:
            raise ConfigError(f"finetune: mix_ratio must be > 0, got {self.mix_ratio}")
        from gatepose.train.crop_model import CropTrainConfig

        known = {f.name for f in fields(CropTrainConfig)} - {"init", "detector", "epochs", "lr", "seed", "threads",
                                                             "zoom_below_px"}  # crop_zoom_below_px sets it
        bad = sorted(set(self.crop) - known)
        if bad:
            raise ConfigError(f"finetune: unknown crop setting {', '.join(bad)} (known: {', '.join(sorted(known))})")


def load_finetune_config(path: str | Path | None = None, **overrides) -> FinetuneConfig:
    """A :class:`FinetuneConfig` from a YAML mapping (None: defaults) with ``overrides``
    (None values ignored); unknown keys are a ConfigError naming the file and key."""
    from gatepose.dataset.yolo_yaml import load_yaml_mapping

    values: dict = {}
    if path is not None:
        values = load_yaml_mapping(path)
    names = {f.name for f in fields(FinetuneConfig)}
    for k in values:
        if k not in names:
            raise ConfigError(f"{path}: unknown key {k!r} (known: {', '.join(sorted(names))})")
    values.update({k: v for k, v in overrides.items() if v is not None})
    for k in ("sigmas", "stage_samples", "lr0"):
        if k in values:
            v = values[k]
            values[k] = tuple(v) if isinstance(v, (list, tuple)) else (v,)
    if "augment" in values:
        values["augment"] = {**FINETUNE_AUGMENT, **dict(values["augment"])}
    if "crop" in values:
        values["crop"] = {**FINETUNE_CROP, **dict(values["crop"])}
    return FinetuneConfig(**values)


@dataclass
class FinetuneResult:
    """What :func:`finetune` wrote and measured (mAP as fractions; errors in pixels)."""

    out_dir: str
    detector: str
    crop_model: str
    n_train_images: int
    n_val_images: int
    stages: list = field(default_factory=list)
    crop: dict = field(default_factory=dict)
    val: dict = field(default_factory=dict)  # {"none": {...}, "crop": {...}}
    seconds: float = 0.0  # wall time of all steps, summed over resumed runs
    config: dict = field(default_factory=dict)

    def to_dict(self) -> dict:
        return asdict(self)

    def summary(self) -> str:
        lines = [f"fine-tuned on {self.n_train_images} images -> {self.detector}, {self.crop_model} "
                 f"({self.seconds / 60:.1f} min)"]
        for mode, m in self.val.items():
            lines.append(f"  val ({self.n_val_images} images) refine {mode:<5}: pose mAP50-95 "
                         f"{100 * m['pose_map50_95']:.1f} @0.025, box mAP50 {100 * m['box_map50']:.1f}, "
                         f"corner median {m['corner_median_px']:.2f} px, {m['n_matched']}/{m['n_gt']} gates")
        return "\n".join(lines)


def _split_sizes(data: Path) -> tuple[int, int]:
    from gatepose.dataset.yolo_yaml import dataset_images

    train, _ = dataset_images(data, "train")
    try:
        val = len(dataset_images(data, "val")[0])
    except InputError:
        val = 0
    return len(train), val


def _curriculum(cfg: FinetuneConfig, n_train: int):
    """The detector stages as a CurriculumConfig (epochs from images seen)."""
    from gatepose.train.config import CurriculumConfig, StageConfig

    stages = []
    for i, (sigma, samples, lr0) in enumerate(zip(cfg.sigmas, cfg.stage_samples, cfg.lr0)):
        epochs = int(min(cfg.max_epochs, max(cfg.min_epochs, math.ceil(int(samples) / max(n_train, 1)))))
        args = {} if i == 0 else {"mosaic": 0.0, "warmup_bias_lr": 0.0, "warmup_epochs": 0.0}
        # no per-epoch validation: the val split is the measure, not a model selector
        args.update(val=False, plots=False, freeze=int(cfg.freeze) or None)
        stages.append(StageConfig(name=f"stage{i + 1}-sigma{sigma:g}", sigma=float(sigma), epochs=epochs,
                                  lr0=float(lr0), args=args))
    return CurriculumConfig(model="yolov8n-pose.yaml", imgsz=cfg.imgsz, batch=cfg.batch, seed=cfg.seed,
                            threads=cfg.threads, common=dict(cfg.augment), stages=tuple(stages),
                            straight=stages[-1])


def _deadline_callback(cfg: FinetuneConfig, curriculum):
    """Ultralytics callback: stop a stage when its share of the budget is spent."""
    total = sum(int(k) for k in cfg.stage_samples) * cfg.detector_seeds  # each member its part
    share = {s.name: cfg.budget_min * 60 * cfg.detector_share * int(k) / total
             for s, k in zip(curriculum.stages, cfg.stage_samples)}
    started: dict = {}

    def on_fit_epoch_end(trainer):
        name = Path(str(trainer.save_dir)).name
        t0 = started.setdefault(name, getattr(trainer, "train_time_start", time.time()))
        if time.time() - t0 > share.get(name, math.inf):
            trainer.stop = True

    return {"on_fit_epoch_end": [on_fit_epoch_end]}


def _step(out: Path, name: str, fn) -> dict:
    """Run ``fn() -> dict`` once: its result is kept in ``out/steps/<name>.json``."""
    marker = out / "steps" / f"{name}.json"
    if marker.is_file():
        return json.loads(marker.read_text())
    t0 = time.time()
    res = fn()
    res["seconds"] = time.time() - t0
    marker.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_text(marker, json.dumps(res, indent=2, default=str))
    return res


def finetune(data: str | Path, out: str | Path, config: FinetuneConfig | None = None,
             progress: bool = True, score: Callable[[Path, Path, Path], dict] | None = None) -> FinetuneResult:
    """Fine-tune the detector and the crop model on ``data`` (a pose dataset YAML, e.g.
    from ``gatepose dataset import``) into the run folder ``out`` (see module docstring).

    Writes ``out/detector.onnx`` (+ ``.json`` sidecar), ``out/crop.onnx`` (+ sidecar) and
    ``out/finetune.json``; returns a :class:`FinetuneResult`. ``score(detector, crop_model,
    data) -> {mode: metrics}`` fills :attr:`FinetuneResult.val` when the data has a val split.
    """
    cfg = config or FinetuneConfig()
    data, out = Path(data), Path(out)
    n_train, n_val = _split_sizes(data)
    from gatepose.runtime.metadata import CROP_MODEL, shipped_model

    weights = Path(cfg.weights) if cfg.weights else shipped_model(DEFAULT_WEIGHTS)
    if not weights.is_file():
        raise InputError(f"{weights}: detector weights to start from not found")
    crop_init = None
    if cfg.crop_init:
        crop_init = shipped_model(CROP_MODEL) if cfg.crop_init == "shipped" else Path(cfg.crop_init)
        if not crop_init.is_file():
            raise InputError(f"{crop_init}: crop model to start from not found")
    out.mkdir(parents=True, exist_ok=True)
    _check_same_run(out, cfg, data)
    from tqdm import tqdm

    detector, crop_path = out / "detector.onnx", out / "crop.onnx"
    scored = bool(n_val and score is not None)
    det_data, n_det = (data, n_train) if cfg.mix_data is None else _mixed_yaml(data, cfg, out)
    steps: dict = {}  # each step's result, read by the steps after it
    plan = _detector_plan(cfg, det_data, out, weights, n_det, detector, steps)
    plan["crop"] = lambda: _train_crop(cfg, data, crop_path, crop_init, detector, progress)
    if scored:
        plan["val"] = lambda: score(detector, crop_path, data)
    for name, fn in tqdm(plan.items(), desc="finetune", unit="step", disable=not progress or None):
        steps[name] = _step(out, name, fn)
    val = {k: v for k, v in steps.get("val", {}).items() if k != "seconds"}
    res = FinetuneResult(out_dir=str(out), detector=str(detector), crop_model=str(crop_path),
                         n_train_images=n_train, n_val_images=n_val,
                         stages=[st for k, v in steps.items() if k.startswith("detector") for st in v["stages"]],
                         crop=steps["crop"], val=val, seconds=sum(float(st["seconds"]) for st in steps.values()),
                         config=_jsonable_config(cfg))
    atomic_write_text(out / "finetune.json", json.dumps(res.to_dict(), indent=2, default=str) + "\n")
    return res


#: Settings that may change between a run and its resumption (they do not change what is trained).
_RESUMABLE_KEYS = ("threads", "budget_min")


def _check_same_run(out: Path, cfg: FinetuneConfig, data: Path) -> None:
    """Record the run's settings in ``out/steps/run.json``; a resumed run must match them."""
    marker = out / "steps" / "run.json"
    now = {k: v for k, v in _jsonable_config(cfg).items() if k not in _RESUMABLE_KEYS}
    now["data"] = str(data.resolve())
    if marker.is_file():
        before = json.loads(marker.read_text())
        diff = sorted(k for k in set(now) | set(before) if now.get(k) != before.get(k))
        if diff:
            raise ConfigError(f"{out}: holds a fine-tuning run with other settings ({', '.join(diff)}); "
                              "use a new --out, or the same settings to resume")
        return
    marker.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_text(marker, json.dumps(now, indent=2, default=str) + "\n")


def _jsonable_config(cfg: FinetuneConfig) -> dict:
    d = asdict(cfg)
    return {k: (list(v) if isinstance(v, tuple) else v) for k, v in d.items()}


def _detector_plan(cfg: FinetuneConfig, data: Path, out: Path, weights: Path, n_train: int, detector: Path,
                   steps: dict) -> dict:
    """The detector's steps: train and export each member (seeds ``seed + k``), then, with
    ``detector_seeds`` > 1, their ensemble as ``detector``. One member keeps the names of a
    single run (steps ``detector`` / ``export``, ``detector-train/``, ``detector.onnx``)."""
    n = cfg.detector_seeds
    plan: dict = {}
    members = []
    for k in range(n):
        tag = "" if k == 0 else f"-seed{cfg.seed + k}"
        member = detector if n == 1 else out / "detector-members" / f"detector-seed{cfg.seed + k}.onnx"
        members.append(member)
        mcfg = replace(cfg, seed=cfg.seed + k)
        plan[f"detector{tag}"] = (lambda c=mcfg, t=tag: _train_detector(c, data, out / f"detector-train{t}",
                                                                        weights, n_train))
        plan[f"export{tag}"] = lambda t=tag, m=member: _export(steps[f"detector{t}"]["best"], cfg.imgsz, m)
    if n > 1:
        from gatepose.train.detector_ensemble import export_detector_ensemble

        plan["ensemble"] = lambda: {"model": str(detector), "members": [str(m) for m in members],
                                    "meta": export_detector_ensemble(members, detector)["ensemble"]}
    return plan


def _train_detector(cfg: FinetuneConfig, data: Path, train_dir: Path, weights: Path, n_train: int) -> dict:
    from gatepose.train.config import TrainRun
    from gatepose.train.curriculum import train_curriculum

    curriculum = _curriculum(cfg, n_train)
    res = train_curriculum(curriculum, TrainRun(data=data, weights=weights, out_dir=train_dir),
                           callbacks=_deadline_callback(cfg, curriculum))
    # the last epoch's weights: no model selection on the val split
    last = res.stages[-1].last if res.stages[-1].last.is_file() else res.best
    return {"best": str(last), "stages": [s.to_dict() for s in res.stages]}


def _mixed_yaml(data: Path, cfg: FinetuneConfig, out: Path) -> tuple[Path, int]:
    """``out/data-mixed.yaml``: ``data``'s train split plus a seeded subset of
    ``cfg.mix_data``'s train images (listed in ``out/mix-train.txt``); val and keypoint
    settings as ``data``'s. Returns (its path, training images in all)."""
    import numpy as np

    from gatepose.dataset.yolo_yaml import dataset_images
    from gatepose.train.dataset_yaml import write_dataset_yaml

    real, d = dataset_images(data, "train")
    sim, _ = dataset_images(cfg.mix_data, "train")
    k = min(len(sim), max(1, int(round(cfg.mix_ratio * len(real)))))
    pick = sorted(np.random.default_rng(cfg.seed).choice(len(sim), k, replace=False))
    lst = out / "mix-train.txt"
    atomic_write_text(lst, "".join(f"{sim[i].absolute()}\n" for i in pick))
    root = Path(d.get("path") or data.parent)
    root = root if root.is_absolute() else data.parent / root
    entries = d["train"] if isinstance(d["train"], list) else [d["train"]]
    mixed = {**d, "path": str(root.resolve()), "train": [str((root / e).resolve()) for e in entries] + [str(lst)]}
    return write_dataset_yaml(out / "data-mixed.yaml", mixed), len(real) + k


def _export(weights: str, imgsz: int, target: Path) -> dict:
    from gatepose.train.export import export_model

    r = export_model(weights, imgsz=imgsz, format="onnx", out=target)
    return {"model": str(r.model_path)}


def _train_crop(cfg: FinetuneConfig, data: Path, target: Path, init: Path | None, detector: Path,
                progress: bool) -> dict:
    from gatepose.train.crop_model import CropTrainConfig, train_crop_model

    ccfg = replace(CropTrainConfig(), **cfg.crop, init=None if init is None else str(init),
                   detector=str(detector), epochs=cfg.crop_epochs, lr=cfg.crop_lr, seed=cfg.seed, threads=cfg.threads,
                   zoom_below_px=cfg.crop_zoom_below_px)  # trained on the view the refiner will give it
    def summary(out: Path, c) -> dict:
        d = train_crop_model(data, out, c, progress=progress).to_dict()
        d.pop("history", None)
        return d

    if cfg.crop_seeds == 1:
        res = summary(target, ccfg)
    else:
        from gatepose.train.crop_ensemble import export_crop_ensemble

        members, summaries = [], []
        for k in range(cfg.crop_seeds):  # each member resumes on its own (<member>.run/last.pt)
            member = target.parent / "crop-members" / f"crop-seed{cfg.seed + k}.onnx"
            member.parent.mkdir(parents=True, exist_ok=True)
            members.append(member)
            summaries.append(summary(member, replace(ccfg, seed=cfg.seed + k)))
        export_crop_ensemble(members, target)
        res = {**summaries[0], "onnx_path": str(target), "seconds": sum(m["seconds"] for m in summaries),
               "members": summaries}
    _set_inference(target, {"zoom_below_px": float(cfg.crop_zoom_below_px), "rescore": bool(cfg.crop_rescore),
                            "looks": int(cfg.crop_looks)})
    return res


def _set_inference(model: Path, settings: dict) -> None:
    """Record inference settings of a trained crop model in its sidecar (``inference``), which
    :class:`gatepose.runtime.refine.crop.CropRefiner` reads as its defaults."""
    from gatepose.runtime.metadata import metadata_path_for, write_metadata

    side = metadata_path_for(model)
    meta = json.loads(side.read_text()) if side.is_file() else {}
    write_metadata(model, {**meta, "inference": {**meta.get("inference", {}), **settings}})
