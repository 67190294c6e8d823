"""COCO keypoints JSON: pycocotools reads it back with the right categories, boxes and keypoints."""

from __future__ import annotations

import numpy as np
import pytest

from gatepose.containers import GateLabel
from gatepose.dataset.coco import read_coco_keypoints, write_coco_keypoints


def test_pycocotools_reads_it(tmp_path):
    COCO = pytest.importorskip("pycocotools.coco").COCO
    a = GateLabel([100, 200, 50, 60], [[80, 175], [120, 175], [120, 225], [80, 225]], [2, 2, 1, 2], gate_id=3)
    b = GateLabel([600, 400, 80, 160], [[590, 330], [0, 0], [0, 0], [590, 470]], [2, 0, 0, 1])
    p = write_coco_keypoints(tmp_path / "c.json", ["x/1.jpg", {"file_name": "x/2.jpg", "id": 7}, "x/3.jpg"],
                             [[a], [a, b], []])
    coco = COCO(str(p))
    (cat,) = coco.loadCats(coco.getCatIds())
    assert cat["name"] == "gate" and cat["keypoints"] == ["tl", "tr", "br", "bl"]
    assert cat["skeleton"] == [[1, 2], [2, 3], [3, 4], [4, 1]]
    assert sorted(coco.getImgIds()) == [1, 3, 7]
    anns = coco.loadAnns(coco.getAnnIds(imgIds=[7]))
    assert len(anns) == 2
    ann_b = anns[1]
    np.testing.assert_allclose(ann_b["bbox"], [560, 320, 80, 160])  # top-left x, y, w, h
    assert ann_b["keypoints"] == [590, 330, 2, 0, 0, 0, 0, 0, 0, 590, 470, 1]
    assert ann_b["num_keypoints"] == 2 and ann_b["area"] == pytest.approx(80 * 160)
    images, labels = read_coco_keypoints(p)
    np.testing.assert_allclose(labels[7][1].box_xywh, b.box_xywh)
    np.testing.assert_array_equal(labels[7][1].visibility, b.visibility)
    assert labels[3] == []
