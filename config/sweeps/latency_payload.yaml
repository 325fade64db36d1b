# Where do the NN laws break: sensor-to-torque latency x payload, for both gain profiles
# and both network profiles (scripts/sweep.py; docs/guides/sweeps.md shows the maps).
#
# "Payload": the simulated plant has no payload key; what it has is the scenario's mass
# change (the plant's link masses from mass_change_time_s on, the controller not told).
# A payload of p kg is modelled as link 2 made p kg heavier from t = 0, spread along
# the link as the plant's model spreads its own mass (centre of mass at l2 / 2, inertia
# recomputed), not as a point mass at the tip.
description: latency x payload, NN state and output feedback, both gain and network profiles
set:
  run.scenario: circle
  scenarios.circle.mass_change_time_s: 0.0     # the payload is there from the start
# The last axis varies fastest: the first ten points (--limit 10) are one law's
# latencies, so even a cut-short sweep crosses the latency where it breaks.
axes:
  run.mode: [state_feedback, output_feedback]
  run.gains: [paper, deployment]
  run.network: [paper, learning]
  payload_kg:
    values: [0.0, 0.25, 0.5, 0.75, 1.0]
    set:
      scenarios.circle.mass_change_link_mass_kg: {offset: [2.0, 0.85], scale: [0.0, 1.0]}
  run.latency_ms: [0.0, 0.25, 0.5, 1.0, 2.0, 3.0, 4.0, 6.0, 8.0, 10.0]
seeds: 3
design: {kind: grid}
maps:
  heatmap: [run.latency_ms, payload_kg]
  line: [run.latency_ms]
  panels: [run.gains, run.network]
