"""GateDetector against Ultralytics' own prediction (same weights, same images), and backends."""

from __future__ import annotations

import numpy as np
import pytest

from gatepose.containers import Detection
from gatepose.errors import ConfigError, InputError
from gatepose.runtime.detector import GateDetector, decode_pose_output, nms_xyxy


@pytest.fixture(scope="module")
def ultralytics_model(tiny_pt, yolo_offline_env):
    torch = pytest.importorskip("torch")
    torch.set_num_threads(1)
    from ultralytics import YOLO

    return YOLO(str(tiny_pt), task="pose")


def _ultra_predict(model, image, imgsz, conf, iou=0.7):
    r = model.predict(image, imgsz=imgsz, conf=conf, iou=iou, rect=False, device="cpu",
                      verbose=False, max_det=300)[0]
    return (r.boxes.xyxy.numpy(), r.boxes.conf.numpy(), r.keypoints.data.numpy())


def _assert_parity(dets: list[Detection], ref, conf):
    boxes, scores, kpts = ref
    ours_scores = np.array([d.score for d in dets])
    # a candidate within float noise of the threshold may fall either side
    near = lambda s: abs(s - conf) < 1e-4  # noqa: E731
    a = [d for d in dets if not near(d.score)]
    keep = [i for i, s in enumerate(scores) if not near(s)]
    assert len(a) == len(keep), f"kept {ours_scores} vs Ultralytics {scores}"
    for d, i in zip(a, keep):
        assert abs(d.score - scores[i]) < 1e-4
        np.testing.assert_allclose(d.box_xyxy, boxes[i], atol=1.0)
        np.testing.assert_allclose(d.corners_px, kpts[i, :, :2], atol=0.5)
        np.testing.assert_allclose(d.corner_conf, kpts[i, :, 2], atol=1e-3)


@pytest.mark.parametrize("conf", [0.25, 0.02])
def test_parity_with_ultralytics_predict(ultralytics_model, tiny_onnx, tiny_imgsz, gate_images, conf):
    det = GateDetector(tiny_onnx, conf=conf, threads=1)
    n_total = 0
    for img in gate_images:
        ref = _ultra_predict(ultralytics_model, img, tiny_imgsz, conf)
        dets = det.detect(img)
        _assert_parity(dets, ref, conf)
        n_total += len(dets)
    assert n_total >= len(gate_images)  # the tiny model does find the drawn gates


def test_parity_is_tight_not_just_within_tolerance(ultralytics_model, tiny_onnx, tiny_imgsz, gate_images):
    # fp32 ORT vs fp32 torch: agreement should be at float precision, far inside 0.5 px
    det = GateDetector(tiny_onnx, conf=0.25, threads=1)
    img = gate_images[1]
    boxes, scores, kpts = _ultra_predict(ultralytics_model, img, tiny_imgsz, 0.25)
    dets = det.detect(img)
    assert dets and len(dets) == len(scores)
    assert np.max(np.abs(dets[0].box_xyxy - boxes[0])) < 0.05
    assert np.max(np.abs(dets[0].corners_px - kpts[0, :, :2])) < 0.05


def test_detections_land_on_the_drawn_gate(tiny_detector, gate_images, gate_images_truth):
    hits = 0
    for img, (box, corners) in zip(gate_images, gate_images_truth):
        dets = tiny_detector.detect(img)
        if not dets:
            continue
        cx, cy = (dets[0].box_xyxy[:2] + dets[0].box_xyxy[2:]) / 2
        hits += abs(cx - box[0]) < box[2] / 4 and abs(cy - box[1]) < box[3] / 4
    assert hits >= len(gate_images) - 1


def test_batch_equals_single(tiny_detector, gate_images):
    batch = tiny_detector.detect_batch(gate_images)
    assert len(batch) == len(gate_images)
    for img, dets_b in zip(gate_images, batch):
        dets_s = tiny_detector.detect(img)
        assert len(dets_s) == len(dets_b)
        for a, b in zip(dets_s, dets_b):
            np.testing.assert_allclose(a.box_xyxy, b.box_xyxy, atol=1e-4)
            np.testing.assert_allclose(a.corners_px, b.corners_px, atol=1e-4)
    assert tiny_detector.detect_batch([]) == []


