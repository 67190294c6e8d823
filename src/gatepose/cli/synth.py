"""``gatepose synth``: synthetic data.

``gatepose synth scenes --out DIR --n N --seed S [--workers W] [--scheduler ADDRESS]
[--domain tii|random]`` renders random labelled gate scenes (thesis 3.4.1; ``random``:
domain-randomised scenes, ``gatepose.synth.domain``). The flight simulator adds
``flight`` and ``benchmark`` from ``gatepose.cli.synth_flight`` when that module exists.
"""

from __future__ import annotations

import importlib
from dataclasses import replace

from gatepose.cli._common import add_output_flags, emit, int_at_least
from gatepose.errors import ConfigError


def _scenes(args) -> int:
    from gatepose.camera import PRESETS
    from gatepose.synth.scenes import ScenesConfig, generate_scenes

    if args.n < 0:
        raise ConfigError(f"--n must be >= 0, got {args.n}")
    if args.workers < 1:
        raise ConfigError(f"--workers must be >= 1, got {args.workers}")
    if args.camera not in PRESETS:
        raise ConfigError(f"--camera must be one of {sorted(PRESETS)}, got {args.camera!r}")
    for name in ("physical_blur", "kernel_blur"):
        v = getattr(args, name)
        if v is not None and not 0 <= v <= 1:
            raise ConfigError(f"--{name.replace('_', '-')} must be in [0, 1], got {v}")
    if not 0.25 <= args.pinhole_scale <= 2.0:
        raise ConfigError(f"--pinhole-scale must be in [0.25, 2], got {args.pinhole_scale}")
    domain_config = None
    if args.domain_config is not None:
        from gatepose.synth.domain import load_domain_config

        if args.domain != "random":
            raise ConfigError("--domain-config needs --domain random")
        domain_config = load_domain_config(args.domain_config)
    cfg = replace(ScenesConfig(), camera=args.camera, supersample=args.supersample, msaa=args.msaa,
                  pinhole_scale=args.pinhole_scale, domain=args.domain, domain_config=domain_config)
    if args.physical_blur is not None:
        cfg = replace(cfg, physical_blur_prob=args.physical_blur)
    if args.kernel_blur is not None:
        cfg = replace(cfg, kernel_blur_prob=args.kernel_blur)
        if args.domain == "random":
            from gatepose.synth.domain import DomainConfig

            cfg = replace(cfg, domain_config=replace(cfg.domain_config or DomainConfig(),
                                                     kernel_blur_prob=args.kernel_blur))
    result = generate_scenes(args.out, args.n, seed=args.seed, workers=args.workers,
                             scheduler=args.scheduler, config=cfg)
    emit(result, args)
    return 0


def register(subparsers) -> None:
    """Add ``synth`` and its sub-commands to the top-level sub-parsers."""
    p = subparsers.add_parser("synth", help="render synthetic scenes and flights",
                              description="Synthetic, labelled data rendered through the real camera model.")
    sub = p.add_subparsers(dest="synth_command", metavar="SUBCOMMAND")
    p.set_defaults(func=lambda args: (p.print_help(), 2)[1])

    q = sub.add_parser(
        "scenes", help="random labelled gate scenes (pre-training set)",
        description="Render N random scenes (five gates, four lights, the camera aimed at one "
                    "gate, random arena/background, exposure, noise and blur) as JPEG + YOLO-pose "
                    "TXT + NPZ of every object's 4x4 pose, plus a COCO keypoints JSON and an "
                    "Ultralytics dataset YAML. Deterministic for --seed; re-running skips finished "
                    "items (atomic writes).")
    q.add_argument("--out", required=True, metavar="DIR", help="output folder")
    q.add_argument("--n", type=int_at_least(1), required=True, help="number of images")
    q.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    q.add_argument("--workers", type=int_at_least(1), default=1, help="local worker processes (default 1)")
    q.add_argument("--scheduler", metavar="ADDRESS", default=None,
                   help="run the items on the Dask distributed scheduler at ADDRESS (e.g. tcp://host:8786)")
    q.add_argument("--camera", default="tii-ellipse-lemniscate", help="camera preset (default %(default)s)")
    q.add_argument("--supersample", type=int, choices=(1, 2, 4), default=1,
                   help="renderer super-sampling per axis (default 1)")
    q.add_argument("--msaa", type=int, choices=(0, 4), default=4,
                   help="multisample anti-aliasing samples (default 4; 0 = aliased, fastest)")
    q.add_argument("--pinhole-scale", type=float, default=1.0, metavar="S",
                   help="render canvas focal scale (default 1; 0.7 renders ~2x fewer pixels, softer centre)")
    q.add_argument("--physical-blur", type=float, default=None, metavar="P",
                   help="fraction of frames with camera-motion blur (default 0.1)")
    q.add_argument("--kernel-blur", type=float, default=None, metavar="P",
                   help="fraction of frames with a thesis 3x3/5x5/7x7 kernel (default 0.5; --domain random 0.35)")
    q.add_argument("--domain", choices=("tii", "random"), default="tii",
                   help="scene generator: tii (thesis/TII-style scenes, default) or random (domain "
                        "randomisation: gate prints, stands, halls with lamps, markers, trusses, "
                        "image effects; docs/synthesis.md)")
    q.add_argument("--domain-config", metavar="YAML", default=None,
                   help="DomainConfig fields for --domain random (ranges as lists)")
    add_output_flags(q)
    q.set_defaults(func=_scenes)

    try:
        flight = importlib.import_module("gatepose.cli.synth_flight")
    except ModuleNotFoundError as e:
        if e.name != "gatepose.cli.synth_flight":
            raise
    else:
        flight.register_into(sub)
