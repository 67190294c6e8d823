"""Dataset build: symlinked images, copied labels, split by flight, loads in Ultralytics."""

from __future__ import annotations

import json
import os

import numpy as np
import pytest

from gatepose.errors import ConfigError, InputError
from gatepose.train.dataset_yaml import build_dataset, read_dataset_yaml, source_of, with_sigmas


def test_layout_and_split(tiny_dataset, tiny_sources):
    flights, scenes = tiny_sources
    root = tiny_dataset.root
    assert tiny_dataset.n_images == {"train": 12, "val": 4}
    assert tiny_dataset.per_source["flight-06a-ellipse"]["split"] == "val"
    assert tiny_dataset.per_source["flight-01a-ellipse"]["split"] == "train"
    assert tiny_dataset.per_source["scenes-s0"]["split"] == "train"
    val_imgs = sorted((root / "images" / "val").iterdir())
    assert {source_of(p) for p in val_imgs} == {"flight-06a-ellipse"}
    img = root / "images" / "train" / "flight-01a-ellipse__frame_00003.jpg"
    assert img.is_symlink()  # not copied
    src = flights / "flight-01a-ellipse" / "camera_flight-01a-ellipse" / "frame_00003.jpg"
    assert os.path.samefile(img, src)
    lab = root / "labels" / "train" / "flight-01a-ellipse__frame_00003.txt"
    assert lab.read_text() == (flights / "flight-01a-ellipse" / "labels_flight-01a-ellipse"
                               / "frame_00003.txt").read_text()
    d = read_dataset_yaml(tiny_dataset.yaml_path)
    assert d["kpt_shape"] == [4, 3] and d["flip_idx"] == [1, 0, 3, 2]
    assert d["names"] == {0: "gate"} and d["kpt_oks_sigmas"] == [0.025] * 4
    assert d["kpt_names"] == {0: ["tl", "tr", "br", "bl"]}


def test_loads_in_ultralytics(tiny_dataset, tiny_sources, tmp_path, no_network):
    from gatepose.train.offline import prepare_offline

    prepare_offline(tmp_path / ".yolo")
    from ultralytics.cfg import get_cfg
    from ultralytics.data import build_yolo_dataset
    from ultralytics.data.utils import check_det_dataset

    data = check_det_dataset(str(tiny_dataset.yaml_path))
    assert data["nc"] == 1 and data["kpt_shape"] == [4, 3] and data["names"] == {0: "gate"}
    assert data["kpt_oks_sigmas"] == [0.025] * 4
    cfg = get_cfg(overrides={"task": "pose", "imgsz": 64, "data": str(tiny_dataset.yaml_path)})
    ds = build_yolo_dataset(cfg, data["val"], 2, data, mode="val")
    assert len(ds) == 4
    flights, _ = tiny_sources
    for lab in ds.labels:
        stem = os.path.basename(lab["im_file"]).split("__", 1)[1].rsplit(".", 1)[0]
        ref = np.loadtxt(flights / "flight-06a-ellipse" / "labels_flight-06a-ellipse" / f"{stem}.txt",
                         ndmin=2)
        np.testing.assert_allclose(lab["keypoints"].reshape(-1, 12), ref[:, 5:], atol=1e-6)
        np.testing.assert_allclose(lab["bboxes"], ref[:, 1:5], atol=1e-6)
    sample = ds[0]
    assert sample["keypoints"].shape[1:] == (4, 3)


def test_flip_uses_flip_idx(tiny_dataset, tmp_path):
    """Ultralytics' horizontal flip with our flip_idx keeps tl, tr, br, bl as seen."""
    from gatepose.train.offline import prepare_offline

    prepare_offline(tmp_path / ".yolo")
    from ultralytics.data.augment import RandomFlip
    from ultralytics.utils.instance import Instances

    d = read_dataset_yaml(tiny_dataset.yaml_path)
    kp = np.array([[[10, 20, 2], [50, 22, 2], [52, 60, 2], [8, 58, 2]]], np.float32)
    inst = Instances(np.array([[30, 40, 44, 40]], np.float32), np.zeros((0, 1000, 2), np.float32),
                     kp.copy(), bbox_format="xywh", normalized=False)
    out = RandomFlip(p=1.0, direction="horizontal", flip_idx=d["flip_idx"])(
        {"img": np.zeros((80, 100, 3), np.uint8), "instances": inst})
    k = out["instances"].keypoints[0]
    # New tl is the old tr mirrored, etc.: x' = W - x, order [1, 0, 3, 2].
    np.testing.assert_allclose(k[:, 0], 100 - kp[0, [1, 0, 3, 2], 0])
    assert k[0, 0] < k[1, 0] and k[3, 0] < k[2, 0]  # tl left of tr, bl left of br


