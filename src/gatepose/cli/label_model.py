"""``gatepose label model SRC --model M [--refine crop] [--out REVIEW]``: auto-labels for review.

SRC is a TII flight folder or any folder of images (no calibration needed). Registered
into ``gatepose label`` by :mod:`gatepose.cli.label` (``register_into``).
"""

from __future__ import annotations

from pathlib import Path

from gatepose.cli._common import add_output_flags, add_pipeline_flags, emit, pipeline_config
from gatepose.errors import ConfigError


def _number(value: str | None, flag: str, kind=float):
    """A flag's text -> number; a bad one is a ConfigError (exit code 3), not argparse's 2."""
    if value is None:
        return None
    try:
        v = kind(value)
    except ValueError:
        raise ConfigError(f"{flag}: not {'an integer' if kind is int else 'a number'}: {value!r}") from None
    return v


def _default_out(src: str) -> Path:
    return Path("runs") / "label" / (Path(src).resolve().name or "images")


def _model(args) -> int:
    from gatepose.labelling.model_assisted import ModelLabelConfig, label_with_model
    from gatepose.labelling.review import ReviewConfig

    review = ReviewConfig(doubt_threshold=_number(args.doubt_threshold, "--doubt-threshold"))
    exclude = () if args.exclude == ["none"] else (tuple(args.exclude) if args.exclude else None)
    kw = {} if exclude is None else {"exclude": exclude}
    cfg = ModelLabelConfig(camera=args.camera, sheet=_number(args.sheet, "--sheet", int), overwrite=args.overwrite,
                           recursive=not args.no_recursive, allow_in_src=args.allow_in_src, review=review, **kw)
    out = args.out if args.out is not None else _default_out(args.src)
    result = label_with_model(args.src, out, args.model, cfg, pipeline_config(args), progress=not args.json)
    emit(result, args)
    return 0


def register_into(label_subparsers) -> None:
    """Add ``model`` to the sub-parsers of ``gatepose label``."""
    q = label_subparsers.add_parser(
        "model", help="auto-label images with the detector (+ refinement) for review",
        description="Run the exported detector over every image of SRC (a TII flight folder, or any "
                    "folder of .jpg/.png images, searched recursively; no calibration needed), refine "
                    "the corners on the full-resolution image and write a review folder: labels/<stem>.txt "
                    "(YOLO-pose), annotations.coco.json and annotations.cvat.xml (import into CVAT or "
                    "Label Studio, correct, and bring back with 'gatepose dataset import'), review.csv "
                    "(gates most doubtful first), contact_sheet.png (the most doubtful gates) and "
                    "summary.json. Corners refined by the pipeline's --refine (default crop: the learned crop model; "
                    "edge = line fits, which need a camera model: an ideal pinhole when none is known). "
                    "Images already labelled in REVIEW are skipped unless --overwrite "
                    "(resumable). Without a camera model everything stays in pixels (no PnP). "
                    "See docs/real-images.md.")
    q.add_argument("src", metavar="SRC", help="a TII flight folder or a folder of images")
    q.add_argument("--model", metavar="M", required=True, help="exported detector (.onnx or OpenVINO .xml)")
    q.add_argument("--out", metavar="REVIEW", default=None,
                   help="review folder (default runs/label/<SRC name>); never SRC's own label folder")
    q.add_argument("--camera", metavar="FILE", default=None,
                   help="calibration JSON/NPZ of the images (default: a TII flight's built-in one; none "
                        "for a plain folder)")
    q.add_argument("--sheet", default="24", metavar="N",
                   help="gates on the contact sheet, most doubtful first (default 24; 0: no sheet)")
    q.add_argument("--doubt-threshold", default="0.5", metavar="X",
                   help="a gate with doubt >= X counts as doubtful (default 0.5)")
    q.add_argument("--exclude", action="append", metavar="GLOB", default=None,
                   help="skip image files whose name matches (repeatable; default 'mask*' and '*_mask.*'; "
                        "'none' skips nothing)")
    q.add_argument("--no-recursive", action="store_true", help="do not search SRC's sub-folders")
    q.add_argument("--allow-in-src", action="store_true", help="allow a review folder inside SRC")
    q.add_argument("--overwrite", action="store_true", help="label images again that REVIEW has already")
    add_pipeline_flags(q, skip=("mapper",))
    add_output_flags(q)
    q.set_defaults(func=_model)
