"""Model-assisted labelling (gatepose.labelling.model_assisted, cli label model)."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from gatepose.cli.main import main
from gatepose.containers import Detection
from gatepose.dataset.labels import read_labels
from gatepose.labelling.model_assisted import detections_to_labels
from gatepose.runtime.config import load_pipeline_config
from tests.runtime.test_refine import SCENES, TOL_PX, perturb, render_gate, true_corners

NAME = "flight-01a-ellipse"


class FakeDetector:
    """Returns the true corners perturbed by up to 3 px (the network's typical error)."""

    def __init__(self, gt):
        self.gt = gt
        self.calls = 0

    def detect(self, image):
        self.calls += 1
        c = perturb(self.gt, seed=self.calls, max_px=3.0)
        box = np.r_[c.min(0) - 5, c.max(0) + 5]
        return [Detection(box, 0.9, c, np.array([0.9, 0.9, 0.9, 0.2]))]


@pytest.fixture(scope="module")
def scene():
    T = SCENES["close-rolled"]
    return render_gate(T, seed=5), true_corners(T)


def _flight(tmp_path, img, n=2):
    cam_dir = tmp_path / NAME / f"camera_{NAME}"
    cam_dir.mkdir(parents=True)
    for i in range(n):
        cv2.imwrite(str(cam_dir / f"image_{i:05d}.png"), img)  # PNG: lossless, so corners stay exact
    return tmp_path / NAME


def _pipe(refine: str, **detector):
    """A pipeline config with refinement ``refine`` (and detector overrides)."""
    return load_pipeline_config(**{"refine.mode": refine, **{f"detector.{k}": v for k, v in detector.items()}})


def test_refined_labels_match_truth(tmp_path, scene):
    img, gt = scene
    d = _flight(tmp_path, img)
    res = label_with_model(d, tmp_path / "rev", detector=FakeDetector(gt), pipeline=_pipe("edge"))
    assert res.n_written == 2 and res.n_gates == 2 and res.n_corners_refined == 8
    (lab,) = read_labels(tmp_path / "rev" / "labels" / "image_00000.txt")
    # Label files store 6 decimals of the normalised coordinate (<= 0.0005 px here).
    err = np.linalg.norm(lab.corners_px - gt, axis=1)
    assert err.max() < TOL_PX["close-rolled"], err
    assert lab.visibility.tolist() == [2, 2, 2, 1]
    # Without refinement the labels keep the detector's (perturbed) corners.
    label_with_model(d, tmp_path / "plain", detector=FakeDetector(gt), pipeline=_pipe("none"))
    lab2 = read_labels(tmp_path / "plain" / "labels" / "image_00000.txt")[0]
    np.testing.assert_allclose(lab2.corners_px, perturb(gt, seed=1, max_px=3.0), atol=1e-3)


def test_detections_to_labels_visibility_and_clipping():
    c = np.array([[-5.0, 10.0], [100.0, 10.0], [100.0, 90.0], [10.0, 90.0]])
    det = Detection(np.array([-10.0, 0.0, 120.0, 100.0]), 0.8, c, np.array([0.9, 0.9, 0.3, 0.9]))
    (lab,) = detections_to_labels([det], 640, 480)
    assert lab.visibility.tolist() == [0, 2, 1, 2]
    np.testing.assert_array_equal(lab.corners_px[0], [0, 0])
    np.testing.assert_allclose(lab.box_xywh, [60.0, 50.0, 120.0, 100.0])
    empty = Detection(np.array([700.0, 0, 800, 10]), 0.8, c, np.ones(4))
    assert detections_to_labels([empty], 640, 480) == []


def test_cli_errors(tmp_path, capsys, scene):
    img, _ = scene
    d = _flight(tmp_path, img, n=1)
    rc = main(["label", "model", str(d), "--model", str(tmp_path / "missing.onnx")])
    assert rc == 2
    assert "missing.onnx" in capsys.readouterr().err
    rc = main(["label", "model", str(tmp_path / "nope"), "--model", "x.onnx"])
    assert rc == 2


# ---------------------------------------------------------------- review folder (label_with_model)
import json  # noqa: E402

from gatepose.errors import ConfigError, InputError  # noqa: E402
from gatepose.labelling.model_assisted import (ModelLabelConfig, label_with_model, list_images,  # noqa: E402
                                               pinhole_camera)
from tests.runtime.conftest import TINY_ONNX, make_gate_images  # noqa: E402
from tests.runtime.test_refine import SCENES as _SCENES  # noqa: E402


def _plain_folder(tmp_path, images, names):
    src = tmp_path / "photos"
    for img, name in zip(images, names):
        (src / name).parent.mkdir(parents=True, exist_ok=True)
        cv2.imwrite(str(src / name), img)
    return src


def test_plain_folder_edge_refinement_in_pixel_space(tmp_path):
    """No calibration: the edge fit runs on an ideal pinhole of the image size."""
    cam = pinhole_camera(640, 480)
    T = _SCENES["centre-frontal"]
    img, gt = render_gate(T, cam=cam, seed=3), true_corners(T, cam)
    src = _plain_folder(tmp_path, [img, img], ["a.png", "seq2/b.png"])
    res = label_with_model(src, tmp_path / "review", detector=FakeDetector(gt), pipeline=_pipe("edge"))
    assert res.source_kind == "folder" and res.camera.startswith("none")
    assert res.n_written == 2 and res.n_gates == 2 and res.n_corners_refined == 8
    assert any("no camera model" in n and "pinhole" in n for n in res.notes)
    for stem in ("a", "seq2/b"):
        (lab,) = read_labels(tmp_path / "review" / "labels" / f"{stem}.txt")
        # the detector's corners are 1.5-3 px off; the edge fit in pixel space brings them within 0.5 px
        assert np.linalg.norm(lab.corners_px - gt, axis=1).max() < 0.5
    coco = json.loads((tmp_path / "review" / "annotations.coco.json").read_text())
    assert [im["file_name"] for im in coco["images"]] == ["a.png", "seq2/b.png"]
    assert not any(p.suffix == ".txt" for p in src.rglob("*"))  # nothing written into SRC


def test_tii_flight_into_review_folder(tmp_path, scene):
    img, gt = scene
    d = _flight(tmp_path, img)
    res = label_with_model(d, tmp_path / "rev", detector=FakeDetector(gt), pipeline=_pipe("edge"))
    assert res.source_kind == "tii-flight" and res.camera == "tii-ellipse-lemniscate" and res.notes == []
    (lab,) = read_labels(tmp_path / "rev" / "labels" / "image_00000.txt")
    assert np.linalg.norm(lab.corners_px - gt, axis=1).max() < TOL_PX["close-rolled"]
    coco = json.loads((tmp_path / "rev" / "annotations.coco.json").read_text())
    assert coco["images"][0]["file_name"] == f"camera_{NAME}/image_00000.png"
    assert not (d / f"label_{NAME}").exists()
    # SRC's own label folder, or a folder inside SRC, is refused
    for bad in (d / f"label_{NAME}", d / "review"):
        with pytest.raises(ConfigError):
            label_with_model(d, bad, detector=FakeDetector(gt), pipeline=_pipe("none"))
    res = label_with_model(d, d / "review", detector=FakeDetector(gt),
                           config=ModelLabelConfig(allow_in_src=True), pipeline=_pipe("none"))
    assert res.n_written == 2


def test_resumable_review_folder(tmp_path, scene):
    img, gt = scene
    src = _plain_folder(tmp_path, [img, img, img], ["f0.png", "f1.png", "f2.png"])
    out = tmp_path / "rev"
    cfg = ModelLabelConfig()
    det = FakeDetector(gt)
    first = label_with_model(src, out, detector=det, config=cfg, pipeline=_pipe("none"))
    assert det.calls == 3 and first.n_written == 3
    coco1 = (out / "annotations.coco.json").read_text()
    (out / "labels" / "f1.txt").unlink()  # a lost label file is rebuilt from the detections file
    again = label_with_model(src, out, detector=det, config=cfg, pipeline=_pipe("none"))
    assert det.calls == 3 and again.n_skipped == 3 and again.n_written == 0 and again.n_gates == 3
    assert (out / "labels" / "f1.txt").is_file()
    assert (out / "annotations.coco.json").read_text() == coco1  # exports rebuilt identically
    assert again.review == first.review
    # a run that writes nothing says why (it used to print "0 written, 3 kept" and no more)
    kept = [n for n in again.notes if "kept" in n]
    assert not any("kept" in n for n in first.notes) and len(kept) == 1
    assert f"3 images kept: already labelled in {out}" in kept[0] and "--overwrite" in kept[0]
    assert "note: 3 images kept" in again.summary()
    other = label_with_model(src, out, detector=det, pipeline=_pipe("none", kpt_conf=0.1))
    assert other.n_stale == 3 and any("--overwrite" in n for n in other.notes)
    over = label_with_model(src, out, detector=det, config=ModelLabelConfig(overwrite=True), pipeline=_pipe("none"))
    assert det.calls == 6 and over.n_written == 3 and over.n_stale == 0


def test_list_images_rules(tmp_path):
    for name in ("a.jpg", "B.PNG", "sub/c.jpeg", ".hidden/d.png", "mask_1.png", "e_mask.png", "notes.txt",
                 "out/f.png"):
        (tmp_path / name).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / name).write_bytes(b"x")
    rel = [p.relative_to(tmp_path).as_posix() for p in list_images(tmp_path, skip=[tmp_path / "out"])]
    assert rel == ["B.PNG", "a.jpg", "sub/c.jpeg"]
    assert [p.name for p in list_images(tmp_path, recursive=False, exclude=())] == [
        "B.PNG", "a.jpg", "e_mask.png", "mask_1.png"]


