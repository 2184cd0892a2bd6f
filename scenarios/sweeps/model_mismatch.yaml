# The proposed controller's actuator model against the rig's motors: the model's lag from 0.5x to 2x
# the plant's (plant_rig.yaml: 12.5 ms spin-up, 25 ms spin-down, 1 step of command delay), the model's
# spin-down scaled with it (up_down) or equal to its spin-up (symmetric), the model's delay one step
# short, right, or one step long; against the standard SMC (no model) and the held-thrust observer
# with the commanded thrust in its regressor (no actuator model at all), on the rig, under a single LOE on rotor 3
# (the paper's first faulty rotor) of three severities, 5 seeds.
#   scripts/sweep.py model_mismatch        (results: docs/results.md, section 4)
# Shortened around the fault as loe_severity: onset 2 s, 8 s after it.
description: "iifc actuator-model error x0.5..x2, symmetric vs up/down, delay -1/0/+1, vs smc, rig, rotor 3"
base_scenario: paper
duration: {after_last_fault: 8.0}
plant_profiles:
  rig:
    params_files: {plant: [plant.yaml, plant_rig.yaml], controller: [controller.yaml, controller_rig.yaml]}
controllers:
  iifc: {controller: iifc}                                            # the model of the axes below
  iifc_commanded: {controller: iifc, observer_regressor: commanded}   # commanded thrust, no model
  smc: {controller: smc}
fault:
  pattern: loe
  rotor: [3]
  lambda: [0.9, 0.7, 0.5]
  onset_s: 2.0
actuator_model:
  time_constant_factor: [0.5, 0.625, 0.75, 0.875, 1.0, 1.25, 1.5, 1.75, 2.0]   # 0.5x..2x, 0.75x and 1.5x included
  shape: [up_down, symmetric]
  delay_offset_steps: [-1, 0, 1]
seeds: [1, 2, 3, 4, 5]
success:
  max_error_deg: 10.0
  recovery_band_deg: 1.0
  recovery_within_s: 5.0
  divergence_deg: 90.0
report: {compare: [iifc, smc]}
