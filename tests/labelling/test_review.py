"""Review list, doubt value and exports (gatepose.labelling.review)."""

from __future__ import annotations

import csv
import json
from xml.etree import ElementTree as ET

import numpy as np
import pytest

from gatepose.containers import Detection
from gatepose.dataset.labels import KEYPOINT_NAMES
from gatepose.errors import ConfigError
from gatepose.labelling.model_assisted import detections_to_labels
from gatepose.labelling.review import (CORNER_COLOURS_BGR, REVIEW_CSV_FIELDS, GateRecord, ReviewConfig,
                                       coco_review_dict, contact_sheet, cvat_xml, gate_doubt, review_rows,
                                       write_coco_review, write_review_csv)

W, H = 640, 480


def _square(x0, y0, side=100.0):
    return np.array([[x0, y0], [x0 + side, y0], [x0 + side, y0 + side], [x0, y0 + side]], float)


def _record(image, gate, corners, score, quality, conf=(0.9, 0.9, 0.9, 0.9), refined=True, pad=20.0):
    c = np.asarray(corners, float)
    box = np.r_[c.min(0) - pad, c.max(0) + pad]
    det = Detection(box, score, c, np.asarray(conf, float), np.asarray(quality, float))
    (lab,) = detections_to_labels([det], W, H)
    return GateRecord(image, gate, W, H, det, lab, refined)


@pytest.fixture
def hand_case():
    """Four gates whose doubts are computed by hand below (default ReviewConfig)."""
    a = _record("a.png", 0, _square(200, 150), 0.9, [0.8, 0.9, 0.9, 0.9])  # 1 - 0.9 * 0.8 = 0.28
    b = _record("b.png", 0, _square(200, 150), 0.6, [1.0, 1.0, 1.0, 1.0])  # 1 - 0.6 = 0.4 (low score? no: 0.6 >= 0.5)
    # a corner 1 px from the left border: 1 - 0.95 * 0.95 * (1 - 0.25) = 0.323125
    c = _record("c.png", 0, _square(1, 150), 0.95, [0.95, 0.95, 0.95, 0.95])
    # tr not placed by the refiner (q = 0): d_corner = 1 -> doubt 1
    d = _record("d.png", 0, _square(300, 200), 0.99, [0.9, 0.0, 0.9, 0.9])
    return [a, b, c, d], {("a.png", 0): 0.28, ("b.png", 0): 0.4, ("c.png", 0): 0.323125, ("d.png", 0): 1.0}


def test_doubt_order_hand_computed(hand_case):
    records, expected = hand_case
    rows = review_rows(records)
    assert [(r.image, r.rank) for r in rows] == [("d.png", 1), ("b.png", 2), ("c.png", 3), ("a.png", 4)]
    for r in rows:
        assert r.doubt == pytest.approx(expected[(r.image, r.gate)], abs=1e-9)
    by = {r.image: r for r in rows}
    assert by["d.png"].reasons == ("corner not placed (tr)",)
    assert by["c.png"].reasons == ("corner near image edge (tl,bl)",)
    assert by["a.png"].reasons == () and by["b.png"].reasons == ()
    assert by["a.png"].min_corner_quality == pytest.approx(0.8)