def _cli_folder(tmp_path):
    images, _ = make_gate_images()
    src = _plain_folder(tmp_path, images, [f"{'seq/' if i % 2 else ''}img_{i}.png" for i in range(len(images))])
    (src / "broken.jpg").write_bytes(b"not an image")
    cv2.imwrite(str(src / "mask_0.png"), images[0])
    return src, len(images)


def test_cli_plain_folder_end_to_end(tmp_path, capsys):
    pytest.importorskip("pycocotools")
    from xml.etree import ElementTree as ET

    from pycocotools.coco import COCO

    src, n = _cli_folder(tmp_path)
    out = tmp_path / "review"
    rc = main(["label", "model", str(src), "--model", str(TINY_ONNX), "--out", str(out), "--sheet", "4",
               "--threads", "1", "--json"])
    assert rc == 0
    res = json.loads(capsys.readouterr().out)
    assert res["n_images"] == n + 1 and res["n_unreadable"] == 1 and res["unreadable"] == ["broken.jpg"]
    assert res["n_written"] == n and res["refine"] == "crop" and res["camera"].startswith("none")
    assert any("no camera model" in s for s in res["notes"])
    assert res["n_gates"] == len(res["review"]) >= 1
    doubts = [r["doubt"] for r in res["review"]]
    assert doubts == sorted(doubts, reverse=True)
    assert res["n_doubtful"] == sum(d >= 0.5 for d in doubts)
    coco = COCO(str(out / "annotations.coco.json"))
    assert len(coco.getAnnIds()) == res["n_gates"] and len(coco.getImgIds()) == n
    assert all(len(a["keypoints"]) == 12 and len(a["corner_quality"]) == 4 for a in coco.dataset["annotations"])
    root = ET.parse(out / "annotations.cvat.xml").getroot()
    assert sum(len(i.findall("skeleton")) for i in root.findall("image")) == res["n_gates"]
    # per image: the label TXT holds what the COCO JSON holds
    for im in coco.dataset["images"]:
        labs = read_labels(out / "labels" / im["file_name"].replace(".png", ".txt"), im["width"], im["height"])
        anns = coco.loadAnns(coco.getAnnIds(imgIds=[im["id"]]))
        assert len(labs) == len(anns)
        for lab, ann in zip(labs, anns):
            kp = np.array(ann["keypoints"], float).reshape(4, 3)
            np.testing.assert_allclose(lab.corners_px, kp[:, :2], atol=2e-3 * max(im["width"], im["height"]))
    sheet = cv2.imread(str(out / "contact_sheet.png"))
    assert sheet is not None and sheet.shape[1] > 100
    summary = json.loads((out / "summary.json").read_text())
    assert summary["state"] == "done" and summary["n_gates"] == res["n_gates"]
    assert summary["settings"]["refine"] == "crop" and "review" not in summary
    with open(out / "review.csv") as f:
        assert len(f.read().splitlines()) == res["n_gates"] + 1
    assert not (src / "labels").exists()


