# Which of the rig's non-idealities decides each controller's Table 1 (issue 23, item 5): Sobol
# indices of the MAX offsets of both faults and the RMS of the second over six factors of
# plant_rig.yaml, on the paper's eq. (63) shortened as the link and loe_severity sweeps shorten it
# (from rest, the first fault 1 s in, the second 3 s after it, 8 s after that). The first fault's RMS
# has no value in this flight (its window starts 5 s after the fault, the second comes at 3 s), and
# the regulating times are ">10 s" (no number) in many flights: neither has an index.
#   scripts/sensitivity.py rig_table1 --controllers iifc,smc       (N = 256: 2048 flights per controller)
#   scripts/sensitivity.py rig_table1 --controllers pid,indi,oracle --n 128   (the field's baselines)
# Each scale multiplies the rig profile's value (1 = the profile); 0 takes the non-ideality away.
# The controllers keep the rig's settings (controller_rig.yaml: the actuator model of the nominal
# motor lag and one step of delay), so a lag or a delay away from nominal is also a model mismatch.
description: "Table 1 offsets (MAX of both faults, RMS of the second) over motor lag, delay, gyro noise, gyro bias, attitude noise, CoG torque on the rig"
sweep:
  base_scenario: paper
  duration: {after_last_fault: 8.0}
  plant_profiles:
    rig:
      params_files: {plant: [plant.yaml, plant_rig.yaml], controller: [controller.yaml, controller_rig.yaml]}
  controllers:                # --controllers iifc,smc: the paper's two; pid,indi,oracle: the baselines
    iifc: {controller: iifc}
    smc: {controller: smc}
    pid: {controller: pid}
    indi: {controller: indi}
    oracle: {controller: oracle}
  fault: {pattern: loe, rotor: [3], lambda: [0.9], onset_s: [1.0]}
  second_fault: {pattern: loe, rotor: [2], lambda: [0.8], after_s: [3.0]}
  seeds: [1]
  success: {max_error_deg: 10.0, recovery_band_deg: 1.0, recovery_within_s: 5.0, divergence_deg: 90.0}
factors:
  motor_lag_scale:          # both time constants (12.5 ms up, 25 ms down on the profile)
    bounds: [0.25, 2.0]
    kind: scale
    sets: {plant: [motor_time_constant, motor_time_constant_down]}
  command_delay_steps:      # 0, 1 or 2 control periods (the profile: 1)
    bounds: [0.0, 3.0]
    kind: integer
    sets: {plant: [command_delay_steps]}
  gyro_noise_scale:         # 8.73e-5 rad/s/sqrt(Hz) on the profile
    bounds: [0.0, 3.0]
    kind: scale
    sets: {plant: [gyro_noise_density]}
  gyro_bias_scale:          # ~0.1 deg/s per axis on the profile
    bounds: [0.0, 3.0]
    kind: scale
    sets: {plant: [gyro_bias]}
  attitude_noise_scale:     # 0.05 deg on the profile
    bounds: [0.0, 3.0]
    kind: scale
    sets: {plant: [attitude_noise_std]}
  cog_torque_scale:         # a 1 mm CoG offset on the profile
    bounds: [0.0, 3.0]
    kind: scale
    sets: {plant: [disturbance_torque]}
n: 256
seed: 7
metrics: [max_offset_1_deg, max_offset_2_deg, rms_2_deg]
