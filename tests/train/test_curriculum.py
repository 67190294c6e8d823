"""Tiny curriculum runs: stages chain best weights, sigmas reach loss and validator, resume."""

from __future__ import annotations

import csv

import numpy as np
import pytest

from gatepose.train.config import CurriculumConfig, StageConfig, default_curriculum, load_curriculum
from gatepose.train.curriculum import stage_args

TINY = dict(imgsz=64, batch=4)


def _tiny_config(stages, straight=None) -> CurriculumConfig:
    base = default_curriculum()
    common = {**base.common, "plots": False}
    return CurriculumConfig(stages=tuple(stages), straight=straight or base.straight,
                            common=common, batch=4, imgsz=64)


def _probe():
    """Callbacks recording, per training, sigmas in loss / validator, start weights, threads."""
    import torch

    rec: list[dict] = []

    def start(trainer):
        w = next(p for n, p in trainer.model.named_parameters() if n.endswith("model.0.conv.weight"))
        rec.append({"save_dir": str(trainer.save_dir), "start_epoch": trainer.start_epoch,
                    "w0": w.detach().float().clone().numpy(), "threads": torch.get_num_threads()})

    def epoch_end(trainer):
        crit = getattr(trainer.model, "criterion", None)
        rec[-1]["loss_sigmas"] = crit.keypoint_loss.sigmas.detach().cpu().numpy().copy()
        rec[-1]["threads_epoch"] = torch.get_num_threads()

    def fit_end(trainer):
        if trainer.validator is not None and hasattr(trainer.validator, "sigma"):
            rec[-1]["val_sigma"] = np.asarray(trainer.validator.sigma).copy()

    return rec, {"on_train_start": [start], "on_train_epoch_end": [epoch_end],
                 "on_fit_epoch_end": [fit_end]}


def _conv0(pt):
    from ultralytics.nn.tasks import load_checkpoint

    model, _ = load_checkpoint(pt)
    return next(p for n, p in model.named_parameters()
                if n.endswith("model.0.conv.weight")).detach().float().numpy()


def test_config_file_is_thesis_default():
    cfg = load_curriculum("configs/curriculum.yaml")
    assert cfg == CurriculumConfig(**{**default_curriculum().__dict__, "source": cfg.source})
    assert [s.sigma for s in cfg.stages] == [0.25, 0.05, 0.025]
    assert [s.epochs for s in cfg.stages] == [50, 50, 50]
    lrs = [s.lr0 for s in cfg.stages]
    assert lrs == sorted(lrs, reverse=True) and len(set(lrs)) == 3
    a = stage_args(cfg, cfg.stages[0], data_yaml="d.yaml", out_dir="o", imgsz=224, device="cpu")
    assert a["optimizer"] == "AdamW" and a["cos_lr"] is False
    assert a["scale"] == 0.1 and a["translate"] == 0.1 and a["fliplr"] == 0.5
    assert a["mosaic"] == 1.0 and a["close_mosaic"] == 10 and a["amp"] is False
    assert "pretrained" not in a  # pretrained=False would re-initialise the chained weights
    b = stage_args(cfg, cfg.stages[1], data_yaml="d.yaml", out_dir="o", imgsz=224,
                   epochs_scale=0.1)
    assert b["epochs"] == 5 and b["mosaic"] == 0.0 and b["lr0"] == 0.001
    # On a GPU: bf16 autocast, which skips Ultralytics' AMP check (it downloads weights).
    g = stage_args(cfg, cfg.stages[2], data_yaml="d.yaml", out_dir="o", imgsz=224, device="0,1")
    assert g["amp"] == "bf16" and g["device"] == "0,1" and g["warmup_bias_lr"] == 0.0
    t = stage_args(cfg, StageConfig("t", 0.1, 5, 0.001, imgsz=320, time_h=0.5), data_yaml="d.yaml",
                   out_dir="o", imgsz=224, device="cpu")
    assert t["imgsz"] == 320 and t["time"] == 0.5


def test_cli_errors(tmp_path, capsys):
    from gatepose.cli.main import main

    assert main(["train", "--data", str(tmp_path / "missing.yaml")]) == 2
    bad = tmp_path / "c.yaml"
    bad.write_text("stages: []\n")
    assert main(["train", "--config", str(bad), "--data", str(bad)]) == 3
    err = capsys.readouterr().err
    assert "missing.yaml" in err and "c.yaml" in err and "Traceback" not in err


@pytest.mark.parametrize("field,value", [("sigma", 0.0), ("epochs", 0), ("lr0", -1.0),
                                         ("args", {"pretrained": False})])
