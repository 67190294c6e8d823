"""FramePipeline: detector -> PnP -> map, T_w_c composition, refinement hook, no torch."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from gatepose.camera import Camera
from gatepose.containers import Detection
from gatepose.errors import ConfigError
from gatepose.gate import GateModel
from gatepose.geometry import invert, rpy_to_matrix, se3
from gatepose.mapping import PaperMapper, TrackMapper
from gatepose.runtime.pipeline import FramePipeline, labels_to_detections

CAM = Camera.preset("tii-ellipse-lemniscate")
GATE = GateModel()
T_B_C = se3(np.array([[0.0, 0, 1], [-1, 0, 0], [0, -1, 0]]), [0.1, 0.0, 0.05])  # camera looking forward
T_W_G = se3(np.eye(3), [6.0, 0.3, 1.5])  # gate normal +x, in front of a drone looking +x


class FakeDetector:
    """Projects the true gate with the camera pose it is told about (an oracle detector)."""

    def __init__(self):
        self.T_w_c = None
        self.calls = 0

    def detect(self, image_bgr):
        self.calls += 1
        T_c_g = invert(self.T_w_c) @ T_W_G
        pix, ok = CAM.project(GATE.inner_corners() @ T_c_g[:3, :3].T + T_c_g[:3, 3])
        assert ok.all()
        box = np.r_[pix.min(0), pix.max(0)]
        return [Detection(box, 0.9, pix, np.array([0.9, 0.9, 0.9, 0.9])),
                Detection(box, 0.5, pix, np.array([0.9, 0.1, 0.9, 0.9]))]  # one corner not confident


@pytest.mark.parametrize("mapper_cls", [PaperMapper, TrackMapper])
def test_process_maps_the_gate(mapper_cls):
    det = FakeDetector()
    mapper = mapper_cls()
    pipe = FramePipeline(det, CAM, GATE, T_B_C, mapper)
    img = np.zeros((480, 640, 3), np.uint8)
    n = 12  # TrackMapper lists a gate after its 10-pose robust start
    for k in range(n):
        T_w_b = se3(rpy_to_matrix([0.0, 0.0, 0.01 * k]), [0.12 * k, 0.0, 1.5])
        det.T_w_c = T_w_b @ T_B_C
        res = pipe.process(img, T_w_b)
        np.testing.assert_allclose(res.T_w_c, T_w_b @ T_B_C)
        assert len(res.detections) == 2 and len(res.poses) == 2
        assert res.poses[0].ok and not res.poses[1].ok
        assert res.poses[1].reason == "fewer than 4 visible corners"
    assert det.calls == n
    assert len(mapper.gates) == 1 and mapper.hits == [n]
    np.testing.assert_allclose(mapper.gates[0].T_w_g, T_W_G, atol=1e-6)


def test_missing_state_estimate_does_not_map():
    det = FakeDetector()
    mapper = PaperMapper()
    pipe = FramePipeline(det, CAM, GATE, T_B_C, mapper)
    det.T_w_c = se3(np.eye(3), [0.0, 0, 1.5]) @ T_B_C
    res = pipe.process(np.zeros((480, 640, 3), np.uint8), np.full((4, 4), np.nan))
    assert np.all(np.isnan(res.T_w_c)) and res.poses[0].ok
    assert mapper.gates == []


def test_edge_refinement_is_called(monkeypatch):
    import gatepose.runtime.refine.edge as refine_mod

    seen = []

    def fake_refine(image, detection, camera, gate_model, config=None):
        seen.append(detection.score)
        return detection.with_corners(detection.corners_px, np.ones(4))

    monkeypatch.setattr(refine_mod, "refine_detection", fake_refine)
    det = FakeDetector()
    det.T_w_c = se3(np.eye(3), [0.0, 0, 1.5]) @ T_B_C
    pipe = FramePipeline(det, CAM, GATE, T_B_C, None, refine="edge")
    res = pipe.process(np.zeros((480, 640, 3), np.uint8), se3(np.eye(3), [0.0, 0, 1.5]))
    assert seen == [0.9, 0.5]
    assert np.all(res.detections[0].corner_quality == 1.0)


def test_from_config_passes_threads_to_the_crop_refiner(recorded_refiner):
    from gatepose.runtime.config import DetectorConfig, PipelineConfig, RefinementConfig

    seen = recorded_refiner
    config = PipelineConfig(detector=DetectorConfig(threads=1), refine=RefinementConfig(mode="crop"))
    FramePipeline.from_config(config, CAM, GATE, T_B_C, detector=FakeDetector(), mapper=False)
    assert seen["mode"] == "crop" and seen["threads"] == 1


def test_labels_to_detections():
    from gatepose.containers import GateLabel

    lab = GateLabel([100, 100, 50, 50], [[80, 80], [120, 80], [120, 120], [80, 120]], [2, 1, 2, 0])
    d = labels_to_detections([lab])[0]
    np.testing.assert_array_equal(d.corner_conf, [1, 1, 1, 0])
    np.testing.assert_array_equal(labels_to_detections([lab], min_visibility=2)[0].corner_conf, [1, 0, 1, 0])
    np.testing.assert_allclose(d.box_xyxy, [75, 75, 125, 125])


@pytest.mark.parametrize("kwargs", [{"refine": "magic"}, {"T_b_c": np.eye(3)}])
def test_bad_config(kwargs):
    args = {"detector": None, "camera": CAM, "gate_model": GATE, "T_b_c": T_B_C, "mapper": None, **kwargs}
    with pytest.raises(ConfigError):
        FramePipeline(**args)


def test_runtime_modules_import_no_torch():
    code = ("import sys; import gatepose.runtime.pipeline, gatepose.pose, gatepose.mapping.paper, "
            "gatepose.mapping.track, gatepose.evaluation.map_error, gatepose.evaluation.report; "
            "bad = [m for m in ('torch', 'ultralytics', 'gatepose.train') if m in sys.modules]; "
            "print(bad); sys.exit(1 if bad else 0)")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert r.returncode == 0, r.stdout + r.stderr
