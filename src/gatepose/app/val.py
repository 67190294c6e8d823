"""``gatepose val`` for every model kind: ``.pt`` through Ultralytics' own validator.

:func:`gatepose.evaluation.keypoint_val.validate` scores ``.onnx`` / OpenVINO models
without torch; a ``.pt`` needs Ultralytics, which only :mod:`gatepose.train` imports.
The application layer joins the two.
"""

from __future__ import annotations

from pathlib import Path

__all__ = ["validate_model"]


def validate_model(model: str | Path, data: str | Path, **kwargs):
    """:func:`gatepose.evaluation.keypoint_val.validate` with the ``.pt`` backend
    (:mod:`gatepose.train.ultralytics_val`) when ``model`` is a ``.pt`` (a ValResult)."""
    from gatepose.evaluation.keypoint_val import validate

    if Path(model).suffix.lower() == ".pt" and Path(model).is_file():
        try:
            from gatepose.train import ultralytics_val
        except ImportError as e:
            from gatepose.errors import MissingDependencyError

            raise MissingDependencyError(f"{model}: .pt models need the train extra "
                                         f"(pip install 'gatepose[train]'; {e.name} is missing)") from None
        kwargs["pt_backend"] = ultralytics_val
    return validate(model, data, **kwargs)