def test_stage_config_rejects(field, value):
    from gatepose.errors import ConfigError

    kw = {"name": "s", "sigma": 0.1, field: value}
    with pytest.raises(ConfigError):
        StageConfig(**kw)


def test_bad_config_file(tmp_path):
    from gatepose.errors import ConfigError

    p = tmp_path / "c.yaml"
    p.write_text("stages:\n  - {name: a, sigma: 0.1, epoch: 3}\n")
    with pytest.raises(ConfigError, match=r"stages\[0\].*epoch"):
        load_curriculum(p)


@pytest.mark.slow  # trains or exports a network on the CPU
def test_curriculum_chains_stages_and_sigmas(tiny_dataset, tmp_path, no_network):
    from gatepose.train.config import TrainRun
    from gatepose.train.curriculum import train_curriculum

    # Stage 1 with a large lr0 so its 3 steps move the weights well beyond fp16 rounding.
    cfg = _tiny_config([StageConfig("a-sigma0.25", 0.25, 1, 0.01),
                        StageConfig("b-sigma0.025", 0.025, 1, 0.001, args={"mosaic": 0.0})])
    rec, cbs = _probe()
    res = train_curriculum(cfg, TrainRun(data=tiny_dataset.yaml_path, out_dir=tmp_path / "run",
                                         device="cpu", **TINY), callbacks=cbs)
    assert [s.name for s in res.stages] == ["a-sigma0.25", "b-sigma0.025"]
    assert len(rec) == 2
    # Sigmas of each stage's dataset YAML reach v8PoseLoss and PoseValidator.
    for r, sigma in zip(rec, (0.25, 0.025)):
        np.testing.assert_allclose(r["loss_sigmas"], [sigma] * 4, rtol=1e-6)
        np.testing.assert_allclose(r["val_sigma"], [sigma] * 4, rtol=1e-6)
        assert r["threads"] == 2 and r["threads_epoch"] == 2
    # Stage 2 starts from stage 1's best.pt (EMA weights, saved in fp16), not a fresh init.
    best1 = _conv0(res.stages[0].best)
    # A re-initialisation (pretrained=False) would restart from stage 1's seed-0 init.
    np.testing.assert_allclose(rec[1]["w0"], best1, atol=2e-4)
    assert np.abs(rec[1]["w0"] - rec[0]["w0"]).max() > 2e-3
    assert res.stages[1].init == str(res.stages[0].best)
    assert res.stages[0].best.is_file() and res.stages[1].best.is_file()
    assert res.best == res.stages[1].best and res.train_time_s > 0
    assert set(res.stages[1].metrics) >= {"pose_map50_95", "box_map50_95"}
    # A second call finds every stage done and trains nothing.
    rec2, cbs2 = _probe()
    again = train_curriculum(cfg, TrainRun(data=tiny_dataset.yaml_path, out_dir=tmp_path / "run",
                                           device="cpu", **TINY), callbacks=cbs2)
    assert rec2 == [] and all(s.skipped for s in again.stages)
    assert again.best == res.best


class _Interrupt(KeyboardInterrupt):
    pass


def test_interrupted_stage_resumes(tiny_dataset, tmp_path, no_network):
    from gatepose.train.config import TrainRun
    from gatepose.train.curriculum import train_curriculum

    straight = StageConfig("straight", 0.025, 2, 0.002, args={"mosaic": 0.0})
    cfg = _tiny_config([StageConfig("unused", 0.25, 1, 0.002)], straight=straight)

    def bomb(trainer):  # "kill" right after epoch 1's checkpoint was written
        raise _Interrupt

    with pytest.raises(_Interrupt):
        train_curriculum(cfg, TrainRun(data=tiny_dataset.yaml_path, out_dir=tmp_path / "run",
                                       device="cpu", straight=True, **TINY), callbacks={"on_model_save": [bomb]})
    last = tmp_path / "run" / "straight" / "weights" / "last.pt"
    assert last.is_file() and not (tmp_path / "run" / "straight" / "stage.json").exists()
    rec, cbs = _probe()
    res = train_curriculum(cfg, TrainRun(data=tiny_dataset.yaml_path, out_dir=tmp_path / "run",
                                         device="cpu", straight=True, **TINY), callbacks=cbs)
    assert len(res.stages) == 1 and res.stages[0].resumed
    assert rec[0]["start_epoch"] == 1  # continued at epoch 2 of 2, not from scratch
    np.testing.assert_allclose(rec[0]["loss_sigmas"], [0.025] * 4)
    with open(tmp_path / "run" / "straight" / "results.csv") as f:
        epochs = [int(float(r["epoch"])) for r in csv.DictReader(f)]
    assert epochs == [1, 2]
    assert res.stages[0].epochs == 2
