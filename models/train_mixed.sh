#!/usr/bin/env bash
# Candidate default model of issue 13 item 5 (a simulator that generalises): the shipped
# phase-3 weights fine-tuned at sigma 0.025 on simulated flights of TII's trajectories mixed
# with domain-randomised and default scenes (configs/default-model-mixed.yaml).
# Not yet run to the end: 40 epochs of ~3,400 images are ~4 h on a 2-core CPU, minutes on a
# GPU (run it there: `gatepose train` picks the GPU). Adopt the result as the default only if
# the simulated test flights do not get worse (docs/real-images.md, "A simulator that
# generalises"); the scoring commands are at the end.
# Every step is deterministic for its seed; re-running a step resumes or skips it.
set -euo pipefail
cd "$(dirname "$0")/.."
G=.venv/bin/gatepose
W=${WORKERS:-2}
# 1. data: the 10 training flights (01-05 ellipse, 07-12 lemniscate minus 09; Table 3.2
#    lighting and blur, TII's trajectories), the test flights, and the scenes
$G synth benchmark --out data/benchmark --seed 0 --workers "$W"
$G synth scenes --out data/scenes-dr --n 1500 --seed 1 --domain random --workers "$W"
$G synth scenes --out data/scenes-tii --n 500 --seed 0 --workers "$W"
# 2. the mixed dataset: every 8th frame of the training flights, val = every 8th frame of
#    the test flights 06a and 09a
$G dataset build --flights data/benchmark/autonomous --scenes data/scenes-dr data/scenes-tii \
  --val flight-06a-ellipse,flight-09a-lemniscate --stride 8 --val-stride 8 --out runs/dataset-mixed
# 3. fine-tune from the shipped weights (resumes where it stopped)
$G train --config configs/default-model-mixed.yaml --data runs/dataset-mixed/data.yaml \
  --imgsz 224 --weights models/gatepose-yolov8n-pose.pt --out runs/train/mixed
P=runs/train/mixed/mixed-sigma0.025/weights/best.pt
$G export --model $P --imgsz 224 --format onnx --out runs/train/mixed/mixed_224.onnx
# 4. scoring: the simulated test flights (all frames; the shipped model: 30.9 / 69.7 mAP50-95
#    at sigma 0.025 without / with crop) and the real venue zero-shot (all 156 shared images)
$G dataset build --flights data/benchmark/autonomous --scenes data/scenes-tii \
  --val flight-06a-ellipse,flight-09a-lemniscate --out runs/dataset-full
M=runs/train/mixed/mixed_224.onnx
$G val --model $M --data runs/dataset-full/data.yaml --sigmas 0.025 --refine none --json > runs/train/mixed/metrics-sim-none.json
$G val --model $M --data runs/dataset-full/data.yaml --sigmas 0.025 --refine crop --json > runs/train/mixed/metrics-sim-crop.json
if [ -d ../shared/data/real/washington-ob-race ]; then
  $G dataset import ../shared/data/real/washington-ob-race --format corners-csv --val none --out runs/real-all --overwrite
  $G val --model $M --data runs/real-all/data.yaml --split train --sigmas 0.25 0.025 \
    --refine none --json > runs/train/mixed/metrics-real-zero-shot.json
fi
