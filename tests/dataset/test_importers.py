"""``gatepose dataset import``: labelled images -> Ultralytics pose dataset.

Tiny generated images and masks with known gates (an inner square, a frame 1.40 x its
size around it, drawn into the mask) are the reference: the mask box must be the drawn
outer frame, the corner box the 1.40 rule, and the written labels the corners
normalised by hand. COCO, CVAT (skeleton and points) and YOLO sources of the same gates
must give the same label files as the CSV.
"""

from __future__ import annotations

import json
import xml.etree.ElementTree as ET
from pathlib import Path

import cv2
import numpy as np
import pytest

from gatepose.cli.main import main
from gatepose.dataset.imports import ImportConfig, import_dataset
from gatepose.dataset.imports.boxes import corner_box_xyxy, mask_boxes
from gatepose.dataset.imports.corners_csv import read_corners_csv
from gatepose.dataset.imports.split import choose_val, evenly_spaced, find_sequences
from gatepose.dataset.labels import read_labels
from gatepose.dataset.yolo_yaml import dataset_images, label_path, load_yaml_mapping
from gatepose.errors import ConfigError, InputError
from gatepose.evaluation.keypoint_val import source_of

W, H = 120, 100  # generated image size (px)
REAL = Path(__file__).parents[2].parent / "shared" / "data" / "real" / "washington-ob-race"


def square(cx: float, cy: float, half: float) -> np.ndarray:
    """Inner corners tl, tr, br, bl (4, 2) of an axis-aligned square gate."""
    return np.array([[cx - half, cy - half], [cx + half, cy - half], [cx + half, cy + half],
                     [cx - half, cy + half]], dtype=float)


def outer_xyxy(corners: np.ndarray, scale: float = 1.40) -> np.ndarray:
    lo, hi = corners.min(0), corners.max(0)
    mid, half = (lo + hi) / 2, (hi - lo) / 2 * scale
    return np.array([*(mid - half), *(mid + half)])


def draw_frame(mask: np.ndarray, corners: np.ndarray) -> None:
    """Fill the frame between the inner square and its 1.40 outer square (255)."""
    x1, y1, x2, y2 = np.round(outer_xyxy(corners)).astype(int)
    mask[max(0, y1):y2, max(0, x1):x2] = 255
    lo, hi = np.round(corners.min(0)).astype(int), np.round(corners.max(0)).astype(int)
    mask[lo[1]:hi[1], lo[0]:hi[0]] = 0


def make_set(root: Path, frames: dict[int, list[np.ndarray]], masks: bool = True,
             csv_lines: list[str] | None = None, header: bool = False) -> Path:
    """``img_N.png`` (+ ``mask_N.png``) and ``corners.csv`` under ``root``; returns the CSV."""
    root.mkdir(parents=True, exist_ok=True)
    lines = ["image,tl_x,tl_y,tr_x,tr_y,br_x,br_y,bl_x,bl_y"] if header else []
    for n, gates in frames.items():
        img = np.full((H, W, 3), 40, np.uint8)
        mask = np.zeros((H, W), np.uint8)
        for c in gates:
            draw_frame(mask, c)
            lines.append(",".join([f"img_{n}.png"] + [f"{v:g}" for v in c.ravel()]))
        img[mask > 0] = (200, 60, 60)
        cv2.imwrite(str(root / f"img_{n}.png"), img)
        if masks:
            cv2.imwrite(str(root / f"mask_{n}.png"), mask)
    csv = root / "corners.csv"
    csv.write_text("\n".join(csv_lines if csv_lines is not None else lines) + "\n")
    return csv


def two_sequences(n1: int = 5, n2: int = 4) -> dict[int, list[np.ndarray]]:
    """Frames 1..n1 and 40..40+n2-1, one gate each, moving slowly to the right."""
    nums = list(range(1, n1 + 1)) + list(range(40, 40 + n2))
    return {n: [square(40 + (n % 7), 50, 15)] for n in nums}


def labels_of(out: Path) -> dict[str, str]:
    return {p.name: p.read_text() for p in sorted((out / "labels").rglob("*.txt"))}


# --- boxes --------------------------------------------------------------------------------

