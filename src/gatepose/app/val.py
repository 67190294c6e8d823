"""``gatepose val`` for every model kind: ``.pt`` through Ultralytics' own validator.

:func:`gatepose.evaluation.keypoint_val.validate` scores ``.onnx`` / OpenVINO models
without torch; a ``.pt`` needs Ultralytics, which only :mod:`gatepose.train` imports.
The application layer joins the two.
"""

from __future__ import annotations

from pathlib import Path

__all__ = ["validate_model"]


def validate_model(model: str | Path, data: str | Path, config=None, **kwargs):
    """:func:`gatepose.evaluation.keypoint_val.validate` (``config``: a
    :class:`~gatepose.runtime.config.PipelineConfig`; ``kwargs``: sigmas, split, device,
    out_dir) with the ``.pt`` backend (:mod:`gatepose.train.ultralytics_val`) when
    ``model`` is a ``.pt`` (a ValResult)."""
    from gatepose.evaluation.keypoint_val import validate

    if Path(model).suffix.lower() == ".pt" and Path(model).is_file():
        import importlib.util

        from gatepose.errors import MissingDependencyError

        # ultralytics_val imports torch lazily: look before the first frame, not at it
        missing = [m for m in ("torch", "ultralytics") if importlib.util.find_spec(m) is None]
        try:
            from gatepose.train import ultralytics_val
        except ImportError as e:
            missing = missing or [e.name]
        if missing:
            raise MissingDependencyError(f"{model}: .pt models need the train extra "
                                         f"(pip install 'gatepose[train]'; {', '.join(missing)} missing); "
                                         "or export it: gatepose export") from None
        kwargs["pt_backend"] = ultralytics_val
    return validate(model, data, config, **kwargs)
