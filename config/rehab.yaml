# Parameters of the whole rehab stack, in ROS 2 parameter-file format.
#
# The same file is read by the offline simulator (scripts/simulate.py) and by every
# node (`--ros-args --params-file config/rehab.yaml`).  `/**` applies to every node.
# Each key is validated on load (rehab_config/schema.py); an unknown key, a value of
# the wrong length or sign is a ConfigError that names the key.
/**:
  ros__parameters:
    robot:
      # Table 1 of the paper.  This is the true plant AND the nominal model used by
      # the model-based law (21); a scenario's mass change only touches the plant.
      link_mass_kg: [2.0, 0.85]
      link_length_m: [0.35, 0.31]
      # ASSUMPTION: Table 1 omits l_ci; we use l_ci = l_i / 2 (uniform links).
      com_fraction: [0.5, 0.5]
      # Table 1: I_i = 1/4 m_i l_i^2 (recomputed from m_i when the mass changes).
      inertia_coefficient: [0.25, 0.25]
      # ASSUMPTION: the paper gives no value of g.
      gravity_mps2: 9.81
      # The robot's names of joint 1 and joint 2 (its /joint_states `name`, its effort
      # controller's `joints`). Every node picks these two out of a larger JointState.
      joint_names: [joint1, joint2]
    loop:
      rate_hz: 1000.0          # control and sampling rate [Hz]; dt = 1 / rate_hz
    run:
      mode: output_feedback    # a key of `laws`: model_based | state_feedback | output_feedback
                               # | pid | computed_torque | slotine_li (the baselines)
      scenario: circle         # a key of `scenarios` (config/scenarios.yaml)
      gains: paper             # a key of controller `gains`: paper | deployment
      network: paper           # a key of controller `nn`: paper | learning
      # What `bringup.py --clock wall` runs unless --gains / --network say otherwise: the
      # profile a user on a real robot gets.  Chosen with config/sweeps/wall_default.yaml
      # (docs/guides/sweeps.md, "The wall-clock default"): the least rms error on the
      # circle among the profiles stable up to the required latency margin.
      wall_clock_gains: deployment
      wall_clock_network: learning
      duration_s: 40.0
      settle_s: 5.0            # error metrics are taken over t >= settle_s
      latency_ms: 0.0          # emulated sensor-to-torque delay (offline and lockstep)
      # A run is called stable when every signal stays finite and
      # max |q - q_d| over t >= settle_s stays below this bound [rad].
      stability_error_bound_rad: 0.05
    laws:
      # The control laws run.mode can name: <mode>: <package.module>:<Class>.  The class
      # declares its label, plot style, what it reads, its gains model and its tick
      # (rehab_controller.laws.ControlLaw); its gains go under controller.gains.<profile>.
      # A law of your own: its module (importable: on PYTHONPATH), one line here and its
      # gains (docs/guides/adding-a-law.md).
      model_based: rehab_controller.laws:ModelBasedLaw           # (21)
      state_feedback: rehab_controller.laws:StateFeedbackLaw     # (23) + (25)
      output_feedback: rehab_controller.laws:OutputFeedbackLaw   # (42) + (43)
      # baselines (issue 29; docs/guides/baselines.md): what a user would run instead
      pid: rehab_controller.baselines:PIDLaw                     # PID + gravity comp.
      computed_torque: rehab_controller.baselines:ComputedTorqueLaw  # (21), nominal model
      slotine_li: rehab_controller.baselines:SlotineLiLaw        # regressor adaptive
    safety:
      # Enforced by the controller AND by the plant/driver side; fixed at start-up
      # (a runtime parameter change is refused), so nothing arriving over the graph
      # can raise them.
      torque_limit_nm: [50.0, 50.0]      # |tau_i| clipped; every clip is counted
      position_limit_rad: [1.0, 1.0]     # controller: |q_i| beyond -> safe stop (latched)
      velocity_limit_radps: [20.0, 20.0] # controller: |v_i| beyond -> safe stop (latched)
      measurement_timeout_ticks: 20      # controller: no fresh sample for 20 ms -> stop
      command_timeout_ticks: 20          # plant/driver: no fresh command for 20 ms -> stop
      # At start the plant/driver holds the arm (as a brake) until the controller's
      # first fresh command: the first messages of a new graph may take tens of ms.
      # That hold is no fault.  No command at all within this (1 s), or no fresh one
      # within command_timeout_ticks of the first: a failed start, reported.
      startup_timeout_ticks: 1000
      # The plant/driver's own limits, checked on its sensors whatever the controller
      # does; wider than the controller's so the controller trips first.
      # A range per joint, [lower, upper], need not be symmetric (a real arm's is not).
      plant_position_lower_rad: [-1.2, -1.2]
      plant_position_upper_rad: [1.2, 1.2]
      plant_velocity_limit_radps: [25.0, 25.0]
      # A sample is accepted only if its stamp is within +-stamp_window_s of the
      # receiving node's clock and newer than the last one (rehab_safety/stamps.py): so
      # one bad stamp blinds a node for at most this long.  Cover the robot-PC /
      # control-PC clock offset plus the worst latency.
      stamp_window_s: 0.25
      # A position sample is accepted only if it is within reach of the last accepted
      # one: |q - q_last| <= plant_velocity_limit * elapsed + sample_noise_rad per joint
      # (rehab_safety/plausibility.py); a bit flip (1e200 rad) or a rogue's 0.5 rad
      # is dropped and counted, however finite.  Cover the sensor's noise, both
      # samples' worth [rad].
      sample_noise_rad: 0.005
      # ... and near the line through the last two accepted ones: within what the
      # arm's acceleration limit allows, plus the noise (rehab_safety/plausibility.py).
      # The torque limit gives the arm at most |M^-1| (tau_limit + |G|) = 956 and 3291
      # rad/s^2 (worst pose of the nominal model), plus Coriolis at speed: rounded up.
      sample_acceleration_limit_radps2: [1500.0, 5000.0]
      # /joint_states, /effort_controller/commands and /observer/joint_states must have
      # exactly one publisher; a second one (a stale driver, a forgotten test node) is
      # an ERROR on /diagnostics and a summary event.  stop: the controller (its input)
      # and the plant (commands) stop the arm; warn: report only; auto: stop with the
      # wall clock, warn with the sim clock.
      second_publisher_response: auto
      resume:
        # After a watchdog stop ends by itself (fresh data again) the reference moved on
        # while the arm was held; resumed as it was, the law's first torque saturates.
        # The law's reference is re-aligned to the held arm (at rest) and blended back
        # to q_d over blend_s, and its torque ramped from the gravity torque over
        # torque_ramp_s (rehab_controller/reentry.py) [s].
        blend_s: 0.5
        torque_ramp_s: 0.05
        # A step on a sample older than late_sample_ms (beyond the path's own fastest
        # latency) does not run the law: the deployment gains are stable up to 5 ms of
        # latency and unstable at 6 ms (docs/guides/sweeps.md), so a late sample's torque
        # may be the unstable one.  It holds the arm instead (counted: late_steps_held);
        # late_handover_steps late steps in a row hand the arm over to the robot side's
        # own stop on its own, fresher sensors (no more commands: late_handovers).
        late_sample_ms: 5.0
        late_handover_steps: 20
      outage:
        # A managed node that dies (the controller, the observer) is restarted by bringup,
        # at most max_restarts_per_minute times a minute (one more ends the session), and
        # brought back configured and active; meanwhile the robot side holds the arm.  A
        # stop caused by a fault does not end by itself (IEC 60204-1): the arm stays held
        # until the operator resumes (scripts/estop.py resume).  auto_resume: true lets
        # bringup resume by itself once the node is back (simulation and tests only).
        auto_resume: false
        max_restarts_per_minute: 3
      stop:
        # The reaction to an e-stop, a limit, a watchdog or a non-finite law output, on
        # both sides (rehab_safety/stop.py).  category 0: 0 N m at once (power cut, the
        # arm falls).  category 1: brake with tau = -D q' + G(q) (nominal gravity); once
        # every |q'_i| <= capture_velocity_radps a spring K_hold to that position joins
        # (so a pushing patient cannot make it drift); at rest (every |q'_i| <=
        # rest_velocity_radps), or after stop_time_s (an overrun, counted), after_stop:
        # hold = keep holding with that law (gravity compensation + spring + damping),
        # zero = 0 N m.  Only 0 and 1 are accepted (2 or 3 is a ConfigError): IEC
        # 60204-1 category 2 (brake, keep power on to hold) is 1 with after_stop: hold.
        category: 1
        damping_nms_per_rad: [12.0, 3.0]
        # |D q'| is clipped to this: a wrong velocity (an observer estimate peaking
        # after a stall) can then push the arm only this hard [N m]
        max_brake_torque_nm: [20.0, 6.0]
        stop_time_s: 0.5
        capture_velocity_radps: 1.0
        rest_velocity_radps: 0.05
        after_stop: hold
        # K_hold: a patient's push J^T f (about 1 N m on joint 2) drifts the held arm by
        # J^T f / K_hold; 80 N m/rad keeps that near 0.013 rad (20 let it reach 0.05).
        # D with it keeps the hold near critically damped (zeta ~ 0.8 with M_22 ~ 0.04).
        hold_stiffness_nm_per_rad: [200.0, 80.0]

plant:
  ros__parameters:
    initial_position_rad: [0.0, 0.0]     # (72)
    initial_velocity_radps: [0.0, 0.0]   # (72)
    user_force:
      # f(t) = bias + sin_amplitude * sin(w t) + cos_amplitude * cos(w t) + d(t) [N]
      # Paper: f = [sin t + 1 + d, 2 cos t + 0.5 + d].  ASSUMPTION: one draw of d per
      # tick, shared by both components, held over the tick (zero-order hold).
      bias_n: [1.0, 0.5]
      sin_amplitude_n: [1.0, 0.0]
      cos_amplitude_n: [0.0, 2.0]
      frequency_radps: 1.0
      noise_std_n: 1.0                   # std of d(t); 0 disables it
    position_noise_std_rad: 0.0          # Gaussian noise on the published position
    seed: 0                              # seeds both noise streams (independently)
    integrator_substeps: 1               # RK4 steps per 1 ms tick
    end_stops:
      # Mechanical joint range (a real arm has hard stops): beyond it a stiff, damped
      # contact torque -K (q - q_stop) - B q' pushes back (never pulls).  Inside the
      # range it is exactly 0, so the paper's runs (|q| < 0.3 rad) are unchanged bit
      # for bit.  Beyond the plant's own limits (safety.plant_position_lower_rad / _upper_rad).
      enabled: true
      lower_rad: [-1.5, -1.5]
      upper_rad: [1.5, 1.5]
      stiffness_nm_per_rad: [20000.0, 20000.0]
      damping_nms_per_rad: [20.0, 5.0]
    mujoco:
      # The MuJoCo plant (simulate.py / bringup.py --plant mujoco, rehab_mujoco): the arm
      # of the URDF generated from `robot`, stepped by MuJoCo (RK4, 1 ms), with the
      # non-ideal effects of one set below (--effects picks one; docs/guides/mujoco.md).
      effects: ideal
      effect_sets:
        ideal:                               # the rigid arm of Table 1, nothing else
          joint_damping_nms_per_rad: [0.0, 0.0]
          coulomb_friction_nm: [0.0, 0.0]
          armature_kgm2: [0.0, 0.0]
          encoder_counts_per_rev: 0          # 0: exact position
          torque_noise_std_nm: [0.0, 0.0]
          torque_ripple_nm: [0.0, 0.0]
          torque_ripple_cycles_per_rev: 0
          payload_kg: 0.0
          link_mass_error_percent: [0.0, 0.0]
        realistic:
          # Values typical of a small geared rehabilitation arm (issue 19 gives the first
          # five; the rest are ASSUMPTIONS of the same order, docs/guides/mujoco.md).
          joint_damping_nms_per_rad: [0.05, 0.05]
          coulomb_friction_nm: [0.1, 0.1]
          armature_kgm2: [0.01, 0.01]
          encoder_counts_per_rev: 131072     # 2^17, a 17-bit absolute encoder
          torque_noise_std_nm: [0.02, 0.02]
          torque_ripple_nm: [0.05, 0.05]
          torque_ripple_cycles_per_rev: 6
          payload_kg: 0.5
          link_mass_error_percent: [5.0, -5.0]
    canopen:
      # Two CiA 402 drives on CANopen, one per joint (bringup.py --plant canopen,
      # rehab_canopen; docs/guides/canopen.md), in cyclic synchronous torque mode.
      # python-can's interface and channel: on a robot PC `socketcan` and `can0`; here
      # (no vcan) `udp_multicast` carries the frames between processes on one host.
      interface: udp_multicast
      channel: 239.74.163.2                # udp_multicast: the group; socketcan: can0
      port: 43113                          # udp_multicast only
      node_ids: [1, 2]                     # joint 1's drive, joint 2's drive
      eds_file: ''                         # '' = the CiA 402 defaults (rehab_canopen/od.py)
      # ASSUMPTIONS of a small geared arm (a 200 mN m motor, 100:1 gear, 1024-line
      # encoder read in quadrature); set your drives' values.  The target torque
      # (0x6071) is in per mille of rated_torque_nm at the motor: 1 per mille is
      # 0.2 mN m x 100 = 0.02 N m at the joint.
      rated_torque_nm: [0.2, 0.2]          # motor rated torque, as the drive's 0x6076
      gear_ratio: [100.0, 100.0]           # motor turns per joint turn
      encoder_counts_per_rev: [4096, 4096] # at the motor (what 0x6064 counts)
      # The shortest wall-clock period this bus and these drives keep; a faster
      # loop.rate_hz is refused at start-up (lockstep is not limited: time is the SYNC
      # count).  Measured over udp_multicast on the 2-core test machine, both ends under
      # SCHED_FIFO 85, quiet (docs/benchmarks/canopen.md): 250 Hz held in every round,
      # 500 Hz and 1 kHz in some.  config/canopen_wall.yaml runs the loop at 250 Hz.
      # Measure your robot PC's bus again (bench/benchmark_canopen.py): a socketcan bus at
      # 1 Mbit/s carries the 5 frames of a tick in about 0.5 ms.
      min_period_s: 0.004
      reply_wait_s: 0.5                    # lockstep: a SYNC's TPDOs within this [s]
      # A drive whose TPDO1 is missing this many ticks in a row is lost: a hardware
      # fault (the robot side stops the arm).  As safety.command_timeout_ticks.
      lost_tpdo_ticks: 20
      sdo_wait_s: 1.0                      # start-up: an SDO answer, a 402 transition [s]

observer:
  ros__parameters:
    epsilon: 0.001                       # (40)-(41)
    lambda1: [4.0, 2.0]                  # lambda_bar_1 of joint 1 and joint 2
    # Exact (matrix-exponential) discretizations; see rehab_observer/high_gain.py:
    #   zoh_newest   x1 held at the newest sample over the interval ending at it
    #   zoh_previous x1 held at the previous sample (classic causal hold)
    #   foh          x1 linear between samples
    #   euler        forward Euler; diverges at 1 kHz (kept only to demonstrate that)
    discretization: zoh_newest

controller:
  ros__parameters:
    # The paper's law (21) "requires the fully-known system dynamics": with true it
    # also knows the scenario's mass change (ideal benchmark); false keeps Table 1.
    model_based_knows_mass_change: true
    nn:
      # Network profiles; run.network picks one (simulate.py / bringup.py --network).
      # S_k(Z) = exp(-||Z / input_scale - mu_k||^2 / eta_squared), Z = [x1, x2, alpha1,
      # alpha1'] (8,), W_i' = -Gamma_i (S z2_i + sigma_i W_i), ||W_i|| <= weight_bound.
      paper:
        # The paper's network.  ASSUMPTION: "256 nodes with centers in [-1,1]^8" is read
        # as the 2^8 = 256 corners of {-c, c}^8 with c = center_magnitude.
        centers: corners
        center_magnitude: 1.0
        input_scale: [1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0]   # Z unscaled
        eta_squared: 1.0
        sigma: [0.02, 0.02]
        gamma: [10.0, 10.0]              # Gamma_i = gamma_i * I_256
        weight_bound: .inf               # no projection (the paper has none)
      learning:
        # OURS, not the paper's (docs/guides/learning-network.md): centres on a 7 x 7
        # grid over the positions' operating region, a few active at every point.
        centers: grid
        # x1 scaled by the reference amplitude 0.14 rad, so the grid's +-1.5 covers
        # |q| <= 0.21 rad (the circle and the step with margin) with spacing 0.035 rad.
        # The other six inputs get one centre at 0 and scales of about 4x their largest
        # steady-tracking value, so their Gaussian factor is ~1 while tracking and
        # fades out in fast transients (no learning from the initial transient).
        grid_levels: [7, 7, 1, 1, 1, 1, 1, 1]
        grid_half_width: [1.5, 1.5, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
        input_scale: [0.14, 0.14, 1.0, 1.0, 2.0, 2.0, 50.0, 50.0]
        eta_squared: 0.25                # width = grid spacing: ~9 centres active
        # Gamma: the learnt torque c = W^T S follows c' ~ -Gamma ||S||^2 z2 (||S||^2 ~ 1.6
        # on the grid), i.e. an integral action with time constant ~K2 / (Gamma ||S||^2)
        # = 0.2-0.4 s at the paper's K2; sigma: the leakage leaves z2 = sigma c / ||S||^2,
        # ~1e-6 rad of z1 at c = 12.6 N m (the changed gravity load), far below the
        # noise floor.  Tuned offline (README): Gamma 50..200 x sigma 1e-4..1e-3.
        sigma: [0.0001, 0.0001]
        gamma: [100.0, 100.0]
        # Largest ||W_i|| seen in the three scenarios is ~26 (joint 1, mass change):
        # the bound only acts if something goes wrong.
        weight_bound: 100.0              # projection onto ||W_i|| <= 100
    robust:
      # Robust term of law (23):
      #   paper:   - sgn(z2) (.) J^T f_bar       (as printed; the default)
      #   bounded: - sgn(z2) (.) |J^T| f_bar     (actually bounds z2^T J^T f)
      #   none:    no robust term
      term: paper
      sign: sign                         # sign | boundary_layer (sat(z2 / width))
      boundary_layer_width: 0.01         # [rad/s]
      force_bound_n: [3.0, 3.4]          # f_bar of the paper
    gains:
      paper:
        model_based:     {k1: [10.0, 10.0],  k2: [8.0, 8.0]}
        state_feedback:  {k1: [50.0, 50.0],  k2: [30.0, 30.0]}
        output_feedback: {k1: [200.0, 80.0], k2: [60.0, 20.0]}
        # The baselines (docs/guides/baselines.md).  Each profile's gains come from one
        # rule and a latency budget tau: 2.5 ms here, 5 ms in deployment (its margin).
        # PID: per joint Kp = M w^2, Kd = 2 zeta M w, Ki = Kp w / n on the nominal M_ii at
        # the operating point q = 0, M = (0.360, 0.0408) kg m^2
        # (rehab_controller.baselines.pid_gains).  zeta = 1: no overshoot; n = 4: the
        # integrator a quarter as fast.  w: the crossover of the arm's PD loop, ~4 w at
        # zeta = 1 (the effective inertia with the other joint free is ~M_ii / 2), loses
        # at most 30 deg to the delay: 4 w tau <= pi / 6, w = pi / (24 tau) ~ 50 rad/s at
        # 2.5 ms: Kp = (899, 102) N m/rad, Kd = (36.0, 4.08) N m s/rad, Ki = (11240, 1276)
        # N m/(rad s).  |u_I| <= 10 N m: 20 % of the torque limit, the rest left to P and
        # D in a saturation.
        pid: {bandwidth_radps: [50.0, 50.0], damping_ratio: [1.0, 1.0],
              integral_ratio: [4.0, 4.0], integral_limit_nm: [10.0, 10.0],
              operating_point_rad: [0.0, 0.0]}
        # law (21)'s gains, with the nominal model and no force sensor
        computed_torque: {k1: [10.0, 10.0], k2: [8.0, 8.0]}
        # Slotine-Li: the poles of the PID's PD part, Lambda = w, K_D = M_ii w (w and M_ii
        # as above).  Gamma of g1, g2 (gravity, what joint i's s sees at ~1 N m per N m):
        # K_D,i^2 / (10 M_ii), 0.4 x the critically damped theta-s loop.  Gamma of the
        # inertia constants a1..a3: 0.01, ~1e-4 of g1's; their regressor entries are
        # accelerations, which the circle hardly excites but the observer's transients do
        # (0.1 loses the 2.5 ms margin).  Box: theta_hat in [0.25, 4] x the nominal.
        slotine_li: {k1: [50.0, 50.0], k2: [18.0, 2.04],
                     adaptation_gain: [0.01, 0.01, 0.01, 90.0, 10.2],
                     parameter_box: [0.25, 4.0]}
      deployment:
        # For a real 1 kHz loop: tuned so the largest stable sensor-to-torque latency
        # (scripts/latency_sweep.py) exceeds the p99 latency measured in wall-clock
        # mode on our 2-core test machine (docs/reference/clocks.md, "Gain profiles and
        # latency margins").  Output feedback (the wall-clock default, with the learning network): chosen by
        # config/sweeps/wall_default.yaml, the least rms on the circle among the gains
        # stable to 5 ms (3x the wall-clock p99 plus a robot-PC / control-PC hop);
        # joint 1's K2 above 12 and joint 2's above 2.5 lose that margin.
        model_based:     {k1: [10.0, 10.0],  k2: [5.0, 4.0]}
        state_feedback:  {k1: [40.0, 40.0],  k2: [10.0, 4.0]}
        output_feedback: {k1: [60.0, 40.0],  k2: [12.0, 2.5]}
        # the baselines: the paper profile's rules at tau = 5 ms, w = pi / (24 tau) ~ 25
        # rad/s: PID Kp = (225, 25.5), Kd = (18.0, 2.04), Ki = (1405, 160); Slotine-Li
        # K_D = M_ii w, Gamma of g_i = K_D,i^2 / (10 M_ii).  Computed torque: as
        # model_based here.
        pid: {bandwidth_radps: [25.0, 25.0], damping_ratio: [1.0, 1.0],
              integral_ratio: [4.0, 4.0], integral_limit_nm: [10.0, 10.0],
              operating_point_rad: [0.0, 0.0]}
        computed_torque: {k1: [10.0, 10.0], k2: [5.0, 4.0]}
        slotine_li: {k1: [25.0, 25.0], k2: [9.0, 1.02],
                     adaptation_gain: [0.01, 0.01, 0.01, 22.5, 2.55],
                     parameter_box: [0.25, 4.0]}