def test_openvino_agrees_with_ort(tiny_onnx, gate_images):
    pytest.importorskip("openvino")
    ort_det = GateDetector(tiny_onnx, backend="ort", conf=0.25, threads=1)
    ov_det = GateDetector(tiny_onnx, backend="openvino", conf=0.25, threads=1, precision="f32")
    assert ov_det.backend_name == "openvino" and ov_det.describe()["precision"] == "f32"
    for img in gate_images:
        a, b = ort_det.detect(img), ov_det.detect(img)
        assert len(a) == len(b)
        for da, db in zip(a, b):
            np.testing.assert_allclose(da.box_xyxy, db.box_xyxy, atol=0.05)
            np.testing.assert_allclose(da.corners_px, db.corners_px, atol=0.05)
            assert abs(da.score - db.score) < 1e-3


def test_openvino_default_precision_close_to_fp32(tiny_onnx, gate_images):
    pytest.importorskip("openvino")
    ref = GateDetector(tiny_onnx, backend="openvino", threads=1, precision="f32")
    dflt = GateDetector(tiny_onnx, backend="openvino", threads=1)  # bf16 on AMX CPUs
    for img in gate_images:
        a, b = ref.detect(img), dflt.detect(img)
        for da in a[:1]:
            assert b, "default precision lost the best detection"
            np.testing.assert_allclose(da.box_xyxy, b[0].box_xyxy, atol=3.0)


# ------------------------------------------------------------------ decoding and NMS

def _iou(a, b):
    ix = max(0.0, min(a[2], b[2]) - max(a[0], b[0]))
    iy = max(0.0, min(a[3], b[3]) - max(a[1], b[1]))
    inter = ix * iy
    return inter / ((a[2] - a[0]) * (a[3] - a[1]) + (b[2] - b[0]) * (b[3] - b[1]) - inter)


def test_nms_against_torchvision():
    torchvision = pytest.importorskip("torchvision")
    import torch

    rng = np.random.default_rng(3)
    for n in (200, 2500):  # the IoU-matrix path and the large-n loop
        xy = rng.uniform(0, 10 * np.sqrt(n), (n, 2))
        wh = rng.uniform(5, 40, (n, 2))
        boxes = np.concatenate([xy, xy + wh], 1)
        scores = rng.uniform(0, 1, n)
        for thr in (0.3, 0.5, 0.7):
            ours = nms_xyxy(boxes, scores, thr)
            ref = torchvision.ops.nms(torch.tensor(boxes), torch.tensor(scores), thr).numpy()
            np.testing.assert_array_equal(ours, ref)


def test_nms_hand_case():
    boxes = np.array([[0, 0, 10, 10], [1, 0, 11, 10], [20, 20, 30, 30], [0, 0, 10, 10.0]])
    scores = np.array([0.9, 0.8, 0.7, 0.95])
    # box 3 (0.95) suppresses 0 (IoU 1) and 1 (IoU 9/11 = 0.818 > 0.7); box 2 is separate
    assert nms_xyxy(boxes, scores, 0.7).tolist() == [3, 2]
    assert _iou(boxes[3], boxes[1]) == pytest.approx(90 / 110)
    # at IoU 0.85, box 1 (0.818) survives
    assert nms_xyxy(boxes, scores, 0.85).tolist() == [3, 1, 2]


def test_decode_hand_built_output():
    n = 6
    raw = np.zeros((17, n), np.float32)
    raw[0:4, 0] = [50, 40, 20, 10]  # cx cy w h
    raw[4, 0] = 0.9
    raw[5:, 0] = np.array([[41, 36, .9], [59, 36, .8], [59, 44, .7], [41, 44, .6]]).ravel()
    raw[0:4, 1] = [51, 40, 20, 10]  # overlaps detection 0 heavily, lower score
    raw[4, 1] = 0.5
    raw[0:4, 2] = [10, 10, 4, 4]
    raw[4, 2] = 0.2  # below conf
    d = decode_pose_output(raw, nc=1, nkpt=4, conf=0.25, iou=0.7)
    assert d["score"].tolist() == pytest.approx([0.9])
    np.testing.assert_allclose(d["box_xyxy"][0], [40, 35, 60, 45])
    np.testing.assert_allclose(d["kpts"][0, :, 2], [.9, .8, .7, .6], atol=1e-6)
    with pytest.raises(ValueError):
        decode_pose_output(raw[:16], nc=1, nkpt=4)


# ------------------------------------------------------------------ errors