def test_doubt_reasons_overlap_outside_low_score():
    a = _record("x.png", 0, _square(200, 150), 0.4, [0.3, 0.9, 0.9, 0.9])
    b = _record("x.png", 1, _square(230, 150), 0.9, [0.9, 0.9, 0.9, 0.9])
    c = _record("y.png", 0, [[-5, 10], [100, 10], [100, 90], [2, 90]], 0.9, [0.9, 0.9, 0.9, 0.9])
    rows = {(r.image, r.gate): r for r in review_rows([a, b, c])}
    ra, rb, rc = rows[("x.png", 0)], rows[("x.png", 1)], rows[("y.png", 0)]
    # boxes 140 px squares shifted by 30 px: IoU = 110 / 170
    iou = (110 * 140) / (2 * 140 * 140 - 110 * 140)
    assert ra.doubt == pytest.approx(1 - 0.4 * 0.3 * (1 - iou))
    assert ra.reasons == ("low score", "low corner confidence (tl)", "overlapping gates")
    assert rb.reasons == ("overlapping gates",)
    assert rc.reasons == ("corner outside image (tl)", "corner near image edge (bl)")
    assert rc.doubt == pytest.approx(1 - 0.9 * 0.9 * 0.75)
    # without refinement q is the pose head's corner confidence
    r = _record("z.png", 0, _square(200, 150), 0.9, [np.nan] * 4, conf=[0.9, 0.2, 0.9, 0.9], refined=False)
    doubt, reasons, q = gate_doubt(r)
    assert doubt == pytest.approx(1 - 0.9 * 0.2) and reasons == ("low corner confidence (tr)",)
    np.testing.assert_allclose(q, [0.9, 0.2, 0.9, 0.9])


@pytest.mark.parametrize("field,value", [("doubt_threshold", 1.5), ("low_score", -0.1), ("edge_margin_px", -1)])
def test_review_config_errors(field, value):
    with pytest.raises(ConfigError, match=field):
        ReviewConfig(**{field: value})


def test_review_csv(tmp_path, hand_case):
    records, _ = hand_case
    rows = review_rows(records)
    p = write_review_csv(tmp_path / "review.csv", rows)
    with open(p, newline="") as f:
        table = list(csv.DictReader(f))
    assert tuple(table[0]) == REVIEW_CSV_FIELDS
    assert [t["image"] for t in table] == ["d.png", "b.png", "c.png", "a.png"]
    assert float(table[0]["doubt"]) == 1.0 and table[0]["reasons"] == "corner not placed (tr)"


def _images(records):
    return [{"file_name": n, "width": W, "height": H} for n in sorted({r.image for r in records} | {"empty.png"})]


def test_coco_export_loads_in_pycocotools(tmp_path, hand_case):
    pytest.importorskip("pycocotools")
    from pycocotools.coco import COCO

    records, _ = hand_case
    records = records + [_record("a.png", 1, [[-5, 10], [100, 10], [100, 90], [10, 90]], 0.7, [0.5] * 4,
                                 conf=[0.9, 0.9, 0.2, 0.9])]
    images = _images(records)
    rows = review_rows(records)
    p = write_coco_review(tmp_path / "annotations.coco.json", images, records, rows)
    coco = COCO(str(p))
    assert coco.loadCats(coco.getCatIds())[0]["keypoints"] == ["tl", "tr", "br", "bl"]
    assert len(coco.getImgIds()) == 5 and len(coco.getAnnIds()) == 5
    img_a = [i for i in coco.dataset["images"] if i["file_name"] == "a.png"][0]
    anns = coco.loadAnns(coco.getAnnIds(imgIds=[img_a["id"]]))
    assert len(anns) == 2
    for ann, rec in zip(anns, [r for r in records if r.image == "a.png"]):
        assert len(ann["keypoints"]) == 12
        x1, y1, x2, y2 = rec.label.box_xyxy
        np.testing.assert_allclose(ann["bbox"], [x1, y1, x2 - x1, y2 - y1])
        assert ann["score"] == pytest.approx(rec.detection.score)
        assert len(ann["corner_quality"]) == 4 and "doubt" in ann
    kp = np.array(anns[1]["keypoints"]).reshape(4, 3)
    np.testing.assert_array_equal(kp[0], [0, 0, 0])  # outside: x = y = v = 0
    assert kp[:, 2].tolist() == [0, 2, 1, 2] and anns[1]["num_keypoints"] == 3
    np.testing.assert_allclose(kp[1, :2], [100, 10])


