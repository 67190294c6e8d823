"""Training of the learned corner refiner (:mod:`gatepose.runtime.refine.crop`), with torch.

Samples: crops of the full-resolution images of a dataset YAML's ``train`` split, each a
``crop_px + 2 * margin_px`` patch cut once (flipped so its corner looks like a top-left
one) and shown as a ``crop_px`` window at a fresh random shift every epoch, with
brightness, contrast and noise jitter. Two kinds of crop centre:

- **label-centred**: every labelled corner with visibility >= ``min_visibility`` (1 also
  takes occluded corners, whose position is known from MoCap), shifted by a Gaussian
  (``shift_sigma_px``) or, for a ``tail_frac`` of them, uniformly up to ``margin_px``;
- **detector-centred** (with ``detector``, a pose ``.onnx``): the corners the network
  itself reports on the training images, so the crop model sees the network's real
  errors, its gross ones included, and crops that hold no corner of that kind at all
  (a false detection, a corner outside the image, a corner outside the window).

The network learns the corner's position in the window (L1, where the corner lies in the
window) and a **quality** logit: will its position be within ``quality_px`` of the label
(binary cross-entropy against its own current error)? That is what lets the runtime keep
the network's corner where the crop holds no corner or an occluded one.

Network: 6 convolutions (two stride-2, then dilated ones: a ~60 px receptive field), a
1-channel heatmap at 1/4 resolution and a soft-argmax (the expected position under the
heatmap's softmax, so the corner is sub-pixel), the heatmap's spread (px), and the
quality head on pooled features. ~60 k parameters, ~20 MMAC per corner.

Deterministic for a seed (CPU), resumable (``last.pt`` after every epoch, atomic), and
exported to ONNX with a JSON sidecar (crop size, data, seed, epochs, measured errors).
"""

from __future__ import annotations

import json
import logging
import time
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import numpy as np

from gatepose.atomic import atomic_path, atomic_write_text
from gatepose.errors import ConfigError, InputError
from gatepose.train.crop_patches import DETECTOR, LABEL, CropSamples, PatchConfig, collect_corner_patches

