"""Suite-wide set-up.

One test process may render with moderngl (Mesa llvmpipe JIT-compiles shaders with its
LLVM) and later import torch._dynamo, which imports triton: loading libtriton after
llvmpipe has run segfaults (its own LLVM's static initialisers clash). Loading triton
first is safe, so do that once per process when it is installed (it is on the CUDA
builds of torch). No gatepose command renders and imports torch in one process.

Ultralytics reads YOLO_CONFIG_DIR once, at its first import, in whichever test imports
it first: point it at a throw-away folder for the whole run so no settings file lands
in the user's home, whatever the test order. `recorded_refiner`: a fixture that records
what `make_refiner` is asked for.
"""

import importlib.util
import os
import tempfile

import pytest


def pytest_configure(config):
    os.environ.setdefault("YOLO_CONFIG_DIR", tempfile.mkdtemp(prefix="gatepose-yolo-"))
    os.environ.setdefault("YOLO_OFFLINE", "1")
    if importlib.util.find_spec("triton") is not None:
        try:
            import triton  # noqa: F401
        except Exception:  # a broken triton must not stop the suite; torch then skips it
            pass


@pytest.fixture
def recorded_refiner(monkeypatch):
    """``make_refiner`` replaced by one that records its arguments (dict: ``mode`` and the
    keyword arguments) and returns the detections unchanged."""
    import gatepose.runtime.refine.modes as modes

    seen: dict = {}

    def fake_make_refiner(mode, camera, gate_model=None, **kwargs):
        seen.update(kwargs, mode=mode)
        return lambda image, dets: list(dets)

    monkeypatch.setattr(modes, "make_refiner", fake_make_refiner)
    return seen
