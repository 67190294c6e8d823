"""The pipeline configuration: YAML round trip, dotted overrides, errors naming the field,
the CLI's shared flag group building the same config as the YAML, FramePipeline.from_config."""

from __future__ import annotations

import argparse
from dataclasses import replace

import numpy as np
import pytest

from gatepose.camera import Camera
from gatepose.cli._common import add_pipeline_flags, pipeline_config
from gatepose.cli.main import main
from gatepose.config import config_to_dict, dump_config, load_config
from gatepose.errors import ConfigError
from gatepose.gate import GateModel
from gatepose.mapping import PaperMapper, TrackMapper
from gatepose.runtime.config import (DetectorConfig, MapperConfig, PipelineConfig, RefinementConfig,
                                     load_pipeline_config)
from gatepose.runtime.pipeline import FramePipeline

CUSTOM = PipelineConfig(
    detector=DetectorConfig(conf=0.3, iou=0.6, kpt_conf=0.4, imgsz=224, backend="openvino", threads=1),
    refine=RefinementConfig(mode="crop+edge", crop_model="m.onnx", crop_backend="ort"),
    mapper=MapperConfig(kind="track"))


def _parse(argv, **kw):
    p = argparse.ArgumentParser()
    add_pipeline_flags(p, **kw)
    return p.parse_args(argv)


@pytest.mark.parametrize("cfg", [PipelineConfig(), CUSTOM])
def test_yaml_round_trip(tmp_path, cfg):
    path = dump_config(cfg, tmp_path / "p.yaml")
    back = load_config(PipelineConfig, path)
    assert back == cfg
    assert config_to_dict(back) == config_to_dict(cfg)


def test_defaults_are_the_documented_ones():
    cfg = PipelineConfig()
    d = cfg.detector
    assert (d.conf, d.iou, d.kpt_conf, d.imgsz, d.backend, d.threads) == (0.25, 0.7, 0.5, None, None, 2)
    # the best measured path by default; the thesis' pipeline is the named preset
    assert (cfg.refine.mode, cfg.refine.crop_model, cfg.mapper.kind) == ("crop", None, "track")


def test_thesis_preset_is_the_paper_mapper_without_refinement(tmp_path):
    from gatepose.runtime.config import PRESETS, preset_path

    assert "thesis" in PRESETS and preset_path("thesis").is_file()
    cfg = load_pipeline_config("thesis")
    assert (cfg.refine.mode, cfg.mapper.kind) == ("none", "paper")
    assert cfg.detector == PipelineConfig().detector and cfg.mapper.paper == PipelineConfig().mapper.paper
    args = _parse(["-c", "thesis", "--conf", "0.3"])
    assert pipeline_config(args) == replace(cfg, detector=replace(cfg.detector, conf=0.3))
    with pytest.raises(ConfigError, match="not found"):  # a name that is no preset is a file path
        load_pipeline_config(str(tmp_path / "thesis2"))


def test_dotted_overrides_on_a_file(tmp_path):
    p = tmp_path / "p.yaml"
    p.write_text("detector:\n  conf: 0.4\nmapper:\n  kind: track\n  track:\n    min_hits: 3\n")
    cfg = load_pipeline_config(p, **{"detector.conf": 0.5, "refine.edge.band_max_px": 20.0})
    assert cfg.detector.conf == 0.5 and cfg.mapper.kind == "track" and cfg.mapper.track.min_hits == 3
    assert cfg.refine.edge.band_max_px == 20.0 and cfg.detector.iou == 0.7


@pytest.mark.parametrize("text, overrides, match", [
    ("detector:\n  confidence: 0.3\n", {}, r"detector: unknown field\(s\) confidence of DetectorConfig"),
    ("detector:\n  conf: high\n", {}, r"detector: conf must be float, got 'high'"),
    ("detector:\n  threads: 1.5\n", {}, r"detector: threads must be int"),
    ("", {"detector.conf": 1.5}, r"detector.conf must be in \[0, 1\]"),
    ("refine:\n  mode: fancy\n", {}, r"refine.mode must be one of"),
    ("mapper:\n  kind: both\n", {}, r"mapper.kind must be one of"),
    ("mapper:\n  paper:\n    alpha: 2\n", {}, r"alpha must be in \[0, 1\]"),
    ("refine:\n  crop:\n    complete_fallback: x\n", {}, "complete_fallback"),
    ("", {"detector.backend": "tensorrt"}, "detector.backend must be one of"),
])
def test_bad_keys_and_values_are_config_errors(tmp_path, text, overrides, match):
    p = tmp_path / "p.yaml"
    p.write_text(text)
    with pytest.raises(ConfigError, match=match):
        load_pipeline_config(p, **overrides)