__all__ = ["CropSamples", "CropTrainConfig", "CropTrainResult", "PatchConfig", "collect_corner_patches",
           "train_crop_model"]

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class CropTrainConfig:
    """Crop-model training settings (defaults: the committed model, models/README.md).

    ``detector``: a pose ``.onnx`` whose corners on the training images are extra crop
    centres (None: label-centred crops only, the 2026-12-14 model's recipe).
    ``quality_px``: the quality head's target is "position error under this".
    ``init``: a crop-model ``.onnx`` to start from (fine-tuning; its BatchNorms stay
    frozen, :mod:`gatepose.train.crop_init`); None trains from scratch.

    Geometric augmentation (training windows only; each keeps a top-left corner a
    top-left corner): ``transpose`` swaps the axes of half the windows (a corner mirrored
    about its diagonal); ``scale_jitter`` / ``rotate_deg`` zoom each patch by a factor in
    ``[1 - j, 1 + j]`` and turn it by up to +-``rotate_deg`` about its centre;
    ``aspect_jitter`` a stretches x by ``sqrt(r)`` and y by ``1 / sqrt(r)``, r in
    ``[1 / (1 + a), 1 + a]`` (log-uniform: gates seen foreshortened the other way, as the
    two sequences of the real venue are, docs/results.md); half the windows get a
    Gaussian blur of sigma up to ``blur_sigma_px``. ``color_jitter`` c: each window's
    channels scaled by independent gains in ``[1 - c, 1 + c]`` (a colour cast, on top of
    the common brightness / contrast jitter).

    ``zoom_below_px``: the corners of gates spanning less than this in x (px) are cut from
    the image enlarged 2x (bilinear, the refiner's ``refine.crop.zoom``), and the value is
    written into the sidecar (``inference.zoom_below_px``), so the refiner looks at them
    the same way (0: none).

    ``extra_data``: a second dataset YAML (e.g. simulated scenes) whose label-centred
    corners (at most ``extra_max_corners``, a seeded subset of its images) join the
    training crops, never the held-out ones: against over-fitting a few real images.
    """

    crop_px: int = 64
    margin_px: int = 24
    shift_sigma_px: float = 6.0
    tail_frac: float = 0.25
    detector: str | None = None
    detector_shift_sigma_px: float = 2.0
    quality_px: float = 2.0
    quality_weight: float = 1.0
    epochs: int = 16
    batch: int = 128
    lr: float = 2e-3
    weight_decay: float = 1e-4
    max_corners: int = 100000  # more than phase 2's train split holds: all of them
    val_frac: float = 0.05
    seed: int = 0
    threads: int = 2
    min_visibility: int = 1
    init: str | None = None
    transpose: bool = False
    blur_sigma_px: float = 0.0
    scale_jitter: float = 0.0
    rotate_deg: float = 0.0
    aspect_jitter: float = 0.0
    color_jitter: float = 0.0
    extra_data: str | None = None
    extra_max_corners: int = 4000
    zoom_below_px: float = 0.0

    def __post_init__(self) -> None:
        if not (self.blur_sigma_px >= 0 and 0 <= self.scale_jitter < 1 and 0 <= self.rotate_deg <= 30
                and 0 <= self.aspect_jitter <= 1 and 0 <= self.color_jitter < 1):
            raise ConfigError("blur_sigma_px >= 0, scale_jitter in [0, 1), rotate_deg in [0, 30], "
                              "aspect_jitter in [0, 1], color_jitter in [0, 1) are required")
        if self.crop_px % 8 or self.crop_px < 32:
            raise ConfigError(f"crop_px must be a multiple of 8 and >= 32, got {self.crop_px}")
        if self.margin_px < 0 or self.epochs < 1 or self.batch < 1:
            raise ConfigError("margin_px >= 0, epochs >= 1 and batch >= 1 are required")
        if not 0.0 <= self.tail_frac <= 1.0:
            raise ConfigError(f"tail_frac must be in [0, 1], got {self.tail_frac}")
        if self.min_visibility not in (1, 2):
            raise ConfigError(f"min_visibility must be 1 (occluded corners too) or 2, got {self.min_visibility}")
        if self.quality_px <= 0:
            raise ConfigError(f"quality_px must be > 0, got {self.quality_px}")
        if not self.zoom_below_px >= 0:
            raise ConfigError(f"zoom_below_px must be >= 0, got {self.zoom_below_px}")


@dataclass
class CropTrainResult:
    """What :func:`train_crop_model` trained, wrote and measured.

    ``val_*``: held-out label-centred visible corners (Gaussian start shift).
    ``det_*``: held-out detector-centred crops: the fraction the quality head accepts,
    the accepted ones' median error and the fraction of accepted ones > 3 px off or
    with no corner (NaN without a detector).
    """

    onnx_path: Path
    n_train: int
    n_val: int
    epochs: int
    val_median_px: float
    val_p90_px: float
    val_coarse_median_px: float
    seconds: float
    n_detector: int = 0
    det_accept_frac: float = float("nan")
    det_accepted_median_px: float = float("nan")
    det_accepted_bad_frac: float = float("nan")
    history: list = field(default_factory=list)

    def to_dict(self) -> dict:
        d = asdict(self)
        d["onnx_path"] = str(self.onnx_path)
        return d

    def summary(self) -> str:
        s = (f"crop model -> {self.onnx_path}: {self.n_train} train / {self.n_val} val crops, "
             f"{self.epochs} epochs, val corner error median {self.val_median_px:.2f} px, "
             f"p90 {self.val_p90_px:.2f} px (shifted start: median {self.val_coarse_median_px:.2f} px)")
        if self.n_detector:
            s += (f"; detector crops: {100 * self.det_accept_frac:.0f}% accepted, median "
                  f"{self.det_accepted_median_px:.2f} px, {100 * self.det_accepted_bad_frac:.1f}% of them bad")
        return s + f" [{self.seconds:.0f} s]"


