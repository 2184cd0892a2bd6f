# The rig fitted to the paper's published numbers (issue 23, item 4):
#   scripts/calibrate.py --target paper            (this spec; --spec NAME for another)
# Every candidate flies eq. (63) headless with the proposed controller (iifc) and the standard SMC
# (smc) on one plant, under the same noise draw; the cost is the distance to Table 1 and to the
# Section 4 swings (quad_ftc_experiment.calibrate.paper_target, docs/calibration.md).
# The flight is eq. (63) shortened: from rest, the first fault at 10 s (the paper's 80 s), the second
# 45 s after it (the paper's 125 s), 35 s after that (the paper's 160 s, the end of the 2nd RMS
# window): every Table 1 window is the paper's, relative to its fault; the 70 s before the first
# fault that the paper flew and this flight does not only hold the attitude at rest.
description: "Table 1 and the Section 4 swings, both controllers, one plant: the paper_rig fit"
sweep:
  base_scenario: paper
  duration: {after_last_fault: 35.0}
  plant_profiles:
    rig:
      params_files: {plant: [plant.yaml, plant_rig.yaml], controller: [controller.yaml, controller_rig.yaml]}
  controllers:
    iifc: {controller: iifc}
    smc: {controller: smc}
  fault: {pattern: loe, rotor: [3], lambda: [0.9], onset_s: [10.0]}
  second_fault: {pattern: loe, rotor: [2], lambda: [0.8], after_s: [45.0]}
  seeds: [1]
  metrics: [table1]
  success: {max_error_deg: 30.0, recovery_band_deg: 1.0, recovery_within_s: 10.0, divergence_deg: 90.0}
# What the fit may change, each within the range a physical rig of this kind allows (the reasons:
# docs/calibration.md, "--target paper"). The controllers keep the paper's Section 4 gains.
parameters:
  # The unit of the observer's gamma is open in the paper (gamma = 1 with thrust in newtons or in a
  # normalised command changes the observer's rate by orders of magnitude). A change of unit
  # multiplies gamma and divides c, so c gamma = 2.5 >= 3/2 of Theorem 1 holds throughout.
  observer_unit_scale:
    {start: 1.0, bounds: [1.0e-6, 1.0], log: true, kind: scale, sets: {controller: [observer_gamma, /observer_c]}}
  # Motor lag of hobby motors and propellers: 12.5 / 25 ms (PX4's Gazebo model) x [0.5, 8] =
  # 6-100 ms spin-up, 12-200 ms spin-down; the observer's actuator model follows the plant (the
  # experimenter knows the motors).
  motor_lag_scale:
    start: 1.0
    bounds: [0.5, 8.0]
    log: true
    kind: scale
    sets:
      plant: [motor_time_constant, motor_time_constant_down]
      controller: [actuator_time_constant, actuator_time_constant_down]
  # Transport delay, ESC update and attitude-filter latency: 0-7 control periods (0-14 ms).
  command_delay_steps:
    {start: 1.0, bounds: [0.0, 8.0], kind: integer, sets: {plant: [command_delay_steps], controller: [actuator_delay_steps]}}
  # Gimbal bearing friction per axis (none on the rig profile).
  gimbal_viscous_friction:
    {start: 0.0, bounds: [0.0, 0.02], kind: value, sets: {plant: [gimbal_viscous_friction]}}
  gimbal_coulomb_friction:
    {start: 0.0, bounds: [0.0, 0.05], kind: value, sets: {plant: [gimbal_coulomb_friction]}}
  # The paper gives J and l but no mass: the collective thrust (hover of 1.5 kg on the profile) of
  # a 1.0-2.45 kg vehicle; the fault's torque is proportional to it.
  hover_thrust_scale:
    {start: 1.0, bounds: [0.67, 1.63], kind: scale, sets: {plant: [initial_rotor_thrust], controller: [collective_thrust]}}
  # The paper's law writes sign(s); an implementation needs a boundary layer (its width is not in
  # the paper): 0.02-2 rad/s.
  boundary_layer_width:
    {start: 0.2, bounds: [0.02, 2.0], log: true, kind: value, sets: {controller: [boundary_layer_width]}}
seed: 1
generations: 30
popsize: 10
