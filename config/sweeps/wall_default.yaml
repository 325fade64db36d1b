# The wall-clock default (run.wall_clock_gains / run.wall_clock_network in rehab.yaml):
# output feedback on the circle, the deployment profile's K2 against the sensor-to-torque
# latency, with the paper's and the learning network.  20 s runs, as
# `bringup.py --clock wall --duration 20` (docs/guides/sweeps.md, "The wall-clock default").
# K1 stays [60, 40]: raising it gained little and cost latency margin.
description: wall-clock default, output feedback, deployment K2 x latency x network
set:
  run.mode: output_feedback
  run.scenario: circle
  run.gains: deployment
  run.duration_s: 20.0
  run.settle_s: 5.0
  controller.gains.deployment.output_feedback.k1: [60.0, 40.0]
axes:
  run.network: [paper, learning]
  controller.gains.deployment.output_feedback.k2:
    - [8.0, 2.0]
    - [12.0, 2.0]
    - [12.0, 2.5]
    - [12.0, 3.0]
    - [16.0, 2.5]
  run.latency_ms: [0.0, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0]
seeds: 2
design: {kind: grid}
maps:
  heatmap: [controller.gains.deployment.output_feedback.k2, run.latency_ms]
  line: [run.latency_ms]
  panels: [run.network]
