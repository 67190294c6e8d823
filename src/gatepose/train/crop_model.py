"""Training of the learned corner refiner (:mod:`gatepose.runtime.refine_crop`), with torch.

Data: every visible corner (visibility 2) of a dataset YAML's ``train`` split. Around
each, a ``crop_px + 2 * margin_px`` patch of the full-resolution image is cut once
(flipped so the corner looks like a top-left one); every epoch a ``crop_px`` window is
taken from it at a random shift (Gaussian, ``shift_sigma_px``, clipped to ``margin_px``:
the pose network's corners are ~6 px off at imgsz 224) with brightness, contrast and
noise jitter, and the network learns the corner's position in the window. A held-out
fraction of the corners (whole images, seeded) measures the error each epoch.

Network: 6 convolutions (two stride-2, then dilated ones: a ~60 px receptive field), a
1-channel heatmap at 1/4 resolution and a soft-argmax (the expected position under the
heatmap's softmax, so the corner is sub-pixel and the loss is a plain L1 on pixels). The
output also carries the heatmap's spread (px) as a confidence. ~60 k parameters,
~20 MMAC per corner.

Deterministic for a seed (CPU), resumable (``last.pt`` after every epoch, atomic), and
exported to ONNX with a JSON sidecar (crop size, data, seed, epochs, measured errors).
"""

from __future__ import annotations

import json
import logging
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from gatepose.atomic import atomic_path, atomic_write_text
from gatepose.errors import ConfigError, InputError

__all__ = ["CropTrainConfig", "CropTrainResult", "collect_corner_patches", "train_crop_model"]

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class CropTrainConfig:
    """Crop-model training settings (defaults: the committed model, models/README.md)."""

    crop_px: int = 64
    margin_px: int = 16
    shift_sigma_px: float = 6.0
    epochs: int = 12
    batch: int = 128
    lr: float = 2e-3
    weight_decay: float = 1e-4
    max_corners: int = 24000
    val_frac: float = 0.05
    seed: int = 0
    threads: int = 2
    min_visibility: int = 2

    def __post_init__(self) -> None:
        if self.crop_px % 8 or self.crop_px < 32:
            raise ConfigError(f"crop_px must be a multiple of 8 and >= 32, got {self.crop_px}")
        if self.margin_px < 0 or self.epochs < 1 or self.batch < 1:
            raise ConfigError("margin_px >= 0, epochs >= 1 and batch >= 1 are required")


@dataclass
class CropTrainResult:
    """What :func:`train_crop_model` trained, wrote and measured."""

    onnx_path: Path
    n_train: int
    n_val: int
    epochs: int
    val_median_px: float
    val_p90_px: float
    val_coarse_median_px: float
    seconds: float
    history: list = field(default_factory=list)

    def to_dict(self) -> dict:
        d = asdict(self)
        d["onnx_path"] = str(self.onnx_path)
        return d

    def summary(self) -> str:
        return (f"crop model -> {self.onnx_path}: {self.n_train} train / {self.n_val} val corners, "
                f"{self.epochs} epochs, val corner error median {self.val_median_px:.2f} px, "
                f"p90 {self.val_p90_px:.2f} px (shifted start: median {self.val_coarse_median_px:.2f} px) "
                f"[{self.seconds:.0f} s]")


def collect_corner_patches(data_yaml: str | Path, split: str = "train", patch_px: int = 96,
                           max_corners: int | None = None, min_visibility: int = 2, seed: int = 0,
                           progress: bool = True):
    """Patches around the labelled corners of a dataset split.

    Returns ``patches`` (N, P, P, 3) uint8 (each flipped to look like a tl corner),
    ``uv`` (N, 2) the corner in patch pixels, ``group`` (N,) the image index (for a split
    by image). With ``max_corners`` a seeded random subset of the images is used.
    """
    import cv2
    from tqdm import tqdm

    from gatepose.dataset.labels import read_labels
    from gatepose.dataset.yolo_yaml import dataset_images, label_path
    from gatepose.runtime.refine_crop import corner_crops, to_crop

    images, _ = dataset_images(data_yaml, split)
    order = np.random.default_rng(seed).permutation(len(images))
    patches, uvs, groups = [], [], []
    n = 0
    for gi in tqdm(order, desc="corner patches", unit="img", disable=not progress or None, leave=False):
        path = images[gi]
        lp = label_path(path)
        if not lp.is_file():
            continue
        img = cv2.imread(str(path), cv2.IMREAD_COLOR)
        if img is None:
            raise InputError(f"{path}: cannot read image")
        H, W = img.shape[:2]
        cs, ks = [], []
        for lab in read_labels(lp, W, H):
            c = np.asarray(lab.corners_px, float)
            for k in range(4):
                if int(lab.visibility[k]) >= min_visibility:
                    cs.append(c[k])
                    ks.append(k)
        if not cs:
            continue
        cs, ks = np.asarray(cs), np.asarray(ks)
        crops, origin = corner_crops(img, cs, ks, patch_px)
        patches.append(crops)
        uvs.append(to_crop(cs, origin, ks, patch_px))
        groups.append(np.full(len(cs), gi))
        n += len(cs)
        if max_corners is not None and n >= max_corners:
            break
    if not patches:
        raise InputError(f"{data_yaml}: no corners with visibility >= {min_visibility} in split '{split}'")
    return np.concatenate(patches), np.concatenate(uvs), np.concatenate(groups)


