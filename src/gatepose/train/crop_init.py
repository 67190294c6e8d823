"""Start a crop-model training from an exported crop model (``.onnx``), for fine-tuning.

The committed crop model ships as ONNX only, where the exporter folded every BatchNorm
into the convolution before it. :func:`load_onnx_weights` puts those folded weights back
into the torch network of :mod:`gatepose.train.crop_model`: each convolution takes the
folded kernel, its BatchNorm becomes the identity plus the folded bias (running mean 0,
running variance ``1 - eps``, weight 1, bias = folded bias). In eval mode the network then
computes exactly what the ONNX file computes (tested). Fine-tuning keeps those BatchNorms
in eval mode (:func:`freeze_batchnorm`): with a few hundred real crops, batch statistics
would overwrite the synthetic model's calibration in the first steps.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from gatepose.errors import InputError

__all__ = ["load_onnx_weights", "freeze_batchnorm"]


def _conv_weights(path: Path) -> tuple[list[tuple[np.ndarray, np.ndarray | None]], dict[str, np.ndarray]]:
    """(kernel, bias) of every Conv node in graph order, and all named initialisers."""
    try:
        import onnx
        from onnx import numpy_helper
    except ImportError as e:  # onnx comes with the train extra
        from gatepose.errors import MissingDependencyError

        raise MissingDependencyError(f"reading {path} needs onnx (pip install 'gatepose[train]')") from e
    try:
        model = onnx.load(str(path))
    except Exception as e:  # noqa: BLE001 - any parse failure is a bad file
        raise InputError(f"{path}: not a readable ONNX file ({e})") from None
    init = {t.name: numpy_helper.to_array(t) for t in model.graph.initializer}
    convs = []
    for node in model.graph.node:
        if node.op_type == "Conv":
            w = init.get(node.input[1])
            b = init.get(node.input[2]) if len(node.input) > 2 else None
            if w is None:
                raise InputError(f"{path}: Conv node {node.name!r} has no constant kernel")
            convs.append((w, b))
    return convs, init


def load_onnx_weights(net, path: str | Path) -> None:
    """Copy the weights of the crop-model ONNX ``path`` into ``net`` (a fresh CornerNet).

    Raises InputError when the file's layers do not match the network (another
    architecture or crop size).
    """
    import torch
    from torch import nn

    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: crop model to start from not found")
    convs, init = _conv_weights(path)
    blocks = [m for m in net.body]
    if len(convs) < len(blocks) + 2:
        raise InputError(f"{path}: {len(convs)} convolutions, expected {len(blocks) + 2} (not a crop model)")
    with torch.no_grad():
        for block, (w, b) in zip(blocks, convs):
            conv, bn = block[0], block[1]
            if tuple(conv.weight.shape) != w.shape:
                raise InputError(f"{path}: layer shape {w.shape} does not match {tuple(conv.weight.shape)}")
            conv.weight.copy_(torch.from_numpy(np.array(w)))
            assert isinstance(bn, nn.BatchNorm2d)
            bn.running_mean.zero_()
            bn.running_var.fill_(1.0 - bn.eps)
            bn.weight.fill_(1.0)
            bn.bias.copy_(torch.from_numpy(np.array(b)) if b is not None else torch.zeros_like(bn.bias))
        for name, module in (("head", net.head), ("qfeat.0", net.qfeat[0]), ("qhead", net.qhead)):
            for p in ("weight", "bias"):
                a = init.get(f"{name}.{p}")
                t = getattr(module, p)
                if a is None or tuple(t.shape) != a.shape:
                    raise InputError(f"{path}: no {name}.{p} of shape {tuple(t.shape)} (not a crop model)")
                t.copy_(torch.from_numpy(np.array(a)))


def freeze_batchnorm(net) -> None:
    """Put every BatchNorm of ``net`` in eval mode (fixed statistics; affine still trains)."""
    from torch import nn

    for m in net.modules():
        if isinstance(m, nn.BatchNorm2d):
            m.eval()
