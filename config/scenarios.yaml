# The paper's three scenarios (Section 4), in ROS 2 parameter-file format.
# q_d,i(t) = offset_i + amplitude_i * sin(frequency * t + phase_i)   (reference: circle)
# q_d,i(t) = offset_i for t >= 0                                     (reference: step)
# From mass_change_time_s on, the PLANT's link masses become mass_change_link_mass_kg
# (a negative time means no change).  The controllers are not told.
/**:
  ros__parameters:
    scenarios:
      circle:
        reference: circle
        amplitude_rad: [0.14, 0.14]
        frequency_radps: 0.5
        phase_rad: [0.0, 1.5707963267948966]   # q_d = [0.14 sin 0.5t, 0.14 cos 0.5t]
        offset_rad: [0.0, 0.0]
        mass_change_time_s: -1.0
        mass_change_link_mass_kg: [2.0, 0.85]
      mass_change:
        reference: circle
        amplitude_rad: [0.14, 0.14]
        frequency_radps: 0.5
        phase_rad: [0.0, 1.5707963267948966]
        offset_rad: [0.0, 0.0]
        mass_change_time_s: 20.0
        mass_change_link_mass_kg: [3.0, 1.5]
      step:
        reference: step
        amplitude_rad: [0.0, 0.0]
        frequency_radps: 0.0
        phase_rad: [0.0, 0.0]
        offset_rad: [0.14, 0.14]
        mass_change_time_s: -1.0
        mass_change_link_mass_kg: [2.0, 0.85]
