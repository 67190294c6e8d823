"""Crop-model ensembles: several trained crop models exported as one ONNX network.

A crop model trained on a few hundred real corners varies from seed to seed by several
mAP points on another sequence of the same venue (docs/results.md, "Crop-model seeds and
ensembles"); the mean of a few such models is steadier and better. The ensemble is one
network (:class:`MeanCornerNet`: the members side by side, their outputs averaged), so it
keeps the crop-model file contract of :mod:`gatepose.runtime.refine.crop` (input
``crops``, output ``corner`` = u, v, spread, quality) and the runtime needs no change;
it costs the members' inference time together.

Members are read back from their training checkpoints (``<model>.run/last.pt``, written by
:func:`gatepose.train.crop_model.train_crop_model`), not from their ONNX files.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

from gatepose.atomic import atomic_write_text
from gatepose.errors import ConfigError, InputError

__all__ = ["export_crop_ensemble", "load_member"]


def load_member(model: str | Path):
    """(torch CornerNet with the member's weights, its crop_px) for a trained crop model
    ``model`` (.onnx) from its checkpoint ``<model>.run/last.pt``."""
    import torch

    from gatepose.train.crop_model import _build_net

    ckpt = Path(model).with_suffix(".run") / "last.pt"
    if not ckpt.is_file():
        raise InputError(f"{ckpt}: no training checkpoint of crop model {model} (an ensemble needs it)")
    st = torch.load(ckpt, weights_only=False)
    crop_px = int(st["config"]["crop_px"])
    net = _build_net(crop_px)
    net.load_state_dict(st["net"])
    return net.eval(), crop_px


def _mean_net(members):
    from torch import nn
    import torch

    class MeanCornerNet(nn.Module):
        """(N, 3, S, S) -> (N, 4): the mean of the members' (u, v, spread, quality)."""

        def __init__(self, nets):
            super().__init__()
            self.members = nn.ModuleList(nets)

        def forward(self, x):
            return torch.stack([m(x) for m in self.members], dim=0).mean(dim=0)

    return MeanCornerNet(members).eval()


def export_crop_ensemble(members: list[str | Path], out: str | Path) -> dict:
    """Write the mean of the crop models ``members`` (trained .onnx files with their
    checkpoints) as one crop model ``out`` (.onnx + JSON sidecar). Returns the sidecar."""
    import torch

    from gatepose.train.crop_model import _export

    out = Path(out)
    if out.suffix != ".onnx":
        raise ConfigError(f"{out}: the crop model is written as .onnx")
    if len(members) < 1:
        raise ConfigError("a crop-model ensemble needs at least one member")
    nets, sizes = zip(*(load_member(m) for m in members))
    if len(set(sizes)) != 1:
        raise ConfigError(f"crop-model ensemble members differ in crop size: {sorted(set(sizes))}")
    with torch.no_grad():
        _export(_mean_net(list(nets)), sizes[0], out)
    metas = []
    for m in members:
        side = Path(m).with_suffix(Path(m).suffix + ".json")
        metas.append(json.loads(side.read_text()) if side.is_file() else {})
    meta = {"crop_px": sizes[0], "outputs": ["u", "v", "spread_px", "quality"], "trained": time.strftime("%Y-%m-%d"),
            "ensemble": [str(m) for m in members],
            "config": metas[0].get("config", {}), "data": metas[0].get("data"),
            "metrics": {"members": [md.get("metrics", {}) for md in metas]}}
    atomic_write_text(out.with_suffix(out.suffix + ".json"), json.dumps(meta, indent=2) + "\n")
    return meta
