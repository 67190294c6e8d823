# Default model, phase 2 of 2 (CPU budget): sigma 0.05 then 0.025 on the benchmark's
# training flights plus the random scenes, starting from phase 1's best weights
# (--weights). The issue's baseline showed the sigma-0.025 score still rising late, so
# the last stage gets the largest share of the time.
model: yolov8n-pose.yaml
imgsz: 224
batch: 32
seed: 0
threads: 2
common:
  optimizer: AdamW
  cos_lr: false
  lrf: 0.01
  scale: 0.1
  translate: 0.1
  hsv_h: 0.015
  hsv_s: 0.7
  hsv_v: 0.4
  fliplr: 0.5
  flipud: 0.0
  degrees: 0.0
  mosaic: 0.0
  close_mosaic: 0
  patience: 100
stages:
  - name: s2-sigma0.05
    sigma: 0.05
    epochs: 30
    lr0: 0.001
    time_h: 0.35
    args: {warmup_bias_lr: 0.0, warmup_epochs: 0.5}
  - name: s3-sigma0.025
    sigma: 0.025
    epochs: 60
    lr0: 0.0005
    time_h: 0.45
    args: {warmup_bias_lr: 0.0, warmup_epochs: 0.5}
