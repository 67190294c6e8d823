"""Speed benchmark (frames, model discovery, stage timing through FramePipeline, ratios,
outputs) and the prefetch stream."""

from __future__ import annotations

import json
import shutil
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from gatepose.errors import ConfigError, InputError
from gatepose.app.speed import SpeedModels, run_speed_benchmark, time_pipeline
from gatepose.evaluation.speed import STAGES, SpeedConfig, SpeedResult, StageStats, find_models, synthetic_frames
from gatepose.runtime.stream import ImageStream, Prefetcher, decode_jpeg

DATA = Path(__file__).resolve().parents[1] / "data"
TINY_ONNX = DATA / "tiny-pose.onnx"


def test_synthetic_frames_are_geometrically_consistent():
    """The drawn gate's corners are where the returned poses project them: PnP recovers T_c_g."""
    import cv2

    from gatepose.camera import Camera
    from gatepose.gate import GateModel
    from gatepose.pose import estimate_gate_pose

    cam, gate = Camera.preset("tii-ellipse-lemniscate"), GateModel()
    jpegs, T_w_b, T_b_c = synthetic_frames(4, cam, gate, seed=0)
    assert len(jpegs) == 4 and T_w_b.shape == (4, 4, 4) and np.allclose(T_b_c, np.eye(4))
    for b, T in zip(jpegs, T_w_b):
        img = decode_jpeg(b)
        assert img.shape == (cam.height, cam.width, 3)
        T_c_g = np.linalg.inv(T @ T_b_c)  # gate frame = world frame
        pc = (T_c_g[:3, :3] @ gate.inner_corners().T).T + T_c_g[:3, 3]
        px, ok = cam.project(pc)
        assert ok.all()
        pose = estimate_gate_pose(px, cam, gate)
        assert pose.ok and np.allclose(pose.T_c_g, T_c_g, atol=1e-6)
        # the opening is background, the frame just outside a corner is the orange gate colour
        c = px.mean(axis=0).round().astype(int)
        tl = px[0] + (px[0] - px.mean(axis=0)) * 0.15
        assert img[c[1], c[0], 2] < 200 and img[int(tl[1]), int(tl[0]), 2] > 180
    assert cv2.imdecode(np.frombuffer(jpegs[0], np.uint8), 1) is not None


def test_stage_stats_hand_case():
    s = StageStats.of(np.arange(1, 101, dtype=float))
    assert s.median_ms == 50.5 and s.mean_ms == 50.5
    assert s.p99_ms == pytest.approx(99.01)


def _model_dir(tmp_path: Path) -> Path:
    d = tmp_path / "models"
    d.mkdir()
    for name in ("gate_128.onnx", "zz-other.onnx"):
        shutil.copy(TINY_ONNX, d / name)
        shutil.copy(TINY_ONNX.with_name(TINY_ONNX.name + ".json"), d / (name + ".json"))
    return d


def test_find_models_by_metadata_size(tmp_path):
    d = _model_dir(tmp_path)
    found, missing = find_models(d, [128, 224], ["ort", "openvino"])
    # both files are 128 models; the one named by the convention wins; openvino falls back to .onnx
    assert found[(128, "ort")].name == "gate_128.onnx" == found[(128, "openvino")].name
    assert sorted(missing) == ["224/openvino", "224/ort"]
    with pytest.raises(InputError):
        find_models(tmp_path / "nope", [128], ["ort"])
    with pytest.raises(ConfigError):
        find_models(d, [128], ["tensorflow"])


def test_stage_timing_adds_up(tiny_detector_speed):
    from gatepose.camera import Camera
    from gatepose.gate import GateModel

    cam, gate = Camera.preset("tii-ellipse-lemniscate"), GateModel()
    jpegs, T_w_b, T_b_c = synthetic_frames(6, cam, gate)
    cfg = SpeedConfig(frames=12, warmup=2, overlap=True)
    row = time_pipeline(tiny_detector_speed, jpegs, T_w_b, T_b_c, cam, gate, cfg)
    assert set(row.stages) == set(STAGES) - {"refine"}
    assert all(v.median_ms >= 0 for v in row.stages.values())
    mean_sum = sum(v.mean_ms for v in row.stages.values())
    assert mean_sum <= row.frame.mean_ms * 1.001 and mean_sum >= 0.8 * row.frame.mean_ms  # a GC pause between laps is in no stage
    assert row.stages["inference"].median_ms > 0 and row.frame.median_ms >= row.stages["inference"].median_ms
    assert row.fps_sequential == pytest.approx(1e3 / row.frame.median_ms)
    assert row.fps_overlapped is not None and row.fps_overlapped > 0
    assert 0 <= row.outside_network_share < 1 and row.imgsz == 128


