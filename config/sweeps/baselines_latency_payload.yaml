# Where do the baselines break: latency x payload on the axes of latency_payload.yaml (the
# NN laws' map), so the two read side by side (docs/guides/baselines.md shows the maps).
# The payload is link 2 made p kg heavier from t = 0, as in latency_payload.yaml.
description: latency x payload, the baselines (PID, computed torque, Slotine-Li), both gain profiles
set:
  run.scenario: circle
  scenarios.circle.mass_change_time_s: 0.0     # the payload is there from the start
axes:
  run.mode: [pid, computed_torque, slotine_li]
  run.gains: [paper, deployment]
  run.latency_ms: [0.0, 0.25, 0.5, 1.0, 2.0, 3.0, 4.0, 6.0, 8.0, 10.0]
  payload_kg:
    values: [0.0, 0.25, 0.5, 0.75, 1.0]
    set:
      scenarios.circle.mass_change_link_mass_kg: {offset: [2.0, 0.85], scale: [0.0, 1.0]}
seeds: 2
design: {kind: grid}
maps:
  heatmap: [run.latency_ms, payload_kg]
  line: [run.latency_ms]
  panels: [run.gains]
