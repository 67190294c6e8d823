"""Starting the crop model from its ONNX export: the torch network reproduces ONNX Runtime."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("torch")
pytest.importorskip("onnx")

from gatepose.errors import InputError  # noqa: E402
from gatepose.runtime.refine.crop import DEFAULT_CROP_MODEL  # noqa: E402
from gatepose.train.crop_init import freeze_batchnorm, load_onnx_weights  # noqa: E402
from gatepose.train.crop_model import _build_net  # noqa: E402


def test_loaded_network_matches_onnx_runtime():
    import onnxruntime as ort
    import torch

    net = _build_net(64)
    load_onnx_weights(net, DEFAULT_CROP_MODEL)
    net.eval()
    x = np.random.default_rng(0).random((8, 3, 64, 64), dtype=np.float32)
    sess = ort.InferenceSession(str(DEFAULT_CROP_MODEL), providers=["CPUExecutionProvider"])
    ref = sess.run(None, {sess.get_inputs()[0].name: x})[0]
    with torch.no_grad():
        got = net(torch.from_numpy(x)).numpy()
    np.testing.assert_allclose(got, ref, rtol=1e-4, atol=1e-3)


def test_frozen_batchnorm_keeps_the_function_in_train_mode():
    import torch

    net = _build_net(64)
    load_onnx_weights(net, DEFAULT_CROP_MODEL)
    x = torch.from_numpy(np.random.default_rng(1).random((4, 3, 64, 64), dtype=np.float32))
    net.eval()
    with torch.no_grad():
        a = net(x)
    net.train()
    freeze_batchnorm(net)
    with torch.no_grad():
        b = net(x)
    torch.testing.assert_close(a, b)


@pytest.mark.parametrize("crop_px, make_file, match", [
    (64, lambda p: p / "missing.onnx", "not found"),
    (64, lambda p: (p / "junk.onnx").write_bytes(b"nope") and p / "junk.onnx", "not a readable ONNX"),
    (96, lambda p: DEFAULT_CROP_MODEL, None),  # a 96-px net has the same layers: loads
])
def test_bad_start_files(tmp_path: Path, crop_px, make_file, match):
    net = _build_net(crop_px)
    path = make_file(tmp_path)
    if match is None:
        load_onnx_weights(net, path)
        return
    with pytest.raises(InputError, match=match):
        load_onnx_weights(net, path)


def test_a_detector_onnx_is_not_a_crop_model():
    tiny = Path(__file__).parents[1] / "data" / "tiny-pose.onnx"
    with pytest.raises(InputError):
        load_onnx_weights(_build_net(64), tiny)
