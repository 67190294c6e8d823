# Default model, domain-randomised fine-tune (issue 13 item 5): the phase-3 weights
# (models/gatepose-yolov8n-pose.pt) fine-tuned at sigma 0.025 on domain-randomised scenes
# (`gatepose synth scenes --domain random --n 1500 --seed 1`) mixed with the first 500
# default scenes of phase 1 (`--n 500 --seed 0`, against forgetting the TII look), for a
# fixed CPU budget. Validation: every 8th frame of test flights 06a and 09a.
model: yolov8n-pose.yaml
imgsz: 224
batch: 32
seed: 0
threads: 1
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
  - name: dr-sigma0.025
    sigma: 0.025
    epochs: 12
    lr0: 0.0005
    time_h: 0.4
    args: {warmup_bias_lr: 0.0, warmup_epochs: 0.5}
