"""Detector ensembles: several exported pose detectors as one ONNX network.

A detector fine-tuned on a few hundred real images varies from seed to seed: on the
shared real venue the seed alone moved the crop-refined score by up to 7.5 mAP points with
the same crop models (docs/results.md, "The detector's own corners"). The mean of a few
such detectors is steadier and, measured on both folds there, better than either member
(docs/results.md, "Detector ensembles").

The ensemble is one graph: the members side by side on the shared input ``images``, their
raw outputs (``output0``: (1, 4 + nc + K * 3, anchors), boxes and corners already decoded
to input pixels, scores after their sigmoid) averaged per anchor by one ``Mean`` node
before non-maximum suppression. The members must be exports of the same architecture at
the same input size (same anchor grid), e.g. fine-tunes of one starting model: then an
anchor's predictions in every member describe the same gate. It keeps the detector's file
contract, so :class:`gatepose.runtime.detector.GateDetector`, both backends and
``gatepose bench int8`` run it unchanged; it costs the members' inference time together.

Torch-free (the ``onnx`` package of the train extra); members are ``.onnx`` files with
their sidecars (``gatepose export``).
"""

from __future__ import annotations

from pathlib import Path

from gatepose.errors import ConfigError, InputError

__all__ = ["export_detector_ensemble"]

#: the input and output names of an Ultralytics pose export
INPUT, OUTPUT = "images", "output0"


def _member_graph(model, k: int):
    """Member ``k``'s graph with every name prefixed ``m<k>_``, reading the shared input."""
    import onnx

    g = onnx.compose.add_prefix(model, prefix=f"m{k}_").graph
    for node in g.node:
        node.input[:] = [INPUT if x == f"m{k}_{INPUT}" else x for x in node.input]
    return g


def _check_members(models, paths) -> None:
    sig = []
    for m, p in zip(models, paths):
        ins = [(i.name, str(i.type)) for i in m.graph.input]
        outs = [(o.name, str(o.type)) for o in m.graph.output]
        if [n for n, _ in ins] != [INPUT] or [n for n, _ in outs] != [OUTPUT]:
            raise InputError(f"{p}: not a pose detector export (input {INPUT!r}, output {OUTPUT!r} expected, "
                             f"got {[n for n, _ in ins]} -> {[n for n, _ in outs]})")
        sig.append((ins, outs))
    if len(set(map(str, sig))) != 1:
        raise InputError(f"detector ensemble members differ in input or output shape: {', '.join(map(str, paths))}")


def export_detector_ensemble(members: list[str | Path], out: str | Path) -> dict:
    """Write the per-anchor mean of the detectors ``members`` (.onnx exports of one
    architecture and input size, with sidecars) as one detector ``out`` (.onnx + sidecar).

    The sidecar is the first member's with ``ensemble`` (each member's file name and
    SHA-256) added. Returns it.
    """
    import onnx
    from onnx import helper

    from gatepose.atomic import atomic_path
    from gatepose.runtime.metadata import read_metadata, write_metadata
    from gatepose.train.export import _sha256

    out = Path(out)
    if out.suffix != ".onnx":
        raise ConfigError(f"{out}: the detector ensemble is written as .onnx")
    paths = [Path(m) for m in members]
    if len(paths) < 1:
        raise ConfigError("a detector ensemble needs at least one member")
    for p in paths:
        if not p.is_file():
            raise InputError(f"{p}: detector ensemble member not found")
    models = [onnx.load(str(p)) for p in paths]
    _check_members(models, paths)
    graphs = [_member_graph(m, k) for k, m in enumerate(models)]
    nodes = [n for g in graphs for n in g.node]
    nodes.append(helper.make_node("Mean", [f"m{k}_{OUTPUT}" for k in range(len(graphs))], [OUTPUT],
                                  name="ensemble/Mean"))
    base = models[0]
    graph = helper.make_graph(nodes, f"mean of {len(paths)} detectors", list(base.graph.input),
                              list(base.graph.output), [i for g in graphs for i in g.initializer])
    model = helper.make_model(graph, opset_imports=list(base.opset_import), ir_version=base.ir_version)
    for prop in base.metadata_props:  # Ultralytics' own metadata (stride, names, kpt_shape, ...)
        model.metadata_props.append(prop)
    onnx.checker.check_model(model)
    meta = {**read_metadata(paths[0]),
            "ensemble": [{"model": p.name, "sha256": _sha256(p)} for p in paths]}
    with atomic_path(out) as tmp:
        onnx.save(model, str(tmp))
    write_metadata(out, meta)
    return meta