def test_mask_box_is_the_drawn_frame_and_corner_box_the_rule():
    c = square(50, 50, 15)
    mask = np.zeros((H, W), np.uint8)
    draw_frame(mask, c)
    (b,) = mask_boxes(mask, [c], W, H)
    assert b.source == "mask"
    np.testing.assert_allclose(b.box_xyxy, [29, 29, 71, 71])  # pixels 29..70 filled
    (r,) = mask_boxes(None, [c], W, H)
    assert r.source == "corners"
    np.testing.assert_allclose(r.box_xyxy, [29, 29, 71, 71])  # extent 30 x 1.40 = 42, centred
    np.testing.assert_allclose(corner_box_xyxy(square(5, 50, 10), W, H), [0, 36, 19, 64])  # clipped


def test_shared_component_falls_back_to_corners():
    a, b = square(35, 50, 12), square(66, 50, 12)  # frames 35+-16.8 and 66+-16.8 overlap
    mask = np.zeros((H, W), np.uint8)
    draw_frame(mask, a)
    draw_frame(mask, b)
    assert cv2.connectedComponents((mask > 127).astype(np.uint8), connectivity=8)[0] == 2  # one + bg
    boxes = mask_boxes(mask, [a, b], W, H)
    assert [x.source for x in boxes] == ["shared", "shared"]
    np.testing.assert_allclose(boxes[0].box_xyxy, outer_xyxy(a))


def test_no_component_around_the_gate_falls_back():
    c = square(50, 50, 15)
    mask = np.zeros((H, W), np.uint8)
    mask[0:5, 0:5] = 255  # something else masked, not this gate's frame
    assert mask_boxes(mask, [c], W, H)[0].source == "corners"


# --- splits -------------------------------------------------------------------------------

@pytest.mark.parametrize("val, expect_val", [
    ("auto", ["seq-040-043"]),
    ("0", ["seq-001-005"]),
    ("seq-040-043", ["seq-040-043"]),
    ("none", []),
])
def test_sequences_and_val_choice(val, expect_val):
    paths = [Path(f"/x/img_{n}.png") for n in two_sequences()]
    seqs = find_sequences(paths[::-1], seq_gap=10)  # input order does not matter
    assert [(s.name, s.first, s.last, len(s.items)) for s in seqs] == [
        ("seq-001-005", 1, 5, 5), ("seq-040-043", 40, 43, 4)]
    seqs, chosen = choose_val(seqs, val, paths[::-1])
    assert [seqs[k].name for k in sorted(chosen)] == expect_val


@pytest.mark.parametrize("val, msg", [("2", "index 2 out of range"), ("seq-9", "no sequence named"),
                                      ("0,1", "every sequence would be val")])
def test_bad_val_choice(val, msg):
    paths = [Path(f"/x/img_{n}.png") for n in two_sequences()]
    with pytest.raises(ConfigError, match=msg):
        choose_val(find_sequences(paths), val, paths)


def test_gap_and_lone_sequence_cut():
    paths = [Path(f"/x/f{n:04d}.jpg") for n in (1, 2, 3, 14, 15)]
    assert [s.name for s in find_sequences(paths, seq_gap=10)] == ["seq-001-003", "seq-014-015"]
    assert [s.name for s in find_sequences(paths, seq_gap=11)] == ["seq-001-015"]
    seqs, chosen = choose_val(find_sequences(paths, seq_gap=11), "auto", paths)
    assert [s.name for s in seqs] == ["seq-001-014", "seq-015-015"] and chosen == {1} and seqs[1].cut


def test_evenly_spaced():
    assert evenly_spaced(10, 3).tolist() == [0, 4, 9]  # round(4.5) -> 4 (banker's)
    assert evenly_spaced(5, 9).tolist() == [0, 1, 2, 3, 4]
    assert evenly_spaced(7, 1).tolist() == [0]


# --- CSV import end to end ----------------------------------------------------------------

