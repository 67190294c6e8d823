# gatepose sigma curriculum (thesis 4.2-4.3). `gatepose train --config configs/curriculum.yaml`
# Each stage fine-tunes the previous stage's best.pt with a lower lr0; its sigma is written
# to the stage's own dataset YAML as kpt_oks_sigmas (Ultralytics' loss + validator read it).
model: yolov8n-pose.yaml   # built from YAML with a 4-corner head (nc 1, kpt_shape [4, 3]); or yolo11n-pose.yaml
data: null                 # dataset YAML from `gatepose dataset build` (or --data)
imgsz: 224                 # default input size (--imgsz); a stage may set its own
batch: 32
seed: 0
threads: 2                 # torch CPU threads (Ultralytics would use cpu_count - 1)
workers: 8                 # dataloader workers on GPU (Ultralytics forces 0 on CPU)

# Shared Ultralytics train arguments: AdamW + linear LR, thesis augmentations.
common:
  optimizer: AdamW
  cos_lr: false            # linear schedule lr0 -> lr0 * lrf
  lrf: 0.01
  scale: 0.1               # +-10 % resize
  translate: 0.1           # +-10 % translation
  hsv_h: 0.015
  hsv_s: 0.7
  hsv_v: 0.4
  fliplr: 0.5              # left-right flip with flip_idx [1, 0, 3, 2]
  flipud: 0.0
  degrees: 0.0
  mosaic: 1.0              # mosaic in the first epochs ...
  close_mosaic: 10         # ... off for the last 10 (with epochs <= 10: off from the start)
  patience: 100

# Optional per stage: imgsz (input size), time_h (Ultralytics `time` budget in hours: the
# stage re-plans its epochs to fit), args (more Ultralytics arguments).
stages:
  - name: s1-sigma0.25
    sigma: 0.25
    epochs: 50
    lr0: 0.002
  - name: s2-sigma0.05
    sigma: 0.05
    epochs: 50
    lr0: 0.001
    args: {mosaic: 0.0, warmup_bias_lr: 0.0}   # fine-tuning: no mosaic, no bias-LR kick
  - name: s3-sigma0.025
    sigma: 0.025
    epochs: 50
    lr0: 0.0005
    args: {mosaic: 0.0, warmup_bias_lr: 0.0}

# `gatepose train --straight`: one stage at the final sigma (thesis Figure 4.2), as many
# epochs as the whole curriculum.
straight:
  name: straight-sigma0.025
  sigma: 0.025
  epochs: 150
  lr0: 0.002
