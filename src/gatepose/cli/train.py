"""``gatepose train``: the sigma curriculum (or one straight stage) with Ultralytics."""

from __future__ import annotations

from gatepose.cli._common import add_output_flags, emit


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "train", help="train the gate-corner pose model (sigma curriculum 0.25 -> 0.05 -> 0.025)",
        description="Train YOLO-pose on a dataset YAML from `gatepose dataset build` through the "
                    "sigma curriculum of configs/curriculum.yaml. Stages resume after an "
                    "interruption (re-run the same command).")
    p.add_argument("--config", default=None, help="curriculum YAML (default: thesis curriculum)")
    p.add_argument("--imgsz", type=int, default=None, help="input size (default: config's, 224)")
    p.add_argument("--data", default=None, help="dataset YAML (overrides the config's 'data')")
    p.add_argument("--weights", default=None, help="start stage 1 from these weights (.pt)")
    p.add_argument("--model", default=None,
                   help="model YAML (yolov8n-pose.yaml, yolo11n-pose.yaml, ...) or .pt")
    p.add_argument("--device", default=None, help="Ultralytics device: cpu, 0, 0,1,2,3 (DDP)")
    p.add_argument("--batch", type=int, default=None, help="batch size (default: config's)")
    p.add_argument("--straight", action="store_true",
                   help="one stage at sigma 0.025 (thesis Figure 4.2 comparison)")
    p.add_argument("--epochs-scale", type=float, default=1.0,
                   help="multiply every stage's epochs (e.g. 0.2 for a short CPU run)")
    p.add_argument("--out", default="runs/train", help="run folder (one sub-folder per stage)")
    add_output_flags(p)
    p.set_defaults(func=_run)

    c = subparsers.add_parser(
        "train-crop", help="train the learned corner refiner (full-resolution crops, --refine crop)",
        description="Train the small crop model of `--refine crop` on the visible corners of a dataset "
                    "YAML's train split and export it to ONNX (+ a JSON sidecar). Resumes from "
                    "<out>.run/last.pt.")
    c.add_argument("--data", required=True, help="dataset YAML (its train split)")
    c.add_argument("--out", default="models/gatepose-corner-crop.onnx", help="the .onnx to write")
    c.add_argument("--config", default=None, metavar="YAML",
                   help="crop-training YAML (keys of CropTrainConfig: augmentations such as color_jitter, "
                        "transpose, scale_jitter; lr, init, extra_data, ...); the flags below override it")
    c.add_argument("--epochs", type=int, default=None, help="epochs (default 16)")
    c.add_argument("--max-corners", type=int, default=None, help="label corners used (default 100000: all)")
    c.add_argument("--batch", type=int, default=None, help="batch size (default 128)")
    c.add_argument("--seed", type=int, default=None, help="seed (default 0)")
    c.add_argument("--detector", default=None,
                   help="a pose .onnx whose corners on the training images are extra crops "
                        "(the network's real errors; the committed model's recipe)")
    add_output_flags(c)
    c.set_defaults(func=_run_crop)
    _register_finetune(subparsers)


def _register_finetune(subparsers) -> None:
    f = subparsers.add_parser(
        "finetune", help="fine-tune the detector and the crop model on a few labelled real images",
        description="Few-shot fine-tuning (thesis 3.4): start from the shipped weights, fine-tune the "
                    "detector through a short sigma schedule and the crop model on the real corners, "
                    "within a time budget; write RUN/detector.onnx (+ sidecar) and RUN/crop.onnx, "
                    "score the val split. Re-run the same command to resume. See docs/real-images.md.")
    f.add_argument("--data", required=True, help="dataset YAML (e.g. from `gatepose dataset import`)")
    f.add_argument("--out", required=True, metavar="RUN", help="run folder")
    f.add_argument("--config", default=None, help="fine-tuning YAML (keys of FinetuneConfig; default: built in)")
    f.add_argument("--budget-min", type=float, default=None,
                   help="wall-time cap in minutes (default 30: 2 CPU cores)")
    f.add_argument("--imgsz", type=int, default=None, help="detector input size (default 224)")
    f.add_argument("--weights", default=None, help="detector .pt to start from (default: the shipped one)")
    f.add_argument("--crop-model", default=None, metavar="ONNX",
                   help="crop model to start from: a .onnx or 'shipped' (default: from scratch, "
                        "measured better on real crops)")
    f.add_argument("--mix-data", default=None, metavar="YAML",
                   help="a simulated dataset YAML whose images join the detector's training (mix_ratio "
                        "of them per real image; default: none)")
    f.add_argument("--seed", type=int, default=None, help="seed (default 0)")
    add_output_flags(f)
    f.set_defaults(func=_run_finetune)


def _run_finetune(args) -> int:
    from gatepose.app.finetune import run_finetune
    from gatepose.train.finetune import load_finetune_config

    cfg = load_finetune_config(args.config, budget_min=args.budget_min, imgsz=args.imgsz,
                               weights=args.weights, crop_init=args.crop_model, seed=args.seed,
                               mix_data=args.mix_data)
    result = run_finetune(args.data, args.out, cfg, progress=not args.json)
    emit(result, args)
    return 0


def _run(args) -> int:
    from gatepose.train.config import TrainRun
    from gatepose.train.curriculum import train_curriculum

    run = TrainRun(imgsz=args.imgsz, device=args.device, weights=args.weights, straight=args.straight,
                   data=args.data, model=args.model, out_dir=args.out, epochs_scale=args.epochs_scale,
                   batch=args.batch)
    result = train_curriculum(args.config, run)
    emit(result, args)
    return 0


def _run_crop(args) -> int:
    from gatepose.config import load_config
    from gatepose.train.crop_model import CropTrainConfig, train_crop_model

    over = {k: v for k, v in (("epochs", args.epochs), ("max_corners", args.max_corners),
                               ("batch", args.batch), ("seed", args.seed),
                               ("detector", args.detector)) if v is not None}
    result = train_crop_model(args.data, args.out, load_config(CropTrainConfig, args.config, **over))
    emit(result, args)
    return 0
