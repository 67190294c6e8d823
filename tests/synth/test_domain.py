"""Domain-randomised scenes (--domain random): the tii default unchanged (scene digests
and, on the reference GL driver, bytes recorded before the option existed), determinism,
labels against an independent projection and the render's mask, every randomised
factor varies, distractors never labelled, YAML config and CLI errors."""

from __future__ import annotations

import hashlib
import json
from dataclasses import fields, is_dataclass, replace
from pathlib import Path

import numpy as np
import pytest

from gatepose.camera import Camera
from gatepose.dataset.labels import read_labels
from gatepose.errors import ConfigError
from gatepose.gate import PART_FRAME
from gatepose.geometry import invert, se3, transform_points
from gatepose.synth.domain import LAYOUTS, STAND_KINDS, DomainConfig, load_domain_config
from gatepose.synth.render import SceneGate
from gatepose.synth.scenes import ScenesConfig, generate_scenes, item_paths, labels_from_render, sample_scene

CAM = Camera.preset("tii-ellipse-lemniscate")
RANDOM = ScenesConfig(domain="random", msaa=0, pinhole_scale=0.5)  # cheap renders for tests


# ------------------------------------------------------------ tii unchanged
def _norm(x):
    if x is None or isinstance(x, (str, bool)):
        return x
    if is_dataclass(x):
        return {f.name: _norm(getattr(x, f.name)) for f in fields(x)}
    if isinstance(x, (tuple, list)):
        return [_norm(v) for v in x]
    a = np.asarray(x)
    return np.round(a.astype(float), 6).tolist() if a.dtype.kind in "fc" else a.tolist()


def _digest(scene, info) -> str:
    d = {"scene": _norm(scene),
         "info": {k: _norm(getattr(info, k)) for k in ("target", "blur", "jpeg_quality", "velocity_w",
                                                        "omega_c", "exposure_s")}}
    return hashlib.sha256(json.dumps(d, sort_keys=True).encode()).hexdigest()


# Recorded with the code before --domain existed (commit fcde868), seed 0, items 0-7.
TII_DIGESTS = {
    0: "e7fc419d166dac2ed41b5d114ea0ed9b8cb83b422c83fd971102a79ba1298fab",
    1: "74c6356d1df0ceda167e71fa54659ee1d360ff35031c52268093c94389e82ba3",
    2: "bb454877cb33f4d4d39f5985364f64ff70a8a5390535d7b29c16f889c9873afc",
    3: "46c22bbc037a5a01e3eb5a1cd2a7873d37c112eb76f24c5abee8b2f62367cb49",
    4: "44cc1c68d6f2dc7d3b2b7579c3d48427a2ada0fac5ba0df67c1dcb0cbed90f67",
    5: "b7f21f5ab1a423e810425e5a95fa9ce6ce6b531fad45eb521ff91af5726908ed",
    6: "6f1c9e71cef6a494f8a6d172068442810c8ea4f501eecada54bea87697178afe",
    7: "0eedf2984d6b06b5f62300f048a966120c246118cee542551927e340bb00c577",
}
# `gatepose synth scenes --n 2 --seed 0` (defaults) before --domain existed, rendered by
# Mesa 22.3.6 llvmpipe (LLVM 15.0.6, 256 bits); other GL drivers may round differently.
TII_BYTES_DRIVER = "llvmpipe (LLVM 15.0.6, 256 bits)|Mesa 22.3.6"
TII_BYTES = {
    "images/000000.jpg": "056a454daf10c346cbc2046054fbe7fe5cc924e589ce7e637436241d7a585eba",
    "images/000001.jpg": "8a798562c25a43c8823b17c4425858bb1bd81fb30a82644e5a20e266b1c8bb7e",
    "labels/000000.txt": "12e0283c0829b57e25735fee29466412b0a54675b551b8927067be605e7690db",
    "labels/000001.txt": "5bc4feef565ca3edaed4e2534e4b16f7afab4e29cdd05fc495ddb0f808773630",
    "poses/000000.npz": "faa3849ec3ddae3c440ec83ec6109f370dc318abb92f25900604dc8d94b020b3",
    "poses/000001.npz": "b0136c1103d6a67923ae9ed517561ec5c62922bcdb4748b68cc79cea301d418b",
}


def test_tii_default_samples_the_same_scenes_as_before():
    assert ScenesConfig().domain == "tii"
    for i, want in TII_DIGESTS.items():
        assert _digest(*sample_scene(np.random.default_rng([0, i]), ScenesConfig())) == want


def _gl_driver() -> str:
    import moderngl

    ctx = moderngl.create_standalone_context(backend="egl")
    try:
        return f"{ctx.info['GL_RENDERER']}|{ctx.info['GL_VERSION']}"
    finally:
        ctx.release()


def test_tii_default_writes_the_same_bytes_as_before(tmp_path):
    driver = _gl_driver()
    renderer, version = TII_BYTES_DRIVER.split("|")
    if renderer not in driver or version not in driver:
        pytest.skip(f"reference bytes were rendered by {TII_BYTES_DRIVER}, this is {driver}")
    generate_scenes(tmp_path, 2, seed=0)
    got = {k: hashlib.sha256((tmp_path / k).read_bytes()).hexdigest() for k in TII_BYTES}
    assert got == TII_BYTES


