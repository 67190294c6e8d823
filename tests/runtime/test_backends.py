"""Backend settings: ONNX Runtime's session options, OpenVINO's input hand-over."""

from __future__ import annotations

import numpy as np
import onnxruntime as ort
import pytest

from gatepose.runtime.backends import OrtBackend


def test_ort_threads_do_not_spin_between_runs(tiny_onnx):
    """Detector and crop model alternate on the same cores: idle threads must yield."""
    b = OrtBackend(tiny_onnx, threads=2)
    opts = b.session.get_session_options()
    assert opts.get_session_config_entry("session.intra_op.allow_spinning") == "0"
    assert opts.intra_op_num_threads == 2
    # same outputs as a session with ONNX Runtime's defaults
    ref = ort.InferenceSession(str(tiny_onnx), providers=["CPUExecutionProvider"])
    inp = ref.get_inputs()[0]
    shape = [d if isinstance(d, int) else 1 for d in inp.shape]
    x = np.random.default_rng(0).random(shape, dtype=np.float32)
    np.testing.assert_allclose(b.session.run(None, {inp.name: x})[0], ref.run(None, {inp.name: x})[0],
                               rtol=1e-5, atol=1e-5)


def test_openvino_shares_its_input_and_gives_openvinos_copying_outputs():
    """The backend hands the input array over (no copy into the request's tensor): outputs as a
    request that copies, for batches that grow and shrink (a shared tensor cannot grow)."""
    pytest.importorskip("openvino")
    from gatepose.runtime.backends import OpenVinoBackend
    from gatepose.runtime.refine.crop import DEFAULT_CROP_MODEL

    b = OpenVinoBackend(DEFAULT_CROP_MODEL, threads=1, precision="f32")
    copying = b.compiled.create_infer_request()
    rng = np.random.default_rng(1)
    for n in (3, 9, 1, 12, 12, 5):
        x = rng.random((n, 3, 64, 64), dtype=np.float32)
        copying.infer({0: x})
        ref = np.array(copying.get_output_tensor(0).data)
        assert np.array_equal(b.run(x), ref)
        assert np.array_equal(b.run(x.astype(np.float64)), ref)  # cast as the copy would
        x.setflags(write=False)
        assert np.array_equal(b.run(x), ref)  # a read-only array is handed over as well
