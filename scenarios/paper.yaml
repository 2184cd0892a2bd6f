# The paper's experiment (Section 4): attitude regulation to q_d = [1 0 0 0] on the rig of
# Section 4 (J, l, epsilon), gains of Section 4, fault scenario eq. (63), 170 s, both controllers.
description: "Paper Section 4: eq. (63) LOE faults (rotor 3 -> 0.9 at 80 s, rotor 2 -> 0.8 at 125 s), 170 s"
duration: 170.0
seed: 0
controllers: [iifc, smc]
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
# Both plant profiles, each controller on each (issue: rig realism), plus the paper's observer as printed
# on the rig: bags in <out>/<variant>/<controller>/ and one report with five columns beside the paper's
# Table 1 (<out>/report/report.md).
variants:
  ideal: {}                                      # plant.yaml: no lag, no noise, no delay
  rig:                                           # lag, delay, IMU noise and bias, CoG torque (sourced values)
    seed: 1
    params_files:
      plant: [plant_rig.yaml]
      controller: [controller_rig.yaml]
  rig_commanded:                                 # the remedy taken away: as `rig`, but the observer's
    seed: 1                                      # regressor Phi = J^-1 L F of eq. (17) with F the commanded
    controllers: [iifc]                          # thrust, as printed: it reads the motor lag as lost
    params_files:                                # effectiveness, the loop limit-cycles (docs/results.md §2)
      plant: [plant_rig.yaml]
      controller: [controller_rig.yaml]
    nodes:
      controller: {observer_regressor: commanded}