def test_errors(tmp_path, tiny_onnx):
    with pytest.raises(InputError):
        GateDetector(tmp_path / "missing.onnx")
    bad = tmp_path / "model.tflite"
    bad.write_bytes(b"x")
    with pytest.raises(InputError):
        GateDetector(bad)
    junk = tmp_path / "junk.onnx"
    junk.write_bytes(b"not a model")
    with pytest.raises(InputError):
        GateDetector(junk)
    with pytest.raises(ConfigError):
        GateDetector(tiny_onnx, imgsz=224)  # fixed 128 model
    with pytest.raises(ConfigError):
        GateDetector(tiny_onnx, backend="tensorflow")
    with pytest.raises(ConfigError):
        GateDetector(tiny_onnx, conf=1.5)
    det = GateDetector(tiny_onnx, threads=1)
    with pytest.raises(InputError):
        det.detect(np.zeros((10, 10), np.uint8))
    with pytest.raises(InputError):
        det.detect(np.zeros((10, 10, 3), np.float32))


def _reduce_model(path, in_shape, axes, keepdims):
    """ONNX whose output is ``ReduceMean(input, axes, keepdims)`` (shapes declared exactly)."""
    import onnx
    from onnx import TensorProto, helper

    out_shape = [1 if i in axes else d for i, d in enumerate(in_shape)
                 if keepdims or i not in axes]
    x = helper.make_tensor_value_info("images", TensorProto.FLOAT, list(in_shape))
    y = helper.make_tensor_value_info("out", TensorProto.FLOAT, out_shape)
    node = helper.make_node("ReduceMean", ["images"], ["out"], axes=list(axes), keepdims=keepdims)
    m = helper.make_model(helper.make_graph([node], "wrong", [x], [y]),
                          opset_imports=[helper.make_opsetid("", 13)])
    m.ir_version = 8
    onnx.save(m, str(path))
    return path


def test_wrong_model_shapes_name_the_file_and_the_problem(tmp_path):
    """The crop model as --model, a model with another head and a 1-channel model: one
    InputError naming the file, at construction (not a ValueError at the first frame)."""
    from gatepose.runtime.metadata import CROP_MODEL, shipped_model

    crop = shipped_model(CROP_MODEL)  # input (n, 3, 64, 64), output (n, 4)
    with pytest.raises(InputError, match=r"crop model.*--crop-model") as e:
        GateDetector(crop, threads=1)
    assert CROP_MODEL in str(e.value)
    head = _reduce_model(tmp_path / "head3.onnx", (1, 3, 32, 32), [3], 0)  # output (1, 3, 32)
    with pytest.raises(InputError, match=r"head3\.onnx: model output \(1, 3, 32\) is not a pose "
                                         r"head.*= 17, N\)"):
        GateDetector(head, threads=1)
    flat = _reduce_model(tmp_path / "flat.onnx", (1, 3, 32, 32), [1, 2, 3], 1)  # 4-D output
    with pytest.raises(InputError, match=r"flat\.onnx: model output \(1, 1, 1, 1\)"):
        GateDetector(flat, threads=1)
    grey = _reduce_model(tmp_path / "grey.onnx", (1, 1, 32, 32), [2, 3], 0)  # 1-channel input
    with pytest.raises(InputError, match=r"grey\.onnx.*1 channels"):
        GateDetector(grey, threads=1)


def test_metadata_from_sidecar(tiny_detector):
    m = tiny_detector.metadata
    assert m["kpt_shape"] == [4, 3] and m["names"] == {0: "gate"} and m["imgsz"] == [128, 128]
    assert tiny_detector.input_hw == (128, 128)


def test_embedded_metadata_without_sidecar(tmp_path, tiny_onnx, gate_images):
    import shutil

    bare = tmp_path / "bare.onnx"
    shutil.copy(tiny_onnx, bare)  # Ultralytics' own metadata_props only, no gatepose sidecar
    det = GateDetector(bare, threads=1)
    assert det.metadata["imgsz"] == [128, 128] and det.metadata["kpt_shape"] == [4, 3]
    assert det.metadata["names"] == {0: "gate"} and "schema" not in det.metadata
    ref = GateDetector(tiny_onnx, threads=1)
    a, b = det.detect(gate_images[0]), ref.detect(gate_images[0])
    assert len(a) == len(b) and all(np.allclose(x.corners_px, y.corners_px) for x, y in zip(a, b))


def test_thread_safe_preprocess_from_a_prefetch_thread(tiny_detector, gate_images):
    from gatepose.runtime.stream import Prefetcher

    seq = [tiny_detector.detect(im) for im in gate_images]
    with Prefetcher(tiny_detector.preprocess, gate_images, depth=3) as pf:
        par = [tiny_detector.postprocess(tiny_detector.infer(x)[0], p) for _, (x, p) in pf]
    for a, b in zip(seq, par):
        assert len(a) == len(b)
        for da, db in zip(a, b):
            np.testing.assert_array_equal(da.corners_px, db.corners_px)
