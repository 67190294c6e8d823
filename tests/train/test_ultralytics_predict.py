"""Ultralytics' predict timed on the same images (the --versus-ultralytics half in train/)."""

from __future__ import annotations

from pathlib import Path

import cv2
import pytest

pytest.importorskip("ultralytics")

DATA = Path(__file__).resolve().parents[1] / "data"


@pytest.mark.slow
def test_time_predict_on_an_onnx_export(tmp_path):
    from tests.runtime.conftest import make_gate_images

    from gatepose.train.ultralytics_predict import PredictTiming, time_predict

    images, _ = make_gate_images(seed=3)
    paths = []
    for i, im in enumerate(images[:3]):
        paths.append(tmp_path / f"{i}.jpg")
        cv2.imwrite(str(paths[-1]), im)
    timing = PredictTiming(frames=4, warmup=1, threads=1, formats=("onnx", "no-such-format"))
    rows = time_predict(DATA / "tiny-pose.pt", paths, 128, timing, export_dir=tmp_path / "exp")
    onnx, bad = rows
    assert onnx["format"] == "onnx" and onnx["fps"] > 0 and onnx["median_ms"] > 0 and onnx["frames"] == 4
    assert Path(onnx["model"]).is_file() and onnx["imgsz"] == 128
    assert "error" in bad and "fps" not in bad  # a format that fails is reported, not raised


def test_time_predict_errors(tmp_path):
    from gatepose.errors import InputError
    from gatepose.train.ultralytics_predict import time_predict

    with pytest.raises(InputError, match="no images"):
        time_predict(DATA / "tiny-pose.pt", [], 128)
    with pytest.raises(InputError, match="not found"):
        time_predict(tmp_path / "x.pt", [tmp_path / "a.jpg"], 128)