def test_cvat_xml_round_trip(hand_case):
    records, _ = hand_case
    records = records + [_record("a.png", 1, [[-5, 10], [100, 10], [100, 90], [10, 90]], 0.7, [0.5] * 4,
                                 conf=[0.9, 0.9, 0.2, 0.9])]
    images = _images(records)
    root = ET.fromstring(cvat_xml(images, records).encode("utf-8"))
    assert root.tag == "annotations" and root.findtext("version") == "1.1"
    labels = root.find("meta/task/labels")
    names = {lb.findtext("name"): lb for lb in labels.findall("label")}
    assert names["gate"].findtext("type") == "skeleton"
    assert [names[k].findtext("parent") for k in KEYPOINT_NAMES] == ["gate"] * 4
    assert "data-label-name=\"tl\"" in names["gate"].findtext("svg")
    imgs = root.findall("image")
    assert [i.get("name") for i in imgs] == [im["file_name"] for im in images]
    assert [int(i.get("id")) for i in imgs] == list(range(len(images)))
    by_name = {i.get("name"): i for i in imgs}
    assert by_name["empty.png"].findall("skeleton") == []
    for name in ("a.png", "b.png", "c.png", "d.png"):
        im = by_name[name]
        assert (im.get("width"), im.get("height")) == (str(W), str(H))
        recs = [r for r in records if r.image == name]
        sks = im.findall("skeleton")
        assert len(sks) == len(recs)
        for sk, rec in zip(sks, recs):
            assert sk.get("label") == "gate" and sk.get("source") == "auto"
            assert float(sk.find("attribute[@name='score']").text) == pytest.approx(rec.detection.score, abs=1e-4)
            pts = {p.get("label"): p for p in sk.findall("points")}
            assert list(pts) == list(KEYPOINT_NAMES)
            for k, kname in enumerate(KEYPOINT_NAMES):
                p = pts[kname]
                v = int(rec.label.visibility[k])
                assert p.get("outside") == str(int(v == 0)) and p.get("occluded") == str(int(v == 1))
                xy = np.array(p.get("points").split(","), float)
                if v:
                    np.testing.assert_allclose(xy, rec.label.corners_px[k], atol=1e-3)
                else:  # outside: the detector's corner clipped into the image
                    np.testing.assert_allclose(xy, np.clip(rec.detection.corners_px[k], 0, [W - 1, H - 1]), atol=1e-3)
    outside = by_name["a.png"].findall("skeleton")[1].find("points[@label='tl']")
    assert outside.get("outside") == "1"


def test_contact_sheet_tiles_and_colours(hand_case):
    records, _ = hand_case
    rows = review_rows(records)
    img = np.full((H, W, 3), 90, np.uint8)
    calls = []

    def read(name):
        calls.append(name)
        return img

    sheet = contact_sheet(rows, records, read, n=3, cols=2, tile_px=160)
    assert sheet.dtype == np.uint8 and sheet.ndim == 3
    # 3 tiles in 2 columns: 2 rows of (160 + 34 band) + gaps, below a 22-px legend
    assert sheet.shape[1] == 2 * (160 + 4) + 4 and sheet.shape[0] == 22 + 2 * (160 + 34 + 4) + 4
    assert sorted(calls) == ["b.png", "c.png", "d.png"]  # the three most doubtful, each read once
    for colour in CORNER_COLOURS_BGR:
        assert np.any(np.all(sheet[22:] == colour, axis=2)), colour
    assert contact_sheet([], records, read) is None
    # an image that cannot be read again still gets its tile (grey, with the text)
    assert contact_sheet(rows, records, lambda n: None, n=1).shape[0] > 0


def test_coco_dict_without_rows_has_no_doubt(hand_case):
    records, _ = hand_case
    d = coco_review_dict(_images(records), records)
    assert all("doubt" not in a and "score" in a for a in d["annotations"])
    json.dumps(d)  # JSON-ready (no NaN, no numpy)