# ------------------------------------------------------------ the random set
N, SEED = 3, 11


@pytest.fixture(scope="module")
def random_set(tmp_path_factory):
    d = tmp_path_factory.mktemp("dr")
    res = generate_scenes(d, N, seed=SEED, config=RANDOM)
    assert res.generated == N and res.config["domain"] == "random"
    return d


def test_random_domain_is_deterministic(random_set, tmp_path):
    a, ia = sample_scene(np.random.default_rng([SEED, 0]), RANDOM)
    b, ib = sample_scene(np.random.default_rng([SEED, 0]), RANDOM)
    assert _digest(a, ia) == _digest(b, ib) and ia.effects == ib.effects
    generate_scenes(tmp_path, 1, seed=SEED, config=RANDOM)
    for k in ("image", "label", "npz"):
        assert item_paths(tmp_path, 0)[k].read_bytes() == item_paths(random_set, 0)[k].read_bytes()
    c, ic = sample_scene(np.random.default_rng([SEED + 1, 0]), RANDOM)
    assert _digest(a, ia) != _digest(c, ic)


def _projected_inner_corners(z, g) -> tuple[np.ndarray, np.ndarray]:
    """Independent reference from the NPZ poses: the 4 inner corners of gate g, projected."""
    s = float(z["gate_inner_side"][g]) / 2
    corners_g = np.array([[0, s, s], [0, -s, s], [0, -s, -s], [0, s, -s]], float)
    T_c_g = invert(z["T_w_c"]) @ z["T_w_g"][g]
    return CAM.project(transform_points(T_c_g, corners_g))


def test_labels_match_the_projected_corners_and_the_mask(random_set):
    from gatepose.synth.scenes import _renderer

    r, _ = _renderer(RANDOM.camera, RANDOM.supersample, RANDOM.pinhole_scale, RANDOM.msaa)
    checked = 0
    for i in range(N):
        p = item_paths(random_set, i)
        labels = read_labels(p["label"])
        scene, info = sample_scene(np.random.default_rng([SEED, i]), RANDOM)
        res = r.render(scene) if info.blur != "physical" else None
        with np.load(p["npz"]) as z:
            assert str(z["domain"]) == "random" and len(z["clutter_kind"]) == len(z["T_w_o"])
            idx = np.nonzero(z["labelled"])[0]
            assert len(labels) == len(idx)
            for lb, g in zip(labels, idx):
                pix, ok = _projected_inner_corners(z, g)
                for (x, y), v in zip(lb.corners_px, lb.visibility):
                    if v == 0:
                        continue
                    # the same point as one of the projected corners (label order = image order)
                    assert np.min(np.linalg.norm(pix[ok] - [x, y], axis=1)) < 1e-3
                    checked += 1
                    if v == 2 and res is not None:  # and it sits on its own gate's frame
                        u, vv = int(np.floor(x + 0.5)), int(np.floor(y + 0.5))
                        win = (slice(max(vv - 2, 0), vv + 3), slice(max(u - 2, 0), u + 3))
                        assert np.any((res.gate_mask[win] == g) & (res.part_mask[win] == PART_FRAME))
    assert checked > 0


def test_distractors_are_never_labelled():
    """A cluttered hall with every gate moved behind the camera: distractors fill the
    image, no label is written; distractor pixels never carry a gate id."""
    from gatepose.synth.scenes import _renderer

    cfg = replace(RANDOM, domain_config=DomainConfig(n_markers=(8, 8), n_tapes=(8, 8), n_trusses=(3, 3),
                                                     n_frames=(3, 3), n_banners=(3, 3), hall_prob=1.0))
    scene, info = sample_scene(np.random.default_rng([5, 0]), cfg)
    assert len(info.extra["clutter_kind"]) == len(scene.arena.clutter)
    kinds = set(info.extra["clutter_kind"].tolist())
    assert {"marker", "tape", "truss", "frame", "banner"} <= kinds
    behind = scene.T_w_c @ se3(np.eye(3), [0.0, 0.0, -30.0])
    hidden = replace(scene, gates=tuple(SceneGate(behind, g.model, g.frame, g.stand) for g in scene.gates))
    r, _ = _renderer(cfg.camera, cfg.supersample, cfg.pinhole_scale, cfg.msaa)
    res = r.render(hidden)
    assert np.isfinite(res.depth_m).mean() > 0.5  # the hall and its clutter are in view
    assert np.all(res.gate_mask == -1)
    labels, arr = labels_from_render(hidden, res, CAM)
    assert labels == [] and not arr["labelled"].any()


def test_window_frames_are_not_square():
    from gatepose.synth.hall import rect_frame

    for i in range(20):
        parts = rect_frame(np.random.default_rng(i), (30.0, 20.0, 10.0), np.array([13.0, 8.0]))
        w, h = parts[0].size_xyz[0], parts[1].size_xyz[0]  # two adjacent sides
        assert max(w, h) / min(w, h) > 1.5