@pytest.mark.parametrize("header", [False, True])
def test_csv_import_writes_a_loadable_dataset(tmp_path, header):
    frames = two_sequences()
    csv = make_set(tmp_path / "src", frames, header=header)
    out = tmp_path / "ds"
    r = import_dataset(csv, out, ImportConfig())
    assert r.n_images == {"train": 5, "val": 4} and r.n_gates == {"train": 5, "val": 4}
    assert r.boxes == {"mask": 9} and r.n_images_with_mask == 9
    assert [(s["name"], s["split"]) for s in r.sequences] == [("seq-001-005", "train"), ("seq-040-043", "val")]
    d = load_yaml_mapping(out / "data.yaml")
    assert d["kpt_shape"] == [4, 3] and d["flip_idx"] == [1, 0, 3, 2] and d["names"] == {0: "gate"}
    assert d["kpt_oks_sigmas"] == [0.025] * 4 and Path(d["path"]) == out.resolve()
    val_imgs, _ = dataset_images(out / "data.yaml", "val")
    train_imgs, _ = dataset_images(out / "data.yaml", "train")
    assert {source_of(p) for p in val_imgs} == {"seq-040-043"} and len(train_imgs) == 5
    img = next(p for p in val_imgs if p.name == "seq-040-043__img_41.png")
    assert img.is_symlink() and img.resolve() == (tmp_path / "src" / "img_41.png").resolve()
    (lb,) = read_labels(label_path(img), W, H)
    c = frames[41][0]
    np.testing.assert_allclose(lb.corners_px, c, atol=1e-4)
    np.testing.assert_allclose(lb.box_xyxy, np.round(outer_xyxy(c)), atol=1e-4)
    assert lb.visibility.tolist() == [2, 2, 2, 2]
    rep = json.loads((out / "import_report.json").read_text())
    assert rep["n_images"] == r.n_images and rep["sequences"] == r.sequences
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]  # no temp folder left


def test_csv_messy_labels_counted(tmp_path):
    frames = {1: [square(40, 50, 15)], 2: [square(40, 50, 15)], 30: [square(40, 50, 15)]}
    csv = make_set(tmp_path / "src", frames, masks=False)
    lines = csv.read_text().splitlines()
    lines.append(lines[0])  # duplicate of the first gate
    lines.append("img_2.png,100,80,125,80,125,101,100,101")  # br, bl at y = 101 > H
    lines.append("img_2.png,10,10,10,10,10,10,10,10")  # no extent: dropped
    csv.write_text("\n".join(lines) + "\n")
    r = import_dataset(csv, tmp_path / "ds", ImportConfig(masks="none", val="none"))
    assert r.n_duplicates_dropped == 1 and r.n_gates_dropped == 1
    assert r.n_corners_out_of_image == 3  # tr x = 125 >= W, br (125, 101), bl y = 101
    assert [(c["corner"], c["where"].endswith(":5")) for c in r.corners_out_of_image] == [
        ("tr", True), ("br", True), ("bl", True)]
    assert r.n_images == {"train": 3, "val": 0} and r.boxes == {"corners": 4}
    d = load_yaml_mapping(tmp_path / "ds" / "data.yaml")
    assert d["val"] == "images/train"
    labels = read_labels(tmp_path / "ds" / "labels" / "train" / "seq-001-002__img_2.txt", W, H)
    assert labels[1].visibility.tolist() == [2, 0, 0, 0]
    np.testing.assert_allclose(labels[1].corners_px[1:], 0)
    np.testing.assert_allclose(labels[1].box_xyxy, [95, 75.8, 120, 100], atol=1e-3)  # y 90.5 +- 14.7, clipped


@pytest.mark.parametrize("edit, exc, msg", [
    (lambda ls: ls + ["img_99.png,1,1,5,1,5,5,1,5"], InputError, r"corners\.csv:4: image 'img_99\.png' not found"),
    (lambda ls: [ls[0], "img_2.png,25,2O,55,20,55,50,25,50"], InputError, r"corners\.csv:2: field tl_y: not a number: '2O'"),
    (lambda ls: [ls[0] + ",7"], InputError, r"corners\.csv:1: expected 9 fields"),
])
def test_csv_errors_name_file_line_field(tmp_path, edit, exc, msg):
    frames = {1: [square(40, 50, 15)], 2: [square(40, 35, 15)], 3: [square(40, 50, 15)]}
    csv = make_set(tmp_path / "src", frames)
    csv.write_text("\n".join(edit(csv.read_text().splitlines())) + "\n")
    with pytest.raises(exc, match=msg):
        import_dataset(csv, tmp_path / "ds", ImportConfig())
    assert not (tmp_path / "ds").exists() and not [p for p in tmp_path.iterdir() if p.name.startswith(".")]


