"""Crop-model training on the tiny drawn-gate dataset: patches hold their corner where
the flip says, a short run exports an ONNX whose output equals torch's, resumes, and the
CLI command runs."""

from __future__ import annotations

import json

import numpy as np
import pytest

pytest.importorskip("torch")

from gatepose.errors import ConfigError  # noqa: E402
from gatepose.train.crop_model import CropTrainConfig, collect_corner_patches, train_crop_model  # noqa: E402

TINY = CropTrainConfig(crop_px=32, margin_px=4, epochs=2, batch=16, max_corners=200, val_frac=0.2)


def test_patches_hold_the_corner_as_a_top_left(tiny_dataset):
    from gatepose.dataset.labels import read_labels
    from gatepose.dataset.yolo_yaml import dataset_images, label_path

    patches, uv, groups = collect_corner_patches(tiny_dataset.yaml_path, "train", 24, progress=False)
    n_corners = sum(int(np.sum(np.asarray(lab.visibility) >= 2))
                    for p in dataset_images(tiny_dataset.yaml_path, "train")[0]
                    for lab in read_labels(label_path(p), 128, 96))
    assert len(patches) == len(uv) == len(groups) == n_corners
    assert patches.shape[1:] == (24, 24, 3) and patches.dtype == np.uint8
    # rounded corner at index 12, or 11 along a flipped axis (i -> 23 - i)
    assert np.all(np.abs(uv - 11.5) <= 1.0)
    # drawn gates are dark frames on brighter noise: the opening's side (lower right of a
    # tl-looking corner) is brighter than the frame's (upper left) on average
    q = patches.astype(float).mean(axis=(0, 3))
    assert q[14:20, 14:20].mean() > q[4:10, 4:10].mean()


def test_train_export_parity_and_resume(tiny_dataset, tmp_path):
    import onnxruntime as ort
    import torch

    from gatepose.train.crop_model import _build_net

    out = tmp_path / "crop.onnx"
    res = train_crop_model(tiny_dataset.yaml_path, out, TINY, progress=False)
    assert out.is_file() and res.epochs == 2 and len(res.history) == 2 and res.n_val > 0
    meta = json.loads(out.with_suffix(".onnx.json").read_text())
    assert meta["crop_px"] == 32 and meta["config"]["seed"] == 0
    # ONNX Runtime == torch on the trained weights (from the checkpoint)
    st = torch.load(tmp_path / "crop.run" / "last.pt", weights_only=False)
    net = _build_net(32)
    net.load_state_dict(st["net"])
    net.eval()
    x = np.random.default_rng(0).random((5, 3, 32, 32), dtype=np.float32)
    with torch.no_grad():
        ref = net(torch.from_numpy(x)).numpy()
    got = ort.InferenceSession(str(out), providers=["CPUExecutionProvider"]).run(None, {"crops": x})[0]
    np.testing.assert_allclose(got, ref, atol=1e-4)
    assert np.all((got[:, :2] >= 0) & (got[:, :2] <= 31)) and np.all(got[:, 2] > 0)
    # a re-run with the same config resumes after the last epoch: same history, same model
    again = train_crop_model(tiny_dataset.yaml_path, out, TINY, progress=False)
    assert again.history == res.history
    assert again.val_median_px == pytest.approx(res.val_median_px)


def test_deterministic_for_a_seed(tiny_dataset, tmp_path):
    one = CropTrainConfig(**{**TINY.__dict__, "epochs": 1})
    a = train_crop_model(tiny_dataset.yaml_path, tmp_path / "a.onnx", one, progress=False)
    b = train_crop_model(tiny_dataset.yaml_path, tmp_path / "b.onnx", one, progress=False)
    assert a.history == b.history


@pytest.mark.parametrize("kwargs, match", [({"crop_px": 30}, "multiple of 8"), ({"epochs": 0}, "epochs")])
def test_bad_config(kwargs, match):
    with pytest.raises(ConfigError, match=match):
        CropTrainConfig(**kwargs)


def test_cli_train_crop_and_val_with_it(tiny_dataset, tmp_path, capsys):
    from gatepose.cli.main import main

    out = tmp_path / "c.onnx"
    rc = main(["train-crop", "--data", str(tiny_dataset.yaml_path), "--out", str(out), "--epochs", "1",
               "--max-corners", "100", "--batch", "16", "--json"])
    assert rc == 0 and out.is_file()
    d = json.loads(capsys.readouterr().out)
    assert d["epochs"] == 1 and d["onnx_path"] == str(out)
    assert main(["train-crop", "--data", str(tiny_dataset.yaml_path), "--out", str(tmp_path / "c.pt")]) == 3
    capsys.readouterr()
    from pathlib import Path

    model = Path(__file__).resolve().parents[1] / "data" / "tiny-pose.onnx"
    rc = main(["val", "--model", str(model), "--data", str(tiny_dataset.yaml_path), "--refine", "crop",
               "--crop-model", str(out), "--json"])
    assert rc == 0
    v = json.loads(capsys.readouterr().out)
    assert v["refine"] == "crop"