def _build_net(crop_px: int):
    import torch
    from torch import nn

    def block(ci, co, stride=1, dil=1):
        return nn.Sequential(nn.Conv2d(ci, co, 3, stride, padding=dil, dilation=dil, bias=False),
                             nn.BatchNorm2d(co), nn.ReLU(inplace=True))

    class CornerNet(nn.Module):
        """(N, 3, S, S) in [0, 1] -> (N, 3): corner (u, v) in crop pixels and spread (px)."""

        def __init__(self, s: int):
            super().__init__()
            self.body = nn.Sequential(block(3, 16, 2), block(16, 32), block(32, 32, 2), block(32, 64),
                                      block(64, 64, dil=2), block(64, 64, dil=4))
            self.head = nn.Conv2d(64, 1, 1)
            h = s // 4
            # heatmap cell centres in crop pixels (pixel centres at integers): cell j covers
            # pixels 4j .. 4j + 3, centre 4j + 1.5
            c = torch.arange(h, dtype=torch.float32) * 4 + 1.5
            self.register_buffer("cx", c.view(1, 1, h))
            self.register_buffer("cy", c.view(1, h, 1))

        def forward(self, x):
            z = self.head(self.body(x - 0.5))[:, 0]  # (N, h, h)
            n, h, w = z.shape
            p = torch.softmax(z.reshape(n, -1), dim=1).reshape(n, h, w)
            u = (p * self.cx).sum(dim=(1, 2))
            v = (p * self.cy).sum(dim=(1, 2))
            var = (p * ((self.cx - u.view(n, 1, 1)) ** 2 + (self.cy - v.view(n, 1, 1)) ** 2)).sum(dim=(1, 2))
            return torch.stack([u, v, torch.sqrt(var + 1e-6)], dim=1)

    return CornerNet(crop_px)


def _windows(patches, uv, cfg: CropTrainConfig, rng: np.random.Generator, augment: bool):
    """Random-shift windows (N, S, S, 3) uint8 -> float (N, 3, S, S) and targets (N, 2)."""
    S, m = cfg.crop_px, cfg.margin_px
    n = len(patches)
    sh = np.clip(np.round(rng.normal(0, cfg.shift_sigma_px, (n, 2))), -m, m).astype(int) if m else np.zeros((n, 2), int)
    o = m + sh  # window origin in the patch (the patch centre is the corner)
    idx = np.arange(S)
    rows = (o[:, 1, None] + idx[None])[:, :, None]
    cols = (o[:, 0, None] + idx[None])[:, None, :]
    win = patches[np.arange(n)[:, None, None], rows, cols].astype(np.float32) / 255.0
    if augment:
        gain = rng.uniform(0.6, 1.4, (n, 1, 1, 1)).astype(np.float32)
        bias = rng.uniform(-0.08, 0.08, (n, 1, 1, 1)).astype(np.float32)
        noise = rng.uniform(0.0, 0.02, (n, 1, 1, 1)).astype(np.float32)
        win = np.clip(win * gain + bias + noise * rng.standard_normal(win.shape).astype(np.float32), 0.0, 1.0)
    return np.ascontiguousarray(win.transpose(0, 3, 1, 2)), (uv - o).astype(np.float32)


