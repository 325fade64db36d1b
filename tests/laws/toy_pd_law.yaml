# The toy law's config entry: its class and its gains (a ROS 2 parameter file, layered
# over config/ with --config).
/**:
  ros__parameters:
    laws:
      toy_pd: toy_pd_law:ToyPDLaw
    run:
      mode: toy_pd
controller:
  ros__parameters:
    gains:
      paper:
        toy_pd: {kp: [400.0, 200.0], kd: [40.0, 10.0]}
