"""gatepose.runtime: the part that flies.

- :mod:`~gatepose.runtime.metadata`: the exported model's sidecar, file names and input
  size (the export itself, which needs torch, is :mod:`gatepose.train.export`).
- :mod:`~gatepose.runtime.detector`: ``GateDetector`` (torch-free; ONNX Runtime or OpenVINO).
- :mod:`~gatepose.runtime.backends`, :mod:`~gatepose.runtime.letterbox`: its pieces.
- :mod:`~gatepose.runtime.stream`: decode frames in a background thread during inference.
- :mod:`~gatepose.runtime.refine` (a subpackage: edge fit, crop model, completion,
  ``make_refiner``), :mod:`~gatepose.runtime.pipeline`: corner refinement and
  the per-frame pipeline (detector -> PnP -> map).

Nothing is imported here: ``from gatepose.runtime.detector import GateDetector``.
"""
