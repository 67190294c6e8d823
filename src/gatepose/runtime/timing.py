"""Per-stage wall-clock timing of the per-frame pipeline (what ``gatepose bench speed`` reports).

:class:`StageTimer` is handed to :meth:`gatepose.runtime.pipeline.FramePipeline.process` (and
its siblings); the pipeline calls :meth:`StageTimer.lap` after each stage, so the benchmark
times the very code a user runs instead of a copy of the frame chain.

    timer = StageTimer()
    for data in jpegs:
        timer.start()
        pipeline.process_jpeg(data, T_w_b, timer=timer)
        timer.end_frame()
    timer.median_ms("inference")
"""

from __future__ import annotations

import time

import numpy as np

__all__ = ["StageTimer", "PIPELINE_STAGES"]

#: The stages :class:`~gatepose.runtime.pipeline.FramePipeline` reports, in order.
PIPELINE_STAGES = ("decode", "preprocess", "inference", "postprocess", "refine", "pnp", "map")


class StageTimer:
    """Milliseconds per stage and per frame, one entry per frame (a stage that did not run in
    a frame counts 0 there, so every stage list has one value per finished frame)."""

    def __init__(self) -> None:
        self.stages: dict[str, list[float]] = {}
        self.frames: list[float] = []
        self._frame: dict[str, float] = {}
        self._t0 = self._t = time.perf_counter()

    def start(self) -> None:
        """A new frame begins now."""
        self._frame = {}
        self._t0 = self._t = time.perf_counter()

    def lap(self, stage: str) -> None:
        """The time since the last lap (or :meth:`start`) belongs to ``stage``."""
        now = time.perf_counter()
        self._frame[stage] = self._frame.get(stage, 0.0) + (now - self._t) * 1e3
        self._t = now

    def end_frame(self) -> float:
        """Close the frame; returns its milliseconds (start to now)."""
        now = time.perf_counter()
        total = (now - self._t0) * 1e3
        names = set(self.stages) | set(self._frame)
        for name in names:
            self.stages.setdefault(name, [0.0] * len(self.frames)).append(self._frame.get(name, 0.0))
        self.frames.append(total)
        self._frame = {}
        self._t0 = self._t = now
        return total

    def ms(self, stage: str) -> np.ndarray:
        """(n_frames,) milliseconds of ``stage`` (zeros where it never ran)."""
        return np.asarray(self.stages.get(stage, [0.0] * len(self.frames)), float)

    def median_ms(self, stage: str) -> float:
        return float(np.median(self.ms(stage))) if self.frames else float("nan")
