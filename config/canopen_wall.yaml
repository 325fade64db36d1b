# The wall clock over CANopen drives, at the rate the bus holds.  Measured on the test
# machine over udp_multicast, both ends under SCHED_FIFO 85 (docs/benchmarks/canopen.md,
# quiet): 250 Hz held in every round, 500 Hz and 1 kHz not in every round.  There the
# output-feedback circle with the deployment gains is stable at 250 Hz, its rms error
# within 3 % of the simulated plant's at the same rate (docs/guides/canopen.md).
#
#   python scripts/bringup.py --plant canopen --emulate --clock wall \
#       --config config/canopen_wall.yaml
#
# Measure your robot PC's bus (bench/benchmark_canopen.py) and set both values from it.
/**:
  ros__parameters:
    loop:
      rate_hz: 250.0
