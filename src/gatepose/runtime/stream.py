"""Overlap JPEG decoding (and preprocessing) with inference: a small ordered prefetcher.

On a 2-core machine the per-frame work splits into a decode/letterbox part (OpenCV,
releases the GIL) and an inference part (ONNX Runtime / OpenVINO, release the GIL).
Running the first for frame i+1 in a background thread while the second runs for frame
i raises throughput; :class:`Prefetcher` does that with a bounded queue of futures, so
results come back in input order and memory stays bounded (``depth`` frames ahead).

    for path, image in ImageStream(paths):            # decode in the background
        dets = detector.detect(image)

    stream = ImageStream(paths, transform=detector.preprocess)   # decode + letterbox
    for path, (x, params) in stream:
        dets = detector.postprocess(detector.infer(x)[0], params)
"""

from __future__ import annotations

from collections import deque
from concurrent.futures import Future, ThreadPoolExecutor
from pathlib import Path
from typing import Callable, Iterable, Iterator, TypeVar

import numpy as np

from gatepose.errors import ConfigError, InputError

__all__ = ["decode_jpeg", "read_image", "encoded_image_problem", "Prefetcher", "ImageStream", "REDUCE_FLAGS",
           "auto_reduce"]

# OpenCV decodes a JPEG at 1/2, 1/4, 1/8 size in the DCT domain, ~3x faster than full size.
REDUCE_FLAGS = {1: "IMREAD_COLOR", 2: "IMREAD_REDUCED_COLOR_2", 4: "IMREAD_REDUCED_COLOR_4",
                8: "IMREAD_REDUCED_COLOR_8"}


def _flag(reduce: int) -> int:
    import cv2

    if reduce not in REDUCE_FLAGS:
        raise ConfigError(f"reduce must be one of {sorted(REDUCE_FLAGS)}, got {reduce}")
    return getattr(cv2, REDUCE_FLAGS[reduce])


def auto_reduce(image_wh: tuple[int, int], input_hw: tuple[int, int]) -> int:
    """Largest decode reduction (1, 2, 4, 8) that still does not upsample into the network.

    The letterbox scale is ``min(H / h, W / w)``; reducing by ``s`` is free of upsampling
    while ``min(H * s / h, W * s / w) <= 1``.
    """
    w, h = image_wh
    H, W = input_hw
    best = 1
    for s in (2, 4, 8):
        if min(H / (h / s), W / (w / s)) <= 1.0:
            best = s
    return best

T = TypeVar("T")
R = TypeVar("R")


def encoded_image_problem(data: bytes | np.ndarray) -> str | None:
    """Why encoded image bytes cannot be decoded whole, before decoding them: "empty", or a
    JPEG cut off before its end-of-image marker (which libjpeg would half-decode, with
    a "Premature end of JPEG file" on stderr naming no file); None if they look whole."""
    buf = memoryview(data).cast("B") if not isinstance(data, np.ndarray) else data.reshape(-1)
    if len(buf) == 0:
        return "empty image"
    if bytes(buf[:2]) == b"\xff\xd8" and b"\xff\xd9" not in bytes(buf[-1024:]):
        return "truncated JPEG (no end-of-image marker)"
    return None


def _simplejpeg():
    """The ``simplejpeg`` module (the ``fastjpeg`` extra), or None when it is not installed."""
    global _SIMPLEJPEG
    if _SIMPLEJPEG is None:
        try:
            import simplejpeg
        except ImportError:
            simplejpeg = False
        _SIMPLEJPEG = simplejpeg
    return _SIMPLEJPEG or None


_SIMPLEJPEG = None


