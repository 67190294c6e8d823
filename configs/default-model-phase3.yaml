# Default model, phase 3 of 3: the corner names of the labels changed to image order
# (labelling.projection.image_corner_order: a gate turned by more than 45 deg in the image
# is named as it looks). Phases 1-2 learnt the old names (commit 3189997); this phase
# fine-tunes phase 2's best weights (--weights) on the renamed benchmark at sigma 0.025,
# the end of the thesis' curriculum, for the CPU time of one session.
model: yolov8n-pose.yaml
imgsz: 224
batch: 32
seed: 0
threads: 2
common:
  optimizer: AdamW
  cos_lr: false
  lrf: 0.05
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
  - name: s3-sigma0.025
    sigma: 0.025
    epochs: 40
    lr0: 0.0005
    time_h: 1.0
    args: {warmup_bias_lr: 0.0, warmup_epochs: 0.5}
