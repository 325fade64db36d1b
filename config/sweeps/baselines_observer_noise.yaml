# The observer's map for the output-feedback baseline: observer epsilon x position noise on
# the axes of observer_noise.yaml (law (42)'s map), so the two read side by side
# (docs/guides/baselines.md shows the maps).
description: observer epsilon x position noise, Slotine-Li (output feedback), both gain profiles
set:
  run.mode: slotine_li
  run.scenario: circle
axes:
  run.gains: [paper, deployment]
  observer.epsilon: [0.0005, 0.001, 0.002, 0.005, 0.01, 0.02]
  plant.position_noise_std_rad: [0.0, 0.00001, 0.00003, 0.0001, 0.0003, 0.001]
seeds: 2
design: {kind: grid}
maps:
  heatmap: [observer.epsilon, plant.position_noise_std_rad]
  line: [plant.position_noise_std_rad]
  panels: [run.gains]