@pytest.fixture(scope="module")
def tiny_detector_speed():
    from gatepose.runtime.detector import GateDetector

    return GateDetector(TINY_ONNX, threads=1)


def test_run_writes_json_and_plot(tmp_path):
    d = _model_dir(tmp_path)
    out = tmp_path / "bench"
    res = run_speed_benchmark(SpeedModels(d, imgsz=[128, 640], backends=["ort"]),
                              config=SpeedConfig(frames=5, warmup=1, threads=1, overlap=False),
                              out_dir=out, progress=False)
    assert len(res.rows) == 1 and res.rows[0].fps_overlapped is None
    assert any("640/ort" in s for s in res.skipped)
    data = json.loads((out / "speed.json").read_text())
    assert data["rows"][0]["imgsz"] == 128 and data["rows"][0]["frames"] == 5
    assert (out / "speed.png").stat().st_size > 1000
    assert "| 128 | ort |" in res.table()


def test_cli_bench_speed_json(tmp_path, capsys):
    from gatepose.cli.main import main

    rc = main(["bench", "speed", "--model", str(TINY_ONNX), "--backend", "ort", "--max-frames", "3",
               "--warmup", "1", "--threads", "1", "--no-overlap", "--out", str(tmp_path), "--json"])
    assert rc == 0
    data = json.loads(capsys.readouterr().out)
    assert data["rows"][0]["backend"] == "ort" and (tmp_path / "speed.json").exists()
    assert main(["bench", "speed", "--model-dir", str(tmp_path / "none")]) == InputError.exit_code


# ------------------------------------------------------------------ stream

def test_prefetcher_keeps_order_and_overlaps():
    def slow_square(v):
        time.sleep(0.02)
        return v * v

    t0 = time.perf_counter()
    out = []
    with Prefetcher(slow_square, range(10), depth=2) as pf:
        for item, res in pf:
            time.sleep(0.02)  # the "inference" of the main thread
            out.append((item, res))
    elapsed = time.perf_counter() - t0
    assert out == [(i, i * i) for i in range(10)]
    assert elapsed < 0.36  # sequential would take 0.40 s; overlapped about 0.22 s


def test_prefetcher_propagates_errors_and_stops_threads():
    def boom(v):
        if v == 3:
            raise ValueError("bad item")
        return v

    before = threading.active_count()
    seen = []
    with pytest.raises(ValueError, match="bad item"):
        for item, _ in Prefetcher(boom, range(10), depth=2):
            seen.append(item)
    assert seen == [0, 1, 2]
    time.sleep(0.05)
    assert threading.active_count() <= before


def test_image_stream_decodes_files_and_bytes(tmp_path):
    import cv2

    img = np.zeros((20, 30, 3), np.uint8)
    img[:, :15] = 255
    p = tmp_path / "a.png"
    cv2.imwrite(str(p), img)
    raw = cv2.imencode(".png", img)[1].tobytes()
    got = list(ImageStream([p, raw], transform=lambda im: im.shape))
    assert got[0] == (p, (20, 30, 3)) and got[1][1] == (20, 30, 3)
    with pytest.raises(InputError):
        list(ImageStream([tmp_path / "missing.jpg"]))
    with pytest.raises(ConfigError):
        Prefetcher(lambda v: v, [], depth=0)


def test_precision_check_on_tiny_dataset(tmp_path):
    pytest.importorskip("openvino")
    from tests.data.make_tiny_model import write_dataset

    from gatepose.evaluation.precision import PrecisionConfig, precision_check

    data = write_dataset(tmp_path / "ds", seed=5)
    res = precision_check(TINY_ONNX, data, PrecisionConfig(sigmas=0.25, max_images=8, threads=1), out_dir=tmp_path)
    ref, ov32, dflt = res.rows
    assert ref.backend == "ort" and ref.delta_map_points == 0.0
    assert ov32.precision == "f32" and abs(ov32.delta_map_points) < 0.5  # same fp32 maths
    assert ov32.corner_shift_max_px < 0.05
    assert 0 <= ref.pose_map50_95 <= 1 and ref.n_images == 8
    assert json.loads((tmp_path / "precision.json").read_text())["rows"][0]["backend"] == "ort"


