"""Random scenes: render-based visibility against a hand-built scene and an independent
3D ray cast (GateModel.ray_hits); image-order corners seen from behind; label files
against the NPZ, pycocotools and the YAML; determinism, kill + resume, pool and Dask."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from gatepose.camera import Camera
from gatepose.dataset.labels import read_labels
from gatepose.gate import PART_FRAME, GateModel
from gatepose.geometry import invert, rpy_to_matrix, se3, transform_points
from gatepose.synth.materials import Material
from gatepose.synth.render import Light, Renderer, Scene, SceneGate, Sensor, look_at
from gatepose.synth.scenes import (ScenesConfig, corner_visibility, generate_scenes, item_paths,
                                   labels_from_render, sample_scene)

CAM = Camera.preset("tii-ellipse-lemniscate")
ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def renderer():
    r = Renderer(CAM, supersample=2)
    yield r
    r.close()


def _hand_scene() -> Scene:
    """Camera at (0, 0, 2) looking +x. Far gate at x = 8 facing the camera; a near gate at
    x = 4 whose bottom-right frame block sits on the ray to the far gate's top-left
    corner; a third gate behind the camera; a fourth seen from behind (rotated 180 deg)."""
    T_w_c = look_at([0.0, 0.0, 2.0], [8.0, 0.0, 2.0])
    m = GateModel()
    far = SceneGate(se3(np.eye(3), [8.0, 0.0, 2.0]), m)
    # the ray to the far tl corner (8, .762, 2.762) crosses x = 4 at (4, .381, 2.381)
    near = SceneGate(se3(np.eye(3), [4.0, 0.381 + 1.05, 2.381 + 1.05]), m, Material((0.1, 0.3, 0.9)))
    behind_cam = SceneGate(se3(np.eye(3), [-5.0, 0.0, 2.0]), m)
    back = SceneGate(se3(rpy_to_matrix([0, 0, np.pi]), [9.0, -5.5, 2.0]), m, Material((0.9, 0.9, 0.1)))
    lights = (Light([2.0, 0.0, 6.0], 200.0), Light([6.0, -3.0, 5.0], 100.0))
    return Scene(T_w_c, (far, near, behind_cam, back), lights, None, sensor=Sensor(gain=None))


def _ray_cast_visibility(scene: Scene, gi: int) -> np.ndarray:
    """Independent reference: 0 not projectable/outside, 1 if any gate's solid (other
    than gate gi's own frame) lies on the segment camera -> corner, else 2 (model order)."""
    g = scene.gates[gi]
    T_c_w = invert(scene.T_w_c)
    corners_w = transform_points(g.T_w_g, g.model.inner_corners())
    _, ok = CAM.project(transform_points(T_c_w, corners_w))
    cam_w = scene.T_w_c[:3, 3]
    vis = np.where(ok, 2, 0)
    for k in np.nonzero(ok)[0]:
        for j, other in enumerate(scene.gates):
            T_g_w = invert(other.T_w_g)
            o = transform_points(T_g_w, cam_w[None])
            d = transform_points(T_g_w, corners_w[k][None]) - o
            model = other.model if j != gi else GateModel(other.model.inner_side, other.model.outer_side,
                                                           other.model.depth, 0.0)
            if j == gi:
                continue  # its own frame never occludes its corner (the convention here)
            if model.ray_hits(o, d, 0.999)[0]:
                vis[k] = 1
    return vis


def test_hand_built_scene_visibility_flags(renderer):
    scene = _hand_scene()
    res = renderer.render(scene)
    labels, arr = labels_from_render(scene, res, CAM)
    want = {0: [1, 2, 2, 2], 1: [2, 2, 2, 2], 2: [0, 0, 0, 0]}
    for gi, flags in want.items():
        assert arr["visibility"][gi].tolist() == flags, (gi, arr["visibility"][gi])
        assert flags == _ray_cast_visibility(scene, gi).tolist()
    assert not arr["labelled"][2]  # behind the camera: no label
    assert arr["labelled"][0] and arr["labelled"][1]
    # gate 3 is seen from behind: labels in image order, tl left of tr, tl above bl
    assert arr["behind"][3] and not arr["behind"][0]
    c = arr["corners_px"][3]
    v = arr["visibility"][3]
    assert np.all(v == 2)
    assert c[0, 0] < c[1, 0] and c[3, 0] < c[2, 0] and c[0, 1] < c[3, 1] and c[1, 1] < c[2, 1]
    want_px, _ = CAM.project(transform_points(invert(scene.T_w_c) @ scene.gates[3].T_w_g,
                                              scene.gates[3].model.inner_corners()))
    assert np.allclose(c, want_px[[1, 0, 3, 2]])
    # the label box holds the visible frame and the corners
    lb = next(label for label in labels if label.gate_id == 0)
    x1, y1, x2, y2 = lb.box_xyxy
    vs, us = np.nonzero((res.gate_mask == 0) & (res.part_mask == PART_FRAME))
    assert x1 <= us.min() and x2 >= us.max() and y1 <= vs.min() and y2 >= vs.max()


