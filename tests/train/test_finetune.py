"""Few-shot fine-tuning: detector + crop model in one resumable run (tiny data, tiny budget)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

pytest.importorskip("torch")
pytest.importorskip("ultralytics")

from gatepose.errors import ConfigError  # noqa: E402
from gatepose.app.finetune import run_finetune  # noqa: E402
from gatepose.train.finetune import FinetuneConfig, _curriculum, load_finetune_config  # noqa: E402

DATA = Path(__file__).resolve().parents[1] / "data"
TINY = dict(weights=str(DATA / "tiny-pose.pt"), imgsz=64, batch=4, sigmas=(0.05,), stage_samples=(8,),
            lr0=(0.001,), min_epochs=1, max_epochs=1, crop_epochs=1, budget_min=5.0)


def test_epochs_are_planned_in_images_seen():
    cfg = FinetuneConfig(stage_samples=(3000, 2000), min_epochs=5, max_epochs=300)
    few, many = _curriculum(cfg, 10), _curriculum(cfg, 1000)
    assert [s.epochs for s in few.stages] == [300, 200]
    assert [s.epochs for s in many.stages] == [5, 5]
    assert [s.sigma for s in few.stages] == [0.05, 0.025]
    # later stages without mosaic; no stage selects weights on the val split
    assert few.stages[1].args["mosaic"] == 0.0 and all(s.args["val"] is False for s in few.stages)


@pytest.mark.parametrize("kwargs, match", [
    ({"sigmas": (0.05,), "stage_samples": (1, 2)}, "one value per stage"),
    ({"imgsz": 100}, "multiple of 32"), ({"budget_min": 0}, "budget-min"),
    ({"detector_share": 1.0}, "detector_share"), ({"sigmas": (0.0, 0.025)}, "> 0"),
    ({"mix_ratio": 0.0}, "mix_ratio"), ({"crop": {"transpos": True}}, "unknown crop setting transpos"),
    ({"crop": {"epochs": 3}}, "unknown crop setting epochs"), ({"crop_seeds": 0}, "crop_seeds"),
    ({"crop": {"zoom_below_px": 30.0}}, "unknown crop setting zoom_below_px"),
    ({"detector_seeds": 0}, "detector_seeds"), ({"crop_zoom_below_px": -1.0}, "crop_zoom_below_px"),
    ({"crop_looks": 3}, "crop_looks"),
])
def test_bad_config(kwargs, match):
    with pytest.raises(ConfigError, match=match):
        FinetuneConfig(**kwargs)


def test_yaml_config_and_overrides(tmp_path):
    p = tmp_path / "ft.yaml"
    p.write_text("sigmas: [0.25, 0.05, 0.025]\nstage_samples: [10, 10, 10]\nlr0: [0.002, 0.001, 0.0005]\n"
                 "augment: {mosaic: 0.0}\ncrop: {transpose: true, epochs_typo: 1}\n")
    with pytest.raises(ConfigError, match="unknown crop setting epochs_typo"):
        load_finetune_config(p)
    p.write_text(p.read_text().replace(", epochs_typo: 1", ""))
    cfg = load_finetune_config(p, budget_min=12.0, seed=None)
    assert cfg.sigmas == (0.25, 0.05, 0.025) and cfg.budget_min == 12.0 and cfg.seed == 0
    assert cfg.augment["mosaic"] == 0.0 and cfg.augment["scale"] == 0.5  # merged with the defaults
    assert cfg.crop == {"batch": 64, "color_jitter": 0.3, "transpose": True}  # likewise
    p.write_text("sigma: 0.05\n")
    with pytest.raises(ConfigError, match="unknown key 'sigma'"):
        load_finetune_config(p)


def test_finetune_writes_both_models_scores_and_resumes(tiny_dataset, tmp_path, no_network):
    import onnxruntime as ort

    out = tmp_path / "run"
    res = run_finetune(tiny_dataset.yaml_path, out, FinetuneConfig(**TINY), progress=False)
    for name in ("detector.onnx", "detector.onnx.json", "crop.onnx", "crop.onnx.json", "finetune.json"):
        assert (out / name).is_file(), name
    sess = ort.InferenceSession(str(out / "detector.onnx"), providers=["CPUExecutionProvider"])
    assert list(sess.get_inputs()[0].shape)[-2:] == [64, 64]
    crop_meta = json.loads((out / "crop.onnx.json").read_text())
    assert crop_meta["config"]["init"] is None  # from scratch by default
    assert crop_meta["config"]["detector"] == str(out / "detector.onnx")
    assert crop_meta["inference"] == {"zoom_below_px": 60.0, "rescore": True, "looks": 2}
    assert set(res.val) == {"none", "crop"} and res.val["none"]["n_gt"] > 0
    assert res.n_train_images == tiny_dataset.n_images["train"] and res.n_val_images == tiny_dataset.n_images["val"]
    assert json.loads((out / "finetune.json").read_text())["val"] == json.loads(json.dumps(res.val))
    # two detectors by default (seeds 0, 1), each trained and exported, detector.onnx their mean
    members = [out / "detector-members" / f"detector-seed{k}.onnx" for k in (0, 1)]
    assert all(m.is_file() for m in members)
    assert (out / "detector-train").is_dir() and (out / "detector-train-seed1").is_dir()
    det_meta = json.loads((out / "detector.onnx.json").read_text())
    assert [m["model"] for m in det_meta["ensemble"]] == [m.name for m in members]
    assert len(res.stages) == 2  # one stage per member
    # a second call finds every step done and trains nothing
    mtime = (out / "detector.onnx").stat().st_mtime_ns
    again = run_finetune(tiny_dataset.yaml_path, out, FinetuneConfig(**TINY), progress=False)
    assert (out / "detector.onnx").stat().st_mtime_ns == mtime and again.val == res.val


def test_crop_model_from_the_shipped_one(tiny_dataset, tmp_path):
    res = run_finetune(tiny_dataset.yaml_path, tmp_path / "run",
                       FinetuneConfig(**{**TINY, "crop_init": "shipped", "crop_seeds": 1, "detector_seeds": 1}),
                       progress=False)
    meta = json.loads(Path(res.crop_model).with_suffix(".onnx.json").read_text())
    assert meta["config"]["init"].endswith("gatepose-corner-crop.onnx")
    assert "ensemble" not in meta and "members" not in res.crop  # crop_seeds 1: one model
    # detector_seeds 1: one detector, as a single run names it
    assert "ensemble" not in json.loads((tmp_path / "run" / "detector.onnx.json").read_text())
    assert not (tmp_path / "run" / "detector-members").exists() and len(res.stages) == 1


def test_cli_errors(tiny_dataset, tmp_path, capsys):
    from gatepose.cli.main import main

    assert main(["finetune", "--data", str(tmp_path / "nope.yaml"), "--out", str(tmp_path / "r")]) == 2
    assert main(["finetune", "--data", str(tiny_dataset.yaml_path), "--out", str(tmp_path / "r"),
                 "--budget-min", "0"]) == 3
    assert main(["finetune", "--data", str(tiny_dataset.yaml_path), "--out", str(tmp_path / "r"),
                 "--weights", str(tmp_path / "none.pt")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 3 and all(line.startswith("gatepose finetune: error:") for line in err)


def test_a_run_folder_refuses_other_settings(tiny_dataset, tmp_path):
    from gatepose.train.finetune import _check_same_run

    out = tmp_path / "run"
    _check_same_run(out, FinetuneConfig(**TINY), tiny_dataset.yaml_path)
    _check_same_run(out, FinetuneConfig(**{**TINY, "threads": 1, "budget_min": 9.0}), tiny_dataset.yaml_path)
    with pytest.raises(ConfigError, match=r"other settings \(lr0\)"):
        _check_same_run(out, FinetuneConfig(**{**TINY, "lr0": (0.01,)}), tiny_dataset.yaml_path)


def test_mixed_yaml_is_the_real_train_split_plus_a_seeded_sim_subset(tiny_dataset, tmp_path):
    """Ultralytics' own dataset check reads the mixed YAML: its train images are the real
    ones plus exactly round(mix_ratio * n_real) simulated ones, the val split unchanged."""
    from ultralytics.data.utils import check_det_dataset

    from gatepose.dataset.yolo_yaml import dataset_images
    from gatepose.train.finetune import _mixed_yaml

    real, _ = dataset_images(tiny_dataset.yaml_path, "train")
    cfg = FinetuneConfig(**{**TINY, "mix_data": str(tiny_dataset.yaml_path), "mix_ratio": 0.5})
    path, n = _mixed_yaml(Path(tiny_dataset.yaml_path), cfg, tmp_path)
    k = round(0.5 * len(real))
    assert n == len(real) + k
    listed = (tmp_path / "mix-train.txt").read_text().split()
    assert len(listed) == k and set(listed) <= {str(p.absolute()) for p in real}
    d = check_det_dataset(str(path))
    train = d["train"] if isinstance(d["train"], list) else [d["train"]]
    assert len(train) == 2 and dataset_images(path, "val")[0] == dataset_images(tiny_dataset.yaml_path, "val")[0]
    assert len(dataset_images(path, "train")[0]) == n
    again, _ = _mixed_yaml(Path(tiny_dataset.yaml_path), cfg, tmp_path / "b")
    assert (tmp_path / "b" / "mix-train.txt").read_text() == (tmp_path / "mix-train.txt").read_text()


@pytest.mark.slow  # a tiny fine-tune with two crop models
def test_crop_seeds_write_one_ensemble_crop_model(tiny_dataset, tmp_path):
    """``crop_seeds: 2``: two members (seeds 0, 1) under crop-members/ and crop.onnx their
    mean (its output on crops equals the mean of the members' ONNX outputs)."""
    import numpy as np
    import onnxruntime as ort

    out = tmp_path / "run"
    res = run_finetune(tiny_dataset.yaml_path, out, FinetuneConfig(**{**TINY, "crop_seeds": 2}), progress=False)
    members = [out / "crop-members" / f"crop-seed{k}.onnx" for k in (0, 1)]
    assert all(m.is_file() for m in members) and len(res.crop["members"]) == 2
    meta = json.loads((out / "crop.onnx.json").read_text())
    assert meta["ensemble"] == [str(m) for m in members] and meta["crop_px"] == 64
    x = np.random.default_rng(0).random((3, 3, 64, 64), dtype=np.float32)
    outs = [ort.InferenceSession(str(p), providers=["CPUExecutionProvider"]).run(None, {"crops": x})[0]
            for p in (*members, out / "crop.onnx")]
    np.testing.assert_allclose(outs[2], (outs[0] + outs[1]) / 2, atol=1e-4)
    assert set(res.val) == {"none", "crop"}
