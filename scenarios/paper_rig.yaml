# The paper's experiment (Section 4, eq. 63, 170 s) on the `paper_rig` profile: the rig fitted to
# the paper's published numbers by `scripts/calibrate.py --target paper` (plant_paper_rig.yaml,
# controller_paper_rig.yaml; docs/results.md section 9), the paper's two controllers and the field's
# baselines. The report puts Table 1 of each run beside the paper's.
#   scripts/run_experiment.py paper_rig --jobs 2 --out runs/paper_rig
description: "Paper Section 4, eq. (63), 170 s, on the paper_rig profile: iifc, smc, pid, indi, oracle"
duration: 170.0
seed: 0
controllers: [iifc, smc, pid, indi, oracle]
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
  paper_rig:                                     # the rig profile, then the fit on top
    seed: 1
    params_files:
      plant: [plant_rig.yaml, plant_paper_rig.yaml]
      controller: [controller_rig.yaml, controller_paper_rig.yaml]
