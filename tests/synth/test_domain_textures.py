"""Domain textures: keys, determinism, the print layout (opening where the gate's hole
is, frame everywhere else), the centring remap (an involution), the ArUco-like marker."""

from __future__ import annotations

import numpy as np
import pytest

from gatepose.synth.domain_textures import DOMAIN_KINDS, centred
from gatepose.synth.textures import get_texture


@pytest.mark.parametrize("kind", DOMAIN_KINDS)
def test_every_kind_renders_and_is_deterministic(kind):
    key = f"{kind}:7:1400" if kind == "gateprint" else f"{kind}:7"
    a = get_texture(key)
    get_texture.cache_clear()
    b = get_texture(key)
    assert a.shape == (256, 256, 3) and a.dtype == np.uint8 and np.array_equal(a, b)
    other = f"{kind}:8:1400" if kind == "gateprint" else f"{kind}:8"
    assert not np.array_equal(a, get_texture(other))


@pytest.mark.parametrize("key", ["gateprint:1", "gateprint:1:900", "gateprint:x:1400", "marker:1:2",
                                 "floor:abc"])
def test_bad_keys_are_value_errors(key):
    with pytest.raises(ValueError):
        get_texture(key)


def test_centred_is_an_involution_and_the_print_has_its_opening():
    d = np.random.default_rng(0).integers(0, 255, (256, 256, 3)).astype(np.uint8)
    assert np.array_equal(centred(centred(d)), d)
    for seed in range(10):
        design = centred(get_texture(f"gateprint:{seed}:1500"))  # as seen from the front
        fw = round(256 * (1 - 1 / 1.5) / 2)
        hole = design[fw + 3:256 - fw - 3, fw + 3:256 - fw - 3].reshape(-1, 3)
        assert np.all(hole == hole[0])  # one flat colour: the frame's inner faces


def test_marker_has_a_black_border_inside_a_white_margin():
    m = centred(get_texture("marker:3"))[..., 0]
    assert m[2, 128] == 255 and m[2, 2] == 255
    n = m.shape[0]
    ring = slice(int(n * 0.15), int(n * 0.19))  # inside the border cell for 4-6 bits
    assert m[n // 2, ring].max() == 0 and m[ring, n // 2].max() == 0 and m[ring, ring].max() == 0