def test_train_max_evenly_spaced(tmp_path):
    frames = {n: [square(40, 50, 15)] for n in list(range(1, 11)) + list(range(50, 53))}
    csv = make_set(tmp_path / "src", frames, masks=False)
    r = import_dataset(csv, tmp_path / "ds", ImportConfig(train_max=3))
    assert r.train_max == 3 and r.n_train_available == 10 and r.n_images == {"train": 3, "val": 3}
    names = sorted(p.name for p in (tmp_path / "ds" / "images" / "train").iterdir())
    assert names == ["seq-001-010__img_1.png", "seq-001-010__img_10.png", "seq-001-010__img_5.png"]
    assert r.sequences[0]["n_images"] == 10 and r.sequences[0]["n_kept"] == 3


def test_out_dir_refused_then_replaced_atomically(tmp_path):
    csv = make_set(tmp_path / "src", two_sequences())
    out = tmp_path / "ds"
    out.mkdir()
    (out / "keep.txt").write_text("x")
    with pytest.raises(ConfigError, match="not empty"):
        import_dataset(csv, out, ImportConfig())
    with pytest.raises(ConfigError, match="replaces a dataset folder only"):
        import_dataset(csv, out, ImportConfig(overwrite=True))
    (out / "keep.txt").unlink()
    import_dataset(csv, out, ImportConfig())
    r = import_dataset(csv, out, ImportConfig(overwrite=True, val="none"))
    assert r.n_images == {"train": 9, "val": 0} and not (out / "images" / "val").exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ds", "src"]


# --- other formats: same labels as the CSV ------------------------------------------------

GATES = {1: [square(40, 50, 15), square(95, 30, 10)], 2: [square(42, 50, 15)], 30: [square(60, 60, 20)]}


def csv_reference(tmp_path: Path) -> dict[str, str]:
    csv = make_set(tmp_path / "src", GATES)
    import_dataset(csv, tmp_path / "ref", ImportConfig())
    return labels_of(tmp_path / "ref")


def coco_dict(names=("tl", "tr", "br", "bl"), order=(0, 1, 2, 3)) -> dict:
    images = [{"id": 10 + n, "file_name": f"images/img_{n}.png", "width": W, "height": H} for n in GATES]
    anns = []
    for n, gates in GATES.items():
        for c in gates:
            kps = []
            for j in order:
                kps += [float(c[j, 0]), float(c[j, 1]), 2]
            anns.append({"id": len(anns) + 1, "image_id": 10 + n, "category_id": 3, "bbox": [0, 0, 1, 1],
                         "keypoints": kps, "num_keypoints": 4})
    cats = [{"id": 1, "name": "person", "keypoints": ["nose"]},
            {"id": 3, "name": "gate", "keypoints": [names[j] for j in order]}]
    return {"images": images, "annotations": anns, "categories": cats}


@pytest.mark.parametrize("names, order", [
    (("tl", "tr", "br", "bl"), (0, 1, 2, 3)),
    (("Top_Left", "top-right", "BOTTOM_RIGHT", "bottom left"), (2, 0, 3, 1)),  # names decide the order
    (("1", "2", "3", "4"), (0, 1, 2, 3)),  # unknown names: file order
])
def test_coco_round_trip(tmp_path, names, order):
    ref = csv_reference(tmp_path)
    # CVAT exports images/ beside annotations/person_keypoints_default.json
    ann = tmp_path / "src" / "annotations" / "person_keypoints_default.json"
    ann.parent.mkdir()
    (tmp_path / "src" / "images").symlink_to(tmp_path / "src")
    ann.write_text(json.dumps(coco_dict(names, order)))
    r = import_dataset(ann, tmp_path / "ds", ImportConfig(format="coco", images_dir=str(tmp_path / "src")))
    assert labels_of(tmp_path / "ds") == ref and r.n_images == {"train": 2, "val": 1}
    import_dataset(ann, tmp_path / "ds2", ImportConfig(format="coco"))  # found via ../images/
    assert labels_of(tmp_path / "ds2") == ref


