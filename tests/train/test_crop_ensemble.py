"""Crop-model ensembles: the exported network's output is the mean of its members' ONNX
outputs (each run on its own by ONNX Runtime: the independent reference)."""

from __future__ import annotations

import json

import numpy as np
import pytest

pytest.importorskip("torch")

from gatepose.errors import ConfigError, InputError  # noqa: E402
from gatepose.train.crop_ensemble import export_crop_ensemble  # noqa: E402
from gatepose.train.crop_model import CropTrainConfig, train_crop_model  # noqa: E402

TINY = CropTrainConfig(crop_px=32, margin_px=4, epochs=1, batch=16, max_corners=100, val_frac=0.2)


@pytest.mark.slow  # trains two networks on the CPU
def test_ensemble_is_the_mean_of_its_members(tiny_dataset, tmp_path):
    import onnxruntime as ort
    from dataclasses import replace

    members = []
    for seed in (0, 1):
        p = tmp_path / f"m{seed}.onnx"
        train_crop_model(tiny_dataset.yaml_path, p, replace(TINY, seed=seed), progress=False)
        members.append(p)
    out = tmp_path / "ens.onnx"
    meta = export_crop_ensemble(members, out)
    assert meta["crop_px"] == 32 and meta["ensemble"] == [str(m) for m in members]
    assert json.loads(out.with_suffix(".onnx.json").read_text())["outputs"][3] == "quality"
    x = np.random.default_rng(0).random((5, 3, 32, 32), dtype=np.float32)

    def run(path):
        s = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
        return s.run(None, {"crops": x})[0]

    a, b, e = run(members[0]), run(members[1]), run(out)
    assert e.shape == (5, 4) and not np.allclose(a, b)  # two seeds differ
    np.testing.assert_allclose(e, (a + b) / 2, atol=1e-4)


def test_ensemble_errors(tmp_path):
    with pytest.raises(ConfigError, match="onnx"):
        export_crop_ensemble([tmp_path / "a.onnx"], tmp_path / "e.pt")
    with pytest.raises(InputError, match="checkpoint"):
        export_crop_ensemble([tmp_path / "a.onnx"], tmp_path / "e.onnx")
    with pytest.raises(ConfigError, match="at least one"):
        export_crop_ensemble([], tmp_path / "e.onnx")
