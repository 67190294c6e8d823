"""ONNX Runtime session settings of :class:`gatepose.runtime.backends.OrtBackend`."""

from __future__ import annotations

import numpy as np
import onnxruntime as ort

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