@pytest.mark.parametrize("edit, msg", [
    (lambda d: d["annotations"][0].update(image_id=99), r"annotation id 1: field image_id: image id 99"),
    (lambda d: d["images"][0].update(file_name="nope.png"), r"image id 11: image 'nope\.png' not found"),
    (lambda d: d["annotations"][1]["keypoints"].__setitem__(4, "x"), r"annotation id 2: field keypoints\[4\]"),
    (lambda d: d["annotations"][1]["keypoints"].__setitem__(5, 3), r"annotation id 2: field keypoints\[5\]: visib"),
    (lambda d: d["annotations"][0].update(keypoints=[1, 2, 2]), r"annotation id 1: field keypoints: expected 12"),
    (lambda d: d["images"][0].update(width=640), r"image id 11: declares 640x100 px"),
    (lambda d: d["annotations"][0].update(image_id="a"), r"annotation id 1: field image_id: not an integer"),
])
def test_coco_errors(tmp_path, edit, msg):
    make_set(tmp_path / "src", GATES)
    d = coco_dict()
    edit(d)
    (tmp_path / "src" / "c.json").write_text(json.dumps(d))
    with pytest.raises(InputError, match=r"c\.json: " + msg):
        import_dataset(tmp_path / "src" / "c.json", tmp_path / "ds", ImportConfig(format="coco"))


def test_coco_images_without_annotations_are_backgrounds(tmp_path):
    make_set(tmp_path / "src", GATES)
    cv2.imwrite(str(tmp_path / "src" / "img_3.png"), np.zeros((H, W, 3), np.uint8))
    d = coco_dict()
    d["images"].append({"id": 99, "file_name": "img_3.png", "width": W, "height": H})
    (tmp_path / "src" / "c.json").write_text(json.dumps(d))
    r = import_dataset(tmp_path / "src" / "c.json", tmp_path / "ds", ImportConfig(format="coco"))
    assert r.n_images == {"train": 3, "val": 1} and r.n_gates == {"train": 3, "val": 1}
    assert labels_of(tmp_path / "ds")["seq-001-003__img_3.txt"] == ""


def cvat_xml(style: str) -> str:
    root = ET.Element("annotations")
    ET.SubElement(root, "version").text = "1.1"
    for k, (n, gates) in enumerate(GATES.items()):
        im = ET.SubElement(root, "image", id=str(k), name=f"img_{n}.png", width=str(W), height=str(H))
        ET.SubElement(im, "box", label="gate", xtl="0", ytl="0", xbr="5", ybr="5")  # ignored
        for c in gates:
            if style == "skeleton":
                sk = ET.SubElement(im, "skeleton", label="gate", source="manual", z_order="0")
                for j in (3, 1, 0, 2):  # any order: the labels name the corners
                    ET.SubElement(sk, "points", label=("tl", "tr", "br", "bl")[j], outside="0", occluded="0",
                                  points=f"{c[j, 0]:.2f},{c[j, 1]:.2f}")
            else:
                ET.SubElement(im, "points", label="gate", occluded="0",
                              points=";".join(f"{x:.2f},{y:.2f}" for x, y in c))
    return ET.tostring(root, encoding="unicode")


@pytest.mark.parametrize("style", ["skeleton", "points"])
def test_cvat_round_trip(tmp_path, style):
    ref = csv_reference(tmp_path)
    (tmp_path / "src" / "annotations.xml").write_text(cvat_xml(style))
    r = import_dataset(tmp_path / "src" / "annotations.xml", tmp_path / "ds", ImportConfig(format="cvat"))
    assert labels_of(tmp_path / "ds") == ref and r.boxes == {"mask": 4}


def test_cvat_outside_and_occluded_and_errors(tmp_path):
    make_set(tmp_path / "src", GATES)
    xml = cvat_xml("skeleton").replace('label="tr" outside="0"', 'label="tr" outside="1"', 1)
    xml = xml.replace('label="bl" outside="0" occluded="0"', 'label="bl" outside="0" occluded="1"', 1)
    (tmp_path / "src" / "a.xml").write_text(xml)
    import_dataset(tmp_path / "src" / "a.xml", tmp_path / "ds", ImportConfig(format="cvat"))
    lb = read_labels(tmp_path / "ds" / "labels" / "train" / "seq-001-002__img_1.txt", W, H)[0]
    assert lb.visibility.tolist() == [2, 0, 2, 1]
    (tmp_path / "src" / "a.xml").write_text(cvat_xml("points").replace("img_2.png", "img_7.png"))
    with pytest.raises(InputError, match=r"a\.xml: image id 1: image 'img_7\.png' not found"):
        import_dataset(tmp_path / "src" / "a.xml", tmp_path / "ds2", ImportConfig(format="cvat"))
    (tmp_path / "src" / "a.xml").write_text(cvat_xml("points").replace(";", ";;", 1))
    with pytest.raises(InputError, match=r"image id 0, points 2: field points: point 2 is not 'x,y'"):
        import_dataset(tmp_path / "src" / "a.xml", tmp_path / "ds2", ImportConfig(format="cvat"))