def test_cli_defaults_do_useful_work_on_a_labelled_flight(tmp_path, capsys, monkeypatch, scene):
    """A flight whose labels_<flight>/ holds truth labels: the defaults write a review folder."""
    img, _ = scene
    d = _flight(tmp_path / "data", img)
    truth = d / f"labels_{NAME}"
    truth.mkdir()
    for i in range(2):
        (truth / f"image_{i:05d}.txt").write_text("truth\n")
    monkeypatch.chdir(tmp_path)
    rc = main(["label", "model", str(d), "--model", str(TINY_ONNX), "--refine", "none", "--threads", "1", "--json"])
    assert rc == 0
    res = json.loads(capsys.readouterr().out)
    assert res["n_written"] == 2 and res["out"] == f"runs/label/{NAME}"
    assert len(list((tmp_path / "runs" / "label" / NAME / "labels").glob("*.txt"))) == 2
    assert [p.read_text() for p in sorted(truth.glob("*.txt"))] == ["truth\n", "truth\n"]


@pytest.mark.parametrize("extra,code,needle", [
    (["--model", "missing.onnx"], 2, "missing.onnx"),
    (["--conf", "2"], 3, "conf"),
    (["--conf", "abc"], 3, "--conf"),
    (["--refine", "bogus"], 3, "refine"),
    (["--sheet", "-1"], 3, "sheet"),
    (["--imgsz", "big"], 3, "--imgsz"),
    (["--doubt-threshold", "7"], 3, "doubt_threshold"),
    (["--crop-model", "nope.onnx"], 2, "nope.onnx"),
    (["--camera", "nope.json"], 2, "nope.json"),
])
def test_cli_exit_codes(tmp_path, capsys, extra, code, needle):
    images, _ = make_gate_images(shapes_wh=((320, 240),))
    src = _plain_folder(tmp_path, images, ["a.png"])
    args = ["label", "model", str(src), "--out", str(tmp_path / "rev")]
    if "--model" not in extra:
        args += ["--model", str(TINY_ONNX)]
    try:
        rc = main(args + extra)
    except SystemExit as e:  # a flag value argparse refuses (the shared pipeline flags): exit 3 too
        rc = e.code
    assert rc == code
    assert needle in capsys.readouterr().err


