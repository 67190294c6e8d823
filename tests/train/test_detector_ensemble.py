"""Detector ensembles: the merged network's output is the mean of its members' outputs,
each member run on its own by ONNX Runtime (the independent reference)."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

onnx = pytest.importorskip("onnx")

from gatepose.errors import ConfigError, InputError  # noqa: E402
from gatepose.train.detector_ensemble import export_detector_ensemble  # noqa: E402

TINY = Path(__file__).resolve().parents[1] / "data" / "tiny-pose.onnx"


def perturbed_copy(src: Path, dst: Path, seed: int) -> Path:
    """``src`` with every float weight scaled by a seeded factor near 1: the same
    architecture and input, other weights (a stand-in for another training seed)."""
    from onnx import numpy_helper

    m = onnx.load(str(src))
    rng = np.random.default_rng(seed)
    for init in m.graph.initializer:
        w = numpy_helper.to_array(init)
        if w.dtype == np.float32 and w.ndim == 4:  # convolution kernels only
            w = w * rng.uniform(0.8, 1.2, size=(w.shape[0], 1, 1, 1)).astype(np.float32)
            init.CopyFrom(numpy_helper.from_array(w, init.name))
    onnx.save(m, str(dst))
    shutil.copy(str(src) + ".json", str(dst) + ".json")
    return dst


def run(path: Path, x: np.ndarray) -> np.ndarray:
    import onnxruntime as ort

    return ort.InferenceSession(str(path), providers=["CPUExecutionProvider"]).run(None, {"images": x})[0]


def test_ensemble_output_is_the_mean_of_its_members(tmp_path):
    a = perturbed_copy(TINY, tmp_path / "a.onnx", 1)
    b = perturbed_copy(TINY, tmp_path / "b.onnx", 2)
    out = tmp_path / "ens.onnx"
    meta = export_detector_ensemble([TINY, a, b], out)
    x = np.random.default_rng(0).random((1, 3, 128, 128), dtype=np.float32)
    ya, yb, yt, ye = run(a, x), run(b, x), run(TINY, x), run(out, x)
    assert ye.shape == yt.shape == (1, 17, 336) and not np.allclose(ya, yb)
    np.testing.assert_allclose(ye, (yt + ya + yb) / 3, rtol=1e-5, atol=1e-4)
    side = json.loads((tmp_path / "ens.onnx.json").read_text())
    assert side["imgsz"] == [128, 128] and side["kpt_shape"] == [4, 3]
    assert [m["model"] for m in side["ensemble"]] == ["tiny-pose.onnx", "a.onnx", "b.onnx"]
    assert meta["ensemble"] == side["ensemble"] and len(side["ensemble"][0]["sha256"]) == 64


def test_the_runtime_detector_runs_an_ensemble_as_a_model(tmp_path):
    """GateDetector on an ensemble of one model twice gives that model's detections."""
    from gatepose.runtime.detector import GateDetector

    out = tmp_path / "twice.onnx"
    export_detector_ensemble([TINY, TINY], out)
    img = (np.random.default_rng(3).random((96, 128, 3)) * 255).astype(np.uint8)
    one = GateDetector(TINY, conf=0.001).detect(img)
    two = GateDetector(out, conf=0.001).detect(img)
    assert len(one) == len(two) > 0
    for d1, d2 in zip(one, two):
        np.testing.assert_allclose(d2.corners_px, d1.corners_px, atol=1e-3)
        assert abs(d2.score - d1.score) < 1e-5


def test_openvino_runs_the_ensemble_as_onnx_runtime_does(tmp_path):
    pytest.importorskip("openvino")
    from gatepose.runtime.backends import open_backend

    out = tmp_path / "ens.onnx"
    export_detector_ensemble([TINY, perturbed_copy(TINY, tmp_path / "a.onnx", 1)], out)
    x = np.random.default_rng(1).random((1, 3, 128, 128), dtype=np.float32)
    got = open_backend(out, "openvino", threads=1, precision="f32").run(x)
    np.testing.assert_allclose(got, run(out, x), rtol=1e-4, atol=1e-3)


def test_ensemble_errors(tmp_path):
    with pytest.raises(ConfigError, match="onnx"):
        export_detector_ensemble([TINY], tmp_path / "e.pt")
    with pytest.raises(ConfigError, match="at least one"):
        export_detector_ensemble([], tmp_path / "e.onnx")
    with pytest.raises(InputError, match="nope.onnx: detector ensemble member not found"):
        export_detector_ensemble([TINY, tmp_path / "nope.onnx"], tmp_path / "e.onnx")
    crop = Path(__file__).resolve().parents[2] / "models" / "gatepose-corner-crop.onnx"
    with pytest.raises(InputError, match="not a pose detector export"):
        export_detector_ensemble([TINY, crop], tmp_path / "e.onnx")
    # another input size: another anchor grid, nothing to average per anchor
    m = onnx.load(str(TINY))
    m.graph.input[0].type.tensor_type.shape.dim[2].dim_value = 96
    other = tmp_path / "other.onnx"
    onnx.save(m, str(other))
    with pytest.raises(InputError, match="differ in input or output shape"):
        export_detector_ensemble([TINY, other], tmp_path / "e.onnx")
    assert not (tmp_path / "e.onnx").exists()