def test_with_sigmas_and_rebuild(tiny_dataset, tiny_sources, tmp_path):
    p = with_sigmas(tiny_dataset.yaml_path, [0.1, 0.2, 0.3, 0.4], tmp_path / "s.yaml")
    d = read_dataset_yaml(p)
    assert d["kpt_oks_sigmas"] == [0.1, 0.2, 0.3, 0.4]
    assert d["path"] == str(tiny_dataset.root)
    with pytest.raises(ConfigError):
        with_sigmas(tiny_dataset.yaml_path, [0.1, 0.2], tmp_path / "bad.yaml")
    flights, scenes = tiny_sources
    out = tmp_path / "ds"
    build_dataset([flights / "flight-01a-ellipse", flights / "flight-06a-ellipse"], [],
                  ["flight-06a-ellipse"], out)
    r = build_dataset([flights], [scenes], ["flight-01a-ellipse"], out)  # rebuild in place
    assert r.n_images == {"train": 8, "val": 8}
    assert len(list((out / "images" / "val").iterdir())) == 8


@pytest.mark.parametrize("case", ["missing-val", "foreign-out", "no-flight", "empty-val"])
def test_errors(tiny_sources, tmp_path, case):
    flights, scenes = tiny_sources
    if case == "missing-val":
        with pytest.raises(ConfigError, match="flight-09a-lemniscate"):
            build_dataset([flights], [], ["flight-09a-lemniscate"], tmp_path / "o")
    elif case == "foreign-out":
        (tmp_path / "o").mkdir()
        (tmp_path / "o" / "mine.txt").write_text("x")
        with pytest.raises(ConfigError, match="not empty"):
            build_dataset([flights], [], ["flight-06a-ellipse"], tmp_path / "o")
    elif case == "no-flight":
        with pytest.raises(InputError):
            build_dataset([tmp_path], [], [], tmp_path / "o")
    else:
        with pytest.raises(InputError, match="empty split"):
            build_dataset([flights], [], [], tmp_path / "o")


def test_cli_json(tiny_sources, tmp_path, capsys):
    from gatepose.cli.main import main

    flights, scenes = tiny_sources
    rc = main(["dataset", "build", "--flights", str(flights), "--scenes", str(scenes),
               "--val", "flight-06a-ellipse", "--out", str(tmp_path / "o"), "--json"])
    assert rc == 0
    out = json.loads(capsys.readouterr().out)
    assert out["n_images"] == {"train": 12, "val": 4}
    rc = main(["dataset", "build", "--flights", str(flights), "--val", "nope", "--out",
               str(tmp_path / "o2")])
    assert rc == 3
    assert "nope" in capsys.readouterr().err


def _copy_sources(tiny_sources, root):
    import shutil

    flights, _ = tiny_sources
    shutil.copytree(flights, root / "autonomous")
    return root / "autonomous"


def test_malformed_labels_are_refused_and_nothing_is_left_behind(tiny_sources, tmp_path):
    flights = _copy_sources(tiny_sources, tmp_path)
    lab = sorted((flights / "flight-01a-ellipse" / "labels_flight-01a-ellipse").glob("*.txt"))[2]
    lab.write_text(lab.read_text() + "0 0.5 0.5 0.1\n")  # a cut-off line
    out = tmp_path / "ds"
    with pytest.raises(InputError, match=rf"^{lab}:2: expected 17 fields"):
        build_dataset([flights], [], ["flight-06a-ellipse"], out)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["autonomous"]  # no out, no temp folder
    lab.write_text(lab.read_text().splitlines()[0] + "\n")
    assert build_dataset([flights], [], ["flight-06a-ellipse"], out).n_images == {"train": 8, "val": 4}


def test_a_failed_rebuild_keeps_the_earlier_build(tiny_sources, tmp_path):
    flights = _copy_sources(tiny_sources, tmp_path)
    out = tmp_path / "ds"
    build_dataset([flights], [], ["flight-06a-ellipse"], out)
    before = sorted(str(p.relative_to(out)) for p in out.rglob("*"))
    with pytest.raises(InputError, match="empty split"):  # no val flight: fails after linking train
        build_dataset([flights], [], [], out)
    assert sorted(str(p.relative_to(out)) for p in out.rglob("*")) == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["autonomous", "ds"]
    r = build_dataset([flights], [], ["flight-01a-ellipse"], out)  # the retry is not blocked
    assert r.n_images == {"train": 4, "val": 8} and (out / "data.yaml").is_file()
