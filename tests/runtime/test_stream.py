"""read_image / decode_jpeg: unreadable images are one InputError naming the file, OpenCV silent."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from gatepose.errors import InputError
from gatepose.runtime.stream import decode_jpeg, encoded_image_problem, read_image


@pytest.fixture()
def jpeg():
    ok, buf = cv2.imencode(".jpg", np.random.default_rng(0).integers(0, 255, (48, 64, 3), np.uint8))
    assert ok
    return buf.tobytes()


def test_whole_images_decode_as_opencv_does(tmp_path, jpeg):
    f = tmp_path / "a.jpg"
    f.write_bytes(jpeg)
    np.testing.assert_array_equal(read_image(f), cv2.imread(str(f)))
    np.testing.assert_array_equal(read_image(f, 2), cv2.imread(str(f), cv2.IMREAD_REDUCED_COLOR_2))
    assert encoded_image_problem(jpeg) is None and decode_jpeg(jpeg).shape == (48, 64, 3)


@pytest.mark.parametrize("cut, why", [
    (lambda b: b[: len(b) // 2], "truncated JPEG"),
    (lambda b: b[:-2], "truncated JPEG"),  # only the end-of-image marker missing
    (lambda b: b"", "empty image"),
    (lambda b: b"GIF89a not really", "cannot decode"),
])
def test_broken_images_name_the_file(tmp_path, jpeg, capfd, cut, why):
    f = tmp_path / "broken.jpg"
    f.write_bytes(cut(jpeg))
    with pytest.raises(InputError, match=f"^{f}: {why}"):
        read_image(f)
    with pytest.raises(InputError, match=why):
        decode_jpeg(cut(jpeg))
    assert "JPEG" not in capfd.readouterr().err  # no libjpeg message without a file name


def test_missing_file(tmp_path, capfd):
    with pytest.raises(InputError, match="nope.jpg: image not found"):
        read_image(tmp_path / "nope.jpg")
    assert "WARN" not in capfd.readouterr().err


def _encode(img, *params):
    ok, buf = cv2.imencode(".jpg", img, list(params))
    assert ok
    return buf.tobytes()


@pytest.mark.parametrize("make", [
    lambda rng: _encode(rng.integers(0, 255, (37, 53, 3), np.uint8)),  # odd size, 4:2:0
    lambda rng: _encode(rng.integers(0, 255, (40, 64, 3), np.uint8), cv2.IMWRITE_JPEG_SAMPLING_FACTOR,
                        cv2.IMWRITE_JPEG_SAMPLING_FACTOR_444),
    lambda rng: _encode(rng.integers(0, 255, (40, 64), np.uint8)),  # greyscale JPEG
    lambda rng: _encode(rng.integers(0, 255, (40, 64, 3), np.uint8), cv2.IMWRITE_JPEG_PROGRESSIVE, 1),
    lambda rng: cv2.imencode(".png", rng.integers(0, 255, (20, 30, 3), np.uint8))[1].tobytes(),
])
@pytest.mark.parametrize("fast", [True, False])
def test_decode_gives_opencvs_pixels_with_and_without_simplejpeg(monkeypatch, make, fast):
    import gatepose.runtime.stream as stream

    if fast:
        pytest.importorskip("simplejpeg")
    monkeypatch.setattr(stream, "_SIMPLEJPEG", None if fast else False)
    data = make(np.random.default_rng(1))
    want = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_COLOR)
    got = decode_jpeg(data)
    assert got.dtype == np.uint8 and got.flags.c_contiguous
    np.testing.assert_array_equal(got, want)
