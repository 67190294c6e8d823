"""``gatepose finetune``: training (:mod:`gatepose.train.finetune`) scored on the val split.

Training never imports the evaluation (docs/DEVELOPING.md), so the application layer
joins them: :func:`run_finetune` hands :func:`score_on_val` to the training run.
"""

from __future__ import annotations

from functools import partial
from pathlib import Path

__all__ = ["run_finetune", "score_on_val", "SCORE_KEYS"]

SCORE_KEYS = ("pose_map50_95", "pose_map50", "box_map50_95", "box_map50", "corner_median_px",
              "corner_p90_px", "n_matched", "corner_median_all_px",
              "corner_p90_all_px", "n_matched_all", "n_gt", "n_images")


def score_on_val(detector: Path, crop_model: Path | None, data: Path, threads: int = 2) -> dict:
    """``{"none": metrics, "crop": metrics}`` of ``detector`` on ``data``'s val split at OKS
    sigma 0.025 (``gatepose val``), plus ``pose_map50_95_sigma0.25`` under ``"none"``
    (the coarse measure: found, roughly right); ``"crop"`` only with a ``crop_model``."""
    from gatepose.evaluation.keypoint_val import validate
    from gatepose.runtime.config import load_pipeline_config

    def config(mode: str):
        return load_pipeline_config(**{"detector.threads": threads, "refine.mode": mode,
                                       "refine.crop_model": None if crop_model is None else str(crop_model)})

    out = {}
    for mode in ("none", "crop") if crop_model is not None else ("none",):
        r = validate(detector, data, config(mode), sigmas=0.025)
        out[mode] = {k: getattr(r, k) for k in SCORE_KEYS}
    r = validate(detector, data, config("none"), sigmas=0.25)
    out["none"]["pose_map50_95_sigma0.25"] = r.pose_map50_95
    return out


def run_finetune(data: str | Path, out: str | Path, config=None, progress: bool = True):
    """:func:`gatepose.train.finetune.finetune` with :func:`score_on_val` (a FinetuneResult)."""
    from gatepose.train.finetune import FinetuneConfig, finetune

    cfg = config or FinetuneConfig()
    return finetune(data, out, cfg, progress=progress, score=partial(score_on_val, threads=cfg.threads))