def decode_jpeg(data: bytes | np.ndarray, reduce: int = 1) -> np.ndarray:
    """Encoded image bytes (JPEG/PNG) -> (H / reduce, W / reduce, 3) uint8 BGR.

    ``reduce`` 2/4/8 decodes a JPEG directly at that fraction of its size (see
    :data:`REDUCE_FLAGS`); detections on it map back with ``scale=reduce``. InputError if
    empty, truncated (see :func:`encoded_image_problem`) or not decodable.

    A full-size JPEG goes through libjpeg-turbo by ``simplejpeg`` where it is installed
    (the ``fastjpeg`` extra: the same pixels as OpenCV's libjpeg-turbo build, without its
    copies); anything it cannot read (PNG, CMYK, ...) goes to ``cv2.imdecode``.
    """
    import cv2

    buf = np.frombuffer(data, np.uint8) if isinstance(data, (bytes, bytearray, memoryview)) else data
    problem = encoded_image_problem(buf)
    if problem is not None:
        raise InputError(problem)
    fast = _simplejpeg() if reduce == 1 and bytes(buf[:2]) == b"\xff\xd8" else None
    if fast is not None:
        try:
            return fast.decode_jpeg(buf, colorspace="BGR")
        except (ValueError, RuntimeError):  # not a baseline/progressive YCbCr JPEG it knows
            pass
    img = cv2.imdecode(buf, _flag(reduce))
    if img is None:
        raise InputError("cannot decode image bytes (not a JPEG/PNG?)")
    return img


def read_image(path: str | Path, reduce: int = 1) -> np.ndarray:
    """Image file -> (H, W, 3) uint8 BGR (``reduce``: as :func:`decode_jpeg`); InputError
    naming the file if it is missing, empty, truncated or not an image (OpenCV prints nothing)."""
    try:
        data = Path(path).read_bytes()
    except FileNotFoundError:
        raise InputError(f"{path}: image not found") from None
    except OSError as e:
        raise InputError(f"{path}: cannot read image ({e.strerror or e})") from None
    try:
        return decode_jpeg(data, reduce)
    except InputError as e:
        raise InputError(f"{path}: {e}") from None


class Prefetcher(Iterator[tuple[T, R]]):
    """Apply ``fn`` to ``items`` in ``workers`` background threads, ``depth`` ahead, in order.

    Yields ``(item, fn(item))``. An exception in ``fn`` is raised when its item is
    reached. Use as a context manager (or call :meth:`close`) to stop early.
    """

    def __init__(self, fn: Callable[[T], R], items: Iterable[T], depth: int = 2, workers: int = 1):
        if depth < 1 or workers < 1:
            raise ConfigError(f"depth and workers must be >= 1, got {depth}, {workers}")
        self._fn = fn
        self._items = iter(items)
        self._depth = int(depth)
        self._pool = ThreadPoolExecutor(max_workers=int(workers), thread_name_prefix="gatepose-prefetch")
        self._queue: deque[tuple[T, Future]] = deque()
        self._closed = False
        self._fill()

    def _fill(self) -> None:
        while not self._closed and len(self._queue) < self._depth:
            try:
                item = next(self._items)
            except StopIteration:
                return
            self._queue.append((item, self._pool.submit(self._fn, item)))

    def __iter__(self) -> "Prefetcher[T, R]":
        return self

    def __next__(self) -> tuple[T, R]:
        if not self._queue:
            self.close()
            raise StopIteration
        item, fut = self._queue.popleft()
        self._fill()  # keep the worker busy while the caller uses this result
        try:
            return item, fut.result()
        except BaseException:
            self.close()
            raise

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        for _, fut in self._queue:
            fut.cancel()
        self._queue.clear()
        self._pool.shutdown(wait=True, cancel_futures=True)

    def __enter__(self) -> "Prefetcher[T, R]":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def __del__(self) -> None:  # pragma: no cover - best effort
        try:
            self.close()
        except Exception:
            pass


class ImageStream(Prefetcher):
    """Decode image files (or encoded bytes) in a background thread, optionally transform.

    Args:
        sources: image paths, or encoded image bytes.
        transform: optional ``fn(image_bgr) -> anything`` run in the same background thread
            (e.g. ``detector.preprocess``), so the main thread only runs the network.
        depth: frames decoded ahead (2 is enough to hide decode behind inference).
        reduce: decode at 1/reduce size (JPEG DCT scaling; pass ``scale=reduce`` to
            ``GateDetector.postprocess``/``detect`` to get full-size pixels back).

    Yields ``(source, image_bgr)`` or ``(source, transform(image_bgr))``.
    """

    def __init__(self, sources: Iterable[str | Path | bytes], transform: Callable | None = None,
                 depth: int = 2, reduce: int = 1):
        _flag(reduce)

        def work(src):
            img = (decode_jpeg(src, reduce) if isinstance(src, (bytes, bytearray, memoryview))
                   else read_image(src, reduce))
            return transform(img) if transform is not None else img

        super().__init__(work, sources, depth=depth, workers=1)
