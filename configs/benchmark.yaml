# The default benchmark set (gatepose synth benchmark): 12 autonomous flights as in
# thesis Table 3.2. Keys are the fields of gatepose.synth.benchmark.BenchmarkConfig.
seed: 0
# Per-flight length in seconds; null = the trajectory's own two laps plus hover_s before
# and after (ellipse ~9.2 s, lemniscate ~11.3 s: 14,760 frames for the 12 flights);
# "full" = the real flight's frame count (Table 3.2, 36,985 frames: hours on 2 cores).
duration_s: null
hover_s: 0.5
speed_scale: 1.0
# Generation order: the test flights (06 ellipse low light, 09 lemniscate high blur) first.
flights: [6, 9, 1, 2, 3, 4, 5, 7, 8, 10, 11, 12]
# true: each flight's tracking wobble (2 cm) is drawn from its seed, so the six flights of
# a trajectory differ in geometry too; false (the generated default set): one path each.
vary_path: false
# Rendering: no supersampling, physical motion blur with one sub-frame per 4 px of image
# motion during the exposure (2 ms normal, 6 ms high blur), at most 4 sub-frames, the gaps
# between them filled by a line kernel along the motion (CPU time: see docs/simulator.md).
supersample: 1
max_subframes: 4
px_per_subframe: 4.0
jpeg_quality: 90
chunk: 16