def _build_net(crop_px: int):
    import torch
    from torch import nn

    def block(ci, co, stride=1, dil=1):
        return nn.Sequential(nn.Conv2d(ci, co, 3, stride, padding=dil, dilation=dil, bias=False),
                             nn.BatchNorm2d(co), nn.ReLU(inplace=True))

    class CornerNet(nn.Module):
        """(N, 3, S, S) in [0, 1] -> (N, 4): corner (u, v) in crop pixels, spread (px) and
        quality (probability that the corner is within ``quality_px``)."""

        def __init__(self, s: int):
            super().__init__()
            self.body = nn.Sequential(block(3, 16, 2), block(16, 32), block(32, 32, 2), block(32, 64),
                                      block(64, 64, dil=2), block(64, 64, dil=4))
            self.head = nn.Conv2d(64, 1, 1)
            self.qfeat = nn.Sequential(nn.Conv2d(64, 16, 1), nn.ReLU(inplace=True))
            # pooled features (mean, max), the log spread and the heatmap's peak -> logit
            self.qhead = nn.Linear(34, 1)
            h = s // 4
            # heatmap cell centres in crop pixels (pixel centres at integers): cell j covers
            # pixels 4j .. 4j + 3, centre 4j + 1.5
            c = torch.arange(h, dtype=torch.float32) * 4 + 1.5
            self.register_buffer("cx", c.view(1, 1, h))
            self.register_buffer("cy", c.view(1, h, 1))

        def forward_logit(self, x):
            f = self.body(x - 0.5)
            z = self.head(f)[:, 0]  # (N, h, h)
            n, h, w = z.shape
            p = torch.softmax(z.reshape(n, -1), dim=1)
            peak = p.max(dim=1, keepdim=True).values
            p = p.reshape(n, h, w)
            u = (p * self.cx).sum(dim=(1, 2))
            v = (p * self.cy).sum(dim=(1, 2))
            var = (p * ((self.cx - u.view(n, 1, 1)) ** 2 + (self.cy - v.view(n, 1, 1)) ** 2)).sum(dim=(1, 2))
            spread = torch.sqrt(var + 1e-6)
            q = self.qfeat(f)
            qin = torch.cat([q.mean(dim=(2, 3)), q.amax(dim=(2, 3)), torch.log(spread).view(n, 1), peak], dim=1)
            return torch.stack([u, v, spread], dim=1), self.qhead(qin)[:, 0]

        def forward(self, x):
            out, logit = self.forward_logit(x)
            return torch.cat([out, torch.sigmoid(logit).view(-1, 1)], dim=1)

    return CornerNet(crop_px)


def _shifts(source: np.ndarray, cfg: CropTrainConfig, rng: np.random.Generator) -> np.ndarray:
    """(N, 2) int window shifts: label crops Gaussian or (``tail_frac``) uniform, detector
    crops a small Gaussian (their centre already carries the network's error)."""
    n, m = len(source), cfg.margin_px
    if not m:
        return np.zeros((n, 2), int)
    g = rng.normal(0, cfg.shift_sigma_px, (n, 2))
    tail = rng.random(n) < cfg.tail_frac
    uni = rng.uniform(-m, m, (n, 2))
    det = rng.normal(0, cfg.detector_shift_sigma_px, (n, 2))
    sh = np.where((source == DETECTOR)[:, None], det, np.where(tail[:, None], uni, g))
    return np.clip(np.round(sh), -m, m).astype(int)


def _windows(patches, uv, shifts, cfg: CropTrainConfig, rng: np.random.Generator, augment: bool):
    """Windows of ``patches`` (N, P, P, 3) at ``shifts`` (N, 2) -> float (N, 3, S, S) and
    targets (N, 2) in window pixels (NaN where there is no corner)."""
    S, m = cfg.crop_px, cfg.margin_px
    n = len(patches)
    if augment and (cfg.scale_jitter > 0 or cfg.rotate_deg > 0 or cfg.aspect_jitter > 0):
        patches, uv = _warp_patches(patches, uv, cfg, rng)
    o = m + shifts  # window origin in the patch (the patch centre is the crop centre)
    idx = np.arange(S)
    rows = (o[:, 1, None] + idx[None])[:, :, None]
    cols = (o[:, 0, None] + idx[None])[:, None, :]
    win = patches[np.arange(n)[:, None, None], rows, cols].astype(np.float32) / 255.0
    if augment:
        gain = rng.uniform(0.6, 1.4, (n, 1, 1, 1)).astype(np.float32)
        bias = rng.uniform(-0.08, 0.08, (n, 1, 1, 1)).astype(np.float32)
        noise = rng.uniform(0.0, 0.02, (n, 1, 1, 1)).astype(np.float32)
        if cfg.color_jitter > 0:  # drawn only when on: the other settings' random streams stay as they were
            c = cfg.color_jitter
            gain = gain * rng.uniform(1 - c, 1 + c, (n, 1, 1, 3)).astype(np.float32)
        win = np.clip(win * gain + bias + noise * rng.standard_normal(win.shape).astype(np.float32), 0.0, 1.0)
    y = (uv - o).astype(np.float32)
    if augment and cfg.blur_sigma_px > 0:
        win = _blur_some(win, cfg.blur_sigma_px, rng)
    if augment and cfg.transpose:
        t = rng.random(n) < 0.5
        win[t] = win[t].transpose(0, 2, 1, 3)
        y[t] = y[t][:, ::-1]
    return np.ascontiguousarray(win.transpose(0, 3, 1, 2)), y


