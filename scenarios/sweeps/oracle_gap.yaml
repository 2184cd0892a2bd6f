# What knowing lambda is worth to the paper's law, and why the oracle loses to iifc on the rig:
# iifc (lambda estimated), oracle (the same law and allocation with the true lambda) and smc
# (lambda taken as 1) on the ideal plant, the rig, and the rig without each of its two unmodelled
# inputs: the CoG torque (disturbance_torque) and the sensor errors (gyro noise and bias,
# attitude-estimate noise).   scripts/sweep.py oracle_gap   (docs/results.md, section 6)
description: "iifc vs oracle vs smc: rotor 3 LOE, lambda 0.3..1, ideal, rig, rig without CoG torque, rig without sensor errors"
base_scenario: paper
duration: {after_last_fault: 8.0}
plant_profiles:
  ideal:
    params_files: {plant: [plant.yaml], controller: [controller.yaml]}
  rig:
    params_files: {plant: [plant.yaml, plant_rig.yaml], controller: [controller.yaml, controller_rig.yaml]}
  rig_no_cog_torque:
    params_files: {plant: [plant.yaml, plant_rig.yaml], controller: [controller.yaml, controller_rig.yaml]}
    nodes: {plant: {disturbance_torque: [0.0, 0.0, 0.0]}}
  rig_no_sensor_errors:
    params_files: {plant: [plant.yaml, plant_rig.yaml], controller: [controller.yaml, controller_rig.yaml]}
    nodes: {plant: {gyro_noise_density: 0.0, gyro_bias: [0.0, 0.0, 0.0], attitude_noise_std: 0.0}}
controllers:
  iifc: {controller: iifc}
  oracle: {controller: oracle}
  smc: {controller: smc}
fault:
  pattern: loe
  rotor: [3]
  lambda: [0.3, 0.5, 0.7, 0.9, 1.0]
  onset_s: [1.0]
seeds: [1, 2, 3]
success:
  max_error_deg: 10.0
  recovery_band_deg: 1.0
  recovery_within_s: 5.0
  divergence_deg: 90.0
report: {compare: [iifc, oracle]}
