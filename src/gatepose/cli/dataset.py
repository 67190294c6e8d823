"""``gatepose dataset build``: an Ultralytics pose dataset over flights and scenes (symlinks)."""

from __future__ import annotations

from gatepose.cli._common import add_output_flags, emit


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
    b.add_argument("--stride", type=int, default=1,
                   help="keep every N-th frame of each training flight (default 1)")
    b.add_argument("--val-stride", type=int, default=1,
                   help="keep every N-th frame of each val flight (default 1)")
    add_output_flags(b)
    b.set_defaults(func=_build)
    p.set_defaults(func=lambda args: (p.print_help(), 2)[1])


def _build(args) -> int:
    from gatepose.train.dataset_yaml import build_dataset

    sigmas = args.sigmas[0] if len(args.sigmas) == 1 else args.sigmas
    result = build_dataset(args.flights, args.scenes,
                           [v.strip() for v in args.val.split(",") if v.strip()], args.out,
                           sigmas=sigmas, stride=args.stride, val_stride=args.val_stride)
    emit(result, args)
    return 0