def train_crop_model(data: str | Path, out: str | Path, config: CropTrainConfig | None = None,
                     progress: bool = True) -> CropTrainResult:
    """Train the crop model on ``data`` (dataset YAML, ``train`` split) and export ``out`` (.onnx).

    Resumes from ``<out>.run/last.pt`` when present (same config), writes every file
    atomically. Returns a :class:`CropTrainResult`.
    """
    import torch

    cfg = config or CropTrainConfig()
    out = Path(out)
    if out.suffix != ".onnx":
        raise ConfigError(f"{out}: the crop model is written as .onnx")
    run_dir = out.with_suffix(".run")
    run_dir.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    torch.manual_seed(cfg.seed)
    torch.set_num_threads(cfg.threads)
    P = cfg.crop_px + 2 * cfg.margin_px
    patches, uv, groups = collect_corner_patches(data, "train", P, cfg.max_corners, cfg.min_visibility,
                                                 cfg.seed, progress)
    rng = np.random.default_rng(cfg.seed)
    ug = np.unique(groups)
    val_g = set(rng.choice(ug, max(1, int(round(cfg.val_frac * len(ug)))), replace=False).tolist())
    is_val = np.array([g in val_g for g in groups])
    tr, va = np.flatnonzero(~is_val), np.flatnonzero(is_val)
    log.info("crop model: %d train / %d val corners", len(tr), len(va))
    # a fixed validation set: one seeded shift per corner, no jitter
    xv, yv = _windows(patches[va], uv[va], cfg, np.random.default_rng(cfg.seed + 1), augment=False)
    net = _build_net(cfg.crop_px)
    opt = torch.optim.AdamW(net.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
    steps_per_epoch = int(np.ceil(len(tr) / cfg.batch))
    sched = torch.optim.lr_scheduler.OneCycleLR(opt, max_lr=cfg.lr, total_steps=cfg.epochs * steps_per_epoch,
                                                pct_start=0.15)
    history: list = []
    start = 0
    ckpt = run_dir / "last.pt"
    if ckpt.is_file():
        st = torch.load(ckpt, weights_only=False)
        if st.get("config") == asdict(cfg):
            net.load_state_dict(st["net"])
            opt.load_state_dict(st["opt"])
            sched.load_state_dict(st["sched"])
            start, history = int(st["epoch"]), list(st["history"])
            log.info("resuming crop-model training after epoch %d", start)
    from tqdm import tqdm

    for epoch in range(start, cfg.epochs):
        erng = np.random.default_rng([cfg.seed, epoch])
        perm = erng.permutation(tr)
        net.train()
        tot, cnt = 0.0, 0
        bar = tqdm(range(steps_per_epoch), desc=f"crop epoch {epoch + 1}/{cfg.epochs}", disable=not progress or None,
                   leave=False)
        for b in bar:
            ib = perm[b * cfg.batch:(b + 1) * cfg.batch]
            x, y = _windows(patches[ib], uv[ib], cfg, erng, augment=True)
            pred = net(torch.from_numpy(x))
            loss = torch.nn.functional.l1_loss(pred[:, :2], torch.from_numpy(y))
            opt.zero_grad()
            loss.backward()
            opt.step()
            sched.step()
            tot += float(loss.detach()) * len(ib)
            cnt += len(ib)
        err = _evaluate(net, xv, yv)
        history.append({"epoch": epoch + 1, "train_l1_px": tot / max(cnt, 1), "val_median_px": float(np.median(err)),
                        "val_p90_px": float(np.percentile(err, 90))})
        log.info("crop epoch %d: %s", epoch + 1, history[-1])
        with atomic_path(ckpt) as tmp:
            torch.save({"net": net.state_dict(), "opt": opt.state_dict(), "sched": sched.state_dict(),
                        "epoch": epoch + 1, "history": history, "config": asdict(cfg)}, tmp)
    err = _evaluate(net, xv, yv)
    coarse = np.linalg.norm(yv - (cfg.crop_px // 2), axis=1)  # the window's centre = the shifted start
    _export(net, cfg.crop_px, out)
    res = CropTrainResult(out, len(tr), len(va), cfg.epochs, float(np.median(err)), float(np.percentile(err, 90)),
                          float(np.median(coarse)), time.perf_counter() - t0, history)
    meta = {"crop_px": cfg.crop_px, "config": asdict(cfg), "data": str(data), "trained": time.strftime("%Y-%m-%d"),
            "metrics": {"val_median_px": res.val_median_px, "val_p90_px": res.val_p90_px,
                        "val_shifted_start_median_px": res.val_coarse_median_px,
                        "n_train": len(tr), "n_val": len(va)}, "history": history}
    atomic_write_text(out.with_suffix(out.suffix + ".json"), json.dumps(meta, indent=2) + "\n")
    return res


def _evaluate(net, x: np.ndarray, y: np.ndarray, batch: int = 512) -> np.ndarray:
    import torch

    net.eval()
    outs = []
    with torch.no_grad():
        for i in range(0, len(x), batch):
            outs.append(net(torch.from_numpy(x[i:i + batch])).numpy())
    p = np.concatenate(outs) if outs else np.zeros((0, 3))
    return np.linalg.norm(p[:, :2] - y, axis=1)


def _export(net, crop_px: int, out: Path) -> None:
    import torch

    net.eval()
    dummy = torch.zeros(1, 3, crop_px, crop_px)
    with atomic_path(out) as tmp:
        torch.onnx.export(net, (dummy,), str(tmp), input_names=["crops"], output_names=["corner"],
                          dynamic_axes={"crops": {0: "n"}, "corner": {0: "n"}}, opset_version=17, dynamo=False)
