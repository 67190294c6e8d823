"""Build the tiny 4-corner gate pose model the tests use (``tiny-pose.pt`` / ``.onnx``).

A yolov8-pose network (kpt_shape [4, 3], one class ``gate``) at very small width and depth
multiples, trained for a few epochs on a few dozen images drawn here (a gate frame as a
filled quad on noise), then exported to ONNX at ``IMGSZ`` with its gatepose metadata
sidecar. It need not be accurate: it must be small, deterministic and produce some
detections, so detector/pipeline tests have real Ultralytics weights to compare against.

Offline by construction: ``YOLO_CONFIG_DIR`` points at a temp folder holding a font
(matplotlib's DejaVuSans as ``Arial.ttf``), so Ultralytics never downloads anything.

Run (about 5 minutes on 2 quiet cores)::

    .venv/bin/python tests/data/make_tiny_model.py            # writes tests/data/tiny-pose.*
    .venv/bin/python tests/data/make_tiny_model.py --out DIR
"""

from __future__ import annotations

import argparse
import os
import shutil
import sys
import tempfile
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
IMGSZ = 128  # training and export input size
N_TRAIN, N_VAL = 48, 8
IMG_W, IMG_H = 320, 240  # drawn image size (4:3 like the TII camera)
EPOCHS = 150
SEED = 0
SIGMAS = [0.025, 0.025, 0.025, 0.025]  # thesis gate-corner OKS sigmas

MODEL_YAML = """\
# yolov8-pose layout at tiny multiples (gatepose test model)
nc: 1
kpt_shape: [4, 3]
depth_multiple: 0.33
width_multiple: 0.125
reg_max: 8  # DFL bins (16 in yolov8); fewer keeps the box branch small
backbone:
  - [-1, 1, Conv, [64, 3, 2]]
  - [-1, 1, Conv, [128, 3, 2]]
  - [-1, 1, C2f, [128, True]]
  - [-1, 1, Conv, [256, 3, 2]]
  - [-1, 2, C2f, [256, True]]
  - [-1, 1, Conv, [512, 3, 2]]
  - [-1, 2, C2f, [512, True]]
  - [-1, 1, Conv, [1024, 3, 2]]
  - [-1, 1, C2f, [1024, True]]
  - [-1, 1, SPPF, [1024, 5]]
head:
  - [-1, 1, nn.Upsample, [None, 2, "nearest"]]
  - [[-1, 6], 1, Concat, [1]]
  - [-1, 1, C2f, [512]]
  - [-1, 1, nn.Upsample, [None, 2, "nearest"]]
  - [[-1, 4], 1, Concat, [1]]
  - [-1, 1, C2f, [256]]
  - [-1, 1, Conv, [256, 3, 2]]
  - [[-1, 12], 1, Concat, [1]]
  - [-1, 1, C2f, [512]]
  - [-1, 1, Conv, [512, 3, 2]]
  - [[-1, 9], 1, Concat, [1]]
  - [-1, 1, C2f, [1024]]
  - [[15, 18, 21], 1, Pose, [nc, kpt_shape]]
"""