def test_yolo_round_trip_keeps_labels(tmp_path):
    ref = csv_reference(tmp_path)
    r = import_dataset(tmp_path / "ref" / "data.yaml", tmp_path / "ds", ImportConfig(format="yolo"))
    assert r.boxes == {"label": 4}
    # images/train and images/val are two groups: sequence names carry the name pattern,
    # and the old <sequence>__ prefix is replaced by the new one
    assert [s["name"] for s in r.sequences] == ["seq-img-001-002", "seq-img-030-030"]
    got = labels_of(tmp_path / "ds")
    assert got == {n.replace("seq-", "seq-img-", 1): t for n, t in ref.items()}


# --- CLI ----------------------------------------------------------------------------------
@pytest.mark.parametrize("json_flag", [["--json"], []])
def test_cli_into_a_closed_pipe_exits_141_without_traceback(tmp_path, json_flag):
    """`gatepose ... [--json] | head -c 0`: the reader is gone before the output is written
    (with --json the command's stdout is stderr until it returns: the real one is closed)."""
    import subprocess
    import sys

    csv = make_set(tmp_path / "src", two_sequences())
    cmd = [sys.executable, "-m", "gatepose.cli.main", "dataset", "import", str(csv), "--format", "corners-csv",
           "--out", str(tmp_path / "ds"), *json_flag]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    proc.stdout.close()  # before the child has imported anything
    err = proc.stderr.read().decode()
    assert proc.wait(timeout=120) == 141, err
    assert "Traceback" not in err and "BrokenPipe" not in err
    assert (tmp_path / "ds" / "data.yaml").is_file()  # the work itself was done



