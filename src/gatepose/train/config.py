"""Curriculum configuration: stages of sigma / epochs / learning rate, loadable from YAML.

Defaults reproduce the thesis (4.2-4.3): three stages with OKS sigmas 0.25 -> 0.05 ->
0.025 on every corner, each fine-tuning the previous stage's best weights for 50 epochs
from a lower initial learning rate; AdamW with a linear LR schedule; +-10 % scale and
translation, HSV, left-right flips, mosaic in the first epochs only.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from gatepose.errors import ConfigError

__all__ = ["StageConfig", "CurriculumConfig", "TrainRun", "load_curriculum", "THESIS_AUGMENT"]

# Thesis 4.2: "+-10% resize and translation, HSV color transformations, and random
# left-right flips. In the initial epochs, mosaic augmentation was also employed.
# AdamW optimizer along with a linear learning rate scheduler".
THESIS_AUGMENT: dict[str, Any] = {
    "optimizer": "AdamW",
    "cos_lr": False,  # linear schedule lr0 -> lr0 * lrf
    "lrf": 0.01,
    "scale": 0.1,
    "translate": 0.1,
    "hsv_h": 0.015,
    "hsv_s": 0.7,
    "hsv_v": 0.4,
    "fliplr": 0.5,  # uses the dataset's flip_idx [1, 0, 3, 2]
    "flipud": 0.0,
    "degrees": 0.0,
    "shear": 0.0,
    "perspective": 0.0,
    "mixup": 0.0,
    "mosaic": 1.0,
    "close_mosaic": 10,
}

# Fine-tuning stages: mosaic only "in the initial epochs" (stage 1); no bias-LR warmup
# kick (Ultralytics' warmup_bias_lr 0.1 is an AdamW step far larger than lr0).
_FINETUNE = {"mosaic": 0.0, "warmup_bias_lr": 0.0}

# Keys gatepose sets itself; a stage's ``args`` may not override them.
_RESERVED = {"data", "model", "project", "name", "exist_ok", "resume", "pretrained",
             "epochs", "lr0", "imgsz", "time", "device"}


@dataclass(frozen=True)
class StageConfig:
    """One curriculum stage.

    ``sigma``: OKS sigma of every corner (written to the stage's dataset YAML as
    ``kpt_oks_sigmas``, which Ultralytics' loss and validator both read);
    ``epochs``; ``lr0`` initial learning rate (AdamW); ``imgsz`` overrides the run's
    input size for this stage (None = the run's); ``time_h`` an Ultralytics ``time``
    budget in hours (the stage then re-plans its epochs to fit; None = no limit);
    ``args`` extra Ultralytics train arguments for this stage (e.g. ``mosaic: 0``).
    """

    name: str
    sigma: float
    epochs: int = 50
    lr0: float = 0.002
    imgsz: int | None = None
    time_h: float | None = None
    args: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        if not self.name or "/" in self.name:
            raise ConfigError(f"stage name {self.name!r} must be a non-empty folder name")
        if not (self.sigma > 0):
            raise ConfigError(f"stage {self.name}: sigma must be > 0, got {self.sigma}")
        if int(self.epochs) < 1:
            raise ConfigError(f"stage {self.name}: epochs must be >= 1, got {self.epochs}")
        if not (self.lr0 > 0):
            raise ConfigError(f"stage {self.name}: lr0 must be > 0, got {self.lr0}")
        bad = _RESERVED & set(self.args)
        if bad:
            raise ConfigError(f"stage {self.name}: args may not set {sorted(bad)} (set by gatepose)")


@dataclass(frozen=True)
class CurriculumConfig:
    """A whole training run: model, data, shared Ultralytics args, stages.

    ``model``: an Ultralytics pose model YAML by name (``yolov8n-pose.yaml``,
    ``yolo11n-pose.yaml``; built from scratch, nothing downloaded) or a ``.pt``;
    ``data``: dataset YAML from ``gatepose dataset build`` (may be given on the CLI);
    ``imgsz``: default input size; ``batch``; ``seed``; ``threads``: torch CPU threads;
    ``common``: Ultralytics train arguments shared by every stage (thesis augmentations);
    ``stages``: the curriculum; ``straight``: the single-stage comparison run
    (thesis Figure 4.2).
    """

    stages: tuple[StageConfig, ...]
    straight: StageConfig
    model: str = "yolov8n-pose.yaml"
    data: str | None = None
    imgsz: int = 224
    batch: int = 32
    seed: int = 0
    threads: int = 2
    workers: int = 8
    common: dict = field(default_factory=lambda: {**THESIS_AUGMENT, "patience": 100})
    source: str | None = None  # file it was loaded from

    def __post_init__(self) -> None:
        if not self.stages:
            raise ConfigError("curriculum needs at least one stage")
        names = [s.name for s in self.stages]
        if len(set(names)) != len(names):
            raise ConfigError(f"stage names must be unique, got {names}")
        bad = _RESERVED & set(self.common)
        if bad:
            raise ConfigError(f"common may not set {sorted(bad)} (set by gatepose)")

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)


@dataclass(frozen=True)
class TrainRun:
    """Where and how one :func:`~gatepose.train.curriculum.train_curriculum` call runs a
    :class:`CurriculumConfig` (its per-call overrides; YAML-loadable with ``load_config``).

    ``imgsz``: input size for stages without their own (None: the config's); ``device``:
    passed to Ultralytics (None: its choice; ``"cpu"``, ``"0"``, ``"0,1"``); ``weights``:
    stage 1 starts from these instead of the model YAML; ``straight``: train only
    ``config.straight`` (thesis Figure 4.2 comparison); ``data``: dataset YAML (overrides
    the config's); ``model``: model YAML name or .pt (overrides the config's); ``out_dir``:
    run folder, one sub-folder per stage; ``epochs_scale``: multiplies every stage's epochs
    (rounded, at least 1); ``batch``: overrides the config's batch size.
    """

    imgsz: int | None = None
    device: str | None = None
    weights: str | Path | None = None
    straight: bool = False
    data: str | Path | None = None
    model: str | None = None
    out_dir: str | Path = "runs/train"
    epochs_scale: float = 1.0
    batch: int | None = None


def default_curriculum() -> CurriculumConfig:
    """The thesis curriculum (used when no config file is given)."""
    return CurriculumConfig(
        stages=(
            StageConfig("s1-sigma0.25", 0.25, 50, 0.002),
            StageConfig("s2-sigma0.05", 0.05, 50, 0.001, args=dict(_FINETUNE)),
            StageConfig("s3-sigma0.025", 0.025, 50, 0.0005, args=dict(_FINETUNE)),
        ),
        straight=StageConfig("straight-sigma0.025", 0.025, 150, 0.002),
    )


def _stage(d: Any, where: str) -> StageConfig:
    if not isinstance(d, dict):
        raise ConfigError(f"{where}: expected a mapping, got {type(d).__name__}")
    known = {f.name for f in dataclasses.fields(StageConfig)}
    unknown = set(d) - known
    if unknown:
        raise ConfigError(f"{where}: unknown field(s) {sorted(unknown)} (known: {sorted(known)})")
    for req in ("name", "sigma"):
        if req not in d:
            raise ConfigError(f"{where}: missing field '{req}'")
    try:
        return StageConfig(name=str(d["name"]), sigma=float(d["sigma"]),
                           epochs=int(d.get("epochs", 50)), lr0=float(d.get("lr0", 0.002)),
                           imgsz=None if d.get("imgsz") is None else int(d["imgsz"]),
                           time_h=None if d.get("time_h") is None else float(d["time_h"]),
                           args=dict(d.get("args") or {}))
    except ConfigError as e:
        raise ConfigError(f"{where}: {e}") from None
    except (TypeError, ValueError) as e:
        raise ConfigError(f"{where}: {e}") from None


def load_curriculum(path: str | Path | None) -> CurriculumConfig:
    """Load a curriculum YAML (see ``configs/curriculum.yaml``); None -> thesis defaults.

    Raises ConfigError naming the file and field on a bad file.
    """
    if path is None:
        return default_curriculum()
    from gatepose.config import read_yaml_mapping

    path = Path(path)
    raw = read_yaml_mapping(path)
    known = {f.name for f in dataclasses.fields(CurriculumConfig)} - {"source"}
    unknown = set(raw) - known
    if unknown:
        raise ConfigError(f"{path}: unknown field(s) {sorted(unknown)} (known: {sorted(known)})")
    stages = raw.get("stages")
    if not isinstance(stages, list) or not stages:
        raise ConfigError(f"{path}: field 'stages' must be a non-empty list")
    default = default_curriculum()
    common = dict(THESIS_AUGMENT)
    common.update(raw.get("common") or {})
    try:
        return CurriculumConfig(
            stages=tuple(_stage(s, f"{path}: stages[{i}]") for i, s in enumerate(stages)),
            straight=_stage(raw["straight"], f"{path}: straight") if "straight" in raw
            else default.straight,
            model=str(raw.get("model", default.model)),
            data=None if raw.get("data") is None else str(raw["data"]),
            imgsz=int(raw.get("imgsz", default.imgsz)),
            batch=int(raw.get("batch", default.batch)),
            seed=int(raw.get("seed", default.seed)),
            threads=int(raw.get("threads", default.threads)),
            workers=int(raw.get("workers", default.workers)),
            common=common,
            source=str(path),
        )
    except ConfigError as e:
        if str(path) in str(e):
            raise
        raise ConfigError(f"{path}: {e}") from None
    except (TypeError, ValueError) as e:
        raise ConfigError(f"{path}: {e}") from None
