# The paper's experiment (Section 4, eq. 63) flown by every built-in controller, on both plant
# profiles: the paper's two (iifc with either observer, smc) beside the field's baselines (pid:
# PX4's cascade, indi: incremental nonlinear dynamic inversion) and oracle (the paper's law with the
# TRUE lambda read from fault/lambda: what knowing lambda would give this law; not flyable).
#   scripts/run_experiment.py baselines --jobs 2 --out runs/baselines   (docs/results.md, section 6)
# Each controller takes its own params file (its registration's: controller.yaml,
# controller_pid.yaml, controller_indi.yaml); the rig variant's controller_rig.yaml gives each what
# its core declares (smc/iifc/oracle: the boundary layer; iifc and indi: the actuator model of the
# rig's motors; pid: nothing), as scenario.shared_controller_settings does for every scenario.
description: "Paper Section 4, eq. (63), 170 s: iifc, iifc_control_law, smc, pid, indi, oracle on ideal and rig"
duration: 170.0
seed: 0
controllers: [iifc, iifc_control_law, smc, pid, indi, oracle]
record: true
fault_schedule:
  faults:
    - {rotor: 3, pattern: loe, start: 80.0, lambda: 0.9}
    - {rotor: 2, pattern: loe, start: 125.0, lambda: 0.8}
nodes:
  plant:
    control_rate: 500.0
    plant_rate: 1000.0
  controller:
    q_desired_wxyz: [1.0, 0.0, 0.0, 0.0]
    omega_desired: [0.0, 0.0, 0.0]
  injector:
    publish_rate: 50.0
variants:
  ideal: {}                                      # plant.yaml: no lag, no noise, no delay
  rig:                                           # as scenarios/paper.yaml's rig variant
    seed: 1
    params_files:
      plant: [plant_rig.yaml]
      controller: [controller_rig.yaml]
