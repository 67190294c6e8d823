"""``gatepose dataset build`` (flights and scenes) and ``gatepose dataset import`` (labelled real
images): Ultralytics pose datasets of symlinked images."""

from __future__ import annotations

from gatepose.cli._common import add_output_flags, emit, int_at_least


def register(subparsers) -> None:
    p = subparsers.add_parser("dataset", help="assemble training datasets")
    sub = p.add_subparsers(dest="dataset_command", metavar="SUBCOMMAND")
    b = sub.add_parser(
        "build", help="Ultralytics pose dataset YAML over TII flights and scene sets",
        description="Link (not copy) the images of TII flights and random scene sets into an "
                    "Ultralytics pose dataset (kpt_shape [4, 3], flip_idx [1, 0, 3, 2], "
                    "kpt_oks_sigmas); split by flight.")
    b.add_argument("--flights", nargs="*", default=[],
                   help="flight folders or folders of flights (e.g. data/benchmark/autonomous)")
    b.add_argument("--scenes", nargs="*", default=[],
                   help="scene-set folders (images/, labels/) or folders of them (train only)")
    b.add_argument("--val", default="flight-06a-ellipse,flight-09a-lemniscate",
                   help="comma-separated flight names for the val split (thesis test flights)")
    b.add_argument("--sigmas", type=float, nargs="+", default=[0.025],
                   help="kpt_oks_sigmas: one value or 4 (default 0.025)")
    b.add_argument("--out", required=True, help="output folder (data.yaml, images/, labels/)")
    b.add_argument("--stride", type=int_at_least(1), default=1,
                   help="keep every N-th frame of each training flight (default 1)")
    b.add_argument("--val-stride", type=int_at_least(1), default=1,
                   help="keep every N-th frame of each val flight (default 1)")
    add_output_flags(b)
    b.set_defaults(func=_build)
    _register_import(sub)
    p.set_defaults(func=lambda args: (p.print_help(), 2)[1])


def _build(args) -> int:
    from gatepose.atomic import ensure_writable_dir
    from gatepose.train.dataset_yaml import build_dataset

    ensure_writable_dir(args.out)

    sigmas = args.sigmas[0] if len(args.sigmas) == 1 else args.sigmas
    result = build_dataset(args.flights, args.scenes,
                           [v.strip() for v in args.val.split(",") if v.strip()], args.out,
                           sigmas=sigmas, stride=args.stride, val_stride=args.val_stride)
    emit(result, args)
    return 0


def _register_import(sub) -> None:
    i = sub.add_parser(
        "import", help="Ultralytics pose dataset from hand-labelled real images",
        description="Import labelled images (a corners CSV, COCO keypoints JSON, CVAT for images "
                    "XML or a YOLO-pose folder) into an Ultralytics pose dataset: symlinked images, "
                    "YOLO-pose labels with outer-frame boxes (from masks, else the corners x "
                    "--box-scale), a train/val split by contiguous frame sequences and "
                    "import_report.json. See docs/real-images.md.")
    i.add_argument("src", metavar="SRC", help="label file (CSV / JSON / XML) or a folder holding one; "
                                              "for yolo a dataset folder or data.yaml")
    i.add_argument("--format", required=True, choices=("corners-csv", "coco", "cvat", "yolo"),
                   help="label format of SRC")
    i.add_argument("--out", required=True, help="output folder (data.yaml, images/, labels/, "
                                                "import_report.json)")
    i.add_argument("--images", default=None, metavar="DIR",
                   help="folder of the images (default: next to SRC, its images/ or ../images/)")
    i.add_argument("--masks", default="auto", metavar="DIR|auto|none",
                   help="gate-frame masks for the boxes: a folder, auto (mask_<stem>.png / "
                        "<stem>_mask.png beside each image; default) or none")
    i.add_argument("--box-scale", type=float, default=1.40,
                   help="box without a mask: inner-corner extent x this, centred (default 1.40)")
    i.add_argument("--sigmas", type=float, nargs="+", default=[0.025],
                   help="kpt_oks_sigmas: one value or 4 (default 0.025)")
    i.add_argument("--val", default="auto",
                   help="val sequences: 0-based indices or names, comma-separated; none (all "
                        "train); auto (default): the last sequence(s) holding ~20%% of the images")
    i.add_argument("--seq-gap", type=int, default=10,
                   help="a new sequence starts where the frame number jumps by more (default 10)")
    i.add_argument("--train-max", type=int, default=None, metavar="N",
                   help="keep only N training images, evenly spaced over the training sequences")
    i.add_argument("--label", default="gate", help="gate label / category name in COCO and CVAT "
                                                   "files (default gate)")
    i.add_argument("--no-prefix", action="store_true",
                   help="keep image names as they are (default: <sequence>__<name>)")
    i.add_argument("--overwrite", action="store_true",
                   help="replace an existing dataset at --out (atomically)")
    add_output_flags(i)
    i.set_defaults(func=_import)


def _import(args) -> int:
    from gatepose.dataset.imports import ImportConfig, import_dataset

    config = ImportConfig(format=args.format, images_dir=args.images, masks=args.masks,
                          box_scale=args.box_scale, sigmas=tuple(args.sigmas), val=args.val,
                          seq_gap=args.seq_gap, train_max=args.train_max, prefix=not args.no_prefix,
                          label=args.label, overwrite=args.overwrite)
    emit(import_dataset(args.src, args.out, config), args)
    return 0