def test_precision_check_with_crop_refinement_scores_as_val(tmp_path):
    """``--refine crop``: the ONNX Runtime fp32 row is what ``gatepose val --refine crop`` scores."""
    pytest.importorskip("openvino")
    from tests.data.make_tiny_model import write_dataset

    from gatepose.evaluation.keypoint_val import validate
    from gatepose.evaluation.precision import PrecisionConfig, precision_check
    from gatepose.runtime.config import load_pipeline_config

    data = write_dataset(tmp_path / "ds", seed=5)
    res = precision_check(TINY_ONNX, data, PrecisionConfig(sigmas=0.25, max_images=None, threads=1,
                                                          refine="crop"))
    ref = res.rows[0]
    val = validate(TINY_ONNX, data, load_pipeline_config(**{"detector.threads": 1, "refine.mode": "crop"}),
                   sigmas=0.25)
    assert res.refine == "crop" and ref.n_images == val.n_images
    assert ref.pose_map50_95 == pytest.approx(val.pose_map50_95, abs=1e-9)
    none = precision_check(TINY_ONNX, data, PrecisionConfig(sigmas=0.25, max_images=None, threads=1))
    assert none.rows[0].pose_map50_95 != ref.pose_map50_95  # the crop model moved the corners


# ------------------------------------------------------------------ reduced JPEG decoding

def test_auto_reduce_hand_cases():
    from gatepose.runtime.stream import auto_reduce

    assert auto_reduce((640, 480), (224, 224)) == 2  # 320x240 still >= 224x168 letterbox
    assert auto_reduce((640, 480), (128, 128)) == 4  # 160x120 >= 128x96
    assert auto_reduce((640, 480), (640, 640)) == 1
    assert auto_reduce((640, 480), (448, 448)) == 1  # 320 < 448: would upsample


