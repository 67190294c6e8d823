"""gatepose val plumbing: images/labels of a split, per-flight breakdown, headline choice."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from gatepose.containers import Detection
from gatepose.errors import ConfigError
from gatepose.evaluation import keypoint_val as kv
from gatepose.evaluation.oks import evaluate_keypoints
from gatepose.runtime.config import PipelineConfig, load_pipeline_config
from tests.train.conftest import make_tii_flight

#: the network's own corners (the pipeline default refines them with the crop model)
RAW = load_pipeline_config(**{"refine.mode": "none"})


@pytest.fixture(scope="module")
def two_flight_dataset(tmp_path_factory):
    from gatepose.train.dataset_yaml import build_dataset

    root = tmp_path_factory.mktemp("kv")
    fl = root / "flights"
    make_tii_flight(fl, "flight-01a-ellipse", 3, seed=1)
    make_tii_flight(fl, "flight-06a-ellipse", 4, seed=6)
    make_tii_flight(fl, "flight-09a-lemniscate", 5, seed=9)
    return build_dataset([fl], [], ["flight-06a-ellipse", "flight-09a-lemniscate"], root / "ds")


def _gt_detections(images, jitter_px, seed=0, drop_flight=None):
    """Detections = GT corners + Gaussian jitter; none for images of ``drop_flight``."""
    from gatepose.dataset.labels import read_labels

    rng = np.random.default_rng(seed)
    out = []
    for p in images:
        if drop_flight and kv.source_of(p) == drop_flight:
            out.append([])
            continue
        labs = read_labels(kv._label_path(p), 128, 96)
        out.append([Detection(l.box_xyxy, 0.9 - 0.01 * i, l.corners_px + rng.normal(0, jitter_px, (4, 2)),
                              np.ones(4)) for i, l in enumerate(labs)])
    return out


def test_dataset_images_and_labels(two_flight_dataset):
    imgs, d = kv.dataset_images(two_flight_dataset.yaml_path, "val")
    assert len(imgs) == 9 and d["kpt_oks_sigmas"] == [0.025] * 4
    assert {kv.source_of(p) for p in imgs} == {"flight-06a-ellipse", "flight-09a-lemniscate"}
    assert all(kv._label_path(p).is_file() for p in imgs)
    assert kv._label_path(Path("/a/images/b/images/val/x.jpg")) == Path("/a/images/b/labels/val/x.txt")
    lst = two_flight_dataset.root / "val.txt"
    lst.write_text("\n".join(str(p) for p in imgs[:3]) + "\n")
    d2 = dict(d, val=str(lst))
    y = two_flight_dataset.root / "list.yaml"
    y.write_text(json.dumps(d2))  # JSON is YAML
    assert kv.dataset_images(y, "val")[0] == imgs[:3]


def test_onnx_path_scores_detector_output(two_flight_dataset, tmp_path, monkeypatch):
    """Perfect detections on flight 06, none on 09: per-flight 0.995 / 0; overall = oks.py."""
    imgs, _ = kv.dataset_images(two_flight_dataset.yaml_path, "val")
    preds = _gt_detections(imgs, 0.0, drop_flight="flight-09a-lemniscate")
    monkeypatch.setattr(kv, "_detector_predictions", lambda *a, **k: preds)
    model = tmp_path / "m.onnx"
    model.write_bytes(b"")
    r = kv.validate(model, two_flight_dataset.yaml_path, RAW)
    assert r.headline_source == "gatepose.oks" and r.sigmas == [0.025] * 4
    assert r.per_flight["flight-06a-ellipse"]["pose_map50_95"] == pytest.approx(0.995)
    assert r.per_flight["flight-09a-lemniscate"]["pose_map50_95"] == 0.0
    assert r.per_flight["flight-09a-lemniscate"]["n_images"] == 5
    assert r.corner_median_px == pytest.approx(0.0, abs=1e-6)
    n06 = r.per_flight["flight-06a-ellipse"]["n_gt"]
    assert r.n_matched == n06 and r.n_gt > n06
    from gatepose.dataset.labels import read_labels

    gts = [read_labels(kv._label_path(p), 128, 96) for p in imgs]
    ref = evaluate_keypoints(preds, gts, 0.025)
    assert r.pose_map50_95 == pytest.approx(ref.map50_95, abs=1e-12)
    assert "flight-06a-ellipse" in r.summary()


def test_sigmas_change_the_score(two_flight_dataset, tmp_path, monkeypatch):
    imgs, _ = kv.dataset_images(two_flight_dataset.yaml_path, "val")
    preds = _gt_detections(imgs, 1.0, seed=3)
    monkeypatch.setattr(kv, "_detector_predictions", lambda *a, **k: preds)
    model = tmp_path / "m.onnx"
    model.write_bytes(b"")
    tight = kv.validate(model, two_flight_dataset.yaml_path, RAW, sigmas=0.025)
    loose = kv.validate(model, two_flight_dataset.yaml_path, RAW, sigmas=0.25)
    assert loose.pose_map50_95 > tight.pose_map50_95
    assert 0.3 < tight.corner_median_px < 3.0  # 1 px jitter per axis -> ~1.2 px


def test_every_matched_gate_counts_in_the_all_figures(two_flight_dataset, tmp_path, monkeypatch):
    """A gate whose score a rescoring refiner pushed below 0.25 leaves the 0.25 median but
    stays in the "all" one: exact on 0-px and 10-px corners, by a hand count."""
    imgs, _ = kv.dataset_images(two_flight_dataset.yaml_path, "val")
    preds = _gt_detections(imgs, 0.0)
    first = next(i for i, d in enumerate(preds) if d)
    d = preds[first][0]  # its corners 10 px off in x, its score between the two thresholds
    preds[first][0] = Detection(d.box_xyxy, 0.1, d.corners_px + [10.0, 0.0], d.corner_conf)
    monkeypatch.setattr(kv, "_detector_predictions", lambda *a, **k: preds)
    model = tmp_path / "m.onnx"
    model.write_bytes(b"")
    r = kv.validate(model, two_flight_dataset.yaml_path, RAW)
    n = sum(len(d) for d in preds)
    assert (r.n_matched, r.n_matched_all) == (n - 1, n)
    assert r.corner_median_px == pytest.approx(0.0, abs=1e-9)
    assert r.corner_median_all_px == pytest.approx(0.0, abs=1e-9)  # 4 of 4n corners are off
    k = 4 * n  # every corner visible in these flights: p90 sits 10 px up where the 4 begin
    assert r.corner_p90_all_px == pytest.approx(np.percentile([0.0] * (k - 4) + [10.0] * 4, 90))
    assert "every matched gate (score >= 0.01)" in r.summary()
    for bad in (0.005, 0.0):  # below val's refinement threshold: in neither
        preds[first][0] = Detection(d.box_xyxy, bad, d.corners_px + [10.0, 0.0], d.corner_conf)
        assert kv.validate(model, two_flight_dataset.yaml_path, RAW).n_matched_all == n - 1


@pytest.mark.parametrize("kw,err", [({"sigmas": [0.1, 0.2]}, "ConfigError")])
def test_bad_options(two_flight_dataset, tmp_path, kw, err):
    import gatepose.errors as ge

    model = tmp_path / "m.onnx"
    model.write_bytes(b"")
    with pytest.raises(getattr(ge, err)):
        kv.validate(model, two_flight_dataset.yaml_path, **kw)
    with pytest.raises(ge.InputError):
        kv.validate(tmp_path / "missing.pt", two_flight_dataset.yaml_path)
    with pytest.raises(ge.ConfigError):
        kv.validate(two_flight_dataset.yaml_path, two_flight_dataset.yaml_path)  # .yaml model


def test_the_pipeline_config_reaches_detector_and_refinement(two_flight_dataset, tmp_path, monkeypatch):
    imgs, _ = kv.dataset_images(two_flight_dataset.yaml_path, "val")
    preds = _gt_detections(imgs, 0.0)
    seen = {}
    monkeypatch.setattr(kv, "_detector_predictions", lambda m, i, det: seen.setdefault("det", det) and preds)
    monkeypatch.setattr(kv, "_refine_all", lambda i, p, refine, threads: seen.setdefault("refine", refine) and p)
    model = tmp_path / "m.onnx"
    model.write_bytes(b"")
    cfg = load_pipeline_config(**{"detector.iou": 0.6, "detector.threads": 1, "refine.crop_model": "c.onnx"})
    r = kv.validate(model, two_flight_dataset.yaml_path, cfg)
    assert seen["det"] == cfg.detector and seen["refine"] == cfg.refine and r.refine == "crop"
    assert PipelineConfig().refine.mode == "crop" == kv.validate(model, two_flight_dataset.yaml_path).refine
    seen.clear()
    assert kv.validate(model, two_flight_dataset.yaml_path, RAW).refine == "none" and "refine" not in seen


def test_onnx_model_end_to_end(two_flight_dataset):
    """The real GateDetector on the tiny test ONNX model: runs, JSON-ready result."""
    model = Path("tests/data/tiny-pose.onnx")
    if not model.is_file():
        pytest.skip("tests/data/tiny-pose.onnx not built")
    pytest.importorskip("gatepose.runtime.detector")
    from gatepose.cli._common import to_jsonable

    r = kv.validate(model, two_flight_dataset.yaml_path, RAW)
    assert r.n_images == 9 and set(r.per_flight) == {"flight-06a-ellipse", "flight-09a-lemniscate"}
    json.dumps(to_jsonable(r))


@pytest.fixture(scope="module")
def tiny_model_dataset(tmp_path_factory):
    """Flights drawn like the training images of tests/data/tiny-pose.* (H6's test model)."""
    import cv2

    draw = pytest.importorskip("tests.data.make_tiny_model").draw_gate_image
    from gatepose.train.dataset_yaml import build_dataset

    root = tmp_path_factory.mktemp("tinymodel")
    for name, n, seed in (("flight-01a-ellipse", 2, 1), ("flight-06a-ellipse", 16, 6),
                          ("flight-09a-lemniscate", 16, 9)):
        rng = np.random.default_rng(seed)
        d = root / "fl" / name
        (d / f"camera_{name}").mkdir(parents=True)
        (d / f"labels_{name}").mkdir()
        for i in range(n):
            img, box, corners = draw(rng)
            cv2.imwrite(str(d / f"camera_{name}" / f"f{i:03d}.jpg"), img)
            s = np.array([320.0, 240.0])
            b = np.r_[box[:2] / s, box[2:] / s]
            kp = " ".join(f"{x:.6f} {y:.6f} 2" for x, y in corners / s)
            (d / f"labels_{name}" / f"f{i:03d}.txt").write_text(
                "0 " + " ".join(f"{v:.6f}" for v in b) + f" {kp}\n")
    return build_dataset([root / "fl"], [], ["flight-06a-ellipse", "flight-09a-lemniscate"],
                         root / "ds")


@pytest.mark.slow  # Ultralytics' validator and predictor on the CPU
def test_pt_headline_agrees_with_oks_and_onnx(tiny_model_dataset, tmp_path):
    """Same network three ways: Ultralytics' validator, oks.py on Ultralytics' predictor,
    oks.py on GateDetector (ONNX). They differ only in preprocessing."""
    pt, onnx = Path("tests/data/tiny-pose.pt"), Path("tests/data/tiny-pose.onnx")
    if not (pt.is_file() and onnx.is_file()):
        pytest.skip("tests/data/tiny-pose.* not built")
    pytest.importorskip("ultralytics")
    from gatepose.app.val import validate_model

    with pytest.raises(ConfigError, match="gatepose.app.val"):  # evaluation alone has no torch path
        kv.validate(pt, tiny_model_dataset.yaml_path, RAW, sigmas=0.25)
    r_pt = validate_model(pt, tiny_model_dataset.yaml_path, RAW, sigmas=0.25, out_dir=tmp_path)
    r_onnx = kv.validate(onnx, tiny_model_dataset.yaml_path, RAW, sigmas=0.25)
    assert r_pt.headline_source == "ultralytics" and r_onnx.headline_source == "gatepose.oks"
    ours = r_pt.gatepose_oks
    assert r_pt.box_map50_95 > 0.5  # the model detects the gates (measured 82.0)
    # 32 images of a weak model: a few borderline matches move mAP by some points.
    for key in ("box_map50_95", "box_map50", "pose_map50_95", "pose_map50"):
        assert abs(getattr(r_pt, key) - ours[key]) < 0.06, (key, getattr(r_pt, key), ours[key])
        assert abs(getattr(r_onnx, key) - ours[key]) < 0.06, (key, getattr(r_onnx, key), ours[key])
    assert abs(r_pt.corner_median_px - r_onnx.corner_median_px) < 2.0
    assert r_pt.per_flight.keys() == r_onnx.per_flight.keys()
