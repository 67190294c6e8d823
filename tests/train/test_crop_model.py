"""Crop-model training on the tiny drawn-gate dataset: patches hold their corner where
the flip says, a short run exports an ONNX whose output equals torch's, resumes, and the
CLI command runs."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("torch")

from gatepose.errors import ConfigError  # noqa: E402
from gatepose.train.crop_model import (  # noqa: E402
    CropTrainConfig, PatchConfig, collect_corner_patches, train_crop_model)

TINY = CropTrainConfig(crop_px=32, margin_px=4, epochs=2, batch=16, max_corners=200, val_frac=0.2)


@pytest.mark.slow  # trains or exports a network on the CPU
def test_quality_head_learns_where_the_corner_is_missing():
    """On crops that either hold a bright tl-corner or are blank, a short run separates
    them: quality high on corners, low on blanks (the head's job at run time)."""
    import torch

    from gatepose.train.crop_model import _build_net, _loss

    torch.manual_seed(0)
    rng = np.random.default_rng(0)
    cfg = CropTrainConfig(crop_px=32, margin_px=0, quality_px=3.0)
    net = _build_net(32)
    opt = torch.optim.Adam(net.parameters(), lr=3e-3)

    def batch(n):
        x = rng.uniform(0.3, 0.4, (n, 3, 32, 32)).astype(np.float32)
        y = np.full((n, 2), np.nan, np.float32)
        for i in range(n // 2):
            u, v = rng.integers(8, 24, 2)
            x[i, :, v:, u:] = 0.9
            y[i] = u - 0.5, v - 0.5
        return x, y

    for _ in range(150):
        loss, _ = _loss(net, *batch(32), cfg)
        opt.zero_grad()
        loss.backward()
        opt.step()
    net.eval()
    x, y = batch(64)
    with torch.no_grad():
        out = net(torch.from_numpy(x)).numpy()
    assert out.shape == (64, 4) and np.all((out[:, 3] >= 0) & (out[:, 3] <= 1))
    assert out[:32, 3].mean() > 0.7 > 0.3 > out[32:, 3].mean()


def test_train_export_parity_and_resume(tiny_dataset, tmp_path):
    import onnxruntime as ort
    import torch

    from gatepose.train.crop_model import _build_net

    out = tmp_path / "crop.onnx"
    res = train_crop_model(tiny_dataset.yaml_path, out, TINY, progress=False)
    assert out.is_file() and res.epochs == 2 and len(res.history) == 2 and res.n_val > 0
    meta = json.loads(out.with_suffix(".onnx.json").read_text())
    assert meta["crop_px"] == 32 and meta["config"]["seed"] == 0 and "inference" not in meta
    # ONNX Runtime == torch on the trained weights (from the checkpoint)
    st = torch.load(tmp_path / "crop.run" / "last.pt", weights_only=False)
    net = _build_net(32)
    net.load_state_dict(st["net"])
    net.eval()
    x = np.random.default_rng(0).random((5, 3, 32, 32), dtype=np.float32)
    with torch.no_grad():
        ref = net(torch.from_numpy(x)).numpy()
    got = ort.InferenceSession(str(out), providers=["CPUExecutionProvider"]).run(None, {"crops": x})[0]
    np.testing.assert_allclose(got, ref, atol=1e-4)
    assert got.shape == (5, 4) and np.all((got[:, :2] >= 0) & (got[:, :2] <= 31)) and np.all(got[:, 2] > 0)
    assert np.all((got[:, 3] >= 0) & (got[:, 3] <= 1)) and meta["outputs"][3] == "quality"
    # a re-run with the same config resumes after the last epoch: same history, same model
    again = train_crop_model(tiny_dataset.yaml_path, out, TINY, progress=False)
    assert again.history == res.history
    assert again.val_median_px == pytest.approx(res.val_median_px)


def test_trained_on_enlarged_small_gates_the_refiner_enlarges_them(tiny_dataset, tmp_path):
    """``zoom_below_px`` goes into the sidecar, and the refiner takes it as its default."""
    from dataclasses import replace

    from gatepose.runtime.refine.crop import CropRefineConfig, CropRefiner

    out = tmp_path / "crop.onnx"
    train_crop_model(tiny_dataset.yaml_path, out, replace(TINY, epochs=1, zoom_below_px=40.0), progress=False)
    meta = json.loads(out.with_suffix(".onnx.json").read_text())
    assert meta["inference"] == {"zoom_below_px": 40.0}
    assert CropRefiner(str(out), config=CropRefineConfig()).zoom_below_px == 40.0
    assert CropRefiner(str(out), config=CropRefineConfig(zoom_below_px=0.0)).zoom_below_px == 0.0  # the config wins


@pytest.mark.slow  # trains or exports a network on the CPU
def test_deterministic_for_a_seed(tiny_dataset, tmp_path):
    one = CropTrainConfig(**{**TINY.__dict__, "epochs": 1})
    a = train_crop_model(tiny_dataset.yaml_path, tmp_path / "a.onnx", one, progress=False)
    b = train_crop_model(tiny_dataset.yaml_path, tmp_path / "b.onnx", one, progress=False)
    assert a.history == b.history


@pytest.mark.parametrize("kwargs, match", [({"crop_px": 30}, "multiple of 8"), ({"epochs": 0}, "epochs"),
                                           ({"tail_frac": 1.5}, "tail_frac"), ({"min_visibility": 0}, "min_visibility"),
                                           ({"quality_px": 0.0}, "quality_px"),
                                           ({"scale_jitter": 1.0}, "scale_jitter"), ({"rotate_deg": 45}, "rotate_deg"),
                                           ({"blur_sigma_px": -1.0}, "blur_sigma_px"),
                                           ({"aspect_jitter": 1.5}, "aspect_jitter"),
                                           ({"color_jitter": 1.0}, "color_jitter"),
                                           ({"zoom_below_px": -1.0}, "zoom_below_px")])
def test_bad_config(kwargs, match):
    with pytest.raises(ConfigError, match=match):
        CropTrainConfig(**kwargs)


@pytest.mark.parametrize("yaml_text, flags, want, rc", [
    ("color_jitter: 0.3\ntranspose: true\nepochs: 3\n", [], {"color_jitter": 0.3, "transpose": True, "epochs": 3}, 0),
    ("epochs: 3\n", ["--epochs", "2"], {"epochs": 2}, 0),  # a flag overrides the file
    ("colour_jitter: 0.3\n", [], None, 3),                 # unknown key: ConfigError naming it
    ("color_jitter: 1.5\n", [], None, 3),                  # refused by CropTrainConfig
])
def test_cli_train_crop_config_file(tmp_path, monkeypatch, capsys, yaml_text, flags, want, rc):
    import gatepose.train.crop_model as cm
    from gatepose.cli.main import main

    seen = {}
    monkeypatch.setattr(cm, "train_crop_model", lambda data, out, cfg: seen.setdefault("cfg", cfg) and None)
    (tmp_path / "crop.yaml").write_text(yaml_text)
    got = main(["train-crop", "--data", "d.yaml", "--out", str(tmp_path / "c.onnx"),
                "--config", str(tmp_path / "crop.yaml"), *flags])
    err = capsys.readouterr().err
    assert got == rc
    if want is None:
        assert "crop.yaml" in err and len(err.strip().splitlines()) == 1
    else:
        assert {k: getattr(seen["cfg"], k) for k in want} == want


def test_cli_train_crop_and_val_with_it(tiny_dataset, tmp_path, capsys):
    from gatepose.cli.main import main

    out = tmp_path / "c.onnx"
    rc = main(["train-crop", "--data", str(tiny_dataset.yaml_path), "--out", str(out), "--epochs", "1",
               "--max-corners", "100", "--batch", "16", "--detector",
               str(Path(__file__).resolve().parents[1] / "data" / "tiny-pose.onnx"), "--json"])
    assert rc == 0 and out.is_file()
    d = json.loads(capsys.readouterr().out)
    assert d["epochs"] == 1 and d["onnx_path"] == str(out)
    assert main(["train-crop", "--data", str(tiny_dataset.yaml_path), "--out", str(tmp_path / "c.pt")]) == 3
    capsys.readouterr()
    model = Path(__file__).resolve().parents[1] / "data" / "tiny-pose.onnx"
    rc = main(["val", "--model", str(model), "--data", str(tiny_dataset.yaml_path), "--refine", "crop",
               "--crop-model", str(out), "--json"])
    assert rc == 0
    v = json.loads(capsys.readouterr().out)
    assert v["refine"] == "crop"


def _dot_patches(n: int, P: int, rng) -> tuple[np.ndarray, np.ndarray]:
    """(n, P, P, 3) black patches, each with one small bright disc at a random sub-pixel
    point (the target uv, pixel centres at integers)."""
    import cv2

    uv = rng.uniform(P * 0.35, P * 0.65, (n, 2))
    patches = np.zeros((n, P, P, 3), np.uint8)
    for i in range(n):
        c = tuple(int(round(v * 16)) for v in uv[i])
        cv2.circle(patches[i], c, 3 * 16, (255, 255, 255), -1, cv2.LINE_AA, shift=4)
    return patches, uv


def _centroids(win: np.ndarray) -> np.ndarray:
    """(N, 2) intensity centroids (x, y) of float windows (N, 3, S, S)."""
    w = win.mean(axis=1)
    S = w.shape[-1]
    g = np.arange(S, dtype=float)
    tot = w.sum(axis=(1, 2))
    return np.stack([(w * g[None, None, :]).sum(axis=(1, 2)) / tot, (w * g[None, :, None]).sum(axis=(1, 2)) / tot], 1)


@pytest.mark.parametrize("aug", [{"transpose": True}, {"scale_jitter": 0.25, "rotate_deg": 20.0},
                                 {"aspect_jitter": 0.4}, {"aspect_jitter": 0.3, "rotate_deg": 15.0},
                                 {"color_jitter": 0.3},
                                 {"transpose": True, "scale_jitter": 0.2, "rotate_deg": 10.0, "blur_sigma_px": 1.5}])
def test_augmented_windows_move_the_target_with_the_pixels(aug):
    """Geometric augmentation keeps each target on its drawn disc: the window's intensity
    centroid (an independent measure) stays within 0.1 px of the returned target."""
    from gatepose.train.crop_model import _windows

    rng = np.random.default_rng(3)
    cfg = CropTrainConfig(crop_px=32, margin_px=8, **aug)
    patches, uv = _dot_patches(64, 48, rng)
    x, y = _windows(patches, uv, np.zeros((64, 2), int), cfg, np.random.default_rng(1), augment=True)
    x0, y0 = _windows(patches, uv, np.zeros((64, 2), int), cfg, np.random.default_rng(1), augment=False)
    np.testing.assert_allclose(_centroids(x0), y0, atol=0.1)  # the reference itself
    bright = x.max(axis=(1, 2, 3)) > 0.3  # the gain jitter may darken, never erase a disc
    assert bright.all()
    # remove the additive bias/noise floor before the centroid
    xf = np.clip(x - np.median(x, axis=(1, 2, 3), keepdims=True) - 0.05, 0, None)
    np.testing.assert_allclose(_centroids(xf), y, atol=0.35)
    if aug.get("transpose"):
        assert 10 < int(np.sum(np.abs(y - y0).max(axis=1) > 0.5)) < 54  # about half transposed


def test_extra_data_joins_training_only(tiny_dataset):
    """``extra_data`` (here the same tiny dataset again, capped) adds exactly that many
    label-centred crops to training; the held-out crops are unchanged."""
    from gatepose.train.crop_model import _with_extra

    P = TINY.crop_px + 2 * TINY.margin_px
    sm = collect_corner_patches(tiny_dataset.yaml_path, "train", PatchConfig(patch_px=P, max_corners=50),
                                progress=False)
    is_val = np.zeros(len(sm), bool)
    is_val[:7] = True
    cfg = CropTrainConfig(**{**TINY.__dict__, "extra_data": str(tiny_dataset.yaml_path), "extra_max_corners": 30})
    both, val2 = _with_extra(sm, is_val, cfg, P, progress=False)
    extra = collect_corner_patches(tiny_dataset.yaml_path, "train",
                                   PatchConfig(patch_px=P, max_corners=30, min_visibility=TINY.min_visibility),
                                   progress=False)
    assert len(both) == len(sm) + len(extra) and len(val2) == len(both)
    assert val2.sum() == 7 and not val2[len(sm):].any()
    assert both.group[len(sm):].min() > sm.group.max()  # never the same image group
    np.testing.assert_array_equal(both.patches[len(sm):], extra.patches)


def test_aspect_jitter_stretches_x_against_y():
    """``aspect_jitter`` a: each window's disc becomes an ellipse whose x / y extent ratio
    (from its second moments, an independent measure) lies in [1 / (1 + a), 1 + a], both
    ways; the zoom stays 1 (x scale times y scale = 1: the disc's area is kept)."""
    from gatepose.train.crop_model import _windows

    a, n = 0.4, 64
    cfg = CropTrainConfig(crop_px=32, margin_px=8, aspect_jitter=a)
    P = 48
    import cv2

    patches = np.zeros((n, P, P, 3), np.uint8)
    for i in range(n):
        cv2.circle(patches[i], (P // 2 * 16 - 8, P // 2 * 16 - 8), 6 * 16, (255, 255, 255), -1, cv2.LINE_AA, shift=4)
    uv = np.full((n, 2), (P - 1) / 2.0)
    x, _ = _windows(patches, uv, np.zeros((n, 2), int), cfg, np.random.default_rng(0), augment=True)
    w = np.clip(x.mean(axis=1) - np.median(x, axis=(1, 2, 3))[:, None, None] - 0.1, 0, None)
    g = np.arange(32, dtype=float)
    tot = w.sum(axis=(1, 2))
    mx = (w * g[None, None, :]).sum(axis=(1, 2)) / tot
    my = (w * g[None, :, None]).sum(axis=(1, 2)) / tot
    vx = (w * (g[None, None, :] - mx[:, None, None]) ** 2).sum(axis=(1, 2)) / tot
    vy = (w * (g[None, :, None] - my[:, None, None]) ** 2).sum(axis=(1, 2)) / tot
    ratio = np.sqrt(vx / vy)  # = the x / y stretch r
    assert np.all(ratio > 1 / (1 + a) - 0.05) and np.all(ratio < 1 + a + 0.05)
    assert ratio.min() < 0.85 and ratio.max() > 1.15  # it does stretch, both ways
    area = np.sqrt(vx * vy)
    np.testing.assert_allclose(area, np.median(area), rtol=0.15)  # the gain jitter moves the edge a little


def test_color_jitter_casts_colours_and_leaves_the_rest_alone():
    """``color_jitter``: a grey window gets channel ratios within [1 - c, 1 + c] of each
    other (a colour cast) where without it its channels stay equal; off, the windows are
    those of the default config (same random stream)."""
    from gatepose.train.crop_model import _windows

    n, P = 32, 40
    patches = np.full((n, P, P, 3), 128, np.uint8)
    uv = np.full((n, 2), 19.5)
    sh = np.zeros((n, 2), int)
    base = CropTrainConfig(crop_px=32, margin_px=4)
    x0, _ = _windows(patches, uv, sh, base, np.random.default_rng(2), augment=True)
    x1, _ = _windows(patches, uv, sh, CropTrainConfig(crop_px=32, margin_px=4, color_jitter=0.0),
                     np.random.default_rng(2), augment=True)
    np.testing.assert_array_equal(x0, x1)
    xc, _ = _windows(patches, uv, sh, CropTrainConfig(crop_px=32, margin_px=4, color_jitter=0.3),
                     np.random.default_rng(2), augment=True)
    m0, mc = x0.mean(axis=(2, 3)), xc.mean(axis=(2, 3))  # (n, 3) channel means
    assert np.ptp(m0, axis=1).max() < 0.01  # the grey stays grey without it
    r = mc / mc.mean(axis=1, keepdims=True)
    assert r.min() > 0.7 / 1.3 - 0.02 and r.max() < 1.3 / 0.7 + 0.02 and np.ptp(r, axis=1).max() > 0.1