def _shift_reduced_vs_full(size: int, reduce: int) -> np.ndarray:
    import cv2

    from gatepose.runtime.letterbox import letterbox

    rng = np.random.default_rng(0)
    img = cv2.GaussianBlur(rng.integers(0, 255, (480, 640, 3), dtype=np.uint8), (0, 0), 4)
    img = cv2.normalize(img, None, 0, 255, cv2.NORM_MINMAX)
    b = cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, 98])[1].tobytes()
    assert decode_jpeg(b, reduce).shape == (480 // reduce, 640 // reduce, 3)
    full, _ = letterbox(decode_jpeg(b), size)
    red, _ = letterbox(decode_jpeg(b, reduce), size)
    g = [cv2.cvtColor(a, cv2.COLOR_BGR2GRAY).astype(np.float64) for a in (full, red)]
    return np.array(cv2.phaseCorrelate(g[0], g[1])[0])


def test_reduced_decode_gives_nearly_the_same_network_input():
    # DCT-reduced decode + letterbox vs full decode + letterbox: the content lines up at
    # 128 (within 0.1 input px) and is shifted by about half an input pixel at 224
    # (OpenCV's bilinear resampling of the two paths differs), i.e. ~1.4 px at 640x480.
    assert np.all(np.abs(_shift_reduced_vs_full(128, 4)) < 0.1)
    assert np.all(np.abs(_shift_reduced_vs_full(224, 2)) < 0.6)


def test_postprocess_scale_maps_to_full_pixels(tiny_detector_speed):
    import cv2

    from tests.runtime.conftest import make_gate_images

    det = tiny_detector_speed
    img = make_gate_images(seed=2, shapes_wh=[(320, 240)])[0][0]
    x, params = det.preprocess(img)
    raw = det.infer(x)[0]
    d1, d2 = det.postprocess(raw, params), det.postprocess(raw, params, scale=2.0)
    assert d1 and len(d1) == len(d2)
    np.testing.assert_allclose(d2[0].corners_px, 2 * d1[0].corners_px, atol=1e-9)
    np.testing.assert_allclose(d2[0].box_xyxy, 2 * d1[0].box_xyxy, atol=1e-9)
    # detect() on a half-size decode lands near the full-size result (in full-size pixels)
    b = cv2.imencode(".jpg", cv2.resize(img, (640, 480)), [cv2.IMWRITE_JPEG_QUALITY, 95])[1].tobytes()
    full, half = det.detect(decode_jpeg(b)), det.detect(decode_jpeg(b, 2), scale=2)
    assert full and half
    assert np.abs(full[0].corners_px - half[0].corners_px).max() < 8.0


@pytest.mark.parametrize("refine", [True, "crop"])
def test_refine_stage_is_timed(tiny_detector_speed, refine):
    pytest.importorskip("gatepose.runtime.refine.crop")
    from gatepose.camera import Camera
    from gatepose.gate import GateModel
    from gatepose.runtime.refine.crop import DEFAULT_CROP_MODEL

    if refine == "crop" and not DEFAULT_CROP_MODEL.is_file():
        pytest.skip("no committed crop model")
    cam, gate = Camera.preset("tii-ellipse-lemniscate"), GateModel()
    jpegs, T_w_b, T_b_c = synthetic_frames(3, cam, gate)
    cfg = SpeedConfig(frames=3, warmup=1, refine=refine)
    assert cfg.refine_mode == ("edge" if refine is True else refine)
    row = time_pipeline(tiny_detector_speed, jpegs, T_w_b, T_b_c, cam, gate, cfg)
    assert "refine" in row.stages and row.fps_overlapped > 0
    assert "refine" not in time_pipeline(tiny_detector_speed, jpegs, T_w_b, T_b_c, cam, gate,
                                                  SpeedConfig(frames=2, warmup=0)).stages
    with pytest.raises(ConfigError):
        SpeedConfig(refine=True, decode_reduce=2)
    with pytest.raises(ConfigError, match="refine must be one of"):
        SpeedConfig(refine="sharpen")
    with pytest.raises(ConfigError):
        SpeedConfig(decode_reduce=3)


def test_the_crop_model_and_its_settings_are_the_configs(tiny_detector_speed, tmp_path):
    """``bench speed -c`` times the YAML's crop model with its crop settings (it timed the
    shipped one whatever the YAML said), and names it in the row."""
    from gatepose.app.speed import _pipeline
    from gatepose.camera import Camera
    from gatepose.gate import GateModel
    from gatepose.runtime.refine.crop import DEFAULT_CROP_MODEL, CropRefineConfig

    if not DEFAULT_CROP_MODEL.is_file():
        pytest.skip("no committed crop model")
    mine = tmp_path / "mine.onnx"
    shutil.copy(DEFAULT_CROP_MODEL, mine)
    shutil.copy(str(DEFAULT_CROP_MODEL) + ".json", str(mine) + ".json")
    cam, gate = Camera.preset("tii-ellipse-lemniscate"), GateModel()
    cfg = SpeedConfig(frames=1, warmup=0, refine="crop", crop_model=str(mine),
                      crop=CropRefineConfig(looks=2, zoom_below_px=50))
    pipe, _, label = _pipeline(tiny_detector_speed, cam, gate, np.eye(4), cfg, None)
    refiner = pipe._refine_fn.__self__
    assert Path(refiner.path) == mine and refiner.looks == 2 and refiner.zoom_below_px == 50
    assert label.endswith(" mine")
    pipe, _, label = _pipeline(tiny_detector_speed, cam, gate, np.eye(4), SpeedConfig(refine="crop"), None)
    assert Path(pipe._refine_fn.__self__.path) == DEFAULT_CROP_MODEL and pipe._refine_fn.__self__.looks == 1


def test_bench_speed_cli_hands_the_yaml_crop_settings_on(monkeypatch, tmp_path):
    """``gatepose bench speed -c Y.yaml``: the YAML's ``refine.crop_model`` and ``refine.crop``
    reach the benchmark's config (the timing itself is stubbed)."""
    import gatepose.app.speed as app_speed
    from gatepose.cli.main import main

    seen = {}

    def fake(models, config, **kw):
        seen["config"] = config
        raise SystemExit(0)

    monkeypatch.setattr(app_speed, "run_speed_benchmark", fake)
    crop = tmp_path / "mine.onnx"
    crop.write_bytes(b"")
    y = tmp_path / "y.yaml"
    y.write_text(f"refine:\n  mode: crop\n  crop_model: {crop}\n  crop:\n    looks: 2\n    zoom_below_px: 50\n")
    with pytest.raises(SystemExit):
        main(["bench", "speed", "--model", str(TINY_ONNX), "-c", str(y), "--json"])
    cfg = seen["config"]
    assert cfg.crop_model == str(crop) and cfg.crop.looks == 2 and cfg.crop.zoom_below_px == 50
    assert cfg.refine_mode == "crop"


def test_machine_label_reads_this_machine():
    import os
    from pathlib import Path

    from gatepose.evaluation.speed import machine_label

    label = machine_label()
    assert label.startswith(f"{os.cpu_count()}-core ")
    cpuinfo = Path("/proc/cpuinfo")
    if cpuinfo.is_file():
        models = [ln.split(":", 1)[1].strip() for ln in cpuinfo.read_text().splitlines() if ln.startswith("model name")]
        if models:
            assert models[0] in label


def test_nothing_to_time_is_an_error_not_an_empty_table(tmp_path):
    """No model of the asked sizes, or only models that are not detectors (the crop model
    as --model): one InputError naming why, not an empty table with exit 0."""
    from gatepose.runtime.metadata import CROP_MODEL, shipped_model

    cfg = SpeedConfig(frames=2, warmup=1, threads=1, overlap=False)
    with pytest.raises(InputError, match=r"nothing to time: 640/ort: no model of that size"):
        run_speed_benchmark(SpeedModels(_model_dir(tmp_path), imgsz=[640], backends=["ort"]), config=cfg,
                            progress=False)
    with pytest.raises(InputError, match=r"no model could be timed: .*crop model.*--crop-model"):
        run_speed_benchmark(SpeedModels(models=[shipped_model(CROP_MODEL)], backends=["ort"]), config=cfg,
                            progress=False)


# ------------------------------------------------------------------ through FramePipeline, ratios

def _pipe(detector, refine="none"):
    from gatepose.camera import Camera
    from gatepose.gate import GateModel
    from gatepose.mapping.paper import PaperMapper
    from gatepose.runtime.pipeline import FramePipeline

    cam = Camera.preset("tii-ellipse-lemniscate")
    return FramePipeline(detector, cam, GateModel(), np.eye(4), PaperMapper(), refine=refine), cam


def test_pipeline_timer_laps_every_stage(tiny_detector_speed):
    from gatepose.runtime.timing import PIPELINE_STAGES, StageTimer

    pipe, cam = _pipe(tiny_detector_speed)
    jpegs, T_w_b, _ = synthetic_frames(3, cam)
    timer = StageTimer()
    plain = [pipe.process_jpeg(b, T) for b, T in zip(jpegs, T_w_b)]
    pipe2, _ = _pipe(tiny_detector_speed)
    for b, T, want in zip(jpegs, T_w_b, plain):
        timer.start()
        got = pipe2.process_jpeg(b, T, timer)
        timer.end_frame()
        assert len(got.detections) == len(want.detections)
        for p, q in zip(got.poses, want.poses):
            assert p.reason == q.reason and np.array_equal(np.isnan(p.T_c_g), np.isnan(q.T_c_g))
    assert set(timer.stages) == set(PIPELINE_STAGES)
    assert len(timer.frames) == 3 and all(len(v) == 3 for v in timer.stages.values())
    total = sum(timer.ms(s) for s in PIPELINE_STAGES)
    assert np.all(total <= np.asarray(timer.frames) + 1e-9) and np.all(total >= 0.95 * np.asarray(timer.frames))


def test_overlapped_stream_gives_the_sequential_results(tiny_detector_speed):
    pipe_a, cam = _pipe(tiny_detector_speed)
    pipe_b, _ = _pipe(tiny_detector_speed)
    jpegs, T_w_b, _ = synthetic_frames(5, cam)
    seq = list(pipe_a.stream(jpegs, T_w_b, overlap=False))
    ovl = list(pipe_b.stream(jpegs, T_w_b, overlap=True))
    assert len(seq) == len(ovl) == 5
    for a, b in zip(seq, ovl):
        assert [d.score for d in a.detections] == [d.score for d in b.detections]
        for p, q in zip(a.poses, b.poses):
            assert p.reason == q.reason
            if p.ok:
                assert np.array_equal(p.T_c_g, q.T_c_g)


def test_ratios_and_versus_ultralytics_hand_case():
    st = {k: StageStats(1.0, 1.0, 1.0) for k in STAGES if k != "refine"}
    st["inference"] = StageStats(8.0, 9.0, 8.0)
    from gatepose.evaluation.speed import SpeedRow

    row = SpeedRow(224, "openvino", "m.onnx", "f32", st, StageStats(10.0, 12.0, 10.0), 100.0, 125.0, 0.2,
                   2.0, 2.0, 10, max_gates_per_frame=4)
    assert row.frame_over_inference == pytest.approx(10 / 8)
    assert row.overlapped_over_inference == pytest.approx(8.0 / 8)  # 125 fps = 8 ms per frame
    res = SpeedResult([row], SpeedConfig(frames=10), {"cpu": "x"},
                      ultralytics=[{"imgsz": 224, "format": "onnx", "fps": 50.0},
                                   {"imgsz": 224, "format": "openvino", "fps": 62.5},
                                   {"imgsz": 640, "format": "onnx", "fps": 9.0},
                                   {"imgsz": 224, "format": "engine", "error": "no GPU"}])
    (v,) = res.versus()
    assert v["ultralytics_format"] == "openvino" and v["ratio"] == pytest.approx(125 / 62.5)
    text = res.ratios()
    assert "1.25 x sequential" in text and "1.00 x overlapped" in text and "= 2.00 x (goal >= 1.5)" in text
    assert res.to_dict()["versus_ultralytics"][0]["ratio"] == 2.0


def test_auto_overlap_keeps_the_faster_way(tiny_detector_speed, monkeypatch):
    pipe, cam = _pipe(tiny_detector_speed)
    jpegs, T_w_b, _ = synthetic_frames(4, cam)
    srcs, poses = jpegs * 6, np.concatenate([T_w_b] * 6)
    got = list(pipe.stream(srcs, poses, overlap="auto", probe=4))
    assert len(got) == 24 and pipe.overlap_chosen in (True, False)
    # a background decode that is slow makes the overlapped probe lose
    import gatepose.runtime.stream as stream

    real = stream.decode_jpeg

    def slow(data, reduce=1):
        time.sleep(0.02)
        return real(data, reduce)

    monkeypatch.setattr(stream, "decode_jpeg", slow)
    pipe2, _ = _pipe(tiny_detector_speed)
    monkeypatch.setattr(pipe2, "_overlapped_stream",
                        lambda s, p, d, t: (time.sleep(0.05) or r for r in pipe2._sequential_stream(s, p, t)))
    assert len(list(pipe2.stream(srcs, poses, overlap="auto", probe=4))) == 24
    assert pipe2.overlap_chosen is False


def test_cli_bench_int8_on_a_tiny_dataset(tmp_path, capsys):
    from tests.data.make_tiny_model import write_dataset

    from gatepose.cli.main import main

    data = write_dataset(tmp_path / "ds", seed=6)
    rc = main(["bench", "int8", "--data", str(data), "--model", str(TINY_ONNX), "--crop-model", "none",
               "--max-images", "4", "--threads", "1", "--out", str(tmp_path / "q"), "--json"])
    assert rc == 0
    out = json.loads(capsys.readouterr().out)
    assert Path(out["detector_int8"]).is_file() and out["crop_int8"] is None
    assert {r["backend"] for r in out["rows"]} <= {"ort", "openvino"} and out["calibration_images"] == 4
    assert main(["bench", "int8", "--data", str(data), "--model", str(tmp_path / "nope.onnx")]) == InputError.exit_code


def test_an_int8_detector_refines_with_the_int8_crop_model_beside_it(tmp_path):
    from types import SimpleNamespace

    from gatepose.app.speed import _crop_model_for

    det = SimpleNamespace(metadata={"precision": "int8"}, model_path=tmp_path / "gate_224_int8.onnx")
    assert _crop_model_for(det) is None  # none beside it: the shipped fp32 one
    (tmp_path / "gatepose-corner-crop_int8.onnx").write_bytes(b"x")
    assert _crop_model_for(det) == str(tmp_path / "gatepose-corner-crop_int8.onnx")
    assert _crop_model_for(SimpleNamespace(metadata={}, model_path=tmp_path / "gate_224.onnx")) is None
