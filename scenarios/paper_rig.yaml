# The paper's experiment on the less ideal `rig` plant profile (motor lag, one sample of command
# delay, IMU noise and bias, CoG torque: quad_ftc_sim/config/plant_rig.yaml) with the controller
# settings for it (quad_ftc_control/config/controller_rig.yaml; see docs/results.md).
description: "Paper Section 4 (eq. 63, 170 s) on the rig plant profile"
duration: 170.0
seed: 1
controllers: [iifc, smc]
record: true
fault_schedule:
  faults:
    - {rotor: 3, pattern: loe, start: 80.0, lambda: 0.9}
    - {rotor: 2, pattern: loe, start: 125.0, lambda: 0.8}
params_files:
  plant: [plant_rig.yaml]
  controller: [controller_rig.yaml]
nodes: {}