def draw_gate_image(rng: np.random.Generator, width: int = IMG_W, height: int = IMG_H
                    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """One image (height, width, 3) uint8 BGR with a gate, its box (cx, cy, w, h) px, corners (4, 2).

    The gate is a random quad (a perspective-warped square frame): outer quad filled with
    a bright colour, inner quad (the labelled corners, tl, tr, br, bl) with darker noise.
    """
    import cv2

    IMG_W, IMG_H = width, height  # noqa: N806
    k = min(width / 320, height / 240)  # gate size scales with the image
    img = rng.integers(0, 90, size=(IMG_H, IMG_W, 3), dtype=np.uint8)
    img = cv2.GaussianBlur(img, (5, 5), 0)
    size = rng.uniform(60, 150) * k
    cx = rng.uniform(size / 2 + 10, IMG_W - size / 2 - 10)
    cy = rng.uniform(size / 2 + 10, IMG_H - size / 2 - 10)
    half = size / 2
    outer = np.array([[-half, -half], [half, -half], [half, half], [-half, half]])
    # mild perspective: jitter the corners, inner frame at 70% of the outer
    jitter = rng.uniform(-0.12, 0.12, size=(4, 2)) * size
    outer_px = outer + jitter + [cx, cy]
    inner_px = 0.7 * (outer + jitter) + [cx, cy]
    colour = tuple(int(c) for c in rng.integers(150, 256, size=3))
    cv2.fillPoly(img, [np.round(outer_px).astype(np.int32)], colour, lineType=cv2.LINE_AA)
    hole = rng.integers(0, 60, size=(IMG_H, IMG_W, 3), dtype=np.uint8)
    mask = np.zeros((IMG_H, IMG_W), np.uint8)
    cv2.fillPoly(mask, [np.round(inner_px).astype(np.int32)], 255, lineType=cv2.LINE_AA)
    img = np.where(mask[..., None] > 127, hole, img).astype(np.uint8)
    x0, y0 = outer_px.min(axis=0)
    x1, y1 = outer_px.max(axis=0)
    box = np.array([(x0 + x1) / 2, (y0 + y1) / 2, x1 - x0, y1 - y0])
    return img, box, inner_px


def write_dataset(root: Path, seed: int = SEED) -> Path:
    """Draw the train/val images and YOLO-pose labels under ``root``; returns the data YAML."""
    import cv2

    rng = np.random.default_rng(seed)
    for split, n in (("train", N_TRAIN), ("val", N_VAL)):
        (root / "images" / split).mkdir(parents=True, exist_ok=True)
        (root / "labels" / split).mkdir(parents=True, exist_ok=True)
        for i in range(n):
            img, box, corners = draw_gate_image(rng)
            cv2.imwrite(str(root / "images" / split / f"{i:04d}.png"), img)
            scale = np.array([IMG_W, IMG_H])
            vals = [0, *(box[:2] / scale), *(box[2:] / scale)]
            for c in corners / scale:
                vals += [c[0], c[1], 2]
            line = " ".join(f"{v:.6f}" if isinstance(v, float) else str(v) for v in vals)
            (root / "labels" / split / f"{i:04d}.txt").write_text(line + "\n")
    data = root / "data.yaml"
    data.write_text(
        f"path: {root}\ntrain: images/train\nval: images/val\n"
        "kpt_shape: [4, 3]\nflip_idx: [1, 0, 3, 2]\n"
        f"kpt_oks_sigmas: {SIGMAS}\nnames:\n  0: gate\n")
    return data


def offline_env(tmp: Path) -> None:
    """Point Ultralytics at a private config dir with a font so it never downloads."""
    import matplotlib

    cfg = tmp / "yolo_config"
    (cfg / "Ultralytics").mkdir(parents=True, exist_ok=True)
    font = Path(matplotlib.get_data_path()) / "fonts" / "ttf" / "DejaVuSans.ttf"
    shutil.copy(font, cfg / "Ultralytics" / "Arial.ttf")
    os.environ["YOLO_CONFIG_DIR"] = str(cfg)
    os.environ["YOLO_OFFLINE"] = "1"
    os.environ.setdefault("OMP_NUM_THREADS", "2")


def build(out_dir: Path, epochs: int = EPOCHS) -> dict:
    """Train and export the tiny model into ``out_dir``; returns the written paths."""
    out_dir.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="gatepose-tiny-") as t:
        tmp = Path(t)
        offline_env(tmp)
        import torch
        import ultralytics.utils.torch_utils as tu
        from ultralytics import YOLO
        from ultralytics.utils import SETTINGS

        SETTINGS.update({"sync": False, "clearml": False, "comet": False, "dvc": False, "mlflow": False, "raytune": False, "vscode_msg": False, "openvino_msg": False})
        tu.NUM_THREADS = 2  # Ultralytics would use cpu_count - 1 = 1 thread here
        torch.set_num_threads(2)
        data = write_dataset(tmp / "ds")
        yaml_path = tmp / "tiny-pose.yaml"
        yaml_path.write_text(MODEL_YAML)
        model = YOLO(str(yaml_path), task="pose")
        model.train(data=str(data), epochs=epochs, imgsz=IMGSZ, batch=16, workers=0,
                    device="cpu", seed=SEED, deterministic=True, optimizer="AdamW", lr0=0.003,
                    warmup_epochs=1, mosaic=0.0, close_mosaic=0, plots=False, amp=False,
                    project=str(tmp / "runs"), name="tiny", exist_ok=True, verbose=False,
                    val=False, fliplr=0.0)
        best = tmp / "runs" / "tiny" / "weights" / "last.pt"
        pt = out_dir / "tiny-pose.pt"
        shutil.copy(best, pt)

    # export through the library path so the sidecar is the real one
    sys.path.insert(0, str(HERE.parents[1] / "src"))
    from gatepose.train.export import export_model

    res = export_model(pt, imgsz=IMGSZ, format="onnx", out=out_dir / "tiny-pose.onnx")
    return {"pt": str(pt), "onnx": str(res.model_path), "metadata": str(res.metadata_path)}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", type=Path, default=HERE)
    p.add_argument("--epochs", type=int, default=EPOCHS)
    args = p.parse_args(argv)
    print(build(args.out, args.epochs))
    return 0


if __name__ == "__main__":
    sys.exit(main())