def test_cli_refuses_bad_sources_and_outputs(tmp_path, capsys, scene):
    img, _ = scene
    d = _flight(tmp_path, img, n=1)
    m = ["--model", str(TINY_ONNX)]
    assert main(["label", "model", str(tmp_path / "nope"), *m, "--out", str(tmp_path / "r")]) == 2
    (tmp_path / "empty").mkdir()
    assert main(["label", "model", str(tmp_path / "empty"), *m, "--out", str(tmp_path / "r")]) == 2
    assert "no images" in capsys.readouterr().err
    assert main(["label", "model", str(d), *m, "--out", str(d / f"labels_{NAME}")]) == 3
    assert "own labels" in capsys.readouterr().err
    assert main(["label", "model", str(d), *m, "--out", str(d / "rev")]) == 3
    assert "inside the source folder" in capsys.readouterr().err
    foreign = tmp_path / "foreign"
    (foreign / "labels").mkdir(parents=True)
    (foreign / "labels" / "x.txt").write_text("0 0.5 0.5 0.1 0.1" + " 0 0 0" * 4 + "\n")
    assert main(["label", "model", str(d), *m, "--out", str(foreign)]) == 3
    with pytest.raises(InputError):
        label_with_model(tmp_path / "nope", tmp_path / "r", detector=FakeDetector(np.zeros((4, 2))))


def test_exports_read_back_by_dataset_import(tmp_path, scene):
    """The loop label -> review -> import closes: the importers read both exports back."""
    cvat_mod = pytest.importorskip("gatepose.dataset.imports.cvat")
    coco_mod = pytest.importorskip("gatepose.dataset.imports.coco")
    img, gt = scene
    src = _plain_folder(tmp_path, [img, img], ["s1/a.png", "b.png"])
    out = tmp_path / "rev"
    label_with_model(src, out, detector=FakeDetector(gt), pipeline=_pipe("none"))
    for images in (cvat_mod.read_cvat(out / "annotations.cvat.xml", images_dir=src),
                   coco_mod.read_coco(out / "annotations.coco.json", images_dir=src)):
        by = {p.path.relative_to(src).as_posix(): p for p in images}
        assert sorted(by) == ["b.png", "s1/a.png"]
        for name, im in by.items():
            (lab,) = read_labels(out / "labels" / name.replace(".png", ".txt"), im.width, im.height)
            (g,) = im.gates
            assert g.visibility.tolist() == lab.visibility.tolist() == [2, 2, 2, 1]
            np.testing.assert_allclose(g.corners_px, lab.corners_px, atol=2e-3)


def test_cli_no_recursive_and_exclude(tmp_path, capsys):
    src, n = _cli_folder(tmp_path)  # 3 images at the top, 2 in seq/, a broken.jpg and a mask
    base = ["label", "model", str(src), "--model", str(TINY_ONNX), "--refine", "none", "--sheet", "0",
            "--threads", "1", "--json"]
    assert main(base + ["--out", str(tmp_path / "r1"), "--no-recursive", "--exclude", "broken*"]) == 0
    res = json.loads(capsys.readouterr().out)
    assert res["n_images"] == 4 and res["n_unreadable"] == 0  # img_0, img_2, img_4 and the mask
    assert not (tmp_path / "r1" / "contact_sheet.png").exists()
    assert main(base + ["--out", str(tmp_path / "r2"), "--exclude", "none"]) == 0
    res = json.loads(capsys.readouterr().out)
    assert res["n_images"] == n + 2 and res["unreadable"] == ["broken.jpg"]