def test_corner_outside_image_is_zero(renderer):
    scene = _hand_scene()
    res = renderer.render(scene)
    corners_c = np.array([[0.0, 0.0, 5.0], [50.0, 0.0, 5.0], [0.0, 0.0, -1.0], [1.0, 1.0, 4.0]])
    pix, vis = corner_visibility(corners_c, 0, res, CAM)
    assert vis[1] == 0 and vis[2] == 0 and np.all(pix[[1, 2]] == 0)


def test_sample_scene_is_a_pure_function_of_the_rng():
    a, ia = sample_scene(np.random.default_rng([4, 2]))
    b, ib = sample_scene(np.random.default_rng([4, 2]))
    assert np.array_equal(a.T_w_c, b.T_w_c) and ia == ib
    assert len(a.gates) == 5 and len(a.lights) == 4
    # non-intersecting gates: bounding circles/spheres apart
    c = np.array([g.T_w_g[:3, 3] for g in a.gates])
    d = np.linalg.norm(c[:, None] - c[None], axis=2) + np.eye(5) * 99
    assert d.min() > 2.2


# --------------------------------------------------------------------- the set
N, SEED = 4, 3


def _files(d: Path) -> dict:
    out = {}
    for p in sorted(d.rglob("*")):
        if p.is_file():
            data = p.read_bytes()
            if p.name == "dataset.yaml":
                data = data.replace(str(d.resolve()).encode(), b"<DIR>")
            out[str(p.relative_to(d))] = data
    return out


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    d = tmp_path_factory.mktemp("ref")
    res = generate_scenes(d, N, seed=SEED)
    assert res.generated == N
    return d


def test_label_files_npz_coco_and_yaml_agree(reference):
    import yaml
    from pycocotools.coco import COCO

    coco = COCO(str(reference / "annotations.json"))
    assert len(coco.getImgIds()) == N
    n_ann = 0
    for i in range(N):
        p = item_paths(reference, i)
        labels = read_labels(p["label"])
        with np.load(p["npz"]) as z:
            assert z["T_w_c"].shape == (4, 4) and z["T_w_g"].shape == (5, 4, 4) and z["T_w_l"].shape == (4, 4, 4)
            idx = np.nonzero(z["labelled"])[0]
            assert len(idx) == len(labels)
            for lb, g in zip(labels, idx):
                vis = z["visibility"][g]
                assert lb.visibility.tolist() == vis.tolist()
                on = vis > 0
                assert np.allclose(lb.corners_px[on], z["corners_px"][g][on], atol=1e-3)  # 6 decimals
        anns = coco.loadAnns(coco.getAnnIds(imgIds=[i + 1]))
        assert len(anns) == len(labels)
        n_ann += len(anns)
    assert n_ann > 0
    y = yaml.safe_load((reference / "dataset.yaml").read_text())
    assert y["kpt_shape"] == [4, 3] and y["flip_idx"] == [1, 0, 3, 2] and y["names"] == {0: "gate"}


def test_visible_corners_sit_on_their_gate_frame_in_the_mask(reference):
    """Re-render the stored scenes: around every v=2 corner the gate's own frame shows."""
    from gatepose.synth.scenes import _renderer

    cfg = ScenesConfig()
    r, cam = _renderer(cfg.camera, cfg.supersample, cfg.pinhole_scale, cfg.msaa)
    checked = 0
    for i in range(N):
        scene, info = sample_scene(np.random.default_rng([SEED, i]), cfg)
        if info.blur == "physical":
            continue
        res = r.render(scene)
        with np.load(item_paths(reference, i)["npz"]) as z:
            for g in np.nonzero(z["labelled"])[0]:
                for (x, y), v in zip(z["corners_px"][g], z["visibility"][g]):
                    if v != 2:
                        continue
                    u, vv = int(np.floor(x + 0.5)), int(np.floor(y + 0.5))
                    win = (slice(max(vv - 2, 0), vv + 3), slice(max(u - 2, 0), u + 3))
                    assert np.any((res.gate_mask[win] == g) & (res.part_mask[win] == PART_FRAME))
                    checked += 1
    assert checked > 0


