"""train.export.export_model / `gatepose export` and runtime.metadata: files, sidecar, and exported models that agree with Ultralytics."""

from __future__ import annotations

import hashlib
import json

import numpy as np
import pytest

from gatepose.errors import ConfigError, InputError, MissingDependencyError
from gatepose.runtime.metadata import (default_export_path, metadata_path_for, model_input_size,
                                       read_metadata)
from gatepose.train.export import export_model

pytest.importorskip("ultralytics")


@pytest.fixture(scope="module")
def exported_96(tiny_pt, tmp_path_factory, yolo_offline_env):
    out = tmp_path_factory.mktemp("export") / "tiny_96.onnx"
    return export_model(tiny_pt, imgsz=96, format="onnx", out=out)


def test_onnx_export_files_and_sidecar(exported_96, tiny_pt):
    res = exported_96
    assert res.model_path.is_file() and res.metadata_path == metadata_path_for(res.model_path)
    side = json.loads(res.metadata_path.read_text())
    assert side["imgsz"] == [96, 96] and side["kpt_shape"] == [4, 3]
    assert side["names"] == {"0": "gate"} and side["precision"] == "fp32"
    assert side["kpt_oks_sigmas"] == [0.025] * 4  # the tiny model's training sigmas
    assert side["source_sha256"] == hashlib.sha256(tiny_pt.read_bytes()).hexdigest()
    assert side["exported_at"].endswith("+00:00")
    # the recorded output shape is what ONNX Runtime really produces: 12^2 + 6^2 + 3^2 anchors
    import onnxruntime as ort

    sess = ort.InferenceSession(str(res.model_path), providers=["CPUExecutionProvider"])
    y = sess.run(None, {sess.get_inputs()[0].name: np.zeros((1, 3, 96, 96), np.float32)})[0]
    assert list(y.shape) == side["output_shape"] == [1, 17, 189]
    meta = read_metadata(res.model_path)
    assert meta["imgsz"] == [96, 96] and meta["names"] == {0: "gate"}
    assert model_input_size(res.model_path) == model_input_size(meta) == 96
    assert model_input_size({"imgsz": [96, 128]}) is None and model_input_size({}) is None
    # no stray files from Ultralytics next to the output
    assert sorted(p.name for p in res.model_path.parent.iterdir()) == ["tiny_96.onnx", "tiny_96.onnx.json"]


def test_exported_model_matches_ultralytics_at_its_size(exported_96, tiny_pt, gate_images):
    import torch
    from ultralytics import YOLO

    from gatepose.runtime.detector import GateDetector

    torch.set_num_threads(1)
    yolo = YOLO(str(tiny_pt), task="pose")
    det = GateDetector(exported_96.model_path, conf=0.1, threads=1)
    assert det.input_hw == (96, 96)
    for img in gate_images[:3]:
        r = yolo.predict(img, imgsz=96, conf=0.1, rect=False, device="cpu", verbose=False)[0]
        ours = det.detect(img)
        assert len(ours) == len(r.boxes)
        for d, b, k in zip(ours, r.boxes.xyxy.numpy(), r.keypoints.data.numpy()):
            np.testing.assert_allclose(d.box_xyxy, b, atol=1.0)
            np.testing.assert_allclose(d.corners_px, k[:, :2], atol=0.5)


def test_openvino_export_runs_in_the_detector(tiny_pt, tmp_path, gate_images, exported_96):
    pytest.importorskip("openvino")
    from gatepose.runtime.detector import GateDetector

    res = export_model(tiny_pt, imgsz=96, format="openvino", out=tmp_path / "tiny_96_openvino_model")
    assert res.model_path.is_dir() and (res.model_path / "tiny_96.xml").is_file()
    assert res.metadata_path == res.model_path / "tiny_96.xml.json"
    ov_det = GateDetector(res.model_path, conf=0.1, threads=1, precision="f32")
    assert ov_det.backend_name == "openvino" and ov_det.metadata["imgsz"] == [96, 96]
    ort_det = GateDetector(exported_96.model_path, conf=0.1, threads=1)
    for img in gate_images[:3]:
        a, b = ort_det.detect(img), ov_det.detect(img)
        assert len(a) == len(b)
        for da, db in zip(a, b):
            np.testing.assert_allclose(da.corners_px, db.corners_px, atol=0.05)


@pytest.mark.slow  # trains or exports a network on the CPU
def test_fp16_onnx_close_to_fp32(tiny_pt, tmp_path, gate_images, exported_96):
    from gatepose.runtime.detector import GateDetector

    import shutil

    pt = tmp_path / "tiny-pose.pt"
    shutil.copy(tiny_pt, pt)
    res = export_model(pt, imgsz=96, format="onnx", half=True)  # default name next to the .pt
    assert res.model_path == tmp_path / "tiny-pose_96_fp16.onnx" and res.precision == "fp16"
    a = GateDetector(exported_96.model_path, conf=0.25, threads=1)
    b = GateDetector(res.model_path, conf=0.25, threads=1)
    for img in gate_images[:3]:
        da, db = a.detect(img), b.detect(img)
        if da:
            assert db
            np.testing.assert_allclose(da[0].corners_px, db[0].corners_px, atol=1.0)


