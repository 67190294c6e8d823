# Default model, phase 1 of 2 (CPU budget): the sigma-0.25 stage on random scenes.
# Reproduce: see models/README.md. Same keys as configs/curriculum.yaml.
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
  mosaic: 1.0
  close_mosaic: 3
  patience: 100
stages:
  - name: s1-sigma0.25
    sigma: 0.25
    epochs: 40
    lr0: 0.002
    time_h: 0.40          # ~24 min on the 2-core CPU; Ultralytics re-plans epochs to fit