def test_same_seed_same_bytes(reference, tmp_path):
    generate_scenes(tmp_path, N, seed=SEED)
    assert _files(tmp_path) == _files(reference)
    other = tmp_path / "other"
    generate_scenes(other, 1, seed=SEED + 1)
    assert (other / "images" / "000000.jpg").read_bytes() != (reference / "images" / "000000.jpg").read_bytes()


def test_killed_run_resumes_to_the_same_set(reference, tmp_path):
    out = tmp_path / "killed"
    env = dict(os.environ, PYTHONPATH=str(ROOT / "src"))
    cmd = [sys.executable, "-m", "gatepose.cli.main", "synth", "scenes", "--out", str(out), "--n", str(N),
           "--seed", str(SEED)]
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        t0 = time.time()
        while time.time() - t0 < 120:
            if len(list((out / "poses").glob("*.npz"))) >= 1 or proc.poll() is not None:
                break
            time.sleep(0.02)
        proc.send_signal(signal.SIGKILL)
    finally:
        proc.wait()
    done = len(list((out / "poses").glob("*.npz")))
    assert done < N, "run finished before it could be killed"
    assert not (out / "annotations.json").exists()
    res = generate_scenes(out, N, seed=SEED)
    assert res.skipped == done and res.generated == N - done
    assert _files(out) == _files(reference)


def test_process_pool_and_dask_give_identical_output(reference, tmp_path):
    from distributed import LocalCluster

    generate_scenes(tmp_path / "pool", N, seed=SEED, workers=2)
    assert _files(tmp_path / "pool") == _files(reference)
    with LocalCluster(n_workers=1, threads_per_worker=1, processes=False, dashboard_address=None) as cluster:
        generate_scenes(tmp_path / "dask", N, seed=SEED, scheduler=cluster.scheduler_address)
    assert _files(tmp_path / "dask") == _files(reference)


def test_cli_scenes_json_and_user_errors(tmp_path, capsys):
    import json

    from gatepose.cli.main import main

    assert main(["synth", "scenes", "--out", str(tmp_path / "c"), "--n", "1", "--seed", "5", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["generated"] == 1 and out["n"] == 1 and Path(out["coco_path"]).exists()
    assert main(["synth", "scenes", "--out", str(tmp_path / "c"), "--n", "1", "--seed", "5"]) == 0
    assert "1 already done" in capsys.readouterr().out
    for bad in (["--n", "-1"], ["--n", "1", "--workers", "0"], ["--n", "1", "--physical-blur", "2"],
                ["--n", "1", "--camera", "nope"]):
        try:  # a bad value is refused by argparse (SystemExit) or by the library (return code)
            rc = main(["synth", "scenes", "--out", str(tmp_path / "d")] + bad)
        except SystemExit as e:
            rc = e.code
        assert rc == 3
        err = capsys.readouterr().err
        lines = [ln for ln in err.strip().splitlines() if not ln.startswith(("usage:", " "))]
        assert len(lines) == 1 and lines[0].startswith("gatepose synth") and "error:" in lines[0], err


def test_subframes_follow_the_image_travel():
    from gatepose.synth.scenes import subframes_for_travel

    gate = SceneGate(se3(np.eye(3), [4.0, 0.0, 2.0]), GateModel())
    T0 = look_at([0.0, 0.0, 2.0], [4.0, 0.0, 2.0])

    def shifted(dy):
        T = T0.copy()
        T[1, 3] += dy
        return T

    assert subframes_for_travel(T0, T0, gate, CAM) == 2
    # 8 cm sideways at 4 m: the gate's centre moves fx * 0.08 / 4 = 5.8 px, its corners
    # (nearer the lens' compressed edge) a little less: 4 sub-frames of <= 1.5 px
    assert subframes_for_travel(shifted(-0.04), shifted(0.04), gate, CAM) == 4
    assert subframes_for_travel(shifted(-0.5), shifted(0.5), gate, CAM, max_n=16) == 16