def _warp_patches(patches: np.ndarray, uv: np.ndarray, cfg: CropTrainConfig, rng: np.random.Generator):
    """Each (P, P, 3) patch zoomed by ``1 +- scale_jitter``, stretched by the aspect
    ``aspect_jitter`` (x by sqrt(r), y by 1 / sqrt(r)) and turned by up to ``rotate_deg``
    about the patch centre (pixel centres at integers); targets ``uv`` (N, 2) moved with
    it (NaN stays NaN)."""
    import cv2

    n, P = len(patches), patches.shape[1]
    c = (P - 1) / 2.0
    scale = rng.uniform(1 - cfg.scale_jitter, 1 + cfg.scale_jitter, n)
    ang = rng.uniform(-cfg.rotate_deg, cfg.rotate_deg, n)
    # drawn only when on: the other settings' random streams stay as they were
    half_log_r = (0.5 * rng.uniform(-1.0, 1.0, n) * np.log1p(cfg.aspect_jitter) if cfg.aspect_jitter > 0
                  else np.zeros(n))
    out = np.empty_like(patches)
    new_uv = np.array(uv, np.float64, copy=True)
    for i in range(n):
        A = cv2.getRotationMatrix2D((c, c), float(ang[i]), float(scale[i]))
        if half_log_r[i]:  # stretch about the centre, then the zoom and turn
            st = np.diag([np.exp(half_log_r[i]), np.exp(-half_log_r[i])])
            A = np.hstack([A[:, :2] @ st, (A[:, :2] @ (np.eye(2) - st) @ np.array([c, c]) + A[:, 2])[:, None]])
        out[i] = cv2.warpAffine(patches[i], A, (P, P), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
        new_uv[i] = A[:, :2] @ uv[i] + A[:, 2]
    return out, new_uv


def _blur_some(win: np.ndarray, sigma_max: float, rng: np.random.Generator) -> np.ndarray:
    """Half of the (N, S, S, 3) windows blurred by a Gaussian of sigma U(0.3, sigma_max)."""
    import cv2

    for i in np.flatnonzero(rng.random(len(win)) < 0.5):
        s = float(rng.uniform(min(0.3, sigma_max), sigma_max))
        win[i] = cv2.GaussianBlur(win[i], (0, 0), s, borderType=cv2.BORDER_REPLICATE)
    return win


def _in_window(y: np.ndarray, crop_px: int) -> np.ndarray:
    """(N,) bool: target (N, 2) exists and lies in the window."""
    return np.all(np.isfinite(y) & (y >= 0) & (y <= crop_px - 1), axis=1)


def _loss(net, x, y, cfg: CropTrainConfig):
    import torch
    import torch.nn.functional as F

    out, logit = net.forward_logit(torch.from_numpy(x))
    has = torch.from_numpy(_in_window(y, cfg.crop_px))
    yt = torch.from_numpy(np.nan_to_num(y))
    err = torch.linalg.norm(out[:, :2] - yt, dim=1)
    l_pos = F.l1_loss(out[has, :2], yt[has]) if bool(has.any()) else out.sum() * 0.0
    good = (has & (err.detach() < cfg.quality_px)).float()
    l_q = F.binary_cross_entropy_with_logits(logit, good)
    return l_pos + cfg.quality_weight * l_q, float(l_pos.detach())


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
    detector = None
    if cfg.detector is not None:
        from gatepose.runtime.detector import GateDetector

        if not Path(cfg.detector).is_file():
            raise InputError(f"{cfg.detector}: detector model not found")
        detector = GateDetector(cfg.detector, threads=cfg.threads)
    run_dir = out.with_suffix(".run")
    run_dir.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    torch.manual_seed(cfg.seed)
    torch.set_num_threads(cfg.threads)
    P = cfg.crop_px + 2 * cfg.margin_px
    patches = PatchConfig(patch_px=P, max_corners=cfg.max_corners, min_visibility=cfg.min_visibility, seed=cfg.seed,
                          zoom_below_px=cfg.zoom_below_px)
    sm = collect_corner_patches(data, "train", patches, progress=progress, detector=detector)
    rng = np.random.default_rng(cfg.seed)
    ug = np.unique(sm.group)
    val_g = rng.choice(ug, max(1, int(round(cfg.val_frac * len(ug)))), replace=False)
    is_val = np.isin(sm.group, val_g)
    if cfg.extra_data is not None:
        sm, is_val = _with_extra(sm, is_val, cfg, P, progress)
    tr, va = np.flatnonzero(~is_val), np.flatnonzero(is_val)
    log.info("crop model: %d train / %d val crops (%d detector-centred)", len(tr), len(va),
             int(np.sum(sm.source == DETECTOR)))
    # fixed validation sets, no jitter: visible label corners at a Gaussian shift (the
    # 2026-12-14 model's measure), and the detector's crops as they come
    vrng = np.random.default_rng(cfg.seed + 1)
    vl = va[(sm.source[va] == LABEL) & (sm.visibility[va] == 2)]
    if len(vl) == 0:
        raise InputError(f"{data}: no visible corners in the held-out images")
    gauss = replace(cfg, tail_frac=0.0)
    xv, yv = _windows(sm.patches[vl], sm.uv[vl], _shifts(sm.source[vl], gauss, vrng), cfg, vrng, augment=False)
    vd = va[sm.source[va] == DETECTOR]
    xd, yd = _windows(sm.patches[vd], sm.uv[vd], np.zeros((len(vd), 2), int), cfg, vrng, augment=False)
    net = _build_net(cfg.crop_px)
    if cfg.init is not None:
        from gatepose.train.crop_init import load_onnx_weights

        load_onnx_weights(net, cfg.init)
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
        if cfg.init is not None:
            from gatepose.train.crop_init import freeze_batchnorm

            freeze_batchnorm(net)
        tot, cnt = 0.0, 0
        bar = tqdm(range(steps_per_epoch), desc=f"crop epoch {epoch + 1}/{cfg.epochs}", disable=not progress or None,
                   leave=False)
        for b in bar:
            ib = perm[b * cfg.batch:(b + 1) * cfg.batch]
            x, y = _windows(sm.patches[ib], sm.uv[ib], _shifts(sm.source[ib], cfg, erng), cfg, erng, augment=True)
            loss, l_pos = _loss(net, x, y, cfg)
            opt.zero_grad()
            loss.backward()
            opt.step()
            sched.step()
            tot += l_pos * len(ib)
            cnt += len(ib)
        err = _evaluate(net, xv, yv)[0]
        history.append({"epoch": epoch + 1, "train_l1_px": tot / max(cnt, 1), "val_median_px": float(np.median(err)),
                        "val_p90_px": float(np.percentile(err, 90)), **_detector_stats(net, xd, yd, cfg)})
        log.info("crop epoch %d: %s", epoch + 1, history[-1])
        with atomic_path(ckpt) as tmp:
            torch.save({"net": net.state_dict(), "opt": opt.state_dict(), "sched": sched.state_dict(),
                        "epoch": epoch + 1, "history": history, "config": asdict(cfg)}, tmp)
    last = history[-1]  # the final weights' held-out numbers (measured after the last epoch)
    coarse = np.linalg.norm(yv - (cfg.crop_px // 2), axis=1)  # the window's centre = the shifted start
    ds = {k: v for k, v in last.items() if k.startswith("det_")}
    _export(net, cfg.crop_px, out)
    res = CropTrainResult(out, len(tr), len(va), cfg.epochs, last["val_median_px"], last["val_p90_px"],
                          float(np.median(coarse)), time.perf_counter() - t0, n_detector=int(np.sum(sm.source == DETECTOR)),
                          det_accept_frac=ds.get("det_accept_frac", float("nan")),
                          det_accepted_median_px=ds.get("det_accepted_median_px", float("nan")),
                          det_accepted_bad_frac=ds.get("det_accepted_bad_frac", float("nan")), history=history)
    meta = {"crop_px": cfg.crop_px, "outputs": ["u", "v", "spread_px", "quality"], "config": asdict(cfg),
            "data": str(data), "trained": time.strftime("%Y-%m-%d"),
            "metrics": {"val_median_px": res.val_median_px, "val_p90_px": res.val_p90_px,
                        "val_shifted_start_median_px": res.val_coarse_median_px,
                        "n_train": len(tr), "n_val": len(va), "n_detector": res.n_detector, **ds},
            "history": history}
    if cfg.zoom_below_px > 0:  # the refiner's default for this model: the view it was trained on
        meta["inference"] = {"zoom_below_px": float(cfg.zoom_below_px)}
    atomic_write_text(out.with_suffix(out.suffix + ".json"), json.dumps(meta, indent=2) + "\n")
    return res


def _with_extra(sm: CropSamples, is_val: np.ndarray, cfg: CropTrainConfig, patch_px: int,
                progress: bool) -> tuple[CropSamples, np.ndarray]:
    """``sm`` plus the label-centred crops of ``cfg.extra_data`` (training only; their
    image groups numbered after ``sm``'s so they never share one)."""
    pc = PatchConfig(patch_px=patch_px, max_corners=cfg.extra_max_corners, min_visibility=cfg.min_visibility,
                     seed=cfg.seed, zoom_below_px=cfg.zoom_below_px)
    ex = collect_corner_patches(cfg.extra_data, "train", pc, progress=progress)
    ex.group = ex.group + int(sm.group.max()) + 1
    both = CropSamples(*(np.concatenate([getattr(sm, k), getattr(ex, k)])
                         for k in ("patches", "uv", "visibility", "source", "group")))
    log.info("crop model: %d extra training crops from %s", len(ex), cfg.extra_data)
    return both, np.concatenate([is_val, np.zeros(len(ex), bool)])


def _evaluate(net, x: np.ndarray, y: np.ndarray, batch: int = 512) -> tuple[np.ndarray, np.ndarray]:
    """(position error (N,) px (NaN where no target), quality (N,)) on windows ``x``."""
    import torch

    net.eval()
    outs = []
    with torch.no_grad():
        for i in range(0, len(x), batch):
            outs.append(net(torch.from_numpy(x[i:i + batch])).numpy())
    p = np.concatenate(outs) if outs else np.zeros((0, 4))
    return np.linalg.norm(p[:, :2] - y, axis=1), p[:, 3]


def _detector_stats(net, x: np.ndarray, y: np.ndarray, cfg: CropTrainConfig) -> dict:
    """Held-out detector crops: accepted fraction (quality >= 0.5), the accepted ones'
    median error and their fraction > 3 px off or with no corner; start median error."""
    if len(x) == 0:
        return {}
    err, q = _evaluate(net, x, y)
    acc = q >= 0.5
    bad = ~np.isfinite(err) | (err > 3.0)
    start = np.linalg.norm(y - (cfg.crop_px // 2), axis=1)
    return {"det_accept_frac": float(acc.mean()),
            "det_accepted_median_px": float(np.nanmedian(err[acc])) if acc.any() else float("nan"),
            "det_accepted_bad_frac": float(bad[acc].mean()) if acc.any() else float("nan"),
            "det_start_median_px": float(np.nanmedian(start)) if np.isfinite(start).any() else float("nan")}


def _export(net, crop_px: int, out: Path) -> None:
    import torch

    net.eval()
    dummy = torch.zeros(1, 3, crop_px, crop_px)
    with atomic_path(out) as tmp:
        torch.onnx.export(net, (dummy,), str(tmp), input_names=["crops"], output_names=["corner"],
                          dynamic_axes={"crops": {0: "n"}, "corner": {0: "n"}}, opset_version=17, dynamo=False)