def test_cli_flags_build_the_yaml_config(tmp_path):
    path = dump_config(CUSTOM, tmp_path / "p.yaml")
    from_flags = pipeline_config(_parse(
        ["--conf", "0.3", "--iou", "0.6", "--kpt-conf", "0.4", "--imgsz", "224", "--backend", "openvino",
         "--threads", "1", "--refine", "crop+edge", "--crop-model", "m.onnx", "--crop-backend", "ort",
         "--mapper", "track"]))
    assert from_flags == CUSTOM == pipeline_config(_parse(["-c", str(path)]))
    # flags win over the file; a file value holds where no flag is given
    mixed = pipeline_config(_parse(["--config", str(path), "--conf", "0.5"]))
    assert mixed.detector.conf == 0.5 and mixed.detector.imgsz == 224
    assert pipeline_config(_parse([])) == PipelineConfig()


def test_label_runs_stay_unrefined_unless_asked(tmp_path):
    assert pipeline_config(_parse([]), labels=True).refine.mode == "none"
    assert pipeline_config(_parse(["--refine", "edge"]), labels=True).refine.mode == "edge"
    p = tmp_path / "p.yaml"
    p.write_text("detector:\n  conf: 0.3\n")
    assert pipeline_config(_parse(["-c", str(p)]), labels=True).refine.mode == "crop"  # the file's (default)
    assert pipeline_config(_parse([]), labels=False).refine.mode == "crop"


def test_cli_flag_group_skip_and_choices():
    args = _parse(["--mapper", "both"], skip=("imgsz",), mapper_choices=("paper", "track", "both"))
    assert not hasattr(args, "imgsz")
    assert pipeline_config(args).mapper.kind == "track"  # "both" is the command's, not a config value
    with pytest.raises(SystemExit):
        _parse(["--backend", "tensorrt"])


def test_cli_bad_config_exits_3(tmp_path, capsys):
    p = tmp_path / "p.yaml"
    p.write_text("detector:\n  conf: high\n")
    assert main(["map", str(tmp_path), "--labels", "-c", str(p)]) == 3
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "detector: conf" in err and str(p) in err


def test_from_config_builds_the_stages():
    cam = Camera.preset("tii-ellipse-lemniscate")
    cfg = PipelineConfig(detector=DetectorConfig(kpt_conf=0.3), refine=RefinementConfig(mode="edge"),
                         mapper=MapperConfig(kind="track"))
    pipe = FramePipeline.from_config(cfg, cam, GateModel(), np.eye(4))
    assert isinstance(pipe.mapper, TrackMapper) and pipe.refine == "edge" and pipe.kpt_conf == 0.3
    assert pipe.pnp_config == cfg.pnp and pipe.detector is None
    plain = FramePipeline.from_config(load_pipeline_config("thesis"), cam, GateModel(), np.eye(4), mapper=False)
    assert plain.mapper is None and plain.refine == "none"
    assert isinstance(MapperConfig().make(), TrackMapper) and isinstance(MapperConfig().make("paper"), PaperMapper)
    assert MapperConfig(track=MapperConfig().track.__class__(min_hits=3)).make("track").config.min_hits == 3


def test_one_count_flag_name_old_names_hidden(capsys):
    from gatepose.cli.main import build_parser

    parser = build_parser()
    for argv, dest, value in [(["bag", "process", "b", "--model", "m", "--out", "o", "--max-images", "5"], "max_frames", 5),
                              (["bag", "process", "b", "--model", "m", "--out", "o", "--max-frames", "6"], "max_frames", 6),
                              (["bench", "speed", "--frames", "7"], "max_frames", 7),
                              (["bench", "speed"], "max_frames", 300),
                              (["map", "f", "--labels", "--max-frames", "8"], "max_frames", 8)]:
        assert getattr(parser.parse_args(argv), dest) == value
    with pytest.raises(SystemExit):
        parser.parse_args(["bag", "process", "--help"])
    out = capsys.readouterr().out
    assert "--max-frames" in out and "--max-images" not in out
    with pytest.raises(SystemExit):
        parser.parse_args(["bench", "speed", "--backend", "tensorrt"])
