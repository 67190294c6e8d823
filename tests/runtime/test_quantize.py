"""int8 static quantisation: the QDQ model runs on both backends, stays close to fp32, keeps the
pose head's decoding float, and the faster model is picked by measurement."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from gatepose.errors import InputError
from gatepose.runtime.quantize import (crop_calibration, detector_calibration, faster_model, int8_path,
                                       quantize_model)

DATA = Path(__file__).resolve().parents[1] / "data"
TINY_ONNX = DATA / "tiny-pose.onnx"


@pytest.fixture(scope="module")
def tiny_int8(tmp_path_factory):
    from tests.runtime.conftest import make_gate_images

    images, _ = make_gate_images(seed=4)
    batches = detector_calibration(images, (128, 128))
    out = tmp_path_factory.mktemp("q") / int8_path(TINY_ONNX).name
    return quantize_model(TINY_ONNX, batches, out), images


def test_int8_detector_is_close_to_fp32_and_keeps_the_head_float(tiny_int8):
    import onnx

    from gatepose.runtime.detector import GateDetector

    q, images = tiny_int8
    assert q.name == "tiny-pose_int8.onnx"
    meta = json.loads(q.with_name(q.name + ".json").read_text())
    assert meta["precision"] == "int8" and meta["kpt_shape"] == [4, 3]
    ops = [n.op_type for n in onnx.load(str(q)).graph.node]
    assert "QuantizeLinear" in ops and "DequantizeLinear" in ops
    # the graph's output (boxes, scores and corners in one tensor) comes out of a float op
    g = onnx.load(str(q)).graph
    producer = {o: n for n in g.node for o in n.output}[g.output[0].name]
    assert producer.op_type not in ("DequantizeLinear", "QuantizeLinear")
    a, b = GateDetector(TINY_ONNX, threads=1), GateDetector(q, threads=1)
    for im in images[:3]:
        da, db = a.detect(im), b.detect(im)
        assert da and db
        assert abs(da[0].score - db[0].score) < 0.1  # the tiny model's corners are too loose to compare
        size = np.max(da[0].box_xyxy[2:] - da[0].box_xyxy[:2])
        assert np.abs(da[0].box_xyxy - db[0].box_xyxy).max() < 0.1 * size


def test_int8_runs_on_openvino(tiny_int8):
    pytest.importorskip("openvino")
    from gatepose.runtime.detector import GateDetector

    q, images = tiny_int8
    assert GateDetector(q, backend="openvino", threads=1).detect(images[0])


def test_faster_model_picks_by_measurement(tiny_int8):
    q, _ = tiny_int8
    x = np.full((1, 3, 128, 128), 0.5, np.float32)
    pick, t = faster_model(TINY_ONNX, q, "ort", x, threads=1, runs=3)
    assert pick in (TINY_ONNX, q) and t["fp32_ms"] > 0 and t["int8_ms"] > 0
    assert (pick == q) == (t["speedup"] >= 1.1)
    never, _ = faster_model(TINY_ONNX, q, "ort", x, threads=1, runs=3, min_gain=1e9)
    assert never == TINY_ONNX


def test_the_two_models_are_timed_in_turn(monkeypatch, tmp_path):
    """Interleaved ABBA rounds (block timing flipped the choice between runs on a 2-core
    machine): a model that takes 6 ms more per run is the slower one, and the runs alternate."""
    import time as _time

    import gatepose.runtime.backends as backends
    from gatepose.runtime import quantize

    calls = []

    class Slow:
        def __init__(self, path):
            self.name, self.ms = Path(path).stem, (6.0 if Path(path).stem == "a" else 0.0)

        def run(self, x):
            calls.append(self.name)
            _time.sleep(self.ms / 1e3)

    monkeypatch.setattr(backends, "open_backend", lambda path, backend, threads=2: Slow(path))
    a, b = tmp_path / "a.onnx", tmp_path / "b_int8.onnx"
    pick, t = quantize.faster_model(a, b, "ort", np.zeros((1, 3, 8, 8), np.float32), runs=4)
    assert pick == b and t["fp32_ms"] > 5.0 > t["int8_ms"] and t["speedup"] > 1.1
    assert calls[6:] == ["a", "b_int8", "b_int8", "a"] * 2  # after 3 warm-up runs each


def test_crop_calibration_cuts_flipped_crops_around_corners():
    rng = np.random.default_rng(0)
    img = rng.integers(0, 255, (100, 120, 3), np.uint8)
    corners = np.array([[[30, 30], [80, 30], [80, 70], [30, 70]]], float)
    (b,) = crop_calibration([img, img], [corners, np.zeros((0, 4, 2))], 16, shift_px=0.0)
    assert b.shape == (4, 3, 16, 16) and b.dtype == np.float32 and 0 <= b.min() and b.max() <= 1
    # tl's crop (not flipped): its pixel (8, 8) is the corner pixel
    np.testing.assert_allclose(b[0, :, 8, 8], img[30, 30] / 255.0, atol=1e-7)


def test_quantize_errors(tmp_path):
    with pytest.raises(InputError, match="fp32 .onnx"):
        quantize_model(tmp_path / "missing.onnx", [np.zeros((1, 3, 8, 8), np.float32)])
    with pytest.raises(InputError, match="calibration"):
        quantize_model(TINY_ONNX, [])


def test_float_scopes_and_raw_outputs_stay_float():
    from gatepose.runtime.quantize import _excluded_nodes

    names = _excluded_nodes(TINY_ONNX)
    assert any(n.endswith("dfl/conv/Conv") for n in names)
    assert any("/cv4." in n for n in names)  # the keypoint branch
    assert all("/cv2." not in n or n.endswith("2/Conv") for n in names)  # box branch: only its raw output conv
    assert not any(n.startswith("/model.0/") for n in names)


def test_an_int8_model_reports_int8(tiny_int8):
    from gatepose.runtime.detector import GateDetector

    q, _ = tiny_int8
    assert GateDetector(q, threads=1).describe()["precision"] == "int8"
    assert GateDetector(TINY_ONNX, threads=1).describe()["precision"] == "fp32"


@pytest.fixture()
def model_with_int8(tiny_int8, tmp_path):
    """The tiny fp32 model with its int8 copy beside it, as ``gatepose bench int8 --out`` leaves them."""
    import shutil

    q, images = tiny_int8
    fp32 = tmp_path / TINY_ONNX.name
    for src, dst in ((TINY_ONNX, fp32), (q, tmp_path / q.name)):
        shutil.copy(src, dst)
        shutil.copy(src.with_name(src.name + ".json"), dst.with_name(dst.name + ".json"))
    return fp32, tmp_path / q.name, images


@pytest.mark.parametrize("mode, beside, want, note, error", [
    ("off", True, "fp32", "", None),
    ("on", True, "int8", "int8: tiny-pose_int8.onnx", None),
    ("on", False, None, None, "no int8 model beside tiny-pose.onnx"),
    ("auto", False, "fp32", "no tiny-pose_int8.onnx beside the model", None),
    ("fast", True, None, None, "detector.int8 must be one of"),
])
def test_resolve_int8_table(model_with_int8, mode, beside, want, note, error):
    from gatepose.errors import ConfigError
    from gatepose.runtime.quantize import resolve_int8

    fp32, q, _ = model_with_int8
    if not beside:
        q.unlink()
    if error:
        with pytest.raises((InputError, ConfigError), match=error):
            resolve_int8(fp32, mode, None, (128, 128), threads=1)
        return
    path, said = resolve_int8(fp32, mode, None, (128, 128), threads=1)
    assert path == {"fp32": fp32, "int8": q}[want] and note in said


def test_resolve_int8_auto_follows_the_timing(model_with_int8, monkeypatch):
    import gatepose.runtime.quantize as quantize

    fp32, q, _ = model_with_int8
    seen = {}

    def fake(a, b, backend, x, threads=2, **kw):  # the measurement is faster_model's (tested above)
        seen.update(backend=backend, shape=x.shape)
        return Path(b), {"fp32_ms": 2.0, "int8_ms": 1.0, "speedup": 2.0, "chosen": Path(b).name}

    monkeypatch.setattr(quantize, "faster_model", fake)
    path, said = quantize.resolve_int8(fp32, "auto", "openvino", (96, 128), threads=1)
    assert path == q and seen == {"backend": "openvino", "shape": (1, 3, 96, 128)} and "-> tiny-pose_int8.onnx" in said
    path, _ = quantize.resolve_int8(q, "auto", "openvino", (96, 128))  # already int8: as given
    assert path == q


def test_detector_config_int8_runs_the_copy(model_with_int8):
    from gatepose.errors import ConfigError
    from gatepose.runtime.config import DetectorConfig
    from gatepose.runtime.detector import GateDetector

    fp32, q, images = model_with_int8
    det = DetectorConfig(int8="on", threads=1).make_detector(fp32)
    ref = GateDetector(q, threads=1)
    assert Path(det.model_path) == q and det.describe()["precision"] == "int8"
    a, b = det.detect(images[0]), ref.detect(images[0])
    assert len(a) == len(b) and np.array_equal(a[0].corners_px, b[0].corners_px)
    assert Path(DetectorConfig(threads=1).make_detector(fp32).model_path) == fp32  # off by default
    with pytest.raises(ConfigError, match="detector.int8"):
        DetectorConfig(int8="yes")


def test_val_with_int8_on_scores_the_copy(model_with_int8, tmp_path):
    from tests.data.make_tiny_model import write_dataset

    from gatepose.evaluation.keypoint_val import validate
    from gatepose.runtime.config import load_pipeline_config

    fp32, q, _ = model_with_int8
    data = write_dataset(tmp_path / "ds", seed=5)
    cfg = {"detector.threads": 1, "refine.mode": "none"}
    via_flag = validate(fp32, data, load_pipeline_config(**cfg, **{"detector.int8": "on"}), sigmas=0.25)
    direct = validate(q, data, load_pipeline_config(**cfg), sigmas=0.25)
    assert via_flag.pose_map50_95 == direct.pose_map50_95 and via_flag.box_map50 == direct.box_map50
    assert via_flag.corner_median_px == direct.corner_median_px


# --- the crop model's int8 copy (refine.crop_int8, --crop-int8) ---------------------------------

@pytest.fixture(scope="module")
def crop_with_int8(tmp_path_factory):
    """The shipped crop model and its int8 copy beside it, calibrated on drawn gates."""
    import shutil

    from gatepose.runtime.refine.crop import DEFAULT_CROP_MODEL
    from tests.runtime.conftest import make_gate_images

    d = tmp_path_factory.mktemp("crop8")
    fp32 = d / DEFAULT_CROP_MODEL.name
    shutil.copy(DEFAULT_CROP_MODEL, fp32)
    shutil.copy(str(DEFAULT_CROP_MODEL) + ".json", str(fp32) + ".json")
    images, truth = make_gate_images(seed=6)
    batches = crop_calibration(images, [np.asarray(c, float)[None] for _, c in truth], 64)
    return fp32, quantize_model(fp32, batches), images, truth


@pytest.mark.parametrize("mode, refine, beside, want, error", [
    ("off", "crop", True, "fp32", None),
    ("on", "crop", True, "int8", None),
    ("on", "crop+edge", True, "int8", None),
    ("on", "none", False, "fp32", None),   # no crop model runs: nothing to resolve
    ("on", "crop", False, None, "no int8 model beside gatepose-corner-crop.onnx.*refine.crop_int8 on"),
    ("auto", "crop", False, "fp32", None),
    ("fast", "crop", True, None, "refine.crop_int8 must be one of"),
])
def test_crop_int8_table(crop_with_int8, tmp_path, mode, refine, beside, want, error):
    import shutil

    from gatepose.errors import ConfigError
    from gatepose.runtime.config import RefinementConfig

    fp32, q, _, _ = crop_with_int8
    here = tmp_path / fp32.name
    for src in (fp32, q) if beside else (fp32,):
        shutil.copy(src, tmp_path / src.name)
    if error:
        with pytest.raises((InputError, ConfigError), match=error):
            RefinementConfig(mode=refine, crop_model=str(here), crop_int8=mode).crop_model_file(threads=1)
        return
    got = RefinementConfig(mode=refine, crop_model=str(here), crop_int8=mode).crop_model_file(threads=1)
    assert Path(got) == {"fp32": here, "int8": tmp_path / q.name}[want]


def test_crop_int8_auto_times_a_frame_of_crops(crop_with_int8, monkeypatch):
    import gatepose.runtime.quantize as quantize
    from gatepose.runtime.config import CROP_INT8_PROBE_BATCH, RefinementConfig

    fp32, q, _, _ = crop_with_int8
    seen = {}

    def fake(a, b, backend, x, threads=2, **kw):
        seen.update(backend=backend, shape=x.shape)
        return Path(b), {"fp32_ms": 2.0, "int8_ms": 1.0, "speedup": 2.0, "chosen": Path(b).name}

    monkeypatch.setattr(quantize, "faster_model", fake)
    got = RefinementConfig(crop_model=str(fp32), crop_int8="auto", crop_backend="openvino").crop_model_file(1)
    assert Path(got) == q and seen == {"backend": "openvino", "shape": (CROP_INT8_PROBE_BATCH, 3, 64, 64)}


def test_crop_int8_on_refines_as_the_int8_file_does(crop_with_int8):
    """The pipeline's refiner with crop_int8 on places the corners the int8 file places."""
    from gatepose.camera import Camera
    from gatepose.containers import Detection
    from gatepose.gate import GateModel
    from gatepose.runtime.config import PipelineConfig, RefinementConfig
    from gatepose.runtime.pipeline import FramePipeline
    from gatepose.runtime.refine.modes import make_refiner

    fp32, q, images, truth = crop_with_int8
    img, (box, corners) = images[0], truth[0]
    h, w = img.shape[:2]
    cam = Camera.pixel(w, h)
    c = np.asarray(corners, float) + 1.5
    det = Detection(box_xyxy=np.r_[c.min(0) - 5, c.max(0) + 5], score=0.9, corners_px=c, corner_conf=np.ones(4))
    cfg = PipelineConfig(refine=RefinementConfig(crop_model=str(fp32), crop_int8="on"))
    pipe = FramePipeline.from_config(cfg, cam, GateModel(), np.eye(4), mapper=False)
    got = pipe._refine_fn(img, [det])[0].corners_px
    ref = make_refiner("crop", cam, crop_model=q, threads=2)(img, [det])[0].corners_px
    plain = make_refiner("crop", cam, crop_model=fp32, threads=2)(img, [det])[0].corners_px
    np.testing.assert_array_equal(got, ref)
    assert not np.array_equal(got, plain)  # the int8 file places them (slightly) elsewhere
