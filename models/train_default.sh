#!/usr/bin/env bash
# Reproduces the default model models/gatepose-yolov8n-pose.pt (+ _224 / _192 .onnx) on a 2-core CPU.
# Measured run: 134 min of training (phase 1 25 min, phase 2 49 min, phase 3 60 min) and the
# crop model, see models/README.md.
# Every step is deterministic for its seed; re-running a step resumes or skips it.
set -euo pipefail
cd "$(dirname "$0")/.."
G=.venv/bin/gatepose
# 1. data: the simulated benchmark (12 flights, thesis Table 3.2) and 1,500 random scenes
$G synth benchmark --out data/benchmark --seed 0 --workers 2
$G synth scenes --out data/scenes --n 1500 --seed 0 --workers 2
# 2. phase 1: sigma 0.25 on the scenes (val: every 8th frame of test flights 06 and 09)
$G dataset build --flights data/benchmark/autonomous/flight-06a-ellipse \
  data/benchmark/autonomous/flight-09a-lemniscate --scenes data/scenes \
  --val flight-06a-ellipse,flight-09a-lemniscate --val-stride 8 --out runs/dataset-phase1
$G train --config configs/default-model-stage1.yaml --data runs/dataset-phase1/data.yaml \
  --imgsz 224 --out runs/train/default-phase1
# 3. phase 2: sigma 0.05 then 0.025 on the 10 training flights (every 4th frame) + scenes
$G dataset build --flights data/benchmark/autonomous --scenes data/scenes \
  --val flight-06a-ellipse,flight-09a-lemniscate --stride 4 --val-stride 8 --out runs/dataset-phase2
$G train --config configs/default-model-stage23.yaml --data runs/dataset-phase2/data.yaml \
  --imgsz 224 --weights runs/train/default-phase1/s1-sigma0.25/weights/best.pt \
  --out runs/train/default-phase2
# Phases 1-2 above ran at commit 3189997, whose labels named the corners by the gate's own
# up; since then a gate that looks turned by more than 45 deg is named as it looks (42 % of
# the benchmark's labels changed). To get the exact phase-2 weights, run steps 1-3 at that
# commit (git worktree add /tmp/gp-3189997 3189997), then come back for phase 3.
# 3b. phase 3: 60 min at sigma 0.025 on the renamed labels, from phase 2's best.pt
#     (the data of step 3, re-labelled: re-run steps 1 and 3 with this commit's code)
$G train --config configs/default-model-phase3.yaml --data runs/dataset-phase2/data.yaml \
  --imgsz 224 --weights runs/train/default-phase2/s3-sigma0.025/weights/best.pt \
  --out runs/train/default-phase3
# 3c. the learned corner refiner of --refine crop (on phase 2's training data, with the
#     crops the exported 224 model's own corners give: step 4's export first)
$G train-crop --data runs/dataset-phase2/data.yaml --out models/gatepose-corner-crop.onnx \
  --detector models/gatepose-yolov8n-pose_224.onnx
# 4. evaluate on all frames of the test flights, export
$G dataset build --flights data/benchmark/autonomous --scenes data/scenes \
  --val flight-06a-ellipse,flight-09a-lemniscate --out runs/dataset-full
cp runs/train/default-phase3/s3-sigma0.025/weights/best.pt models/gatepose-yolov8n-pose.pt
$G export --model models/gatepose-yolov8n-pose.pt --imgsz 224 --format onnx   # -> models/gatepose-yolov8n-pose_224.onnx
$G export --model models/gatepose-yolov8n-pose.pt --imgsz 192 --format onnx   # -> models/gatepose-yolov8n-pose_192.onnx
M=models/gatepose-yolov8n-pose
$G val --model ${M}_224.onnx --data runs/dataset-full/data.yaml --sigmas 0.025 --json > models/metrics-224-sigma0.025.json
$G val --model ${M}_224.onnx --data runs/dataset-full/data.yaml --sigmas 0.025 --refine edge --json > models/metrics-224-sigma0.025-refine.json
$G val --model ${M}_224.onnx --data runs/dataset-full/data.yaml --sigmas 0.025 --refine crop --json > models/metrics-224-sigma0.025-crop.json
$G val --model ${M}_224.onnx --data runs/dataset-full/data.yaml --sigmas 0.025 --refine crop+edge --json > models/metrics-224-sigma0.025-crop-edge.json
$G val --model ${M}_224.onnx --data runs/dataset-full/data.yaml --sigmas 0.25 --json > models/metrics-224-sigma0.25.json
$G val --model ${M}_192.onnx --data runs/dataset-full/data.yaml --sigmas 0.025 --json > models/metrics-192-sigma0.025.json
$G val --model $M.pt --data runs/dataset-full/data.yaml --sigmas 0.025 --imgsz 224 --json > models/metrics-224-sigma0.025-pt.json
