# What the rig's non-idealities do to each controller, and what the controller settings of
# controller_rig.yaml are for (docs/results.md, section 3): every run on the `rig` plant profile
# (plant_rig.yaml), eq. (63), 170 s, seed 1; one report column per controller setting.
description: "Rig profile, eq. (63), 170 s: the controller settings of controller_rig.yaml one at a time"
duration: 170.0
seed: 1
controllers: [smc_phi_0_05, smc, iifc_commanded_regressor, iifc_symmetric_model, iifc_no_leakage, iifc]
controller_variants:
  smc_phi_0_05: {controller: smc, boundary_layer_width: 0.05}          # the ideal profile's boundary layer
  iifc_commanded_regressor: {controller: iifc, observer_regressor: commanded}   # no actuator model
  iifc_symmetric_model: {controller: iifc, actuator_time_constant_down: -1.0}   # model lag 12.5 ms both ways
  iifc_no_leakage: {controller: iifc, observer_null_leakage: 0.0}     # the paper's observer, no leakage
record: true
fault_schedule:
  faults:
    - {rotor: 3, pattern: loe, start: 80.0, lambda: 0.9}
    - {rotor: 2, pattern: loe, start: 125.0, lambda: 0.8}
params_files:
  plant: [plant_rig.yaml]
  controller: [controller_rig.yaml]
nodes:
  plant:
    control_rate: 500.0
    plant_rate: 1000.0