# ------------------------------------------------------------ it varies
def test_every_randomised_factor_varies():
    from gatepose.synth.textures import get_texture

    ratios, depths, textures, stands, plain, n_gates, kinds = [], [], set(), set(), 0, set(), set()
    blurs, quality, gamma, wb, bloom, vign, halls, lamps, layouts = set(), [], [], [], [], [], set(), [], set()
    for i in range(60):
        scene, info = sample_scene(np.random.default_rng([1, i]), RANDOM)
        n_gates.add(len(scene.gates))
        for g in scene.gates:
            ratios.append(g.model.outer_side / g.model.inner_side)
            depths.append(g.model.depth)
            plain += g.frame.texture is None
            if g.frame.texture:
                textures.add(g.frame.texture)
        stands |= set(info.extra["gate_stand"].tolist())
        kinds |= set(info.extra["clutter_kind"].tolist())
        layouts.add(str(info.extra["layout"]))
        lamps.append(int((info.extra["clutter_kind"] == "lamp").sum()))
        halls.add(scene.arena is not None)
        blurs.add(info.blur)
        quality.append(info.jpeg_quality)
        gamma.append(scene.sensor.gamma)
        fx = info.effects
        wb.append(fx.wb_gain_rgb)
        bloom.append(fx.bloom_strength)
        vign.append(fx.vignette_strength)
    assert min(ratios) < 1.22 and max(ratios) > 1.52
    assert np.ptp(depths) > 0.2 and len(n_gates) >= 4 and plain > 0 and len(textures) > 30
    assert stands == set(STAND_KINDS) and layouts == set(LAYOUTS) and halls == {True, False}
    assert {"stand", "marker", "tape", "truss", "frame", "banner", "clutter", "lamp"} <= kinds
    assert {"none", "kernel", "defocus", "physical"} <= blurs
    assert min(quality) < 50 and max(quality) > 85 and np.ptp(gamma) > 0.5 and max(lamps) > 10
    assert np.ptp(np.asarray(wb), axis=0).min() > 0.1
    assert 0 in bloom and max(bloom) > 0.5 and 0 in vign and max(vign) > 0.3
    # printed frames differ in colour across gates/seeds
    means = [get_texture(t)[:20].reshape(-1, 3).mean(axis=0) for t in sorted(textures)[:20]]
    assert np.ptp(np.asarray(means), axis=0).min() > 60


def test_domain_config_yaml_and_validation(tmp_path):
    p = tmp_path / "dc.yaml"
    p.write_text("n_gates: [2, 3]\nhall_size_m: [[10, 20], [10, 20], [5, 6]]\neffects:\n  bloom_prob: 1.0\n")
    dc = load_domain_config(p)
    assert dc.n_gates == (2, 3) and dc.hall_size_m[2] == (5, 6) and dc.effects.bloom_prob == 1.0
    for text, word in (("bogus: 1\n", "bogus"), ("effects: {nope: 2}\n", "nope"),
                       ("n_gates: [0, 3]\n", "n_gates"), ("stand_probs: [1.0]\n", "stand_probs"),
                       ("- 1\n", "mapping")):
        p.write_text(text)
        with pytest.raises(ConfigError, match=word):
            load_domain_config(p)
    with pytest.raises(ConfigError, match="domain"):
        ScenesConfig(domain="nope")


def test_cli_domain_flags(tmp_path, capsys):
    from gatepose.cli.main import main

    cfg = tmp_path / "dc.yaml"
    cfg.write_text("n_gates: [1, 1]\n")
    out = tmp_path / "o"
    assert main(["synth", "scenes", "--out", str(out), "--n", "1", "--domain", "random", "--domain-config",
                 str(cfg), "--msaa", "0", "--pinhole-scale", "0.5", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["config"]["domain_config"]["n_gates"] == [1, 1]
    with np.load(item_paths(out, 0)["npz"]) as z:
        assert str(z["domain"]) == "random" and z["T_w_g"].shape == (1, 4, 4)
    cfg.write_text("bogus: 1\n")
    for extra in (["--domain", "random", "--domain-config", str(cfg)], ["--domain-config", str(cfg)]):
        assert main(["synth", "scenes", "--out", str(tmp_path / "d"), "--n", "1"] + extra) == 3
        err = capsys.readouterr().err
        assert err.startswith("gatepose synth: error:") and err.count("\n") == 1


def test_contact_sheet_grid(random_set, tmp_path):
    import cv2

    from gatepose.synth.contact import contact_sheet

    p = contact_sheet(random_set, tmp_path / "s.png", range(N), cols=2, tile_wh=(64, 48), colour_bits=5)
    img = cv2.imread(str(p))
    assert img.shape == (96, 128, 3)  # 3 tiles + 1 blank in a 2 x 2 grid
    assert img[48:, 64:].max() == 0 and img[:48, :64].max() > 0
    with pytest.raises(FileNotFoundError):
        contact_sheet(random_set, tmp_path / "t.png", [N + 5])