def test_default_paths(tmp_path):
    pt = tmp_path / "gate.pt"
    assert default_export_path(pt, 224).name == "gate_224.onnx"
    assert default_export_path(pt, (192, 256), "openvino", "fp16").name == "gate_192x256_fp16_openvino_model"
    assert default_export_path(pt, 640, "engine", "fp16").name == "gate_640_fp16.engine"


def test_errors(tmp_path, tiny_pt):
    with pytest.raises(InputError):
        export_model(tmp_path / "nope.pt")
    bad = tmp_path / "m.onnx"
    bad.write_bytes(b"x")
    with pytest.raises(InputError):
        export_model(bad)
    with pytest.raises(ConfigError):
        export_model(tiny_pt, imgsz=100)  # not a multiple of 32
    with pytest.raises(ConfigError):
        export_model(tiny_pt, format="tflite")
    with pytest.raises(ConfigError):
        export_model(tiny_pt, int8=True)  # needs --data
    with pytest.raises(ConfigError):
        export_model(tiny_pt, half=True, int8=True, data=tmp_path / "d.yaml")


def _has_trt_gpu() -> bool:
    try:
        import tensorrt  # noqa: F401
        import torch

        return torch.cuda.is_available()
    except ImportError:
        return False


@pytest.mark.skipif(_has_trt_gpu(), reason="tensorrt and a GPU are present")
def test_engine_without_tensorrt_or_gpu_is_a_clear_error(tiny_pt):
    with pytest.raises((MissingDependencyError, ConfigError), match="engine"):
        export_model(tiny_pt, imgsz=96, format="engine")


@pytest.mark.gpu
@pytest.mark.skipif(not _has_trt_gpu(), reason="needs tensorrt and a CUDA GPU")
def test_engine_export_on_gpu(tiny_pt, tmp_path):
    res = export_model(tiny_pt, imgsz=128, format="engine", half=True, out=tmp_path / "tiny.engine")
    assert res.model_path.is_file() and res.model_path.stat().st_size > 0
    assert json.loads(res.metadata_path.read_text())["precision"] == "fp16"


def test_cli_export_json_and_error(tiny_pt, tmp_path, capsys):
    from gatepose.cli.main import main

    out = tmp_path / "cli.onnx"
    assert main(["export", "--model", str(tiny_pt), "--imgsz", "64", "--out", str(out), "--json"]) == 0
    printed = json.loads(capsys.readouterr().out)
    assert printed["imgsz"] == [64, 64] and out.is_file()
    rc = main(["export", "--model", str(tmp_path / "missing.pt")])
    assert rc == InputError.exit_code
    assert "missing.pt" in capsys.readouterr().err


@pytest.mark.slow
def test_int8_onnx_export_with_calibration_data(tiny_pt, tmp_path, gate_images, exported_96):
    from tests.data.make_tiny_model import write_dataset

    from gatepose.runtime.detector import GateDetector

    data = write_dataset(tmp_path / "ds", seed=3)
    res = export_model(tiny_pt, imgsz=96, int8=True, data=data, out=tmp_path / "tiny_96_int8.onnx")
    assert res.precision == "int8" and res.model_path.is_file()
    assert json.loads(res.metadata_path.read_text())["precision"] == "int8"
    # INT8 weights are about 4x smaller than fp32
    assert res.model_path.stat().st_size < 0.5 * exported_96.model_path.stat().st_size
    a = GateDetector(exported_96.model_path, threads=1)
    b = GateDetector(res.model_path, threads=1)
    found = 0
    for img in gate_images:
        da, db = a.detect(img), b.detect(img)
        if da and db:
            found += 1
            assert np.abs(da[0].corners_px - db[0].corners_px).max() < 10.0  # quantised, not broken
    assert found >= 1


def test_export_never_touches_the_network(tiny_pt, tmp_path, monkeypatch):
    import socket

    attempts = []

    def local(host) -> bool:
        return str(host) in ("127.0.0.1", "::1", "localhost", "") or str(host).startswith("127.")

    real_connect, real_gai = socket.socket.connect, socket.getaddrinfo

    def connect(self, address, *a, **k):
        host = address[0] if isinstance(address, tuple) else address
        if isinstance(address, tuple) and not local(host):
            attempts.append(address)
            raise OSError(f"blocked network connection to {address}")
        return real_connect(self, address, *a, **k)

    def getaddrinfo(host, *a, **k):
        h = host.decode() if isinstance(host, bytes) else host
        if h is not None and not local(h):
            attempts.append((h, "dns"))
            raise OSError(f"blocked name lookup {h}")
        return real_gai(host, *a, **k)

    monkeypatch.setattr(socket.socket, "connect", connect)
    monkeypatch.setattr(socket, "getaddrinfo", getaddrinfo)
    export_model(tiny_pt, imgsz=64, out=tmp_path / "net.onnx")
    assert attempts == []