def test_cli_json_and_exit_codes(tmp_path, capsys):
    csv = make_set(tmp_path / "src", two_sequences())
    assert main(["dataset", "import", str(csv), "--format", "corners-csv", "--out", str(tmp_path / "ds"),
                 "--json", "--val", "1", "--train-max", "2"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["n_images"] == {"train": 2, "val": 4} and d["boxes"] == {"mask": 6}
    assert [s["split"] for s in d["sequences"]] == ["train", "val"]
    assert main(["dataset", "import", str(csv), "--format", "corners-csv", "--out", str(tmp_path / "ds")]) == 3
    assert "not empty" in capsys.readouterr().err
    csv.write_text(csv.read_text() + "img_77.png,1,1,5,1,5,5,1,5\n")
    assert main(["dataset", "import", str(tmp_path / "src"), "--format", "corners-csv",
                 "--out", str(tmp_path / "ds3")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "corners.csv:10: image 'img_77.png' not found" in err
    csv.write_text("".join(csv.read_text().splitlines(keepends=True)[:-1]))
    assert main(["dataset", "import", str(csv), "--format", "corners-csv", "--out", str(tmp_path / "ds4"),
                 "--val", "5"]) == 3
    assert "--val: sequence index 5 out of range" in capsys.readouterr().err
    assert main(["dataset", "import", str(csv), "--format", "corners-csv", "--out", str(tmp_path / "ds4"),
                 "--masks", "none", "--box-scale", "1.2", "--val", "none"]) == 0
    out = capsys.readouterr().out
    assert "9 corners" in out and "train: 9 images" in out


# --- the shared real images ---------------------------------------------------------------

@pytest.mark.skipif(not (REAL / "corners.csv").is_file(), reason="../shared/data/real not present")
def test_shared_real_images(tmp_path):
    r = import_dataset(REAL / "corners.csv", tmp_path / "ds", ImportConfig())
    assert sum(r.n_images.values()) == 156 and sum(r.n_gates.values()) == 359
    assert r.n_corners_out_of_image == 2  # x = -2 (img_54) and y = 360 in a 360-px image (img_243)
    assert r.boxes == {"mask": 149, "shared": 210}  # 86 images hold touching gates
    assert [(s["first"], s["last"], s["n_images"]) for s in r.sequences] == [(6, 74, 58), (232, 331, 98)]
    # mask boxes of gates not cut by the image edge agree with the 1.40 rule
    ratios = []
    for im in read_corners_csv(REAL / "corners.csv"):
        mask = cv2.imread(str(REAL / im.path.name.replace("img_", "mask_")), cv2.IMREAD_GRAYSCALE)
        corners = [g.corners_px for g in im.gates]
        for c, b in zip(corners, mask_boxes(mask, corners, im.width, im.height)):
            x1, y1, x2, y2 = b.box_xyxy
            if b.source != "mask" or x1 <= 0 or y1 <= 0 or x2 >= im.width or y2 >= im.height:
                continue
            rule = corner_box_xyxy(c, 10 ** 6, 10 ** 6)
            ratios.append(((x2 - x1) / (rule[2] - rule[0]), (y2 - y1) / (rule[3] - rule[1])))
    a = np.array(ratios)
    assert len(a) == 137 and np.all(np.abs(a - 1) <= 0.10, axis=1).mean() >= 0.9  # all 137 are


def test_coco_label_studio_style(tmp_path):
    """Label Studio: categories without keypoint names (model_index order), parent boxes
    without keypoints, upload names with an 8-hex prefix."""
    ref = csv_reference(tmp_path)
    d = coco_dict()
    d["categories"] = [{"id": 3, "name": "gate"}]
    for im in d["images"]:
        im["file_name"] = "images/1a2b3c4d-" + im["file_name"].split("/")[-1]
    d["annotations"].append({"id": 99, "image_id": 11, "category_id": 3, "bbox": [1, 1, 5, 5]})
    (tmp_path / "src" / "ls.json").write_text(json.dumps(d))
    import_dataset(tmp_path / "src" / "ls.json", tmp_path / "ds", ImportConfig(format="coco"))
    assert labels_of(tmp_path / "ds") == ref


def test_yolo_bare_label_folder_with_images(tmp_path):
    """``gatepose label model`` layout: labels/<stem>.txt beside nothing, images elsewhere."""
    ref = csv_reference(tmp_path)
    labels = tmp_path / "review" / "labels"
    labels.mkdir(parents=True)
    for name, text in ref.items():
        (labels / name.split("__", 1)[1]).write_text(text)
    r = import_dataset(labels, tmp_path / "ds", ImportConfig(format="yolo", images_dir=str(tmp_path / "src")))
    assert labels_of(tmp_path / "ds") == ref and r.boxes == {"label": 4}
    bad = labels / "img_2.txt"
    bad.write_text("0 0.5 0.5 0.2 0.2 0.1 0.1 2 0.2 0.1 2 0.2 0.2 2 0.1 x 2\n")
    with pytest.raises(InputError, match=r"img_2\.txt:1: field 16 \(bl_y\): not a number"):
        import_dataset(labels, tmp_path / "ds2", ImportConfig(format="yolo", images_dir=str(tmp_path / "src")))


def test_failure_while_writing_keeps_the_old_dataset(tmp_path):
    """Two folders with an img_1.png each: fine with sequence prefixes, a name clash
    without; the failed --overwrite import leaves the earlier dataset untouched."""
    for sub in ("a", "b"):
        make_set(tmp_path / "src" / sub, {1: [square(40, 50, 15)], 2: [square(41, 50, 15)]})
    csv = tmp_path / "src" / "all.csv"
    csv.write_text("".join(f"{sub}/" + line + "\n" for sub in ("a", "b")
                           for line in (tmp_path / "src" / sub / "corners.csv").read_text().split()))
    out = tmp_path / "ds"
    r = import_dataset(csv, out, ImportConfig())
    assert [s["name"] for s in r.sequences] == ["seq-img-001-002", "seq-img-001-002-2"]
    before = labels_of(out)
    with pytest.raises(ConfigError, match="would both be named img_1.png"):
        import_dataset(csv, out, ImportConfig(prefix=False, overwrite=True))
    assert labels_of(out) == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ds", "src"]
