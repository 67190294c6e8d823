# Candidate default model (issue 13 item 5, issue 14's follow-up): the phase-3 weights
# fine-tuned at sigma 0.025 on a mix of every 8th frame of the 10 training flights flown on
# TII's trajectories (Table 3.2 lighting and blur), 1,500 domain-randomised scenes
# (`synth scenes --domain random --n 1500 --seed 1`) and 500 default scenes (`--n 500
# --seed 0`), for a fixed budget. Validation: every 8th frame of test flights 06a and 09a.
# The whole recipe: models/train_mixed.sh.
model: yolov8n-pose.yaml
imgsz: 224
batch: 32
seed: 0
threads: 2
common:
  optimizer: AdamW
  cos_lr: false
  lrf: 0.05
  scale: 0.3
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
  - name: mixed-sigma0.025
    sigma: 0.025
    epochs: 40
    lr0: 0.0005
    time_h: 1.0
    args: {warmup_bias_lr: 0.0, warmup_epochs: 0.5}
